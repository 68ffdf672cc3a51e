"""colcon builds the package the way a ROS 2 workspace does, and `ros2 run`'s lookup (the
ament index, then <prefix>/lib/uav_goal_comm/<node>) finds every node; the installed
run_all.sh then runs a short simulation from the install tree alone. The message package
(interfaces/uav_goal_comm_interfaces, ament_cmake) is inside the package's folder, where
colcon does not look: `--base-paths src src/uav_goal_comm/interfaces` finds both. setup.sh
builds the message package with colcon (launch_scripts/build_interfaces.sh: VENV/ros_ws),
and its install there is checked as a working message package of its own; the workspace
here builds the Python package over the venv (its C++ is not compiled a second time)."""

import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import time

from ament_index_python.packages import get_package_prefix
import procs
import pytest
from run_files import finish_short_run
from run_files import short_run_params

pytestmark = pytest.mark.cli

ROOT = Path(__file__).resolve().parents[1]
COLCON = Path(sys.executable).parent / 'colcon'
NODES = ('bs_agent', 'channel', 'uav', 'target', 'metrics', 'sim_clock')
VENV = Path(sys.prefix)
INTERFACES = 'uav_goal_comm_interfaces'


def _copy_package(dest):
    """The package's sources only (no .venv, caches or build trees of the checkout)."""
    ignore = shutil.ignore_patterns('__pycache__', '*.egg-info', '*.pt')
    for name in ('package.xml', 'setup.py', 'setup.cfg'):
        shutil.copy2(ROOT / name, dest / name)
    for name in ('resource', 'config', 'launch_scripts', 'uav_goal_comm', 'interfaces'):
        shutil.copytree(ROOT / name, dest / name, ignore=ignore)


def _site_packages(prefix):
    return (prefix / 'lib' / f'python{sys.version_info.major}.{sys.version_info.minor}' /
            'site-packages')


#: setup.sh's colcon install of the message package (launch_scripts/build_interfaces.sh)
INTERFACES_PREFIX = VENV / 'ros_ws' / 'install' / INTERFACES


@pytest.fixture(scope='module')
def colcon_prefix(tmp_path_factory):
    """The package built once by colcon into a temporary workspace: its install prefix."""
    if not COLCON.exists():
        pytest.skip('colcon-common-extensions not installed')
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'uav_goal_comm'
    src.mkdir(parents=True)
    _copy_package(src)

    def listed(*base_paths):
        run = subprocess.run([str(COLCON), '--log-base', 'log', 'list', '--names-only',
                              *base_paths], cwd=ws, capture_output=True, text=True,
                             timeout=120)
        return sorted(run.stdout.split()), run.stdout + run.stderr

    names, text = listed()
    assert names == ['uav_goal_comm'], text
    names, text = listed('--base-paths', 'src', 'src/uav_goal_comm/interfaces')
    assert names == ['uav_goal_comm', INTERFACES], text
    # the underlay is the venv (rclpy, the wheels' CMake packages and the message package
    # setup.sh installed), as after `source .venv/bin/activate`
    env = dict(os.environ, AMENT_PREFIX_PATH=str(VENV),
               PATH=f'{VENV / "bin"}{os.pathsep}{os.environ["PATH"]}')
    build = subprocess.run([str(COLCON), '--log-base', 'log', 'build', '--base-paths', 'src',
                            '--build-base', 'build', '--install-base', 'install'],
                           cwd=ws, capture_output=True, text=True, timeout=1200, env=env)
    assert build.returncode == 0, build.stdout + build.stderr
    assert 'Summary: 1 package finished' in build.stdout, build.stdout
    return ws / 'install' / 'uav_goal_comm'


def test_colcon_builds_and_installs_the_message_package(tmp_path):
    """setup.sh's colcon install of uav_goal_comm_interfaces alone (not the venv's copy)
    gives the messages: the module from install/, its libraries, its .msg files and index
    entry."""
    prefix = INTERFACES_PREFIX
    assert (prefix / 'share' / INTERFACES / 'package.xml').is_file(), \
        f'no colcon install of {INTERFACES} at {prefix}: run launch_scripts/setup.sh'
    share = prefix / 'share' / INTERFACES
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' /
            INTERFACES).is_file()
    sources = sorted(p.name for p in (ROOT / 'interfaces' / INTERFACES / 'msg').glob('*.msg'))
    assert sources and sorted(p.name for p in (share / 'msg').glob('*.msg')) == sources
    env = dict(os.environ, PYTHONPATH=str(_site_packages(prefix)),
               LD_LIBRARY_PATH=f'{prefix / "lib"}{os.pathsep}'
                               f'{os.environ.get("LD_LIBRARY_PATH", "")}')
    probe = subprocess.run([sys.executable, '-c', f'''
import {INTERFACES}
from {INTERFACES}.msg import Command
from rclpy.serialization import deserialize_message, serialize_message
msg = Command(k_max=3, tti=7)
assert deserialize_message(serialize_message(msg), Command) == msg
print({INTERFACES}.__file__)
'''], env=env, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert probe.returncode == 0, probe.stdout + probe.stderr
    assert probe.stdout.startswith(str(prefix)), probe.stdout


def test_colcon_install_layout_and_ros2_run_lookup(colcon_prefix, tmp_path, ros_domain_id):
    prefix = colcon_prefix
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix),
               PYTHONPATH=str(_site_packages(prefix)),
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


ROS2 = Path(sys.executable).parent / 'ros2'


@pytest.mark.skipif(not ROS2.exists(), reason='the ROS 2 CLI is not installed in this venv: '
                    'run ROS2CLI_SRC=../shared/vendor/ros2cli-jazzy-src.tar.gz '
                    'launch_scripts/setup.sh --with-ros2cli (CI does)')
def test_real_ros2_cli_on_the_colcon_install(colcon_prefix, tmp_path, ros_domain_id):
    """As after `source install/setup.bash` over the venv: ros2 finds the installed package
    first, `ros2 run` starts every node from <prefix>/lib/uav_goal_comm, `ros2 node list`
    sees them, and the installed package reads its config through the ament index."""
    prefix = colcon_prefix
    venv = Path(sys.prefix)
    env = dict(os.environ, AMENT_PREFIX_PATH=f'{prefix}{os.pathsep}{venv}',
               PYTHONPATH=str(_site_packages(prefix)), ROS_DOMAIN_ID=str(ros_domain_id))

    def ros2(*args, timeout=120):
        return subprocess.run([str(ROS2), *args], env=env, capture_output=True, text=True,
                              timeout=timeout, cwd=tmp_path)

    assert ros2('pkg', 'prefix', 'uav_goal_comm').stdout.strip() == str(prefix)
    probe = subprocess.run([sys.executable, '-c', 'from uav_goal_comm.core.config import '
                            'default_scenario_path; print(default_scenario_path())'],
                           env=env, capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert probe.stdout.strip() == str(prefix / 'share' / 'uav_goal_comm' / 'config' /
                                       'scenario.yaml'), probe.stdout + probe.stderr
    share = prefix / 'share' / 'uav_goal_comm'
    params = ['--ros-args', '--params-file', str(share / 'config' / 'ros_params.yaml'),
              '--params-file', str(short_run_params(tmp_path))]
    nodes = {}
    try:
        for node in NODES:  # the clock last: the others wait for it, seen by node list
            if node == 'sim_clock':
                want = sorted(f'/{n}' for n in NODES if n != 'sim_clock')
                deadline = time.monotonic() + 120
                while True:  # short windows, again until every node is seen
                    listed = ros2('node', 'list', '--no-daemon', '--spin-time', '1')
                    if sorted(listed.stdout.split()) == want or time.monotonic() > deadline:
                        break
                assert sorted(listed.stdout.split()) == want, listed.stdout + listed.stderr
            nodes[node] = procs.start([str(ROS2), 'run', 'uav_goal_comm', node, *params],
                                      env=env, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    except BaseException:
        procs.cleanup(*nodes.values())
        raise
    finish_short_run(nodes, tmp_path)
