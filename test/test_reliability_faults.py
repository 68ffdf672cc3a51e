"""Nothing lost and nothing silent: message accounting with loss detection, and SIGKILL of
any one node process mid-run without respawn (the clock names it, partial results are written
and marked incomplete, run_all.sh --no-respawn exits non-zero and stops the rest; with
respawn, the default: test_reliability_respawn.py). The killed runs are held before TTI
HOLD_AT_TTI (held_runs.py) when the kill comes: still going, not long."""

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
from run_files import alive
from run_files import pids

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.policies import PController
from uav_goal_comm.graph import accounting
from uav_goal_comm.graph import protocol
from uav_goal_comm.graph.reference import first_difference
from uav_goal_comm.graph.reference import reference_records
from uav_goal_comm.nodes.inprocess import run_in_process

ROOT = Path(__file__).resolve().parents[1]
OVERRIDES = ['timing.episode_ttis=20']
ROLES = (protocol.CLOCK,) + protocol.PARTICIPANTS
#: the killed runs are held before this TTI (and have its records) when the kill comes
HOLD_AT_TTI = 30


@pytest.mark.rclpy
def test_a_clean_run_accounts_for_every_message(ros_domain_id):
    episodes = 2
    run = run_in_process({'scenario_overrides': OVERRIDES}, {'sim_clock': {'episodes': episodes}},
                         domain_id=ros_domain_id, timeout_s=120.0)
    assert set(run.exit_codes.values()) == {0}
    summary = run.summary
    assert summary['complete'] and not summary['failed'] and summary['failure'] == []
    assert summary['messages_lost'] == 0 and summary['rejected_messages'] == 0
    assert sorted(summary['accounting']) == sorted(ROLES)  # every node's ledger
    ttis = episodes * 20
    for key in accounting.AUDITED:
        topic = protocol.TOPICS[key]
        row = summary['audit']['topics'][topic.name]
        per_publisher = 1 if key == 'done' else ttis  # sim/done: once, after the last TTI
        assert row['sent'] == per_publisher * len(topic.publishers), (key, row)
        assert all(row[role] == row['sent'] for role in topic.subscribers), (key, row)
    assert summary['accounting']['bs_agent']['sent']['bs_command'] == ttis
    assert summary['accounting']['channel']['received']['bs_command'] == {
        'accepted': ttis, 'rejected': 0}


@pytest.mark.rclpy
def test_a_message_lost_inside_the_emulation_fails_the_run_and_names_it(ros_domain_id):
    """The channel's transport 'loses' the uav/pose of TTI 7: the run cannot close that TTI,
    the clock aborts it, and the accounting shows where the message went missing."""
    seen = []

    def lose_one(nodes, context):
        sub = nodes['channel']._subscriptions_by_key['uav_pose']
        deliver = sub.callback

        def lossy(msg):
            seen.append(msg)
            if len(seen) != 8:  # TTI 7
                deliver(msg)
        sub.callback = lossy
        return []

    run = run_in_process({'scenario_overrides': OVERRIDES},
                         {'sim_clock': {'episodes': 2, 'stall_timeout_s': 2.0}},
                         domain_id=ros_domain_id, timeout_s=120.0, before_spin=lose_one)
    assert run.exit_codes['sim_clock'] == 1 and set(run.exit_codes.values()) == {1}
    assert 'TTI 7 did not close' in run.nodes['sim_clock'].reason
    assert run.summary['failed'] and not run.summary['complete']
    assert len(run.records) == 7
    audit = accounting.audit({role: node.ledger() for role, node in run.nodes.items()})
    assert audit['dropped'] == {'uav/pose -> channel': 1}
    assert accounting.audit_problems(audit) == [
        "messages lost inside the emulation: {'uav/pose -> channel': 1}"]


def _records(out):
    return [json.loads(line) for line in (out / 'ttis.jsonl').read_text().splitlines()
            if line.endswith('}')]


@pytest.mark.graph
@pytest.mark.slow
@pytest.mark.parametrize('role', ROLES)
def test_sigkill_of_any_node_mid_run(tmp_path, ros_domain_id, role):
    out = tmp_path / 'run'
    cmd = ['bash', str(ROOT / 'launch_scripts' / 'run_all.sh'), '--domain-id',
           str(ros_domain_id), '--output-dir', str(out), '--episodes', '3',
           '--timeout', '200', '--no-respawn', '--params', str(held_params(out, HOLD_AT_TTI))
           ] + [a for o in OVERRIDES for a in ('--set', o)]
    proc = procs.start(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       text=True)
    try:
        # both events: the clock says the run is held, and metrics wrote the TTIs before the
        # hold (a SIGKILL of metrics keeps only what it wrote)
        deadline = time.monotonic() + 120
        while not held_with_records(out, HOLD_AT_TTI):
            assert proc.poll() is None, procs.finish(proc, 60)
            assert time.monotonic() < deadline, 'the run was not held'
            time.sleep(0.05)
        started = pids(out)
        os.kill(started[role], signal.SIGKILL)
        killed_at = time.time()
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        procs.cleanup(proc)
    assert proc.returncode == 1, stdout + stderr
    assert f'{role} exited with code 137' in stderr
    assert [r for r, pid in started.items() if alive(pid)] == []  # run_all stopped the rest
    logs = {r: (out / f'{r}.log').read_text() for r in ROLES}
    if role == protocol.CLOCK:  # the participants notice the clock's silence themselves
        for r in protocol.PARTICIPANTS:
            assert 'sim_clock silent' in logs[r] or 'sim_clock disappeared' in logs[r], r
    else:  # the clock names the dead participant
        line = next(x for x in logs[protocol.CLOCK].splitlines() if 'aborted: ' in x)
        assert ('silent for more than liveness_timeout_s' in line or 'disappeared' in line) \
            and f"'{role} (" in line, line
        noticed_at = float(line.split('[')[2].split(']')[0])
        assert noticed_at - killed_at < 60  # bounded (liveness_timeout_s = 3 s here)
    # the partial results: written, marked incomplete and failed, correct as far as they go
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['complete'] is False and summary['failed'] is True and summary['failure']
    if role == 'metrics':
        assert summary['written_by'] == protocol.CLOCK
    records = _records(out)
    assert len(records) == HOLD_AT_TTI
    scenario = load_scenario(None, OVERRIDES)
    episodes = len(records) // 20 + 1
    reference = reference_records(scenario, PController(scenario), episodes)
    assert first_difference(records, reference[:len(records)]) is None
    assert 'partial results (marked incomplete)' in stderr
