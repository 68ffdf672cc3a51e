"""Intruders as a user makes them, with the real `ros2` CLI against run_all.sh: a pose
published before the start, a forged 'finished' and a forged 'aborted', a `--once` publisher
during the run, a second `ros2 run uav_goal_comm bs_agent`. Each ends in a named failure or
in records equal to a clean run's (the core env's, which a clean run equals bit for bit).

The runs are short and held (held_runs.py: the target's hold_at_tti), not long: a test acts
on the run while it waits before TTI HOLD_AT_TTI, waits for the nodes' own log lines that
say the intruder's message reached them (delivery, not the CLI's count of matched readers),
and only then releases the run to its end."""

import json
import os
from pathlib import Path
import subprocess
import sys
import time

from held_runs import HELD_LINE
from held_runs import held_params
from held_runs import release
from held_runs import wait_for_text
import procs
import pytest

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.policies import PController
from uav_goal_comm.graph import protocol
from uav_goal_comm.graph.reference import first_difference
from uav_goal_comm.graph.reference import reference_records

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
ROS2 = VENV / 'bin' / 'ros2'
RUN_ALL = ROOT / 'launch_scripts' / 'run_all.sh'
OVERRIDES = ['timing.episode_ttis=20', 'seed=3']
#: episodes of a run (100 TTIs); it is held before TTI HOLD_AT_TTI, in its second episode
EPISODES = 5
HOLD_AT_TTI = 30

pytestmark = [pytest.mark.cli, pytest.mark.skipif(
    not ROS2.exists(), reason='the ROS 2 CLI is not installed in this venv: run '
    'ROS2CLI_SRC=../shared/vendor/ros2cli-jazzy-src.tar.gz launch_scripts/setup.sh '
    '--with-ros2cli (CI does)')]


def _env(domain_id):
    return dict(os.environ, AMENT_PREFIX_PATH=str(VENV),
                PATH=f'{VENV / "bin"}{os.pathsep}{os.environ["PATH"]}',
                ROS_DOMAIN_ID=str(domain_id))


def _run_all(env, out, episodes, *extra):
    """A run held before TTI HOLD_AT_TTI until ``release``."""
    return procs.start(
        ['bash', str(RUN_ALL), '--output-dir', str(out), '--episodes', str(episodes),
         '--set', OVERRIDES[0], '--seed', '3', '--no-record', '--no-plot', '--timeout', '600',
         '--params', str(held_params(out, HOLD_AT_TTI)), *extra], cwd=ROOT, env=env,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _wait_until_held(out, run):
    """Until the clock says the target holds the run (it is going, waiting before
    HOLD_AT_TTI)."""
    assert wait_for_text(out / 'sim_clock.log', HELD_LINE, run), \
        ('the run ended before it was held', _finish(run, 60))


def _ros2(env, *args):
    return procs.start([str(ROS2), *args], cwd=ROOT, env=dict(env, PYTHONUNBUFFERED='1'),
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


#: a bound, not a wait: a `--once` CLI stays until the test has seen its message delivered
#: (the readers' log lines) and stops it. Its writer may see a reader match before the reader
#: sees the writer; a writer gone 0.1 s (the CLI's default) after its one RELIABLE sample
#: left it undelivered (CI rehearsal: both nodes 0 rejected, the run unchanged). Staying, it
#: delivers the sample by reliable repair once the reader matches.
KEEP_ALIVE_S = 600


def _pub_once(env, node_name, topic, type_name, values, subscribers):
    """`ros2 topic pub --once`: it waits for ``subscribers`` matched readers, publishes,
    and stays (KEEP_ALIVE_S at most) until ``_stop_pub``."""
    return _ros2(env, 'topic', 'pub', '--once', '-w', str(subscribers),
                 '--max-wait-time-secs', '120', '--keep-alive', str(KEEP_ALIVE_S),
                 '-n', node_name, topic, type_name, values)


def _finish(proc, timeout=600):
    out, _ = procs.finish(proc, timeout)
    return proc.returncode, out


def _stop_pub(pub):
    """Stop a `ros2 topic pub` that stays alive after it published (Ctrl-C); what it printed.
    It must have published and not failed: its exit code after Ctrl-C is not its own verdict."""
    text, _ = procs.stop(pub, 30)
    assert 'Traceback' not in text, text
    return text


def _delivered(out, roles, text, run, timeout_s=180):
    """Until the log of every node of ``roles`` names ``text`` (a node logs each message it
    refuses): the message reached them. False if the run ended first."""
    return all([wait_for_text(out / f'{role}.log', text, run, timeout_s) for role in roles])


def _stop(proc):
    """Ctrl-C to the process group, as a terminal's: `ros2 run bs_agent` leaves the stop to
    its node (SIGINT to `ros2 run` alone left the node running until the 30 s kill)."""
    procs.stop(proc, 30, group=True)


def _records(out):
    return [json.loads(line) for line in (out / 'ttis.jsonl').read_text().splitlines()]


def _unchanged(out, episodes):
    scenario = load_scenario(None, OVERRIDES)
    return first_difference(_records(out), reference_records(
        scenario, PController(scenario), episodes))


def _logs(out):
    return {p.stem: p.read_text() for p in out.glob('*.log')}


def test_a_pose_published_before_the_start_changes_nothing(tmp_path, ros_domain_id):
    env = _env(ros_domain_id)
    # a default PoseStamped() (stamp 0), as soon as bs_agent and channel subscribe: five
    # times, 0.5 s apart. The CLI's count of readers is its writer's side of the match only,
    # and a CI rehearsal's single --once pose reached neither reader (0 rejected): the run is
    # held until a reader's log says it refused one
    pub = _ros2(env, 'topic', 'pub', '--times', '5', '--rate', '2', '-w', '2',
                '--max-wait-time-secs', '120', '--keep-alive', str(KEEP_ALIVE_S),
                '-n', 'early_pose', '/uav/pose', 'geometry_msgs/msg/PoseStamped', '{}')
    run = None
    try:
        # its publisher exists (it says so once it waits) before the nodes do
        deadline = time.monotonic() + 120
        while 'Waiting for at least' not in pub.stdout.readline():
            assert pub.poll() is None and time.monotonic() < deadline, pub.communicate()
        # tolerated: the clock would refuse to start if it were still in the graph then.
        # If it only matches after the start, its stamp-0 pose is rejected all the same,
        # just not as early (the in-process test pins that case)
        run = _run_all(env, tmp_path, EPISODES, '--tolerate', 'early_pose')
        _wait_until_held(tmp_path, run)
        refused = 'rejected a message on uav/pose'
        deadline = time.monotonic() + 180
        while not any(refused in _logs(tmp_path).get(r, '') for r in ('bs_agent', 'channel')):
            assert run.poll() is None and time.monotonic() < deadline, \
                ('no reader refused the pose', _logs(tmp_path))
            time.sleep(0.1)  # the poll interval of a wait for the event above
        pub_text = _stop_pub(pub)
        release(ros_domain_id)
        code, text = _finish(run)
    finally:
        for proc in (pub, run):
            if proc is not None:
                _stop(proc)
    assert 'publishing #1' in pub_text, pub_text
    assert code == 0, text
    assert _unchanged(tmp_path, EPISODES) is None
    accounting = json.loads((tmp_path / 'summary.json').read_text())['accounting']
    counts = {r: accounting[r]['received']['uav_pose'] for r in ('bs_agent', 'channel')}
    assert sum(c['rejected'] for c in counts.values()) >= 1, counts
    assert all(c['accepted'] == EPISODES * 20 for c in counts.values()), counts
    print(f'pose before the start: {counts}')
    assert not any('duplicate message' in log for log in _logs(tmp_path).values())


def test_a_forged_finished_and_a_forged_aborted_are_refused(tmp_path, ros_domain_id):
    env = _env(ros_domain_id)
    episodes = EPISODES
    scenario = load_scenario(None, OVERRIDES)
    tti_ns = round(scenario.timing.tti_s * protocol.NS_PER_S)
    last = protocol.RUN_EPOCH_NS + (episodes * 20 - 1) * tti_ns
    sec, nanosec = protocol.ns_to_stamp(last)
    # (node name, status, its text: what the refusing nodes' and the clock's log lines name)
    forged = [
        ('forger_aborted', '{state: 3, reason: forged}', 'aborted: forged'),
        ('forger_finished', f'{{header: {{stamp: {{sec: {sec}, nanosec: {nanosec}}}, '
         f'frame_id: world}}, state: 2, ttis: {episodes * 20}}}', 'finished'),
    ]
    # tolerated by the clock's graph check, which would abort the run naming them if it saw
    # them: here the per-message check alone stands between them and the participants
    run = _run_all(env, tmp_path, episodes, *[a for n, _, _ in forged for a in ('--tolerate', n)])
    pubs, texts, delivered = [], [], []
    try:
        _wait_until_held(tmp_path, run)
        # one after the other: a node logs at most one refusal a second (its throttle), and
        # the second CLI's start takes longer than that
        for name, values, status in forged:
            # every participant and the clock's own reader, each for this status's own line
            # (the clock's line for the first also says 'forged status': a rehearsal's wait
            # for the second took it, and the clock counted 1 foreign status, not 2)
            pub = _pub_once(env, name, '/sim/status', protocol.TOPICS['status'].type_name,
                            values, len(protocol.PARTICIPANTS) + 1)
            pubs.append(pub)
            delivered.append(
                _delivered(tmp_path, protocol.PARTICIPANTS, f'status {status!r} refused', run)
                and _delivered(tmp_path, ['sim_clock'], f'forged status {status!r}', run))
            texts.append(_stop_pub(pub))
        release(ros_domain_id)
        code, text = _finish(run)
    finally:
        for proc in pubs + [run]:
            _stop(proc)
    assert all(delivered), ('the run ended before both reached every node', texts, text)
    assert all('publishing #1' in t for t in texts), texts
    assert code == 0, text
    assert _unchanged(tmp_path, episodes) is None
    accounting = json.loads((tmp_path / 'summary.json').read_text())['accounting']
    for role in protocol.PARTICIPANTS:
        status = accounting[role]['received']['status']
        assert status.get('foreign') == 2, (role, status)
    assert accounting['sim_clock']['received']['status'].get('foreign') == 2
    clock_log = _logs(tmp_path)['sim_clock']
    named = [line for line in clock_log.splitlines() if 'forged status' in line]
    assert any("'aborted: forged'" in line for line in named), clock_log
    assert any("'finished'" in line for line in named), clock_log
    print('\n'.join(named))


def test_a_once_publisher_during_the_run_is_named_and_changes_nothing(tmp_path, ros_domain_id):
    """An untolerated `ros2 topic pub --once` on uav/pose while the run goes: the clock's
    graph check (every PRESENCE_CHECK_PERIOD_S of a run, and a held run stays in it) names
    it and aborts; the records closed before are the clean run's (a pose that reached a
    reader before the abort was refused: its stamp names TTI 0; the test of the forged
    statuses covers the per-message check alone)."""
    env = _env(ros_domain_id)
    run = _run_all(env, tmp_path, EPISODES)
    pub = None
    try:
        _wait_until_held(tmp_path, run)  # never released: the graph check ends the run
        pub = _pub_once(env, 'oneshot', '/uav/pose', 'geometry_msgs/msg/PoseStamped',
                        f'{{header: {{stamp: {{sec: {protocol.RUN_EPOCH_NS // protocol.NS_PER_S}'
                        '}}, pose: {position: {x: 5.0}}}', 1)
        code, text = _finish(run)
    finally:
        for proc in (pub, run):
            if proc is not None:
                _stop(proc)
    assert code == 1, text
    logs = _logs(tmp_path)
    assert "intruder(s) during TTI 30: publishers the handshake did not announce: node " \
        "'oneshot' (namespace '/') publishes on /uav/pose" in logs['sim_clock'], logs['sim_clock']
    records = _records(tmp_path)
    assert len(records) == HOLD_AT_TTI, len(records)
    scenario = load_scenario(None, OVERRIDES)
    assert first_difference(records, reference_records(
        scenario, PController(scenario), 2)[:len(records)]) is None
    refused = [r for r in ('bs_agent', 'channel') if 'rejected a message on uav/pose' in logs[r]]
    print(f'the --once publisher was named by the graph check; refused before by {refused}')


def test_a_second_bs_agent_is_named(tmp_path, ros_domain_id):
    env = _env(ros_domain_id)
    run = _run_all(env, tmp_path, EPISODES)
    second = None
    try:
        _wait_until_held(tmp_path, run)  # never released: the second bs_agent ends the run
        second = _ros2(env, 'run', 'uav_goal_comm', 'bs_agent', '--ros-args', '--params-file',
                       str(ROOT / 'config' / 'ros_params.yaml'))
        code, text = _finish(run)
    finally:
        for proc in (second, run):
            if proc is not None:
                _stop(proc)
    assert code == 1, text
    clock_log = _logs(tmp_path)['sim_clock']
    assert 'intruder(s) during TTI' in clock_log, clock_log
    assert "node 'bs_agent' (namespace '/') publishes on" in clock_log, clock_log
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['complete'] is False and summary['failed'] is True
    records = _records(tmp_path)  # what was closed before the abort is the clean run's
    assert len(records) == HOLD_AT_TTI, len(records)
    scenario = load_scenario(None, OVERRIDES)
    assert first_difference(records, reference_records(
        scenario, PController(scenario), -(-len(records) // 20))[:len(records)]) is None
