"""The console script as users type it: real subprocesses, progress bar on, no --no-progress."""

import json
import os
from pathlib import Path
import subprocess
import sys

import pytest

from uav_goal_comm.cli import SUBCOMMANDS

# a Python per sub-command, and a quick reproduce (training): 647 s and 294 s of a 1474 s
# unit run at load ~40 (docs/development.md, "Measured"); slow, still in the whole suite
pytestmark = pytest.mark.slow

CLI = Path(sys.executable).parent / 'uav-goal-comm'
TINY = ['--dqn', 'total_updates=40', '--dqn', 'learning_starts=64', '--dqn', 'num_envs=16',
        '--dqn', 'hidden_sizes=[16, 16]', '--dqn', 'batch_size=16']


def _env():
    # tqdm draws the bar on any stream; a wide terminal keeps the postfix on the line
    return dict(os.environ, COLUMNS='200')


#: every sub-command's `--help` in a child of its own (os.fork) of one Python that imported
#: torch and numpy first: each child imports only its own sub-command's modules, as the
#: console script does, without paying torch's ~2.5 CPU s once per sub-command (a Python
#: per sub-command cost 20 CPU s). Prints {name: [exit code, stdout, stderr]} as JSON.
HELP_EACH = r'''
import contextlib, io, json, os, sys, traceback
import numpy, torch  # third-party, shared by the children
from uav_goal_comm.cli import SUBCOMMANDS, main
results = {}
for name in SUBCOMMANDS:
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(read_end)
        out, err, code = io.StringIO(), io.StringIO(), 0
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                main([name, '--help'])
        except SystemExit as exc:
            code = exc.code or 0
        except BaseException:
            err.write(traceback.format_exc())
            code = 1
        with os.fdopen(write_end, 'w') as f:
            json.dump([code, out.getvalue(), err.getvalue()], f)
        os._exit(0)
    os.close(write_end)
    with os.fdopen(read_end) as f:
        results[name] = json.load(f)
    os.waitpid(pid, 0)
json.dump(results, sys.stdout)
'''


def test_top_level_and_every_subcommand_help_print_without_a_traceback():
    top = subprocess.run([str(CLI), '--help'], capture_output=True, text=True, env=_env(),
                         timeout=900)  # generous: a loaded machine
    each = subprocess.run([sys.executable, '-c', HELP_EACH], capture_output=True, text=True,
                          env=_env(), timeout=900)
    assert each.returncode == 0, each.stderr
    runs = {(): (top.returncode, top.stdout, top.stderr)}
    runs.update({(name,): tuple(r) for name, r in json.loads(each.stdout).items()})
    assert set(runs) == {()} | {(name,) for name in SUBCOMMANDS}
    for cmd, (code, out, err) in runs.items():
        assert code == 0, (cmd, err)
        assert 'Traceback' not in err, (cmd, err)
        assert out.startswith('usage: uav-goal-comm'), (cmd, out)
        if not cmd:
            # every sub-command is listed with its help line, '95% CIs' printed as typed
            assert all(name in out for name in SUBCOMMANDS)
            assert 'tracking success per d_th with 95% CIs' in out
            assert '%%' not in out
        else:
            assert SUBCOMMANDS[cmd[0]][1] in ' '.join(out.split()), cmd


def test_reproduce_quick_runs_with_its_progress_bar(tmp_path):
    # the quick profile sets eval_interval = 0: the log rows carry no eval/success. The bar
    # is drawn by in-process training, `--workers 1` (on Ray, the default, each finished
    # task prints a line instead)
    proc = subprocess.run([str(CLI), 'reproduce', '--profile', 'quick', '--episodes', '2',
                           '--d-th', '2', '--no-plot', '--workers', '1',
                           '--out-dir', str(tmp_path)] + TINY,
                          capture_output=True, text=True, timeout=900, env=_env())
    assert proc.returncode == 0, proc.stderr
    assert 'Traceback' not in proc.stderr
    # the bar ran for both agents and shows its postfix (epsilon; no success without evals)
    assert proc.stderr.count('DeepP d_th=2') >= 2 and 'eps=' in proc.stderr
    assert 'success=' not in proc.stderr
    table = json.loads((tmp_path / 'table.json').read_text())
    assert table['dqn_config']['eval_interval'] == 0 and table['episodes'] == 2


@pytest.mark.parametrize('old, new', [
    ('uav_goal_comm.experiments.bench_ros', 'uav_goal_comm.experiments.benchmarks.bench_ros'),
    ('uav_goal_comm.nodes.launcher', 'uav_goal_comm.runtime.launcher'),
])
def test_an_old_python_m_path_still_runs_and_names_its_new_place(old, new):
    """issue 16: a module that moved keeps its documented `python -m` path; importing the
    old path fails naming the new one (an empty stand-in would hide the move)."""
    run = subprocess.run([sys.executable, '-m', old, '--help'], capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0 and 'usage:' in run.stdout
    assert f'{old} moved to {new}' in run.stderr
    with pytest.raises(ImportError, match=f'moved to {new}'):
        __import__(old)


@pytest.mark.unit
@pytest.mark.parametrize('flag', [['--k-values', '1', '2'], ['--kp', '1.5'],
                                  ['--validation-episodes', '500']])
def test_adaptive_k_options_the_front_replaced_are_refused_naming_it(flag):
    """issue 16: an option that no longer means anything is refused with what replaced it,
    never silently ignored (adaptive-k's rule search became the classical front)."""
    run = subprocess.run([str(CLI), 'adaptive-k', *flag], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 2
    assert f'{flag[0]} is gone' in run.stderr and 'classical front' in run.stderr
