"""run_all.sh's traps write to the script's own stdout and stderr, wherever the signal lands.

Bash runs a trap inside the command the signal interrupted, with that command's redirections:
rehearsal 67 lost a second Ctrl-C's note because it came while `running` read /proc with
`2>/dev/null`. These tests take the trap lines and the noting function from run_all.sh itself
and raise the signal, deterministically, inside such a redirection (`kill -INT $$` in a
`{ ...; } 2>/dev/null` group)."""
from __future__ import annotations

from pathlib import Path
import re
import signal
import subprocess

import pytest

pytestmark = pytest.mark.unit

RUN_ALL = Path(__file__).resolve().parents[1] / 'launch_scripts' / 'run_all.sh'


def _script() -> str:
    return RUN_ALL.read_text()


def _function(name: str) -> str:
    match = re.search(rf'^{name}\(\) {{\n.*?^}}\n', _script(), re.M | re.S)
    assert match, f'run_all.sh has no function {name}()'
    return match.group(0)


def _trap_line(signal_name: str) -> str:
    """The top-level `trap '...' SIG` line of run_all.sh for SIG."""
    lines = [line for line in _script().splitlines()
             if re.fullmatch(rf"trap '[^']+' {signal_name}", line)]
    assert len(lines) == 1, f'run_all.sh should set one top-level {signal_name} trap: {lines}'
    return lines[0]


def _bash(body: str) -> subprocess.CompletedProcess:
    """Run ``body`` after run_all.sh's saved-fd line, with SIGINT at its default (a trap
    cannot be set on a signal bash inherited as ignored)."""
    saved = re.search(r'^exec \{out_fd\}>&1 \{err_fd\}>&2$', _script(), re.M)
    assert saved, 'run_all.sh does not keep its own stdout and stderr as out_fd and err_fd'
    return subprocess.run(['bash', '-c', saved.group(0) + '\n' + body],
                          capture_output=True, text=True, timeout=30,
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def test_a_trap_writes_where_the_interrupted_command_writes():
    """Why the saved fds: a trap's plain `>&2` follows the interrupted command's `2>/dev/null`."""
    done = _bash("trap 'echo plain >&2; echo saved >&\"$err_fd\"' INT\n"
                 '{ kill -INT $$; :; } 2>/dev/null\n')
    assert done.returncode == 0, done.stderr
    assert done.stderr.split() == ['saved']


@pytest.mark.parametrize('signal_name', ['INT', 'TERM'])
def test_the_note_of_a_further_signal_reaches_stderr_from_inside_a_redirection(signal_name):
    done = _bash(_function('note_further_signals') + 'note_further_signals\n'
                 f'{{ kill -{signal_name} $$; :; }} 2>/dev/null >/dev/null\n'
                 'echo after >&2\n')
    assert done.returncode == 0, done.stderr
    assert done.stderr.splitlines() == [
        'run_all: already stopping (the partial summary is being written)', 'after']


@pytest.mark.parametrize('signal_name', ['INT', 'TERM'])
def test_the_stop_writes_to_the_scripts_own_fds_from_inside_a_redirection(signal_name):
    """The stop's trap (on_signal: its lines, cleanup's, the partial summary) and the EXIT
    trap, each taken inside `2>/dev/null >/dev/null`: here with stand-ins that write to fds
    1 and 2 as the real ones do."""
    done = _bash('on_signal() { cleanup; echo "stop out $1"; echo "stop err $1" >&2; exit 7; }\n'
                 'cleanup() { trap - EXIT; echo "cleanup out"; echo "cleanup err" >&2; }\n'
                 + _trap_line('EXIT') + '\n' + _trap_line(signal_name) + '\n'
                 f'{{ kill -{signal_name} $$; :; }} 2>/dev/null >/dev/null\n')
    assert done.returncode == 7, done.stderr
    assert done.stdout.splitlines() == ['cleanup out', f'stop out {signal_name}']
    assert done.stderr.splitlines() == ['cleanup err', f'stop err {signal_name}']
    done = _bash('cleanup() { trap - EXIT; echo "cleanup out"; echo "cleanup err" >&2; }\n'
                 + _trap_line('EXIT') + '\n{ exit 3; } 2>/dev/null >/dev/null\n')
    assert done.returncode == 3, done.stderr
    assert (done.stdout, done.stderr) == ('cleanup out\n', 'cleanup err\n')


def test_the_children_do_not_inherit_the_saved_fds():
    """Each process started in the background closes nap_fd, out_fd and err_fd."""
    background = [line for line in _script().splitlines()
                  if re.search(r'[^&]&$', line.rstrip()) and not line.lstrip().startswith('#')]
    assert background, 'found no background start in run_all.sh'
    for line in background:
        assert '{nap_fd}<&- {out_fd}>&- {err_fd}>&- &' in line, line
