"""Two simulations at the same time on one machine do not see each other's messages: (a) in
different DDS domains, (b) in one domain under different namespaces. Each equals its own
core-env reference and no node rejected a single message (cross-talk would show as rejects
or as different records: both runs use the same topic names, stamps and TTI grid)."""

import json
from pathlib import Path
import signal
import subprocess
import time

import procs
import pytest

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.policies import PController
from uav_goal_comm.nodes.reference import first_difference
from uav_goal_comm.nodes.reference import reference_records

ROOT = Path(__file__).resolve().parents[1]
OVERRIDES = ['timing.episode_ttis=20']
EPISODES = 3


def _start(out, domain_id, seed, namespace, episodes):
    cmd = ['bash', str(ROOT / 'launch_scripts' / 'run_all.sh'), '--domain-id', str(domain_id),
           '--output-dir', str(out), '--episodes', str(episodes), '--seed', str(seed)]
    for o in OVERRIDES:
        cmd += ['--set', o]
    if namespace:
        cmd += ['--namespace', namespace]
    return procs.start(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       text=True)


def _records(out):
    lines = (out / 'ttis.jsonl').read_text().splitlines()
    return [json.loads(line) for line in lines if line.endswith('}')]


def _check(out, seed, records):
    scenario = load_scenario(None, OVERRIDES + [f'seed={seed}'])
    episodes = len(records) // scenario.timing.episode_ttis
    assert episodes >= 1
    reference = reference_records(scenario, PController(scenario), episodes)
    assert first_difference(records[:len(reference)], reference) is None, out
    for log in out.glob('*.log'):
        assert 'rejected a message' not in log.read_text(), log


@pytest.mark.parametrize('separation', ['domain_ids', 'namespaces'])
def test_two_simultaneous_runs_do_not_see_each_other(tmp_path, ros_domain_id, separation,
                                                     another_ros_domain_id):
    """Run a goes on until run b has finished (so b ran entirely inside a), then is stopped
    with Ctrl-C; a's records so far and all of b's equal their own references."""
    if separation == 'domain_ids':
        where = {'a': (another_ros_domain_id, None), 'b': (ros_domain_id, None)}
    else:
        where = {'a': (ros_domain_id, 'sim_a'), 'b': (ros_domain_id, 'sim_b')}
    a = _start(tmp_path / 'a', where['a'][0], 1, where['a'][1], 10 ** 6)
    b = None
    try:
        log = tmp_path / 'a' / 'sim_clock.log'
        deadline = time.monotonic() + 120
        while not (log.exists() and 'all participants matched' in log.read_text()):
            assert a.poll() is None, procs.finish(a, 60)
            assert time.monotonic() < deadline, 'run a did not start'
            time.sleep(0.1)
        b = _start(tmp_path / 'b', where['b'][0], 2, where['b'][1], EPISODES)
        b_out = b.communicate(timeout=240)
        assert a.poll() is None, 'run a ended before run b finished'
        a.send_signal(signal.SIGINT)
        a.communicate(timeout=60)
    finally:
        procs.cleanup(a, b)
    assert b.returncode == 0, b_out
    b_records = _records(tmp_path / 'b')
    assert len(b_records) == EPISODES * 20
    _check(tmp_path / 'b', 2, b_records)
    assert json.loads((tmp_path / 'b' / 'summary.json').read_text())['rejected_messages'] == 0
    a_records = _records(tmp_path / 'a')
    _check(tmp_path / 'a', 1, a_records)
