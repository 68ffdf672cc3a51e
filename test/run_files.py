"""Helpers of the multi-process tests: the processes run_all.sh started (its `pids` file)."""

import os
from pathlib import Path


def alive(pid: int) -> bool:
    """Whether a process with this pid exists (a zombie counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def pids(out: Path) -> dict[str, int]:
    """role -> pid of the latest process run_all.sh started for it (respawns append)."""
    found = {}
    for line in (out / 'pids').read_text().splitlines():
        role, pid = line.split()
        found[role] = int(pid)
    return found
