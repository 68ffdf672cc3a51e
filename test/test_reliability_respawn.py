"""Respawn and resume (run_all.sh, real processes, real DDS): a node killed (SIGKILL) or
stopped (SIGSTOP past liveness_timeout_s) mid-run is noticed, the graph restarts at the last
whole episode, and the run ends with exit 0 and the records of a clean run, byte for byte;
once the respawns are spent the run fails as before."""

import contextlib
import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from held_runs import held_after_restarts
from held_runs import held_params
from held_runs import kill_held_and_release
from held_runs import release
from held_runs import set_parameter
from held_runs import wait_for
import numpy as np
import procs
import pytest
from ros_domains import leased_domain
from run_files import alive
from run_files import pids

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.policies import PController
from uav_goal_comm.graph import protocol
from uav_goal_comm.graph.reference import first_difference
from uav_goal_comm.graph.reference import reference_records
from uav_goal_comm.graph.resume import comparable_summary
from uav_goal_comm.nodes.inprocess import run_in_process

ROOT = Path(__file__).resolve().parents[1]
EPISODE_TTIS = 50
EPISODES = 24
OVERRIDES = [f'timing.episode_ttis={EPISODE_TTIS}']
ROLES = (protocol.CLOCK,) + protocol.PARTICIPANTS
#: the bound on noticing a SIGKILL (the supervisor polls waitpid every 0.02 s)
DETECTION_S = 1.5
NOTICED = re.compile(r'run_all: (\w+) \(pid (\d+)\) (.*?); noticed at ([0-9.]+) \(unix s\)')


def _start(out, domain_id, *extra):
    cmd = ['bash', str(ROOT / 'launch_scripts' / 'run_all.sh'), '--domain-id', str(domain_id),
           '--output-dir', str(out), '--episodes', str(EPISODES), '--timeout', '240',
           '--no-plot'] + [a for o in OVERRIDES for a in ('--set', o)] + list(extra)
    return procs.start(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       text=True)


def _records_count(out):
    try:
        with open(out / 'ttis.jsonl', 'rb') as f:
            return f.read().count(b'\n')
    except FileNotFoundError:
        return 0


def _wait_for(out, proc, ttis, deadline_s=120.0):
    deadline = time.monotonic() + deadline_s
    while _records_count(out) < ttis:
        assert proc.poll() is None, procs.finish(proc, 60)
        assert time.monotonic() < deadline, f'the run did not reach TTI {ttis}'
        time.sleep(0.02)


def _finish(proc, timeout_s=240):
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
    finally:
        procs.cleanup(proc)
    return stdout, stderr


def _kill_at(out, proc, kills, sig=signal.SIGKILL):
    """Send ``sig`` to each (role, TTI) of ``kills`` once the records reach that TTI, the
    whole graph restarted after the previous one; returns [(role, pid, unix time)]."""
    sent = []
    previous = None  # every role's pid when the previous signal went out
    for role, tti in kills:
        # a death restarts every node (the supervisor kills the rest): until each role has a
        # new process, a role's listed pid may be one the supervisor is killing (CI
        # rehearsal: ProcessLookupError for the second kill, of another role)
        deadline = time.monotonic() + 120
        while previous is not None and any(pids(out)[r] == p for r, p in previous.items()):
            assert proc.poll() is None, procs.finish(proc, 60)
            assert time.monotonic() < deadline, f'the graph was not restarted: {pids(out)}'
            time.sleep(0.05)
        _wait_for(out, proc, tti)
        previous = pids(out)
        os.kill(previous[role], sig)
        sent.append((role, previous[role], time.time()))
    return sent


def _check_same_as_clean(out, clean):
    assert (out / 'ttis.jsonl').read_bytes() == (clean / 'ttis.jsonl').read_bytes()
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['complete'] and not summary['failed'] and summary['messages_lost'] == 0
    assert comparable_summary(summary) == comparable_summary(
        json.loads((clean / 'summary.json').read_text()))
    return summary


def _noticed(stderr):
    return [(m.group(1), int(m.group(2)), m.group(3), float(m.group(4)))
            for m in NOTICED.finditer(stderr)]


@pytest.fixture(scope='module')
def clean_run(tmp_path_factory):
    """One uninterrupted run, the reference of every test here (it equals the core env)."""
    out = tmp_path_factory.mktemp('clean') / 'run'
    with leased_domain(os.getpid() * 37 + 157) as domain_id:  # (its own, like every test's)
        proc = _start(out, domain_id, '--no-record')
        stdout, stderr = _finish(proc)
    assert proc.returncode == 0, stdout + stderr
    scenario = load_scenario(None, OVERRIDES)
    records = [json.loads(line) for line in (out / 'ttis.jsonl').read_text().splitlines()]
    reference = reference_records(scenario, PController(scenario), EPISODES)
    assert first_difference(records, reference) is None
    assert json.loads((out / 'summary.json').read_text())['restarts'] == []
    return out


@pytest.mark.slow
@pytest.mark.parametrize('role', ROLES)
def test_sigkill_of_any_node_at_a_random_tti_resumes_with_identical_records(
        tmp_path, ros_domain_id, clean_run, role):
    """The run is held before the TTI of the kill (held_runs.py), the respawned graph held
    there too until the test releases it: still going when the kill comes, not long."""
    rng = np.random.default_rng(ROLES.index(role))
    tti = int(rng.integers(EPISODE_TTIS // 2, EPISODES * EPISODE_TTIS // 2))
    out = tmp_path / 'run'
    proc = _start(out, ros_domain_id, '--no-record', '--params', str(held_params(out, tti)))
    clock_log = out / 'sim_clock.log'
    try:
        assert wait_for(lambda: held_after_restarts(clock_log, tti, 0), proc,
                        f'the hold before TTI {tti}'), procs.finish(proc, 60)
        pid = pids(out)[role]
        killed_at = kill_held_and_release(proc, clock_log, tti, pid, ros_domain_id)
        stdout, stderr = _finish(proc)
    finally:
        procs.cleanup(proc)
    assert proc.returncode == 0, stdout + stderr
    noticed = _noticed(stderr)
    assert [(r, p) for r, p, _, _ in noticed] == [(role, pid)], stderr
    assert 'killed by SIGKILL' in noticed[0][2]
    latency_s = noticed[0][3] - killed_at
    assert latency_s < DETECTION_S, f'SIGKILL of {role} noticed after {latency_s:.3f} s'
    assert not alive(pid)
    summary = _check_same_as_clean(out, clean_run)
    (restart,) = summary['restarts']
    assert restart['roles'] == [role] and restart['pid'] == pid
    # resumed at an episode start, no later than the episode the kill cut
    assert restart['resumed_at_tti'] % EPISODE_TTIS == 0
    assert restart['resumed_at_tti'] <= tti
    assert [r for r, p in pids(out).items() if alive(p)] == []


@pytest.mark.graph
def test_sigkill_of_every_node_in_turn_in_one_run_resumes_with_identical_records(
        tmp_path, ros_domain_id, clean_run):
    """The kill matrix above in one run (this tier's version of it): a SIGKILL of each role
    in turn, the next once the whole graph was restarted; each death noticed and named, one
    restart per kill, and the records of the clean run byte for byte. Each kill comes while
    the run is held before its TTI (held_runs.py): the first hold from the params file;
    each respawned graph holds where it resumed (the file's hold lies behind it), and the
    next kill's hold is set on its target then. Still going at every kill, not long."""
    kills = [(role, 100 + 150 * i) for i, role in enumerate(ROLES)]
    out = tmp_path / 'run'
    proc = _start(out, ros_domain_id, '--no-record', '--max-restarts', str(len(kills)),
                  '--params', str(held_params(out, kills[0][1])))
    clock_log = out / 'sim_clock.log'
    sent = []
    previous = {}  # every role's pid when the previous kill went out
    try:
        for restarts, (role, tti) in enumerate(kills):
            if restarts:  # graph `restarts`, respawned, holds where it resumed: on to `tti`
                assert wait_for(lambda r=restarts: held_after_restarts(clock_log, None, r),
                                proc, f'the hold of graph {restarts}'), procs.finish(proc, 60)
                set_parameter(ros_domain_id, '/target', 'hold_at_tti', tti)
            assert wait_for(lambda r=restarts, t=tti: held_after_restarts(clock_log, t, r),
                            proc, f'graph {restarts} held before TTI {tti}'), \
                procs.finish(proc, 60)
            # the pids file lists this graph's processes, none of the killed graph's
            assert wait_for(lambda old=previous: all(pids(out)[r] != p for r, p in old.items()),
                            proc, 'the pids of the respawned graph'), procs.finish(proc, 60)
            previous = pids(out)
            os.kill(previous[role], signal.SIGKILL)
            sent.append((role, previous[role], time.time()))
        assert wait_for(lambda: held_after_restarts(clock_log, None, len(kills)), proc,
                        'the hold of the last graph'), procs.finish(proc, 60)
        release(ros_domain_id)
        stdout, stderr = _finish(proc)
    finally:
        procs.cleanup(proc)
    assert proc.returncode == 0, stdout + stderr
    noticed = _noticed(stderr)
    assert [(r, p) for r, p, _, _ in noticed] == [(r, p) for r, p, _ in sent], stderr
    assert all('killed by SIGKILL' in cause for _, _, cause, _ in noticed), stderr
    summary = _check_same_as_clean(out, clean_run)
    assert [r['roles'] for r in summary['restarts']] == [[r] for r in ROLES]
    for restart, (_, tti) in zip(summary['restarts'], kills):
        assert restart['resumed_at_tti'] % EPISODE_TTIS == 0
        assert restart['resumed_at_tti'] <= tti
    assert not any(alive(p) for _, p, _ in sent)


@contextlib.contextmanager
def _cores_busy(count=2):
    """Two CPU burners (both cores busy) for the duration of the block."""
    burners = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
               for _ in range(count)]
    try:
        yield
    finally:
        for b in burners:
            b.kill()
            b.wait()


@pytest.mark.slow
def test_several_kills_in_one_run_with_both_cores_busy(tmp_path, ros_domain_id, clean_run):
    """Three SIGKILLs of random roles at random TTIs (seeded) while two CPU burners run: each
    noticed within DETECTION_S, no other restart (no false alarm), identical records. The
    no-false-alarm check is this run's: the whole run is under load, most of it between
    kills, and a death noticed or a restart made that no kill caused fails it (it was also
    a clean run of its own under two burners, the same length, which added nothing else)."""
    rng = np.random.default_rng(11)
    ttis = sorted(int(t) for t in rng.choice(np.arange(60, EPISODES * EPISODE_TTIS - 200,
                                                       EPISODE_TTIS * 2), 3, replace=False))
    roles = [ROLES[i] for i in rng.integers(0, len(ROLES), 3)]
    with _cores_busy():
        out = tmp_path / 'run'
        proc = _start(out, ros_domain_id, '--no-record', '--max-restarts', '3')
        sent = _kill_at(out, proc, list(zip(roles, ttis)))
        stdout, stderr = _finish(proc)
    assert proc.returncode == 0, stdout + stderr
    noticed = _noticed(stderr)
    assert [(r, p) for r, p, _, _ in noticed] == [(r, p) for r, p, _ in sent], stderr
    for (role, _, killed_at), (_, _, _, noticed_at) in zip(sent, noticed):
        assert noticed_at - killed_at < DETECTION_S, (role, noticed_at - killed_at)
    summary = _check_same_as_clean(out, clean_run)
    assert [r['roles'] for r in summary['restarts']] == [[r] for r in roles]


@pytest.mark.graph
def test_sigstop_past_the_liveness_timeout_is_killed_and_resumed(tmp_path, ros_domain_id,
                                                                clean_run):
    """SIGSTOP of the uav for liveness_timeout_s (3 s) + 2 s, then SIGCONT: the clock declares
    it dead, the supervisor kills the stopped process and resumes; the recorder (on here, as
    by default) keeps recording across the resume."""
    out = tmp_path / 'run'
    proc = _start(out, ros_domain_id)
    (_, pid, _), = _kill_at(out, proc, [('uav', 300)], signal.SIGSTOP)
    # until the supervisor has killed the stopped uav (the event; it was a fixed 5 s: the
    # liveness timeout + 2 s), bounded; the SIGCONT then only frees one it never noticed
    deadline = time.monotonic() + 120
    while alive(pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    try:
        os.kill(pid, signal.SIGCONT)
    except ProcessLookupError:
        pass  # already killed by the supervisor
    stdout, stderr = _finish(proc)
    assert proc.returncode == 0, stdout + stderr
    assert not alive(pid)
    summary = _check_same_as_clean(out, clean_run)
    (restart,) = summary['restarts']
    # seen stopped; or, if the clock's abort came after the SIGCONT (a loaded machine), seen
    # exiting after the clock declared it dead
    assert restart['roles'] == ['uav'] and ('stopped' in restart['cause'] or
                                            'declared dead' in restart['cause']), restart
    # the verdict names the stopped node and its pid, not the first node to exit
    assert restart['pid'] == pid and restart['pids'] == {'uav': pid}, restart
    assert f'run_all: uav (pid {pid}) ' in stderr, stderr
    assert (out / 'bag' / 'metadata.yaml').exists()


@pytest.mark.graph
def test_the_run_fails_once_the_respawns_are_spent(tmp_path, ros_domain_id):
    out = tmp_path / 'run'
    proc = _start(out, ros_domain_id, '--no-record', '--max-restarts', '1')
    _kill_at(out, proc, [('channel', 100), ('channel', 400)])
    stdout, stderr = _finish(proc)
    assert proc.returncode == 1, stdout + stderr
    assert 'respawn limit reached: channel restarted 1 times' in stderr
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['complete'] is False and summary['failed'] is True
    assert len(summary['restarts']) == 1
    assert [r for r, p in pids(out).items() if alive(p)] == []


def _in_process(out, domain_id, episodes, resume_from=''):
    return run_in_process({'scenario_overrides': ['timing.episode_ttis=20'],
                           'resume_from': resume_from},
                          {'sim_clock': {'episodes': episodes, 'output_dir': str(out)},
                           'metrics': {'output_dir': str(out)}},
                          domain_id=domain_id, timeout_s=120.0)


@pytest.mark.graph
def test_resume_from_an_episode_record_cut_mid_episode_or_complete(tmp_path, ros_domain_id):
    """The resume protocol without the supervisor (one process): a record cut mid-episode
    (as a kill leaves it) resumes at its last whole episode; a complete record (every TTI in,
    the run killed before it finished) only ends. Both give the clean run's files."""
    clean = _in_process(tmp_path / 'clean', ros_domain_id, 3)
    assert set(clean.exit_codes.values()) == {0}
    text = (tmp_path / 'clean' / 'ttis.jsonl').read_text()
    lines = text.splitlines(keepends=True)
    for name, kept in (('cut', ''.join(lines[:47]) + lines[47][:30]), ('complete', text)):
        out = tmp_path / name
        out.mkdir()
        (out / 'ttis.jsonl').write_text(kept)
        run = _in_process(out, ros_domain_id, 3, str(out / 'ttis.jsonl'))
        assert set(run.exit_codes.values()) == {0}, name
        assert run.nodes['sim_clock'].first_tti == (40 if name == 'cut' else 60)
        assert (out / 'ttis.jsonl').read_text() == text, name
        assert comparable_summary(run.summary) == comparable_summary(clean.summary), name


@pytest.mark.rclpy
def test_a_node_built_for_another_resume_point_refuses_the_run(tmp_path, ros_domain_id):
    """A participant started for a new run while the clock resumes (or the reverse) stops
    the run with a message naming both TTIs, instead of running from the wrong state."""
    clean = _in_process(tmp_path, ros_domain_id, 2)
    assert set(clean.exit_codes.values()) == {0}
    record = str(tmp_path / 'ttis.jsonl')
    run = run_in_process({'scenario_overrides': ['timing.episode_ttis=20']},
                         {'sim_clock': {'episodes': 3, 'output_dir': str(tmp_path),
                                        'resume_from': record}},
                         domain_id=ros_domain_id, timeout_s=120.0)
    assert run.exit_codes['uav'] == 1
    assert 'the clock starts the run at TTI 40, this node was built for TTI 0' in \
        run.nodes['uav'].reason
