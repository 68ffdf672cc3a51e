"""The fleet as a ROS 2 graph (nodes/fleet.py) through run_all.sh: its records equal the core
FleetEnv's byte for byte (M = 3, 2 BSs, a handover), and the ROS CLI sees what a user
expects (``ros2 node list``, ``ros2 topic echo /uav2/pose``, viz/markers with every UAV,
target and BS), an intruder is named and stops the run."""

import json
import os
from pathlib import Path
import subprocess
import sys
import time

from held_runs import HELD_LINE
from held_runs import held_params
from held_runs import kill_held_and_release
from held_runs import set_parameter
from held_runs import wait_for
from held_runs import wait_for_text
import procs
import pytest

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.registry import make_policy
from uav_goal_comm.graph import fleet

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
ROS2 = VENV / 'bin' / 'ros2'
RUN_ALL = ROOT / 'launch_scripts' / 'run_all.sh'
#: 3 UAVs on 2 BSs (the study's diagonal, run_all.sh's default for 2), a short A3 trigger:
#: seed 0 hands UAVs over in the first episode
OVERRIDES = ['timing.episode_ttis=20', 'fleet.association.time_to_trigger_ttis=2',
             'fleet.association.handover_margin_db=0.5']
FLEET = ['--uavs', '3', '--base-stations', '2']
#: the CLI test's run: held before this TTI, then moved on HOLD_STEP_TTIS at a time while
#: its echoes wait for a message
HOLD_AT_TTI = 40
HOLD_STEP_TTIS = 20


def _args(out, episodes, *extra):
    cmd = ['bash', str(RUN_ALL), '--output-dir', str(out), '--episodes', str(episodes),
           *FLEET]
    for o in OVERRIDES:
        cmd += ['--set', o]
    return cmd + list(extra)


def _scenario():
    return load_scenario(None, OVERRIDES + [
        'fleet.uavs=3', 'fleet.base_stations=2',
        'fleet.base_station_positions_m=[[0.0, 0.0, 0.0], [140.0, 140.0, 0.0]]'])


@pytest.mark.graph
def test_run_all_fleet_equals_the_core_fleet_env_with_a_handover(tmp_path, ros_domain_id):
    # under a whole-graph namespace (-r __ns:=/fleet_a): every name is relative to it
    proc = subprocess.run(_args(tmp_path, 2, '--domain-id', str(ros_domain_id), '--timeout',
                                '200', '--namespace', 'fleet_a'),
                          capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'fleet: 3 UAVs' in proc.stdout and 'per UAV' in proc.stdout
    scenario = _scenario()
    reference = fleet.reference_lines(scenario, make_policy('p_controller', scenario), 2)
    lines = (tmp_path / 'ttis.jsonl').read_text().splitlines(keepends=True)
    assert lines == reference
    records = [json.loads(line) for line in lines]
    assert sum(u['handover'] for r in records for u in r['uavs']) >= 1
    assert {u['serving_bs'] for r in records for u in r['uavs']} == {0, 1}
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['complete'] and not summary['failed'] and summary['episodes'] == 2
    assert len(summary['fleet']['success']['2']['per_uav']) == 3
    assert summary['fleet']['handovers'] >= 1 and summary['rejected_messages'] == 0


@pytest.mark.graph
def test_bad_fleet_flags_are_named(tmp_path):
    for flags, text in ((['--uavs', '0'], '--uavs must be a positive integer'),
                        (['--base-stations', '3'], '--base-stations 3: give their positions'),
                        (['--uavs', '2', '--records', 'compact'], 'writes jsonl only')):
        proc = subprocess.run(['bash', str(RUN_ALL), '--output-dir', str(tmp_path), *flags],
                              capture_output=True, text=True, timeout=60, cwd=ROOT)
        assert proc.returncode == 2 and text in proc.stderr, proc.stderr


def _env(domain_id):
    return dict(os.environ, AMENT_PREFIX_PATH=str(VENV),
                PATH=f'{VENV / "bin"}{os.pathsep}{os.environ["PATH"]}',
                ROS_DOMAIN_ID=str(domain_id),
                PYTHONUNBUFFERED='1')


def _wait_for_ttis(out, run, count, timeout_s=300):
    """Until ttis.jsonl has ``count`` records (the run is going) or the run has ended."""
    records = out / 'ttis.jsonl'
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and run.poll() is None:
        if records.exists() and records.read_text().count('\n') >= count:
            return
        time.sleep(0.1)
    raise AssertionError(f'the run did not reach {count} TTIs: {run.poll()}')


@pytest.mark.cli
@pytest.mark.skipif(not ROS2.exists(), reason='the ROS 2 CLI is not installed in this venv: '
                    'launch_scripts/setup.sh --with-ros2cli')
def test_ros2_cli_sees_the_fleet_namespaces(tmp_path, ros_domain_id):
    """Against a held run (the fleet target process's hold_at_tti): the run waits while the
    CLI looks; the echoes get their messages as the test moves the hold forward (a volatile
    topic gives a late reader only what is published after it matched); the intruder comes
    while the run is held, so the run cannot end before it is seen."""
    env = _env(ros_domain_id)
    hold = HOLD_AT_TTI
    run = procs.start(_args(tmp_path, 150, '--timeout', '600', '--viz', '--params',
                            str(held_params(tmp_path, hold))),
                      cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                      text=True)
    clock_log = tmp_path / 'sim_clock.log'
    try:
        assert wait_for_text(clock_log, f'{HELD_LINE} {hold} ', run, 300), 'not held'
        # the typed messages read as what happened, field by name (the types given: a fresh
        # CLI need not have discovered the publishers)
        types = fleet.topics(3, 2)
        wanted_fields = {
            '/uav2/pose': ('geometry_msgs/msg/PoseStamped', ('position:', 'frame_id: world')),
            '/bs0/schedule': (types['bs0/schedule'].type_name,
                              ('base_station_id: 0', 'commands:')),
            '/channel/slots': (types['channel/slots'].type_name,
                               ('serving_bs_id:', 'handover:', 'k_max:', 'slots:',
                                'decode_time_s:')),
            # viz draws both BSs (ids 0, 1) and the three pairs (ids 1000 .. 1008)
            '/viz/markers': ('visualization_msgs/msg/MarkerArray', ('id: 1008',)),
        }
        echoes = {topic: procs.start([str(ROS2), 'topic', 'echo', '--once', '--no-daemon',
                                      topic, type_name], cwd=ROOT, env=env,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True)
                  for topic, (type_name, _) in wanted_fields.items()}
        # each echo ends with its first message; until all have, the run goes on a step
        while any(e.poll() is None for e in echoes.values()):
            hold += HOLD_STEP_TTIS
            assert hold < 150 * 20, 'the echoes got nothing in the whole run'
            set_parameter(ros_domain_id, '/target', 'hold_at_tti', hold)
            wait_for(lambda h=hold: all(e.poll() is not None for e in echoes.values()) or
                     f'{HELD_LINE} {h} ' in clock_log.read_text(errors='replace'), run,
                     f'the echoes or the hold at TTI {hold}', 300)
            assert run.poll() is None, 'the run ended while the echoes waited'
        for topic, echo in echoes.items():
            out, _ = procs.finish(echo, 60)
            assert echo.returncode == 0 and all(f in out for f in wanted_fields[topic][1]), \
                (topic, out[-3000:])
            if topic == '/viz/markers':
                ids = [int(line.split(':')[1]) for line in out.splitlines()
                       if line.strip().startswith('id:')]
                assert sorted(ids) == [0, 1] + list(range(1000, 1009)), out[-3000:]
        # a CLI call lists what its discovery has found so far: asked again until every
        # node is in (the run is held meanwhile)
        wanted = {'/uav0/uav', '/uav2/uav', '/target2/target', '/bs0/bs_agent',
                  '/bs1/bs_agent', '/channel', '/metrics', '/sim_clock', '/viz'}
        deadline = time.monotonic() + 120
        names = set()
        while not wanted <= names and run.poll() is None and time.monotonic() < deadline:
            names |= set(subprocess.run([str(ROS2), 'node', 'list', '--no-daemon'], env=env,
                                        capture_output=True, text=True,
                                        timeout=120).stdout.split())
        assert wanted <= names, sorted(names)
        # an intruder on a UAV's pose while the run is held: the channel process, which
        # reads it, aborts the run naming it (its publisher check runs on a wall-time timer)
        pub = procs.start([str(ROS2), 'topic', 'pub', '-r', '1', '-n', 'intruder',
                           '/uav1/pose', 'geometry_msgs/msg/PoseStamped',
                           '{header: {stamp: {sec: 946684800}}}'], cwd=ROOT, env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            out, _ = procs.finish(run, 300)
        finally:
            procs.stop(pub, 30)
        assert run.returncode != 0, out
    finally:
        procs.stop(run, 60)
    channel_log = (tmp_path / 'channel.log').read_text()
    assert ('intruder(s) during TTI' in channel_log and "node 'intruder' (namespace '/') "
            'publishes on /uav1/pose' in channel_log), channel_log[-2000:]
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['complete'] is False and summary['failed'] and summary['ttis'] > 0


def _first_pids(out):
    pids = {}
    for line in (out / 'pids').read_text().splitlines():
        role, pid = line.split()
        pids.setdefault(role, int(pid))
    return pids


#: the respawn test's run: 20 episodes of 20 TTIs, held (and killed) before this TTI, which
#: is mid-episode: the record is cut inside episode 15 and the resume replays from TTI 300
KILL_AT_TTI = 310
RESPAWN_EPISODES = 20


@pytest.mark.graph
@pytest.mark.parametrize('role', ['channel', 'metrics'])
def test_a_killed_fleet_process_is_respawned_and_the_records_are_the_same(
        tmp_path, ros_domain_id, role):
    """SIGKILL of a fleet process mid-run: the supervisor restarts the graph, every process
    resumes at the first episode the record does not hold, the records equal the env's.
    The run is held (the target process's hold_at_tti) before KILL_AT_TTI, so the kill lands
    while it is going whatever the machine's pace, not in a run made long for it; metrics has
    recorded every TTI before the hold when the kill comes. The respawned target holds there
    again; the test releases it once the new clock says so (a set sent before could reach
    the dying one)."""
    episodes = RESPAWN_EPISODES
    run = procs.start(_args(tmp_path, episodes, '--domain-id', str(ros_domain_id), '--respawn',
                            '--timeout', '400', '--params',
                            str(held_params(tmp_path, KILL_AT_TTI))),
                      cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    clock_log = tmp_path / 'sim_clock.log'
    try:
        _wait_for_ttis(tmp_path, run, KILL_AT_TTI)
        kill_held_and_release(run, clock_log, KILL_AT_TTI, _first_pids(tmp_path)[role],
                              ros_domain_id)
        out, _ = procs.finish(run, 420)
    finally:
        procs.stop(run, 60)
    assert run.returncode == 0, out
    scenario = _scenario()
    reference = fleet.reference_lines(scenario, make_policy('p_controller', scenario), episodes)
    assert (tmp_path / 'ttis.jsonl').read_text().splitlines(keepends=True) == reference
    summary = json.loads((tmp_path / 'summary.json').read_text())
    (restart,) = summary['restarts']
    assert restart['roles'] == [role] and restart['resumed_at_tti'] == 300, restart
    assert summary['complete'] and summary['episodes'] == episodes
