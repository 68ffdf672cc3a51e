"""Two simulations at the same time on one machine do not see each other's messages: (a) in
different DDS domains, (b) in one domain under different namespaces. Each equals its own
core-env reference and no node rejected a single message (cross-talk would show as rejects
or as different records: both runs use the same topic names, stamps and TTI grid)."""

import json
from pathlib import Path
import signal
import subprocess
import time

from held_runs import HELD_LINE
from held_runs import held_params
from held_runs import set_parameter
from held_runs import wait_for_text
import procs
import pytest

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.policies import PController
from uav_goal_comm.graph.reference import first_difference
from uav_goal_comm.graph.reference import reference_records

pytestmark = pytest.mark.graph

ROOT = Path(__file__).resolve().parents[1]
OVERRIDES = ['timing.episode_ttis=20']
EPISODES = 3
#: both runs are held before this TTI (held_runs.py) until the other one is going
HOLD_AT_TTI = 20


def _start(out, domain_id, seed, namespace, episodes):
    out.mkdir(parents=True, exist_ok=True)
    cmd = ['bash', str(ROOT / 'launch_scripts' / 'run_all.sh'), '--domain-id', str(domain_id),
           '--output-dir', str(out), '--episodes', str(episodes), '--seed', str(seed),
           '--params', str(held_params(out, HOLD_AT_TTI)), '--no-plot']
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
    with Ctrl-C; a's records so far and all of b's equal their own references. Both are held
    (before TTI 20) while the other starts, so neither start-up competes with a run for the
    CPU; then a goes on (its lock-step traffic flows) before b goes on to its end."""
    if separation == 'domain_ids':
        where = {'a': (another_ros_domain_id, None), 'b': (ros_domain_id, None)}
    else:
        where = {'a': (ros_domain_id, 'sim_a'), 'b': (ros_domain_id, 'sim_b')}

    def target(run):
        domain_id, namespace = where[run]
        return domain_id, f'/{namespace}/target' if namespace else '/target'

    a = _start(tmp_path / 'a', where['a'][0], 1, where['a'][1], 10 ** 6)
    b = None
    try:
        assert wait_for_text(tmp_path / 'a' / 'sim_clock.log', HELD_LINE, a), \
            ('run a ended before it was held', procs.finish(a, 60))
        b = _start(tmp_path / 'b', where['b'][0], 2, where['b'][1], EPISODES)
        assert wait_for_text(tmp_path / 'b' / 'sim_clock.log', HELD_LINE, b), \
            ('run b ended before it was held', procs.finish(b, 60))
        set_parameter(*target('a'), 'hold_at_tti', -1)  # a goes on, past its hold
        deadline = time.monotonic() + 120
        while len(_records(tmp_path / 'a')) <= 2 * HOLD_AT_TTI:
            assert a.poll() is None, procs.finish(a, 60)
            assert time.monotonic() < deadline, 'run a did not go on'
            time.sleep(0.1)  # the poll interval of a wait for a's records
        set_parameter(*target('b'), 'hold_at_tti', -1)  # then b, to its end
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
