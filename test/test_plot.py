"""`uav-goal-comm plot RUN_DIR` and `evaluate --plot`: the PNGs of a run from its records."""

import json

import pytest

from uav_goal_comm.cli import main
from uav_goal_comm.experiments.commands.plot import PLOTS
from uav_goal_comm.experiments.commands.plot import read_records

pytestmark = pytest.mark.unit

PNG = b'\x89PNG\r\n\x1a\n'


def test_evaluate_plot_writes_records_and_pngs_that_plot_redraws(tmp_path, capsys):
    out = tmp_path / 'plots'
    assert main(['evaluate', '--episodes', '4', '--plot', str(out), '--plot-episodes', '2',
                 '--set', 'timing.episode_ttis=30', '--seed', '2']) == 0
    records = read_records(out / 'ttis.jsonl')
    assert len(records) == 2 * 30 and {r['episode'] for r in records} == {0, 1}
    for name in PLOTS:
        assert (out / name).read_bytes()[:8] == PNG and (out / name).stat().st_size > 10_000
    assert main(['plot', str(out), '--episodes', '1']) == 0
    assert 'wrote' in capsys.readouterr().out
    for name in PLOTS:
        assert (out / 'plots' / name).read_bytes()[:8] == PNG


def test_plot_names_what_is_wrong(tmp_path, capsys):
    assert main(['plot', str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert 'ttis.jsonl not found' in err, err
    (tmp_path / 'ttis.jsonl').write_text('{"episode": 0}\n')
    assert main(['plot', str(tmp_path)]) == 2
    assert 'record lacks' in capsys.readouterr().err
    (tmp_path / 'ttis.jsonl').write_text('not json\n')
    with pytest.raises(ValueError, match='ttis.jsonl:1: not JSON'):
        read_records(tmp_path / 'ttis.jsonl')
    good = {'episode': 0, 'tti': 0, 'uav_m': [[0, 0, 0]], 'target_m': [[1, 0, 0]],
            'distance_m': [1.0], 'decoded': True, 'transmissions': 1, 'k_max': 1}
    (tmp_path / 'ttis.jsonl').write_text(json.dumps(good) + '\n')
    assert main(['plot', str(tmp_path), '--episodes', '5']) == 2
    assert 'none of the episodes [5]' in capsys.readouterr().err


def test_plot_imports_neither_torch_nor_the_other_sub_commands(tmp_path):
    """run_all.sh plots every run: `uav-goal-comm plot` imports its own module only (the
    whole command line imported torch, Ray's sweeps and every study: ~2 CPU s a run)."""
    import subprocess
    import sys
    out = tmp_path / 'plots'
    assert main(['evaluate', '--episodes', '1', '--plot', str(out), '--plot-episodes', '1',
                 '--set', 'timing.episode_ttis=10']) == 0
    probe = subprocess.run([sys.executable, '-c', f'''
import sys
from uav_goal_comm.cli import main, SUBCOMMANDS
assert main(['plot', {str(out)!r}, '--quiet']) == 0
others = [m for name, (m, _) in SUBCOMMANDS.items() if name != 'plot' and m in sys.modules]
print(sorted(others), 'torch' in sys.modules)
'''], capture_output=True, text=True, timeout=300)
    assert probe.returncode == 0, probe.stderr
    assert probe.stdout.split('\n')[0] == '[] False', probe.stdout
