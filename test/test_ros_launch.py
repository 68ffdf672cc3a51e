"""`ros2 launch uav_goal_comm uav_goal_comm.launch.py` on the pip route (issue 19 item 4): the
real ros2 CLI's launch verb (ros2launch, jazzy) starts the six nodes; a short run goes to
its end with the records of the core env, and a terminal's Ctrl-C (SIGINT to the launch's
process group) keeps the partial summary."""

import importlib.util
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from held_runs import held_params
from held_runs import held_with_records
import procs
import pytest

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.policies import PController
from uav_goal_comm.graph.reference import first_difference
from uav_goal_comm.graph.reference import reference_records

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
ROS2 = VENV / 'bin' / 'ros2'
LAUNCH_FILE = 'uav_goal_comm.launch.py'
NODES = ('sim_clock', 'bs_agent', 'channel', 'uav', 'target', 'metrics')
OVERRIDES = 'timing.episode_ttis=20'
#: the run is held before this TTI when the Ctrl-C comes (well under way): the partial
#: summary holds exactly these TTIs
UNDER_WAY_TTIS = 200

pytestmark = [pytest.mark.cli, pytest.mark.skipif(
    not (VENV / 'bin' / 'ros2').exists(), reason='the ROS 2 CLI is not installed in this '
    'venv: run ROS2CLI_SRC=../shared/vendor/ros2cli-jazzy-src.tar.gz launch_scripts/setup.sh '
    '--with-ros2cli (CI does)'), pytest.mark.skipif(
    importlib.util.find_spec('ros2launch') is None, reason='ros2launch (`ros2 launch`) is not '
    'installed: setup.sh installs it from ROS_JAZZY_SRC (default '
    '../shared/vendor/ros-jazzy-extra-src.tar.gz), which was not there '
    '(launch_scripts/build_ros_extras.sh)')]


def _env(domain_id):
    """What `source .venv/bin/activate` gives (plus this test's domain)."""
    return dict(os.environ, AMENT_PREFIX_PATH=str(VENV), ROS_DOMAIN_ID=str(domain_id),
                PATH=f'{VENV / "bin"}{os.pathsep}{os.environ["PATH"]}',
                PYTHONUNBUFFERED='1')


def _launch(out, domain_id, *args):
    log = open(out.parent / f'{out.name}_launch.log', 'w')
    cmd = [str(ROS2), 'launch', 'uav_goal_comm', LAUNCH_FILE, f'output_dir:={out}',
           f'scenario_overrides:={OVERRIDES}', *args]
    proc = procs.start(cmd, env=_env(domain_id), cwd=out.parent, stdout=log,
                       stderr=subprocess.STDOUT)
    log.close()
    return proc, out.parent / f'{out.name}_launch.log'


def _records(out: Path) -> list[dict]:
    path = out / 'ttis.jsonl'
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.endswith('}')]


def test_the_launch_file_is_installed_and_lists_its_arguments(tmp_path, ros_domain_id):
    shown = subprocess.run([str(ROS2), 'launch', 'uav_goal_comm', LAUNCH_FILE, '--show-args'],
                           env=_env(ros_domain_id), capture_output=True, text=True,
                           timeout=120, cwd=tmp_path)
    assert shown.returncode == 0, shown.stdout + shown.stderr
    for name in ('episodes', 'policy', 'output_dir', 'namespace', 'seed', 'params_file',
                 'scenario_overrides', 'checkpoint'):
        assert f"'{name}'" in shown.stdout, (name, shown.stdout)


@pytest.mark.parametrize('namespace', ['', 'sim_l'])
def test_ros2_launch_runs_the_graph_to_the_end(tmp_path, ros_domain_id, namespace):
    out = tmp_path / 'run'
    proc, log = _launch(out, ros_domain_id, 'episodes:=3', 'seed:=6',
                        *([f'namespace:={namespace}'] if namespace else []))
    try:
        procs.finish(proc, 240, 'ros2 launch')
    finally:
        procs.cleanup(proc)
    text = log.read_text()
    assert proc.returncode == 0, text[-5000:]
    for node in NODES:  # each started and ended by the launch
        assert f'[{node}-' in text and 'process has finished cleanly' in text, (node, text)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['complete'] is True and summary['ttis'] == 60, summary
    assert summary['rejected_messages'] == 0
    scenario = load_scenario(None, [OVERRIDES, 'seed=6'])
    reference = reference_records(scenario, PController(scenario), 3)
    assert first_difference(_records(out), reference) is None
    if namespace:  # the nodes' loggers name it: [<namespace>.<node>]
        assert f'[{namespace}.sim_clock]: all participants matched' in text, text[-5000:]


def test_a_failing_node_makes_ros2_launch_exit_1_naming_it(tmp_path, ros_domain_id):
    out = tmp_path / 'run'
    proc, log = _launch(out, ros_domain_id, 'episodes:=1', 'policy:=no_such_policy')
    try:
        procs.finish(proc, 240, 'ros2 launch')
    finally:
        procs.cleanup(proc)
    text = log.read_text()
    assert proc.returncode == 1, text[-5000:]
    assert 'node bs_agent exited with code 2' in text, text[-5000:]


def test_ctrl_c_on_ros2_launch_keeps_the_partial_summary(tmp_path, ros_domain_id):
    """The Ctrl-C comes while the run is held (held_runs.py: the params file's hold_at_tti
    for the target) and metrics closed the TTIs before the hold (the target flies ahead of
    metrics: those in flight still close after its hold is said): still going, not long."""
    out = tmp_path / 'run'
    proc, log = _launch(out, ros_domain_id, 'episodes:=20',
                        f'params_file:={held_params(out, UNDER_WAY_TTIS)}')
    try:
        deadline = time.monotonic() + 180
        # two events: the clock's line and the records on disk
        while not held_with_records(out, UNDER_WAY_TTIS, clock_log=log):
            assert proc.poll() is None, log.read_text()[-5000:]
            assert time.monotonic() < deadline, log.read_text()[-5000:]
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the terminal's whole foreground group
        procs.finish(proc, 120, 'ros2 launch after Ctrl-C')
    finally:
        procs.cleanup(proc)
    text = log.read_text()
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['complete'] is False and summary['written_by'] == 'metrics', text[-5000:]
    assert summary['ttis'] == UNDER_WAY_TTIS == len(_records(out)), summary['ttis']
    assert any('SIGINT' in f for f in summary['failure']), summary['failure']
    # ros2 launch ends as it does on a Ctrl-C (0): the nodes' 130 are the stop's, not failures
    assert proc.returncode == 0, text[-5000:]
    assert 'exited with code' not in text, text[-5000:]
    for node in NODES:  # each stopped by the signal in a run (130)
        assert f'[{node}-' in text, node
    assert text.count('exit code 130') == len(NODES), text[-5000:]
