"""Honest parameters with the real `ros2 param` CLI (issue 19 item 6): every parameter is
read-only (a set is refused with a reason) or honoured when set (viz's rate_hz, the
recorder's quiet_s: a set callback checks and applies it); a command-line `-p` wins over the
shipped params file's node section, and the node says which value it used."""

import os
from pathlib import Path
import subprocess
import sys
import time

import procs
import pytest

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
ROS2 = VENV / 'bin' / 'ros2'
#: wall s of a call's fixed spin when its (two) CLI nodes start: short, because the wait
#: for the node is `--timeout` below, which returns as soon as the node is discovered
SPIN_S = '0.2'
#: wall s `ros2 param` itself waits for the node to be discovered (`--timeout N`, its
#: default 1 s: under load that missed the node, and every miss cost a whole new call)
NODE_WAIT_S = '60'
PARAMS = ROOT / 'config' / 'ros_params.yaml'

pytestmark = [pytest.mark.cli, pytest.mark.skipif(
    not ROS2.exists(), reason='the ROS 2 CLI is not installed in this venv: run '
    'ROS2CLI_SRC=../shared/vendor/ros2cli-jazzy-src.tar.gz launch_scripts/setup.sh '
    '--with-ros2cli')]


def _env(domain_id):
    return dict(os.environ, AMENT_PREFIX_PATH=str(VENV), ROS_DOMAIN_ID=str(domain_id),
                PATH=f'{VENV / "bin"}{os.pathsep}{os.environ["PATH"]}',
                PYTHONUNBUFFERED='1')


def _ros2(env, *args):
    proc = subprocess.run([str(ROS2), *args], env=env, capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    return proc.stdout + proc.stderr


def _param(env, verb, node, name, *value, timeout_s=120):
    """`ros2 param VERB`: the CLI waits (`--timeout`) until it discovered the node, and its
    service call waits for the node's services; called again if it still said 'Node not
    found'."""
    deadline = time.monotonic() + timeout_s
    while True:
        text = _ros2(env, 'param', verb, '--no-daemon', '--spin-time', SPIN_S, '--timeout',
                     NODE_WAIT_S, node, name, *value).strip()
        if 'Node not found' not in text or time.monotonic() > deadline:
            return text


def _start(env, log_path, role, *args):
    log = open(log_path, 'w')
    proc = procs.start([str(ROS2), 'run', 'uav_goal_comm', role, '--ros-args', *args],
                       env=env, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    log.close()
    return proc


def _stop(proc, log_path):
    """Ctrl-C as in a terminal (the process group: `ros2 run` and its node; SIGKILL after
    procs.stop's 60 s)."""
    procs.stop(proc, group=True)


def _ended_as_a_ros_node(proc, log_path):
    """The idle node took the Ctrl-C as a ROS 2 node does: exit 0 (not killed)."""
    assert proc.returncode == 0, (proc.returncode, log_path.read_text()[-3000:])


def _wait_for_line(proc, log_path, text, timeout_s=120):
    deadline = time.monotonic() + timeout_s
    while text not in log_path.read_text():
        assert proc.poll() is None, log_path.read_text()
        assert time.monotonic() < deadline, f'no {text!r} in {log_path}'
        time.sleep(0.05)


def test_viz_honours_rate_hz_and_refuses_the_rest(tmp_path, ros_domain_id):
    env = _env(ros_domain_id)
    log = tmp_path / 'viz.log'
    viz = _start(env, log, 'viz', '--params-file', str(PARAMS))
    try:
        _wait_for_line(viz, log, 'reading the poses')  # up, its services with it
        assert _param(env, 'set', '/viz', 'rate_hz', '2.5') == 'Set parameter successful'
        _wait_for_line(viz, log, 'rate_hz set to 2.5: markers at most 2.5 times per wall '
                       'second from now on')
        assert _param(env, 'get', '/viz', 'rate_hz') == 'Double value is: 2.5'
        refused = _param(env, 'set', '/viz', 'rate_hz', '0.0')
        assert refused.startswith('Setting parameter failed') and 'rate_hz must be a double ' \
            'in (0, 1000], got 0.0' in refused, refused
        assert _param(env, 'get', '/viz', 'rate_hz') == 'Double value is: 2.5'
        for name, value in (('markers_subscribers', '3'), ('scenario_file', 'x.yaml')):
            refused = _param(env, 'set', '/viz', name, value)
            assert refused.startswith('Setting parameter failed') and 'read-only' in refused, \
                (name, refused)
    finally:
        _stop(viz, log)
    _ended_as_a_ros_node(viz, log)


def test_the_recorder_honours_quiet_s_and_refuses_the_rest(tmp_path, ros_domain_id):
    env = _env(ros_domain_id)
    log = tmp_path / 'recorder.log'
    recorder = _start(env, log, 'recorder', '-p', f'bag_dir:={tmp_path / "bag"}')
    try:
        _wait_for_line(recorder, log, 'recording ')
        assert _param(env, 'set', '/recorder', 'quiet_s', '2.5') == 'Set parameter successful'
        _wait_for_line(recorder, log, 'quiet_s set to 2.5 s')
        assert _param(env, 'get', '/recorder', 'quiet_s') == 'Double value is: 2.5'
        refused = _param(env, 'set', '/recorder', 'quiet_s', '-1.0')
        assert 'quiet_s must be a double in [0, 3600], got -1.0' in refused, refused
        for name, value in (('bag_dir', '/tmp/elsewhere'), ('stop_after_abort', 'false')):
            refused = _param(env, 'set', '/recorder', name, value)
            assert refused.startswith('Setting parameter failed') and 'read-only' in refused, \
                (name, refused)
    finally:
        _stop(recorder, log)
    _ended_as_a_ros_node(recorder, log)


def test_a_command_line_p_wins_over_the_params_file_and_says_so(tmp_path, ros_domain_id):
    """The issue's case: the shipped file's `/**/metrics: output_dir: ''` beat `-p`."""
    env = _env(ros_domain_id)
    log = tmp_path / 'metrics.log'
    out = tmp_path / 'out'
    metrics = _start(env, log, 'metrics', '--params-file', str(PARAMS),
                     '-p', f'output_dir:={out}', '-p', 'start_timeout_s:=300.0')
    try:
        _wait_for_line(metrics, log, "parameter output_dir: using the command line's -p "
                       f"output_dir:='{out}', not the params file's '' (the command line "
                       'wins)')
        assert _param(env, 'get', '/metrics', 'output_dir') == f'String value is: {out}'
        # a value only the file or only the command line gives is simply used
        assert _param(env, 'get', '/metrics', 'start_timeout_s') == 'Double value is: 300.0'
        assert _param(env, 'get', '/metrics', 'liveness_timeout_s') == 'Double value is: 3.0'
        assert (out / 'ttis.jsonl').exists()  # it did write where the command line said
    finally:
        _stop(metrics, log)
    _ended_as_a_ros_node(metrics, log)
