"""One sweep API for every multi-agent study (reproduce, sensitivity, pareto, multi-seed).

A study is a list of :class:`Task` s -- a stable key naming the configuration, a module-level
function and its keyword arguments -- handed to :func:`run_tasks`, which returns the results
keyed and ordered as the tasks were given, whatever order they finish in. Each task must be
deterministic given its arguments (seeds are arguments), so a table built from the results
is the same for any number of workers.

This module is the only place that knows how tasks are executed. ``workers == 1`` without a
cluster address runs them one after another in this process.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from dataclasses import field
import os
import sys
import time
from typing import Any
from typing import Callable
from typing import Mapping
from typing import Sequence


@dataclass(frozen=True)
class Task:
    """One unit of a sweep: ``fn(**kwargs)``; ``key`` names its configuration."""

    key: str
    fn: Callable[..., Any]
    kwargs: Mapping[str, Any] = field(default_factory=dict)


class TaskError(RuntimeError):
    """A task failed on every attempt; the message names its key (its configuration)."""


def add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    """``--workers`` and ``--ray-address``, shared by every sweep command."""
    parser.add_argument('--workers', type=int, default=1, metavar='N',
                        help='tasks run at once (default 1: one after another in this '
                        'process)')
    parser.add_argument('--ray-address', default=None, metavar='ADDR',
                        help='join an existing Ray cluster at ADDR instead of running locally')


def _check_tasks(tasks: Sequence[Task]) -> None:
    keys = [t.key for t in tasks]
    duplicates = sorted({k for k in keys if keys.count(k) > 1})
    if duplicates:
        raise ValueError(f'sweep task keys must be unique; repeated: {duplicates}')


def call_task(fn: Callable[..., Any], kwargs: Mapping[str, Any]) -> Any:
    """Run one task with one torch intra-op thread (faster for our small nets, reproducible)."""
    if 'torch' in sys.modules:
        sys.modules['torch'].set_num_threads(1)
    return fn(**dict(kwargs))


def run_tasks(tasks: Sequence[Task], *, workers: int = 1, ray_address: str | None = None,
              retries: int = 1, progress: bool = True, desc: str = 'sweep') -> dict[str, Any]:
    """Run every task; return ``{key: result}`` in the order of ``tasks``.

    A task that raises is retried ``retries`` times; if it still fails, :class:`TaskError`
    names its key. ``progress`` prints one line per finished task to stderr.
    """
    _check_tasks(tasks)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f'workers must be a positive integer, got {workers!r}')
    if workers != 1 or ray_address is not None:
        raise ValueError('this build runs sweeps in-process only: use --workers 1 without '
                         '--ray-address')
    results: dict[str, Any] = {}
    start = time.perf_counter()
    for i, task in enumerate(tasks):
        for attempt in range(retries + 1):
            try:
                results[task.key] = call_task(task.fn, task.kwargs)
                break
            except Exception as exc:  # noqa: BLE001 - re-raised with the task's name
                if attempt == retries:
                    raise TaskError(f'{desc}: task {task.key!r} failed after '
                                    f'{attempt + 1} attempt(s): {exc!r}') from exc
                if progress:
                    print(f'{desc}: task {task.key!r} failed ({exc!r}); retrying',
                          file=sys.stderr)
        if progress:
            print(f'{desc}: {i + 1}/{len(tasks)} done ({task.key}, '
                  f'{time.perf_counter() - start:.0f} s)', file=sys.stderr)
    return results


def default_workers() -> int:
    """All cores of this machine."""
    return os.cpu_count() or 1
