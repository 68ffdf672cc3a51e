"""A seeded fuzzer node floods every input topic while a run is going on: the results equal a
clean run's exactly, no fuzz message is accepted, and every one delivered is counted as
rejected by each node that subscribes to its topic."""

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
from rclpy.parameter import Parameter

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.policies import PController
from uav_goal_comm.graph import protocol
from uav_goal_comm.graph.reference import first_difference
from uav_goal_comm.graph.reference import reference_records
from uav_goal_comm.nodes.inprocess import run_in_process
from uav_goal_comm.testing.fuzzer import FuzzerNode
from uav_goal_comm.testing.fuzzer import INPUT_TOPICS
from uav_goal_comm.testing.fuzzer import MATCHED_LINE

ROOT = Path(__file__).resolve().parents[1]
OVERRIDES = ['timing.episode_ttis=20']
#: the multi-process run is held before this TTI until the fuzzer has matched every reader
HOLD_AT_TTI = 20
#: the fuzzer stops this many TTIs before the end (what it sent is consumed by then)
MARGIN_TTIS = 20
#: topics whose accepted count is the same in every run of a seed; on sim/ready (the
#: participants' heartbeats), /clock (the clock's) and diagnostics (ledgers sent at the last
#: TTI and at the end) it depends on the wall time taken
COUNTED = tuple(k for k in INPUT_TOPICS if k not in ('ready', 'diagnostics'))


def _delivered(fuzz_counts: dict) -> dict:
    """topic key -> fuzz messages every subscriber received (type confusion never matches)."""
    return {key: sum(n for kind, n in fuzz_counts['sent'].get(key, {}).items()
                     if kind != 'type_confusion') for key in INPUT_TOPICS}


def _accounting(nodes: dict) -> dict:
    return {role: node.ledger() for role, node in nodes.items()}


def check_fuzzed_accounting(clean: dict, fuzzed: dict, fuzz_counts: dict,
                            exact=COUNTED) -> tuple[int, int]:
    """Race-free by construction: on every ``exact`` topic each receiver accepted exactly
    what it accepted in the clean run (no fuzz message was taken: a duplicate of a legitimate
    message may be taken in its place, then the original is rejected); on every input topic
    each receiver rejected at least what it rejected in the clean run and at most that plus
    the fuzz it was sent (a fuzz message still queued when a node stopped, or sent after its
    last ledger, or before the fuzzer's writer matched it, is not counted; so no equality),
    and the receivers together rejected more where the fuzz sent anything. Returns
    (rejections the fuzz caused, fuzz deliveries = messages x their subscribers)."""
    delivered = _delivered(fuzz_counts)
    caused = expected = 0
    for key in INPUT_TOPICS:
        caused_here = 0
        for role in protocol.TOPICS[key].subscribers:
            got, want = fuzzed[role]['received'][key], clean[role]['received'][key]
            if key in exact:
                assert got['accepted'] == want['accepted'], (role, key, got, want)
            assert want['rejected'] <= got['rejected'] <= want['rejected'] + delivered[key], (
                role, key, got, want, delivered[key])
            caused_here += got['rejected'] - want['rejected']
            expected += delivered[key]
        # where the fuzz sent something, its subscribers together rejected more than in the
        # clean run. Not each one: a fast run (200 TTIs in ~0.2 s) can end before the fuzzer's
        # writer has matched one reader (seen: metrics got none of 198 statuses that the
        # other four rejected); a topic the fuzzer's draws left alone stays equal
        assert caused_here >= (1 if delivered[key] else 0), (key, caused_here, delivered[key])
        caused += caused_here
    # /clock: the participants' guard drops the negative times before rclpy's TimeSource
    # (which would raise); the TimeSource reads /clock best effort with depth 1, so a burst
    # may overwrite some before they are read: at most what was sent, and some
    negative = fuzz_counts['negative_clock']
    for role in protocol.PARTICIPANTS:
        rejected = fuzzed[role]['received']['clock']['rejected']
        assert 0 < rejected <= negative, (role, rejected, negative)
        caused += rejected
        expected += negative
    return caused, expected


@pytest.mark.rclpy
def test_fuzzed_in_process_run_equals_the_clean_run(ros_domain_id):
    episodes = 3
    scenario = load_scenario(None, OVERRIDES)
    common = {'scenario_overrides': OVERRIDES}
    per_role = {'sim_clock': {'episodes': episodes}}
    clean = run_in_process(common, per_role, domain_id=ros_domain_id, timeout_s=120.0)
    # the clock lets the fuzzer through (any other extra publisher fails the run)
    per_role = {'sim_clock': {'episodes': episodes,
                              'tolerated_publishers': ['fuzzer', 'fuzzer_types']}}
    fuzzers = []

    def add_fuzzer(nodes, context):
        fuzzers.append(FuzzerNode(context=context, parameter_overrides=[
            Parameter('scenario_overrides', value=OVERRIDES), Parameter('seed', value=3),
            Parameter('messages_per_tti', value=8), Parameter('episodes', value=episodes)]))
        return fuzzers

    fuzzed = run_in_process(common, per_role, domain_id=ros_domain_id, timeout_s=120.0,
                            executor='events', before_spin=add_fuzzer)
    assert set(fuzzed.exit_codes.values()) == {0}
    assert first_difference(fuzzed.records, clean.records) is None
    reference = reference_records(scenario, PController(scenario), episodes)
    assert first_difference(fuzzed.records, reference) is None
    counts = fuzzers[0].counts()
    assert counts['fuzzed_ttis'] >= 20 and counts['type_confusion_matched'] == 0
    assert all(_delivered(counts)[key] > 0 for key in INPUT_TOPICS), counts
    caused, expected = check_fuzzed_accounting(_accounting(clean.nodes),
                                               _accounting(fuzzed.nodes), counts)
    print(f'in-process fuzz: {counts["total_sent"]} messages over {counts["fuzzed_ttis"]} TTIs, '
          f'{expected} deliveries, {caused} rejected, 0 accepted, results equal')


@pytest.mark.graph
def test_fuzzer_process_against_run_all(tmp_path, ros_domain_id):
    """The fuzzer in a process of its own against run_all.sh's six: the run is held (before
    HOLD_AT_TTI) until the fuzzer's writers have matched every reader of every input topic
    (its own log line: an event), then goes on fuzzed to its end. From the release on the
    fuzz skips nothing as unmatched, so 20 episodes fuzz ~360 TTIs. (It was a 6,000-TTI run
    so that the endpoints would match inside it: 190 s and 120 CPU s; and its wait for the
    fuzzer's log line had gone stale, so that it failed in every run, xfail hiding that.)"""
    # The fuzzer creates its endpoints only once the run has started (the participants match
    # by count). So it starts first, and the run starts once it waits for /clock.
    episodes = 20
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    out = tmp_path / 'run'
    counts_file = tmp_path / 'fuzz.json'
    fuzz_log = tmp_path / 'fuzzer.log'
    with open(fuzz_log, 'w') as log:
        fuzzer = procs.start(
            [sys.executable, '-m', 'uav_goal_comm.testing.fuzzer', '--ros-args',
             '-p', f'scenario_overrides:={OVERRIDES}', '-p', 'seed:=11',
             '-p', 'messages_per_tti:=6', '-p', f'episodes:={episodes}',
             '-p', f'margin_ttis:={MARGIN_TTIS}', '-p', f'output_file:={counts_file}'],
            stdout=log, stderr=subprocess.STDOUT, text=True, env=env)
    run = None
    try:
        # the fuzzer's own line (FuzzerNode: 'waiting for <clock topic>: the fuzz starts
        # with the run')
        waiting = f'waiting for {protocol.TOPICS["clock"].name}: the fuzz starts'
        assert wait_for_text(fuzz_log, waiting, fuzzer, timeout_s=60), fuzz_log.read_text()
        out.mkdir()
        run = procs.start(
            ['bash', str(ROOT / 'launch_scripts' / 'run_all.sh'), '--domain-id',
             str(ros_domain_id), '--output-dir', str(out), '--episodes', str(episodes),
             '--timeout', '200', '--tolerate', 'fuzzer', '--tolerate', 'fuzzer_types',
             '--no-plot', '--params', str(held_params(out, HOLD_AT_TTI))] +
            [a for o in OVERRIDES for a in ('--set', o)],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        assert wait_for_text(out / 'sim_clock.log', HELD_LINE, run), procs.finish(run, 60)
        assert wait_for_text(fuzz_log, MATCHED_LINE, fuzzer), fuzz_log.read_text()
        release(ros_domain_id)
        stdout, stderr = procs.finish(run, 240, 'run_all.sh')
        procs.finish(fuzzer, 60, 'the fuzzer')
        fuzz_out = fuzz_log.read_text()
    finally:
        procs.cleanup(run, fuzzer)
    assert run.returncode == 0, stdout + stderr
    assert fuzzer.returncode == 0, fuzz_out
    scenario = load_scenario(None, OVERRIDES)
    records = [json.loads(line) for line in (out / 'ttis.jsonl').read_text().splitlines()]
    assert first_difference(records, reference_records(
        scenario, PController(scenario), episodes)) is None
    counts = json.loads(counts_file.read_text())
    # every TTI from the first pose the fuzzer saw to the margin before the end was fuzzed,
    # none skipped. Where it begins is discovery's: its reader of uav/pose is made when
    # the run starts and the uav's writer may match it only after the release (a CI
    # rehearsal's fuzz began at TTI 21, one after the hold: a bound of 'from the hold on'
    # failed there)
    ttis = episodes * scenario.timing.episode_ttis
    first = counts['first_fuzzed_tti']
    assert first is not None and counts['fuzzed_ttis'] == ttis - MARGIN_TTIS - first, counts
    assert counts['type_confusion_matched'] == 0
    assert all(_delivered(counts)[key] > 0 for key in INPUT_TOPICS), counts
    # the recorder believed the clock's 'finished' (not a fuzzed or replayed status) and
    # closed the bag on it
    recorder_log = (out / 'recorder.log').read_text()
    assert "the run is over ('finished' on sim/status)" in recorder_log, recorder_log[-3000:]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['complete'] and not summary['failed'] and summary['messages_lost'] == 0
    # a clean run's counts, derived: one accepted message per TTI and subscriber (sim/done:
    # one per participant and run; sim/status: 'running' and 'finished'), nothing rejected
    clean = {role: {'received': {key: {'accepted': ttis, 'rejected': 0}
                                 for key in ledger['received']}}
             for role, ledger in summary['accounting'].items()}
    clean['sim_clock']['received']['done']['accepted'] = len(protocol.PARTICIPANTS)
    for role in protocol.PARTICIPANTS:
        clean[role]['received']['status']['accepted'] = 0
        clean[role]['received']['clock']['rejected'] = 0
        # the ledger in the summary is the one sent after its sim/done (before 'finished')
        # or at the end: 'running' and perhaps 'finished', never a fuzz status
        assert summary['accounting'][role]['received']['status']['accepted'] in (1, 2)
    # Across processes a node's ledger in the summary is the one it sent after its
    # sim/done: a fuzz message still queued behind that is consumed but not in the summary.
    caused, expected = check_fuzzed_accounting(
        clean, summary['accounting'], counts, exact=tuple(k for k in COUNTED if k != 'status'))
    print(f'multi-process fuzz: {counts["total_sent"]} messages over {counts["fuzzed_ttis"]} '
          f'TTIs, {expected} deliveries, {caused} rejected in the summary, 0 accepted, results '
          'equal')


@pytest.mark.rclpy
def test_a_fuzzer_that_never_heard_the_clock_stops_when_the_clock_goes(ros_domain_id):
    """A run can end before a fuzzer started beside it hears /clock (a CI rehearsal: 2,000
    TTIs in 1.9 s); the fuzzer then stops when sim_clock leaves the graph, fuzzed 0 TTIs."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from uav_goal_comm_interfaces.msg import RunStatus

    from uav_goal_comm.nodes import messages
    from uav_goal_comm.nodes.executors import tear_down

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    fuzzer = clock = executor = None
    try:
        fuzzer = FuzzerNode(context=context, parameter_overrides=[
            Parameter('scenario_overrides', value=OVERRIDES)])
        clock = rclpy.create_node('sim_clock', context=context)  # only its sim/status writer
        clock.create_publisher(RunStatus, protocol.TOPICS['status'].name,
                               messages.LOCKSTEP_QOS)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(fuzzer)
        deadline = time.monotonic() + 20
        while not fuzzer._clock_seen and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert fuzzer._clock_seen and not fuzzer.finished.done()
        clock.destroy_node()  # the clock leaves the graph
        deadline = time.monotonic() + 20
        while not fuzzer.finished.done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert fuzzer.finished.done() and fuzzer.exit_code == 0
        assert 'before this node heard /clock' in fuzzer.reason and fuzzer.fuzzed_ttis == 0
    finally:
        tear_down(executor, [fuzzer, clock], context)
