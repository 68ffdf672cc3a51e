"""Intruders as a user makes them, with the real `ros2` CLI against run_all.sh: a pose
published before the start, a forged 'finished' and a forged 'aborted', a `--once` publisher
during the run, a second `ros2 run uav_goal_comm bs_agent`. Each ends in a named failure or
in records equal to a clean run's (the core env's, which a clean run equals bit for bit)."""

import json
import os
from pathlib import Path
import subprocess
import sys
import time

import procs
import pytest

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.policies import PController
from uav_goal_comm.nodes import protocol
from uav_goal_comm.nodes.reference import first_difference
from uav_goal_comm.nodes.reference import reference_records

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
ROS2 = VENV / 'bin' / 'ros2'
RUN_ALL = ROOT / 'launch_scripts' / 'run_all.sh'
OVERRIDES = ['timing.episode_ttis=20', 'seed=3']
#: a run that outlasts a CLI call's start-up and discovery (~12,000 TTIs, >= 10 s)
LONG_EPISODES = 600
#: a run that outlasts the CLI's discovery of the nodes before the start (4,000 TTIs)
EPISODES = 200

pytestmark = pytest.mark.skipif(
    not ROS2.exists(), reason='the ROS 2 CLI is not installed in this venv: run '
    'ROS2CLI_SRC=../shared/vendor/ros2cli-jazzy-src.tar.gz launch_scripts/setup.sh '
    '--with-ros2cli (CI does)')


def _env(domain_id):
    return dict(os.environ, AMENT_PREFIX_PATH=str(VENV),
                PATH=f'{VENV / "bin"}{os.pathsep}{os.environ["PATH"]}',
                ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')


def _run_all(env, out, episodes, *extra):
    return procs.start(
        ['bash', str(RUN_ALL), '--output-dir', str(out), '--episodes', str(episodes),
         '--set', OVERRIDES[0], '--seed', '3', '--no-record', '--no-plot', '--timeout', '600',
         *extra], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)


def _ros2(env, *args):
    return procs.start([str(ROS2), *args], cwd=ROOT, env=dict(env, PYTHONUNBUFFERED='1'),
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


#: wall s a `--once` CLI stays after it published (ros2 topic pub's default is 0.1 s). Its
#: writer may see a reader match before the reader sees the writer; a writer gone 0.1 s after
#: its one RELIABLE sample left it undelivered (CI rehearsal: both nodes 0 rejected, the run
#: unchanged). Staying, it delivers the sample by reliable repair once the reader matches.
KEEP_ALIVE_S = 10


def _pub_once(env, node_name, topic, type_name, values, subscribers):
    """`ros2 topic pub --once`: it waits for ``subscribers`` matched readers, publishes,
    stays KEEP_ALIVE_S and exits."""
    return _ros2(env, 'topic', 'pub', '--once', '-w', str(subscribers),
                 '--max-wait-time-secs', '120', '--keep-alive', str(KEEP_ALIVE_S),
                 '-n', node_name, topic, type_name, values)


def _published(pub, run, timeout_s=180):
    """Wait until the `--once` CLI ``pub`` has published (its 'publisher: beginning loop'
    line); returns whether the run ``run`` was still going then. False also if the CLI
    exited first, or the run ended while the CLI was still waiting for its readers (it says
    so every second)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and run.poll() is None:
        line = pub.stdout.readline()
        if 'publisher: beginning loop' in line:
            return run.poll() is None
        if not line:  # the CLI exited
            return False
    return False


def _finish(proc, timeout=600):
    out, _ = procs.finish(proc, timeout)
    return proc.returncode, out


def _stop(proc):
    procs.stop(proc, 30)


def _wait_for_ttis(out, proc, count, timeout_s=300):
    """Until ttis.jsonl has ``count`` records (the run is going) or the run has ended."""
    records = out / 'ttis.jsonl'
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        if records.exists() and records.read_text().count('\n') >= count:
            return
        time.sleep(0.1)
    raise AssertionError(f'the run did not reach {count} TTIs: {proc.poll()}')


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
    # and a CI rehearsal's single --once pose reached neither reader (0 rejected)
    pub = _ros2(env, 'topic', 'pub', '--times', '5', '--rate', '2', '-w', '2',
                '--max-wait-time-secs', '120', '--keep-alive', str(KEEP_ALIVE_S),
                '-n', 'early_pose', '/uav/pose', 'geometry_msgs/msg/PoseStamped', '{}')
    try:
        # its publisher exists (it says so once it waits) before the nodes do
        deadline = time.monotonic() + 120
        while 'Waiting for at least' not in pub.stdout.readline():
            assert pub.poll() is None and time.monotonic() < deadline, pub.communicate()
        # tolerated: the clock would refuse to start if it were still in the graph then.
        # Long enough for the CLI to discover the nodes on a loaded machine (it once took
        # longer than a 1-s run): if it only matches after the start, its stamp-0 pose is
        # rejected all the same, just not as early (the in-process test pins that case)
        code, text = _finish(_run_all(env, tmp_path, EPISODES, '--tolerate', 'early_pose'))
        pub_code, pub_text = _finish(pub, 120)
    finally:
        _stop(pub)
    assert pub_code == 0, pub_text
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
    # 36,000 TTIs: the two CLI processes must start and match inside the run on a loaded
    # machine too
    episodes = 3 * LONG_EPISODES
    scenario = load_scenario(None, OVERRIDES)
    tti_ns = round(scenario.timing.tti_s * protocol.NS_PER_S)
    last = protocol.RUN_EPOCH_NS + (episodes * 20 - 1) * tti_ns
    sec, nanosec = protocol.ns_to_stamp(last)
    forged = {
        'forger_aborted': "{status: [{name: sim_clock, message: 'aborted: forged'}]}",
        'forger_finished': f'{{header: {{stamp: {{sec: {sec}, nanosec: {nanosec}}}}}, '
                           f"status: [{{name: sim_clock, message: finished, values: "
                           f"[{{key: ttis, value: '{episodes * 20}'}}]}}]}}",
    }
    # tolerated by the clock's graph check, which would abort the run naming them if it saw
    # them: here the per-message check alone stands between them and the participants
    run = _run_all(env, tmp_path, episodes, *[a for n in forged for a in ('--tolerate', n)])
    pubs = []
    try:
        _wait_for_ttis(tmp_path, run, 20)
        # every participant and the clock's own reader
        pubs = [_pub_once(env, name, '/sim/status', 'diagnostic_msgs/msg/DiagnosticArray',
                          values, len(protocol.PARTICIPANTS) + 1)
                for name, values in forged.items()]
        published_during_the_run = all([_published(p, run) for p in pubs])
        results = [_finish(p, 180) for p in pubs]
        code, text = _finish(run)
    finally:
        for proc in pubs + [run]:
            _stop(proc)
    assert published_during_the_run, ('the run was over before both were sent', results)
    assert all(c == 0 for c, _ in results), results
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


def test_a_once_publisher_during_the_run_is_named_or_changes_nothing(tmp_path, ros_domain_id):
    env = _env(ros_domain_id)
    # 3 x LONG_EPISODES (36,000 TTIs): the CLI's start and discovery must fall inside the
    # run, and a 12,000-TTI run on a loaded machine once did not hold them
    episodes = 3 * LONG_EPISODES
    run = _run_all(env, tmp_path, episodes)
    pub = None
    try:
        _wait_for_ttis(tmp_path, run, 20)
        pub = _pub_once(env, 'oneshot', '/uav/pose', 'geometry_msgs/msg/PoseStamped',
                        f'{{header: {{stamp: {{sec: {protocol.RUN_EPOCH_NS // protocol.NS_PER_S}'
                        '}}, pose: {position: {x: 5.0}}}', 1)
        # until the CLI has published, or the run ended (the clock may see the CLI's
        # publisher and abort before it matched anyone: then it waits in vain)
        published_during_the_run = _published(pub, run)
        code, text = _finish(run)
        if code == 0:
            pub_code, pub_text = _finish(pub, 180)
    finally:
        for proc in (pub, run):
            if proc is not None:
                _stop(proc)
    if code != 0:  # the clock's graph check saw it: the run stops, naming it
        assert "node 'oneshot' (namespace '/') publishes on /uav/pose" in \
            _logs(tmp_path)['sim_clock'], text
        print('the --once publisher was named by the graph check')
        return
    assert published_during_the_run, ('the run was over before the --once message was sent',
                                      pub_text)
    assert pub_code == 0, pub_text
    assert _unchanged(tmp_path, episodes) is None
    accounting = json.loads((tmp_path / 'summary.json').read_text())['accounting']
    rejected = sum(accounting[r]['received']['uav_pose']['rejected']
                   for r in ('bs_agent', 'channel'))
    assert rejected >= 1
    print(f'the --once message was rejected ({rejected} x), the records are unchanged')


def test_a_second_bs_agent_is_named(tmp_path, ros_domain_id):
    env = _env(ros_domain_id)
    run = _run_all(env, tmp_path, 100 * LONG_EPISODES)
    second = None
    try:
        _wait_for_ttis(tmp_path, run, 20)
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
    scenario = load_scenario(None, OVERRIDES)
    assert first_difference(records, reference_records(
        scenario, PController(scenario), -(-len(records) // 20))[:len(records)]) is None
