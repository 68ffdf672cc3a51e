"""Parameters that mean what they say, and a partial summary on SIGINT / SIGTERM.

Every parameter of every node has a value (what ``ros2 param dump`` shows), read through the
nodes' own parameter services as the ``ros2 param`` CLI does; every one the node reads once is
read-only, so a set is refused with a reason. SIGINT / SIGTERM of the clock, of metrics or of
run_all.sh mid-run leaves a summary.json marked incomplete, naming the signal.
"""

import json
import os
from pathlib import Path
import signal
import subprocess
import time

from held_runs import held_params
from held_runs import held_with_records
import procs
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from run_files import alive

from uav_goal_comm.nodes.executors import tear_down
from uav_goal_comm.nodes.inprocess import NODE_CLASSES
from uav_goal_comm.testing.fuzzer import FuzzerNode

ROOT = Path(__file__).resolve().parents[1]
OVERRIDES = ['timing.episode_ttis=20']
#: rclpy's own parameter, which it reads live (not one of ours)
RCLPY_OWN = {'use_sim_time'}
#: (node, parameter) of these nodes that a set changes during the run (a set callback):
#: the target's hold_at_tti, the test hook that holds a run (test/held_runs.py)
WRITABLE = {('target', 'hold_at_tti')}


def _call(executor, future, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while not future.done():
        assert time.monotonic() < deadline, 'parameter service did not answer'
        executor.spin_once(timeout_sec=0.05)
    return future.result()


@pytest.mark.rclpy
@pytest.mark.parametrize('overrides', [[], OVERRIDES])
def test_every_parameter_has_a_value_and_read_once_ones_refuse_a_set(ros_domain_id, overrides):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    nodes, executor = [], None
    try:
        common = [Parameter('scenario_overrides', value=overrides)] if overrides else []
        for cls in list(NODE_CLASSES.values()) + [FuzzerNode]:
            nodes.append(cls(context=context, parameter_overrides=list(common)))
        cli = Node('param_cli', context=context)
        nodes.append(cli)  # torn down with them: a live node keeps the DDS participant
        executor = SingleThreadedExecutor(context=context)
        for node in nodes:
            executor.add_node(node)
        for node in nodes[:-1]:
            client = AsyncParameterClient(cli, node.get_fully_qualified_name())
            deadline = time.monotonic() + 20.0
            while not client.services_are_ready():
                assert time.monotonic() < deadline, f'{node.get_name()}: no parameter services'
                executor.spin_once(timeout_sec=0.05)
            names = _call(executor, client.list_parameters()).result.names
            ours = sorted(set(names) - RCLPY_OWN)
            assert {'scenario_file', 'scenario_overrides', 'executor', 'start_timeout_s',
                    'liveness_timeout_s'} <= set(ours), node.get_name()
            values = _call(executor, client.get_parameters(names)).values
            assert len(values) == len(names)
            unset = [n for n, v in zip(names, values) if v.type == 0]  # PARAMETER_NOT_SET
            assert unset == [], f'{node.get_name()}: parameters without a value: {unset}'
            got = dict(zip(names, values))
            assert list(got['scenario_overrides'].string_array_value) == overrides
            # a set of any of ours is refused, with a reason, and changes nothing; but the
            # writable ones (honoured by a set callback) take it
            for name in ours:
                before = node.get_parameter(name).value
                result = _call(executor, client.set_parameters(
                    [Parameter(name, value=before)]))
                (res,) = result.results
                if (node.get_name(), name) in WRITABLE:
                    assert res.successful, (node.get_name(), name, res.reason)
                else:
                    assert not res.successful and 'read-only' in res.reason, (node.get_name(),
                                                                              name)
                assert node.get_parameter(name).value == before
        # and in-process: the node's own view agrees
        clock = nodes[0]
        assert clock.get_parameter('episodes').value == 1
        res = clock.set_parameters([Parameter('episodes', value=5)])[0]
        assert not res.successful and 'read-only' in res.reason
        assert clock.episodes == 1 and clock.get_parameter('episodes').value == 1
    finally:
        tear_down(executor, nodes, context)


def _records(out):
    path = out / 'ttis.jsonl'
    if not path.exists():
        return 0
    return sum(1 for line in path.read_text().splitlines() if line.endswith('}'))


@pytest.mark.graph
@pytest.mark.parametrize('target,signum', [('metrics', signal.SIGINT),
                                           ('sim_clock', signal.SIGTERM),
                                           ('run_all', signal.SIGINT)])
def test_a_signal_mid_run_leaves_a_summary_marked_incomplete(tmp_path, ros_domain_id, target,
                                                             signum):
    """The signal comes while the run is held before TTI 30 (held_runs.py) and metrics
    closed the 30 TTIs before it (the target flies ahead of metrics: the TTIs in flight
    still close after its hold is said): still going, not long; the partial summary holds
    exactly those 30 TTIs."""
    out = tmp_path / 'run'
    cmd = ['bash', str(ROOT / 'launch_scripts' / 'run_all.sh'), '--domain-id',
           str(ros_domain_id), '--output-dir', str(out), '--episodes', '3',
           '--timeout', '200', '--params', str(held_params(out, 30))] + \
        [a for o in OVERRIDES for a in ('--set', o)]
    proc = procs.start(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       text=True)
    try:
        deadline = time.monotonic() + 120
        while not held_with_records(out, 30):
            assert proc.poll() is None, procs.finish(proc, 60)
            assert time.monotonic() < deadline, 'the run was not held'
            time.sleep(0.05)
        pids = {line.split()[0]: int(line.split()[1])
                for line in (out / 'pids').read_text().splitlines()}
        os.kill(proc.pid if target == 'run_all' else pids[target], signum)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        procs.cleanup(proc)
    assert proc.returncode != 0, stdout + stderr
    assert [r for r, pid in pids.items() if alive(pid)] == []
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['complete'] is False and summary['failed'] is True, summary['failure']
    name = signal.Signals(signum).name
    assert any(f'interrupted by {name}' in f for f in summary['failure']), summary['failure']
    assert summary['ttis'] == 30 == _records(out), summary['ttis']
