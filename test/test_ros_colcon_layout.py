"""colcon builds the package the way a ROS 2 workspace does, and `ros2 run`'s lookup (the
ament index, then <prefix>/lib/uav_goal_comm/<node>) finds every node; the installed
run_all.sh then runs a short simulation from the install tree alone."""

import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

from ament_index_python.packages import get_package_prefix
import pytest

ROOT = Path(__file__).resolve().parents[1]
COLCON = Path(sys.executable).parent / 'colcon'
NODES = ('bs_agent', 'channel', 'uav', 'target', 'metrics', 'sim_clock')


def _copy_package(dest):
    """The package's sources only (no .venv, caches or build trees of the checkout)."""
    ignore = shutil.ignore_patterns('__pycache__', '*.egg-info', '*.pt')
    for name in ('package.xml', 'setup.py', 'setup.cfg'):
        shutil.copy2(ROOT / name, dest / name)
    for name in ('resource', 'config', 'launch_scripts', 'uav_goal_comm'):
        shutil.copytree(ROOT / name, dest / name, ignore=ignore)


@pytest.mark.skipif(not COLCON.exists(), reason='colcon-common-extensions not installed')
def test_colcon_install_layout_and_ros2_run_lookup(tmp_path, ros_domain_id):
    src = tmp_path / 'ws' / 'src' / 'uav_goal_comm'
    src.mkdir(parents=True)
    _copy_package(src)
    ws = tmp_path / 'ws'
    build = subprocess.run([str(COLCON), '--log-base', 'log', 'build', '--base-paths', 'src',
                            '--build-base', 'build', '--install-base', 'install'],
                           cwd=ws, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout + build.stderr
    prefix = ws / 'install' / 'uav_goal_comm'
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix),
               PYTHONPATH=str(prefix / 'lib' / f'python{sys.version_info.major}.'
                              f'{sys.version_info.minor}' / 'site-packages'),
               ROS_DOMAIN_ID=str(ros_domain_id))
    # what `ros2 run uav_goal_comm <node>` does: package prefix from the ament index
    os.environ['AMENT_PREFIX_PATH'], saved = str(prefix), os.environ.get('AMENT_PREFIX_PATH')
    try:
        found = Path(get_package_prefix('uav_goal_comm'))
    finally:
        if saved is None:
            del os.environ['AMENT_PREFIX_PATH']
        else:
            os.environ['AMENT_PREFIX_PATH'] = saved
    assert found == prefix
    for node in NODES:
        exe = found / 'lib' / 'uav_goal_comm' / node
        assert exe.is_file() and os.access(exe, os.X_OK), exe
    share = found / 'share' / 'uav_goal_comm'
    assert (share / 'package.xml').is_file()
    assert (share / 'config' / 'scenario.yaml').is_file()
    assert (share / 'config' / 'ros_params.yaml').is_file()
    # the installed scripts import the installed package, not the checkout
    probe = subprocess.run([sys.executable, '-c', 'import uav_goal_comm; print('
                            'uav_goal_comm.__file__)'], env=env, capture_output=True,
                           text=True, timeout=60, cwd=tmp_path)
    assert probe.stdout.startswith(str(prefix)), probe.stdout + probe.stderr
    out = tmp_path / 'run'
    run = subprocess.run(['bash', str(share / 'launch_scripts' / 'run_all.sh'),
                          '--domain-id', str(ros_domain_id), '--episodes', '1',
                          '--set', 'timing.episode_ttis=10', '--output-dir', str(out),
                          '--timeout', '120'],
                         env=dict(env, UAV_GOAL_COMM_VENV=str(Path(sys.executable).parents[1])),
                         capture_output=True, text=True, timeout=180, cwd=tmp_path)
    assert run.returncode == 0, run.stdout + run.stderr
    assert f'{prefix}/lib/uav_goal_comm' in run.stdout  # run_all.sh ran the installed nodes
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['ttis'] == 10 and 'P(success)' in run.stdout
