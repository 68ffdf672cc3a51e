"""Ctrl-C keeps the run (issue 19 item 1): the signals a terminal sends.

A terminal's Ctrl-C sends SIGINT to every process of the foreground process group at once:
run_all.sh, its supervisor, every node, the recorder; the supervisor then signals its nodes
again. Each test starts the processes in a session of their own and sends the signal to the
whole group (``os.killpg``), as the terminal does, or SIGTERM to run_all.sh alone (a service
manager). Every ending keeps the partial summary.json (``complete: false``, the TTIs done:
as many as ttis.jsonl holds) and exits 128 + the signal; a second Ctrl-C during the orderly
stop does not lose it. Each run is held (held_runs.py: the target's hold_at_tti) before TTI
UNDER_WAY_TTIS when the signal comes, a run still going that costs no CPU while the test
acts, not a long one. The tests wait for events (the clock's hold line, a line in a log),
never for a fixed time.
"""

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
from run_files import alive
from run_files import pids

pytestmark = pytest.mark.graph

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
ROS2 = VENV / 'bin' / 'ros2'
OVERRIDES = ['timing.episode_ttis=20']
ROLES = ('sim_clock', 'channel', 'uav', 'target', 'metrics', 'bs_agent')
#: start the commands (argv[1]: role -> argv) in this process group, each with its log in
#: argv[2]; wait for all; write role -> exit code to argv[3]
LEADER = '''
import json, signal, subprocess, sys
signal.signal(signal.SIGINT, lambda *_: None)
cmds, out, codes = json.loads(sys.argv[1]), sys.argv[2], sys.argv[3]
nodes = {}
for role, cmd in cmds.items():
    with open(f'{out}/{role}.log', 'w') as log:
        nodes[role] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
result = {}
for role, proc in nodes.items():
    while True:
        try:
            result[role] = proc.wait()
            break
        except InterruptedError:
            pass
with open(codes, 'w') as f:
    json.dump(result, f)
'''
#: the run is held before this TTI when the signal comes (well under way): the partial
#: summary holds exactly these TTIs
UNDER_WAY_TTIS = 30
#: the runs' length, past the hold: a run that is not held ends by itself and fails the wait
EPISODES = 3


def _records(out: Path) -> int:
    path = out / 'ttis.jsonl'
    if not path.exists():
        return 0
    return sum(1 for line in path.read_text().splitlines() if line.endswith('}'))


def _held(out: Path) -> bool:
    """Held before TTI UNDER_WAY_TTIS with its records (a rehearsal's SIGTERM came after the
    hold line, before metrics' last record: 29 TTIs in the summary)."""
    return held_with_records(out, UNDER_WAY_TTIS)


def _wait_for(what: str, condition, procs_=(), timeout_s: float = 120.0,
              log: Path | None = None) -> None:
    """Poll ``condition`` until it holds; fail if one of ``procs_`` exits first (with the
    tail of ``log``, run_all.sh's output, in the message)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        tail = '' if log is None else '\n' + log.read_text()[-3000:]
        for proc in procs_:
            assert proc.poll() is None, \
                f'{proc.args[:3]} exited ({proc.returncode}) before {what}{tail}'
        assert time.monotonic() < deadline, f'no {what} within {timeout_s} s{tail}'
        time.sleep(0.05)


def _run_all(tmp_path, domain_id, *extra):
    out = tmp_path / 'run'
    log = open(tmp_path / 'run_all.log', 'w')
    cmd = ['bash', str(ROOT / 'launch_scripts' / 'run_all.sh'), '--domain-id', str(domain_id),
           '--output-dir', str(out), '--episodes', str(EPISODES), '--timeout', '300',
           '--no-plot', '--params', str(held_params(out, UNDER_WAY_TTIS)), *extra] + \
        [a for o in OVERRIDES for a in ('--set', o)]
    proc = procs.start(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    log.close()
    return proc, out


def _assert_partial_summary(out: Path, signal_name: str) -> dict:
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['complete'] is False and summary['failed'] is True, summary['failure']
    assert summary['written_by'] == 'metrics'
    assert any(signal_name in f for f in summary['failure']), summary['failure']
    assert summary['ttis'] == UNDER_WAY_TTIS == _records(out), summary['ttis']
    return summary


def _assert_no_hard_stop(out: Path) -> None:
    """No node was cut short: no KeyboardInterrupt, no traceback in any node log."""
    for role in ROLES:
        text = (out / f'{role}.log').read_text(errors='replace')
        assert 'KeyboardInterrupt' not in text and 'Traceback' not in text, (role, text[-3000:])


@pytest.mark.parametrize('presses', [1, 2])
def test_ctrl_c_in_a_terminal_keeps_the_partial_summary(tmp_path, ros_domain_id, presses):
    """With two presses the second must come while run_all.sh is still stopping: the
    supervisor is held (SIGSTOP, its signals pending) from before the first press until
    run_all.sh has noted the second ('already stopping'), so the stop cannot end between
    the two, however slow this process is to send the second (a rehearsal under load saw
    the whole stop end first)."""
    proc, out = _run_all(tmp_path, ros_domain_id)
    log = tmp_path / 'run_all.log'
    supervisor = None
    try:
        _wait_for(f'the hold before TTI {UNDER_WAY_TTIS}', lambda: _held(out), [proc], log=log)
        started = pids(out)
        if presses == 2:
            supervisor = _supervisor_of(proc.pid)
            os.kill(supervisor, signal.SIGSTOP)
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the whole foreground group
        if presses == 2:  # again, once run_all.sh has begun its orderly stop
            _wait_for('orderly stop', lambda: 'interrupted by SIGINT' in log.read_text(),
                      [proc], log=log)
            os.killpg(proc.pid, signal.SIGINT)
            _wait_for('the second press noted', lambda: 'already stopping' in log.read_text(),
                      [proc], log=log)
            os.kill(supervisor, signal.SIGCONT)  # its stop goes on, with the signals it got
        procs.finish(proc, 120, 'run_all.sh after Ctrl-C')
    finally:
        if supervisor is not None and alive(supervisor):
            os.kill(supervisor, signal.SIGCONT)
        procs.cleanup(proc)
    text = log.read_text()
    assert proc.returncode == 130, text[-3000:]
    assert [r for r, pid in started.items() if alive(pid)] == []
    _assert_partial_summary(out, 'interrupted by SIGINT')
    _assert_no_hard_stop(out)
    assert 'INCOMPLETE after' in text and 'partial results (marked incomplete)' in text, text
    if presses == 2:
        assert 'already stopping' in text, text[-3000:]
    assert (out / 'bag' / 'metadata.yaml').exists()  # the recorder closed its bag too


def test_sigterm_to_run_all_keeps_the_partial_summary_and_exits_143(tmp_path, ros_domain_id):
    proc, out = _run_all(tmp_path, ros_domain_id)
    try:
        _wait_for(f'the hold before TTI {UNDER_WAY_TTIS}', lambda: _held(out), [proc])
        started = pids(out)
        proc.send_signal(signal.SIGTERM)  # run_all.sh alone, as a service manager does
        procs.finish(proc, 120, 'run_all.sh after SIGTERM')
    finally:
        procs.cleanup(proc)
    text = (tmp_path / 'run_all.log').read_text()
    assert proc.returncode == 143, text[-3000:]
    assert [r for r, pid in started.items() if alive(pid)] == []
    # run_all.sh passes the stop on to its nodes as SIGINT (the supervisor's stop)
    _assert_partial_summary(out, 'interrupted by SIGINT')
    _assert_no_hard_stop(out)


def _supervisor_of(run_all_pid: int) -> int:
    """The pid of run_all.sh's supervisor (its child ``python -m ...runtime.supervisor``)."""
    children = Path(f'/proc/{run_all_pid}/task/{run_all_pid}/children').read_text().split()
    found = [int(c) for c in children if 'runtime.supervisor' in
             Path(f'/proc/{c}/cmdline').read_bytes().decode(errors='replace')]
    assert len(found) == 1, (children, found)
    return found[0]


def test_a_supervisor_that_cannot_stop_leaves_no_node_behind(tmp_path, ros_domain_id):
    """The supervisor stopped (SIGSTOP: it can take no signal, reap nothing) when run_all.sh
    gets SIGTERM: past --stop-timeout run_all.sh stops the nodes of its pids file itself
    (SIGINT: metrics still writes the partial summary), kills the supervisor, and exits only
    once every node is gone (the rehearsal saw six nodes outlive a stop under load)."""
    proc, out = _run_all(tmp_path, ros_domain_id, '--stop-timeout', '1')
    supervisor = None
    try:
        _wait_for(f'the hold before TTI {UNDER_WAY_TTIS}', lambda: _held(out), [proc])
        started = pids(out)
        supervisor = _supervisor_of(proc.pid)
        os.kill(supervisor, signal.SIGSTOP)
        proc.send_signal(signal.SIGTERM)
        procs.finish(proc, 120, 'run_all.sh after SIGTERM, its supervisor stopped')
    finally:
        if supervisor is not None and alive(supervisor):
            os.kill(supervisor, signal.SIGKILL)
        procs.cleanup(proc)
    text = (tmp_path / 'run_all.log').read_text()
    assert proc.returncode == 143, text[-3000:]
    assert 'the supervisor did not stop within 1 s' in text, text[-3000:]
    assert 'stopping node process(es)' in text, text[-3000:]
    assert not alive(supervisor)
    assert [r for r, pid in started.items() if alive(pid)] == [], text[-3000:]
    _assert_partial_summary(out, 'interrupted by SIGINT')
    _assert_no_hard_stop(out)


@pytest.mark.cli
@pytest.mark.skipif(not ROS2.exists(), reason='the ROS 2 CLI is not installed in this venv: '
                    'ROS2CLI_SRC=../shared/vendor/ros2cli-jazzy-src.tar.gz '
                    'launch_scripts/setup.sh --with-ros2cli')
def test_ctrl_c_on_six_ros2_run_processes_keeps_the_partial_summary(tmp_path, ros_domain_id):
    """Six `ros2 run` in one process group, as a shell script started from a terminal runs
    them; Ctrl-C reaches each `ros2 run` and its node."""
    out = tmp_path / 'run'
    out.mkdir()
    run_params = out / 'run_params.yaml'  # a second file: it overrides the node sections
    run_params.write_text(
        "/**:\n  ros__parameters:\n    scenario_overrides: ['timing.episode_ttis=20']\n"
        f"/**/sim_clock:\n  ros__parameters:\n    episodes: {EPISODES}\n"
        f"/**/target:\n  ros__parameters:\n    hold_at_tti: {UNDER_WAY_TTIS}\n"
        f"/**/metrics:\n  ros__parameters:\n    output_dir: '{out}'\n")
    env = dict(os.environ, AMENT_PREFIX_PATH=str(VENV), ROS_DOMAIN_ID=str(ros_domain_id),
               PATH=f'{VENV / "bin"}{os.pathsep}{os.environ["PATH"]}',
               PYTHONUNBUFFERED='1')
    codes_file = out / 'codes.json'
    cmds = {role: [str(ROS2), 'run', 'uav_goal_comm', role, '--ros-args', '--params-file',
                   str(ROOT / 'config' / 'ros_params.yaml'), '--params-file', str(run_params)]
            for role in ROLES}
    # the terminal's foreground job: a leader in a session of its own that starts the six in
    # its process group and waits for them (a Ctrl-C reaches it too: it only waits on)
    leader = procs.start([sys.executable, '-c', LEADER, json.dumps(cmds), str(out),
                          str(codes_file)], cwd=ROOT, env=env)
    try:
        _wait_for(f'the hold before TTI {UNDER_WAY_TTIS}', lambda: _held(out), [leader],
                  timeout_s=180)
        os.killpg(leader.pid, signal.SIGINT)
        procs.finish(leader, 120, 'the six ros2 run after Ctrl-C')
    finally:
        procs.cleanup(leader)
    codes = json.loads(codes_file.read_text())
    # every node stopped by the signal in a run: 130 (ros2 run returns its node's code)
    odd = {role: (out / f'{role}.log').read_text()[-3000:] for role, c in codes.items()
           if c != 130}
    assert codes == dict.fromkeys(ROLES, 130), (codes, odd)
    _assert_partial_summary(out, 'interrupted by SIGINT')
    _assert_no_hard_stop(out)
