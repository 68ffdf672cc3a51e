"""pytest plugin of .ci/run (``-p tier_times``): the wall time each cost tier took in one run.

Every test belongs to the costliest tier whose marker it carries (``TIERS``, setup.cfg
registers the markers; a test with none is ``unmarked``). At the end of the session the
terminal summary has one line per tier: tests, failures, the sum of the tests' wall times
(setup + call + teardown, so a module-scoped fixture counts where it is set up or torn down)
and the slowest test, then the slowest tests of the session, each with the CPU time it cost
(this process and the children it waited for: a graph's node processes, a CLI's), which is
what the suite's wall time follows on a machine whose cores are all busy.
``--tier-times=PATH`` also writes them as JSON, with every test's wall and CPU time. The
whole suite still runs in one session: the tiers are read off the run, not run apart. With
the suite's workers (pytest-xdist) the tiers' sums add up the workers' time, more than the
session's. A test's CPU is measured where it runs (a worker; an rclpy child pytest for the
tests it runs) and misses what its processes did after it stopped waiting for them.
"""

from __future__ import annotations

import collections
import json
from pathlib import Path
import resource
import time

import pytest

#: costliest first: a test marked ``graph`` and ``slow`` counts as ``slow``
TIERS = ('slow', 'hosts', 'cli', 'graph', 'rclpy', 'unit')
UNMARKED = 'unmarked'
#: the slowest tests listed in the summary (all of them go to the JSON, slowest first)
SLOWEST_SHOWN = 20


def _cpu_s() -> float:
    """CPU s (user + system) of this process and of every child it has waited for."""
    own, children = (resource.getrusage(who) for who in
                     (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


class TestCpu:
    """In the process that runs the tests (a worker, or the only one): each test's CPU s
    from its setup to its teardown, carried to the controller in the teardown report's
    ``user_properties`` (pytest-xdist sends those along)."""

    def __init__(self):
        self.started = {}

    @pytest.hookimpl(tryfirst=True)
    def pytest_runtest_setup(self, item):
        self.started[item.nodeid] = _cpu_s()

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_makereport(self, item, call):
        if call.when == 'teardown' and item.nodeid in self.started:
            item.user_properties.append(('cpu_s', _cpu_s() - self.started.pop(item.nodeid)))
        yield


def tier_of(item) -> str:
    for tier in TIERS:
        if item.get_closest_marker(tier) is not None:
            return tier
    return UNMARKED


class TierTimes:
    def __init__(self, path: str | None):
        self.path = path
        self.tier = {}                                  # nodeid -> tier
        self.wall_s = collections.defaultdict(float)    # nodeid -> s, all phases
        self.cpu_s = {}                                 # nodeid -> CPU s, all phases
        self.failed = set()
        self.started = time.monotonic()

    @pytest.hookimpl(trylast=True)
    def pytest_collection_modifyitems(self, items):
        self.tier = {item.nodeid: tier_of(item) for item in items}

    def pytest_runtest_logreport(self, report):
        if report.nodeid not in self.tier:  # run by a pytest-xdist worker: this process
            # (the controller) collected nothing; the report carries the test's markers
            self.tier[report.nodeid] = next(
                (t for t in TIERS if t in getattr(report, 'keywords', {})), UNMARKED)
        self.wall_s[report.nodeid] += report.duration
        for name, value in getattr(report, 'user_properties', ()):
            if name == 'cpu_s':
                self.cpu_s[report.nodeid] = value
        if report.failed:
            self.failed.add(report.nodeid)

    def table(self) -> dict:
        tiers = {}
        for tier in TIERS + (UNMARKED,):
            ids = [i for i, t in self.tier.items() if t == tier and i in self.wall_s]
            if not ids:
                continue
            slowest = max(ids, key=self.wall_s.__getitem__)
            tiers[tier] = {'tests': len(ids),
                           'failed': sum(i in self.failed for i in ids),
                           'wall_s': round(sum(self.wall_s[i] for i in ids), 1),
                           'cpu_s': round(sum(self.cpu_s.get(i, 0.0) for i in ids), 1),
                           'slowest': slowest,
                           'slowest_s': round(self.wall_s[slowest], 1)}
        return tiers

    def pytest_terminal_summary(self, terminalreporter):
        tiers = self.table()
        session_s = time.monotonic() - self.started
        write = terminalreporter.write_line
        terminalreporter.section('wall time per tier (setup + call + teardown of its tests)')
        for tier, row in tiers.items():
            write(f'{tier:9} {row["tests"]:4d} tests {row["failed"]:3d} failed '
                  f'{row["wall_s"]:8.1f} s  cpu {row["cpu_s"]:7.1f} s   '
                  f'slowest {row["slowest_s"]:.1f} s {row["slowest"]}')
        write(f'{"session":9} {sum(r["tests"] for r in tiers.values()):4d} tests '
              f'{len(self.failed):3d} failed {session_s:8.1f} s   (collection included)')
        slowest = sorted(self.wall_s, key=self.wall_s.__getitem__, reverse=True)
        write(f'the {SLOWEST_SHOWN} slowest tests (wall s, CPU s, tier):')
        for nodeid in slowest[:SLOWEST_SHOWN]:
            write(f'  {self.wall_s[nodeid]:7.1f} {self.cpu_s.get(nodeid, 0.0):7.1f} '
                  f'{self.tier.get(nodeid, UNMARKED):8} {nodeid}')
        if self.path:
            path = Path(self.path)
            path.parent.mkdir(parents=True, exist_ok=True)
            tests = {i: round(self.wall_s[i], 2) for i in slowest}
            cpu = {i: round(self.cpu_s[i], 2) for i in slowest if i in self.cpu_s}
            path.write_text(json.dumps({'session_s': round(session_s, 1), 'tiers': tiers,
                                        'tests_s': tests, 'tests_cpu_s': cpu},
                                       indent=1) + '\n',
                            encoding='utf-8')


def pytest_addoption(parser):
    parser.addoption('--tier-times', metavar='PATH', default=None,
                     help='also write the per-tier wall times as JSON to PATH')


def pytest_configure(config):
    if getattr(config.option, 'numprocesses', None) in (None, 0) or \
            hasattr(config, 'workerinput'):  # this process runs the tests
        config.pluginmanager.register(TestCpu(), 'tier_times_cpu_')
    if hasattr(config, 'workerinput'):  # a pytest-xdist worker: the controller tells
        return
    config.pluginmanager.register(TierTimes(config.getoption('--tier-times')), 'tier_times_')
