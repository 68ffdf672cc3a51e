"""Held runs for tests that act on a run still going: the target's test hook ``hold_at_tti``
(nodes/target.py) stops the lock-step before that TTI, the clock says so in its log
('target holds the run'), and the test releases it (``release``) once what it waited for has
happened. A held run costs no CPU while it waits, and its records are a clean run's.

Not a test module: the helpers the graph and cli tests share for it."""

from __future__ import annotations

from pathlib import Path
import time

import yaml

ROOT = Path(__file__).resolve().parents[1]
#: what sim_clock logs when a participant's heartbeat says it holds the run
HELD_LINE = 'target holds the run: held before TTI'


def held_params(out: Path, hold_at_tti: int, base: Path = ROOT / 'config' / 'ros_params.yaml',
                name: str = 'held_params.yaml') -> Path:
    """A params file for run_all.sh --params: ``base`` with the target's hold_at_tti set."""
    params = yaml.safe_load(base.read_text())
    target = params.setdefault('/**/target', {}).setdefault('ros__parameters', {})
    target['hold_at_tti'] = int(hold_at_tti)
    path = out.parent / f'{out.name}_{name}'
    path.write_text(yaml.safe_dump(params, sort_keys=False))
    return path


def wait_for(predicate, proc=None, what: str = 'an event', timeout_s: float = 180.0) -> bool:
    """Until ``predicate()`` (what a node wrote: a log line, a record): True; False if
    ``proc`` (the run) ended first and the predicate still does not hold. Raises
    AssertionError at the deadline, naming ``what``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        if proc is not None and proc.poll() is not None:
            return bool(predicate())
        time.sleep(0.1)  # the poll interval of a wait for an event, with a deadline
    raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')


def wait_for_text(path: Path, text: str, proc=None, timeout_s: float = 180.0) -> bool:
    """Until the file ``path`` (a node's log) contains ``text``: True; False if ``proc`` (the
    run) ended first. Raises AssertionError at the deadline."""
    return wait_for(lambda: path.exists() and text in path.read_text(errors='replace'),
                    proc, f'{text!r} in {path}', timeout_s)


def held_with_records(out: Path, hold_at_tti: int, clock_log: Path | None = None) -> bool:
    """Whether the run writing to ``out`` is held before ``hold_at_tti`` (the clock's line in
    ``clock_log``, default out/sim_clock.log) and metrics wrote the records of every TTI
    before it. Both: the target flies ahead of metrics (TARGET_LEAD_TTIS), so the TTIs in
    flight when it stops still close after its hold is said."""
    clock_log = clock_log or out / 'sim_clock.log'
    records = out / 'ttis.jsonl'
    if not (clock_log.exists() and records.exists()):
        return False
    if f'{HELD_LINE} {hold_at_tti} ' not in clock_log.read_text(errors='replace'):
        return False
    return sum(1 for line in records.read_text().splitlines() if line.endswith('}')) >= \
        hold_at_tti


def held_after_restarts(clock_log: Path, hold_at_tti: int | None, restarts: int) -> bool:
    """Whether the clock of the graph respawned ``restarts`` times (0: the first graph) said
    it is held before ``hold_at_tti`` (None: before any TTI; a respawned target whose hold
    lies behind the episode it resumed from holds there). The supervisor appends each
    respawned clock's log to the same file after its mark (runtime/supervisor.py
    RESTART_MARK); a hold said before the mark is an earlier graph's, whose target may be
    dying (a set sent to it is lost)."""
    from uav_goal_comm.runtime.supervisor import RESTART_MARK
    text = clock_log.read_text(errors='replace') if clock_log.exists() else ''
    parts = text.split(f'{RESTART_MARK} ')
    held = HELD_LINE if hold_at_tti is None else f'{HELD_LINE} {hold_at_tti} '
    return len(parts) == restarts + 1 and held in parts[-1]


def kill_held_and_release(run, clock_log: Path, hold_at_tti: int, pid: int, domain_id: int,
                          timeout_s: float = 300.0) -> float:
    """SIGKILL ``pid`` of the held ``run`` (run_all.sh --respawn) once its first graph holds
    before ``hold_at_tti``; once the respawned graph (whose target restarts with the same
    hold) holds there too, release it. Returns the unix time of the kill. AssertionError if
    the run ends before either hold."""
    import os
    import signal
    killed_at = None
    for restarts in (0, 1):
        assert wait_for(lambda r=restarts: held_after_restarts(clock_log, hold_at_tti, r),
                        run, f'the hold of graph {restarts}', timeout_s), \
            f'the run ended before graph {restarts} held before TTI {hold_at_tti}'
        if restarts == 0:
            os.kill(pid, signal.SIGKILL)
            killed_at = time.time()
    release(domain_id, timeout_s)
    return killed_at


def set_parameter(domain_id: int, node_name: str, name: str, value,
                  timeout_s: float = 120.0) -> None:
    """Set ``name`` of the node ``node_name`` (e.g. '/target') as ``ros2 param set`` would,
    from a parameter client in this process: it waits for the node's parameter services (an
    event, not a discovery window) and for the node's answer."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from uav_goal_comm.nodes.executors import tear_down
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = executor = None
    try:
        node = rclpy.create_node('test_parameter_client', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        client = AsyncParameterClient(node, node_name)
        assert client.wait_for_services(timeout_sec=timeout_s), \
            f'{node_name} offers no parameter services after {timeout_s} s'
        future = client.set_parameters([Parameter(name, value=value)])
        executor.spin_until_future_complete(future, timeout_sec=timeout_s)
        assert future.done(), f'{node_name} did not answer the set of {name} in {timeout_s} s'
        result = future.result().results[0]
        assert result.successful, f'{node_name} refused {name} = {value!r}: {result.reason}'
    finally:
        tear_down(executor, [node], context)


def release(domain_id: int, timeout_s: float = 120.0) -> None:
    """Let a held run go on to its end (the target's hold_at_tti = -1)."""
    set_parameter(domain_id, '/target', 'hold_at_tti', -1, timeout_s)
