"""Helpers of the multi-process tests: the processes run_all.sh started (its `pids` file)."""

import json
import os
from pathlib import Path

from procs import cleanup
from procs import finish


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


def short_run_params(out: Path) -> Path:
    """A second params file for a 10-TTI, one-episode graph with metrics writing into
    ``out`` (it overrides the node sections of the first; a -p would not)."""
    path = out / 'run_params.yaml'
    path.write_text("/**:\n  ros__parameters:\n    scenario_overrides: "
                    "['timing.episode_ttis=10']\n/**/sim_clock:\n  ros__parameters:\n"
                    f"    episodes: 1\n/**/metrics:\n  ros__parameters:\n"
                    f"    output_dir: '{out}'\n")
    return path


def finish_short_run(procs: dict, out: Path) -> None:
    """Wait for the nodes of a short_run_params graph (``procs``: node -> Popen, stdout
    piped, started with procs.start); each must exit 0 and the summary hold all 10 TTIs,
    nothing rejected. Kills what is left either way (their process groups)."""
    try:
        for node, proc in procs.items():
            text, _ = finish(proc, 240, node)
            assert proc.returncode == 0, f'{node}: {text}'
    finally:
        cleanup(*procs.values())
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['ttis'] == 10 and summary['rejected_messages'] == 0
