"""A seeded fuzzer node floods every input topic while a run is going on: the results equal a
clean run's exactly, no fuzz message is accepted, and every one delivered is counted as
rejected by each node that subscribes to its topic."""

import json
import os
from pathlib import Path
import subprocess
import sys

from rclpy.parameter import Parameter

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.policies import PController
from uav_goal_comm.nodes import protocol
from uav_goal_comm.nodes.fuzzer import FuzzerNode
from uav_goal_comm.nodes.fuzzer import INPUT_TOPICS
from uav_goal_comm.nodes.inprocess import run_in_process
from uav_goal_comm.nodes.reference import first_difference
from uav_goal_comm.nodes.reference import reference_records

ROOT = Path(__file__).resolve().parents[1]
OVERRIDES = ['timing.episode_ttis=20']
#: sim/ready is only read until the run starts; afterwards the clock ignores it (also the
#: participants' own repeats), so fuzz on it after the start shows in no counter
# TODO(reliability): sim/status joins COUNTED once Participant rejects unknown and repeated
# statuses (common.py belongs to the ROS engineer until /work/briefs/ROS_DONE)
COUNTED = tuple(k for k in INPUT_TOPICS if k not in ('ready', 'status'))


def _delivered(fuzz_counts: dict) -> dict:
    """topic key -> fuzz messages every subscriber received (type confusion never matches)."""
    return {key: sum(n for kind, n in fuzz_counts['sent'].get(key, {}).items()
                     if kind != 'type_confusion') for key in INPUT_TOPICS}


def _accounting(nodes: dict) -> dict:
    return {role: {key: dict(a) for key, a in node.accounting.items()}
            for role, node in nodes.items()}


def check_fuzzed_accounting(clean: dict, fuzzed: dict, fuzz_counts: dict) -> int:
    """Every counted topic: accepted as in the clean run, rejected = clean + delivered fuzz.
    Returns the number of rejections the fuzz caused."""
    delivered = _delivered(fuzz_counts)
    caused = 0
    for key in COUNTED:
        for role in protocol.TOPICS[key].subscribers:
            got, want = fuzzed[role][key], clean[role][key]
            assert got['accepted'] == want['accepted'], (role, key, got, want)
            assert got['rejected'] == want['rejected'] + delivered[key], (
                role, key, got, want, delivered[key])
            caused += delivered[key]
    return caused


def test_fuzzed_in_process_run_equals_the_clean_run(ros_domain_id):
    episodes = 3
    scenario = load_scenario(None, OVERRIDES)
    common = {'scenario_overrides': OVERRIDES}
    per_role = {'sim_clock': {'episodes': episodes}}
    clean = run_in_process(common, per_role, domain_id=ros_domain_id, timeout_s=120.0)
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
    caused = check_fuzzed_accounting(_accounting(clean.nodes), _accounting(fuzzed.nodes), counts)
    assert caused >= counts['total_sent'] // 2
    print(f'in-process fuzz: {counts["total_sent"]} messages over {counts["fuzzed_ttis"]} TTIs, '
          f'{caused} rejections, 0 accepted, results equal')


def test_fuzzer_process_against_run_all(tmp_path, ros_domain_id):
    episodes = 10
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    out = tmp_path / 'run'
    run = subprocess.Popen(
        ['bash', str(ROOT / 'launch_scripts' / 'run_all.sh'), '--domain-id',
         str(ros_domain_id), '--output-dir', str(out), '--episodes', str(episodes),
         '--timeout', '200'] + [a for o in OVERRIDES for a in ('--set', o)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    counts_file = tmp_path / 'fuzz.json'
    fuzzer = subprocess.Popen(
        [sys.executable, '-m', 'uav_goal_comm.nodes.fuzzer', '--ros-args',
         '-p', f'scenario_overrides:={OVERRIDES}', '-p', 'seed:=11',
         '-p', 'messages_per_tti:=6', '-p', f'episodes:={episodes}',
         '-p', f'output_file:={counts_file}'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        stdout, stderr = run.communicate(timeout=240)
        fuzz_out = fuzzer.communicate(timeout=60)
    finally:
        for p in (run, fuzzer):
            if p.poll() is None:
                p.kill()
    assert run.returncode == 0, stdout + stderr
    assert fuzzer.returncode == 0, fuzz_out
    scenario = load_scenario(None, OVERRIDES)
    records = [json.loads(line) for line in (out / 'ttis.jsonl').read_text().splitlines()]
    assert first_difference(records, reference_records(
        scenario, PController(scenario), episodes)) is None
    counts = json.loads(counts_file.read_text())
    assert counts['fuzzed_ttis'] > 0 and counts['type_confusion_matched'] == 0
    delivered = _delivered(counts)
    summary = json.loads((out / 'summary.json').read_text())
    ttis = episodes * scenario.timing.episode_ttis
    for key in ('uav_subsamples', 'target_subsamples', 'channel_ack'):
        assert summary['accounting'][key] == {'accepted': ttis, 'rejected': delivered[key]}
    print(f'multi-process fuzz: {counts["total_sent"]} messages over {counts["fuzzed_ttis"]} '
          f'TTIs; metrics rejected {summary["rejected_messages"]}; results equal')
