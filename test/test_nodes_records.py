"""The compact per-TTI record (graph/records.py, metrics record_format:=compact): at most
200 B per TTI, the core env's values exactly (as far as it keeps them: the TTI-end
positions, every distance), and a resumed run's file equals a clean run's byte for byte:
in-process (resume_from a cut and a complete file) and under run_all.sh's supervisor (a
SIGKILL mid-run, the graph respawned)."""

import json
from pathlib import Path
import subprocess

from held_runs import held_params
from held_runs import kill_held_and_release
from held_runs import wait_for
import procs
import pytest
from run_files import pids

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.policies import PController
from uav_goal_comm.graph import records
from uav_goal_comm.graph import resume
from uav_goal_comm.graph.reference import first_difference
from uav_goal_comm.graph.reference import reference_records
from uav_goal_comm.graph.resume import comparable_summary
from uav_goal_comm.nodes.inprocess import run_in_process

pytestmark = pytest.mark.rclpy

OVERRIDES = ['timing.episode_ttis=20']
ROOT = Path(__file__).resolve().parents[1]


def _run(out, domain_id, episodes, resume_from=''):
    return run_in_process({'scenario_overrides': OVERRIDES, 'resume_from': resume_from},
                          {'sim_clock': {'episodes': episodes, 'output_dir': str(out)},
                           'metrics': {'output_dir': str(out), 'record_format': 'compact'}},
                          domain_id=domain_id, timeout_s=120.0)


def test_the_compact_record_is_small_exact_and_resumes_byte_for_byte(tmp_path, ros_domain_id):
    clean = _run(tmp_path / 'clean', ros_domain_id, 3)
    assert set(clean.exit_codes.values()) == {0}
    path = tmp_path / 'clean' / records.COMPACT_FILE
    assert not (tmp_path / 'clean' / 'ttis.jsonl').exists()
    scenario = load_scenario(None, OVERRIDES)
    size = records.record_size(scenario.timing.subsamples_per_tti)
    assert size <= 200
    data = path.read_bytes()
    assert len(data) == 12 + 60 * size  # the header, then 60 records of `size` bytes
    print(f'compact record: {size} B per TTI ({len(data)} B for 60 TTIs)')
    # the core env's values, exactly, in the compact view (TTI-end positions)
    reference = [records.compact_view(r)
                 for r in reference_records(scenario, PController(scenario), 3)]
    assert first_difference(records.read(path), reference) is None
    assert first_difference(clean.records, reference) is None
    # resumed from a file cut mid-episode (as a kill leaves it) or complete: same bytes
    for name, kept in (('cut', data[:12 + 47 * size + 30]), ('complete', data),
                       ('empty', data[:5])):
        out = tmp_path / name
        out.mkdir()
        (out / records.COMPACT_FILE).write_bytes(kept)
        if name == 'empty':  # not even a header: refused by name, not taken for a record
            with pytest.raises(resume.ResumeError, match='too short for a compact record'):
                resume.recorded_episodes(out / records.COMPACT_FILE, 20)
            continue
        run = _run(out, ros_domain_id, 3, str(out / records.COMPACT_FILE))
        assert set(run.exit_codes.values()) == {0}, name
        assert run.nodes['sim_clock'].first_tti == (40 if name == 'cut' else 60)
        assert (out / records.COMPACT_FILE).read_bytes() == data, name
        assert comparable_summary(run.summary) == comparable_summary(clean.summary), name


def test_a_record_is_packed_and_read_back_unchanged():
    record = {'episode': 3, 'tti': 7, 'uav_m': [[9.0, 9.0, 9.0], [1.5, -2.25, 30.0]],
              'target_m': [[0.0, 0.0, 0.0], [0.1, 0.2, 0.0]], 'distance_m': [1.0, 0.1 + 0.2],
              'reward': -0.125, 'decoded': False, 'decode_time_s': None, 'transmissions': 3,
              'k_max': 4, 'ack': [False, False, False]}
    data = records.pack(record, 2)
    assert len(data) == records.record_size(2) == 77 + 16
    assert records.unpack(data, 2) == records.compact_view(record)
    decoded = record | {'decoded': True, 'decode_time_s': 0.000125, 'ack': [False, True, True]}
    assert records.unpack(records.pack(decoded, 2), 2) == records.compact_view(decoded)
    with pytest.raises(ValueError, match='at most 16 repetitions'):
        records.header_bytes(10, 17)


#: run_all.sh's runs here: RUN_ALL_EPISODES of 50 TTIs; the killed one is held (the target's
#: hold_at_tti) and killed before KILL_AT_TTI, inside episode 8
RUN_ALL_EPISODES, KILL_AT_TTI = 10, 410


def _run_all(out, domain_id, *extra):
    return procs.start(
        ['bash', str(ROOT / 'launch_scripts' / 'run_all.sh'), '--domain-id', str(domain_id),
         '--output-dir', str(out), '--episodes', str(RUN_ALL_EPISODES), '--set',
         'timing.episode_ttis=50', '--records', 'compact', '--no-record', '--no-plot',
         '--timeout', '300', *extra],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.mark.graph
def test_run_all_resumes_the_compact_record_byte_for_byte(tmp_path, ros_domain_id):
    """run_all.sh --records compact: a SIGKILL mid-run, the graph respawned by the supervisor
    (resume_from the ttis.bin), and the file equals a clean run's byte for byte. The killed
    run is held before KILL_AT_TTI (so the kill lands while it is going, whatever the
    machine's pace) and killed once the file holds every TTI before it; the respawned target
    holds there again until the new clock says so, and is then released."""
    clean = _run_all(tmp_path / 'clean', ros_domain_id)
    stdout, _ = procs.finish(clean, 300, 'the clean run')
    assert clean.returncode == 0, stdout
    out = tmp_path / 'killed'
    path = out / records.COMPACT_FILE
    run = _run_all(out, ros_domain_id, '--params', str(held_params(out, KILL_AT_TTI)))
    clock_log = out / 'sim_clock.log'
    try:
        full = 12 + KILL_AT_TTI * records.record_size(10)  # the header, then every record
        assert wait_for(lambda: path.exists() and path.stat().st_size >= full, run,
                        f'{KILL_AT_TTI} records in {path}'), procs.finish(run, 60)
        assert path.stat().st_size == full  # held: not one record more
        kill_held_and_release(run, clock_log, KILL_AT_TTI, pids(out)['channel'],
                              ros_domain_id)
        stdout, _ = procs.finish(run, 300, 'the killed run')
    finally:
        procs.cleanup(run)
    assert run.returncode == 0, stdout
    assert path.read_bytes() == (tmp_path / 'clean' / records.COMPACT_FILE).read_bytes()
    (restart,) = json.loads((out / 'summary.json').read_text())['restarts']
    assert restart['roles'] == ['channel'] and restart['resumed_at_tti'] == 400, restart
