"""Fixtures of every test: its own DDS domain, discovery kept local (loopback UDP, no shared
memory), nothing of rclpy left behind (nodes, contexts, DDS threads), Fast DDS's abandoned
shared memory cleaned, the rclpy tier in child processes, tiers enforced, and a crash while
the interpreter exits printed with its stacks."""

import contextlib
import faulthandler
import itertools
import os
from pathlib import Path
import subprocess
import sys
import weakref

import procs
import pytest
from ros_domains import leased_domain

# Several pytest runs may share this machine: keep discovery on this host, and give every test
# its own domain id, leased so that concurrent runs never share one (ros_domains.py).
# Discovery on this host as rmw_fastrtps's LOCALHOST range does it, but on loopback UDP only
# (why: the profile's comment), for this process and everything the tests start; SYSTEM_DEFAULT
# makes rmw take the profile as it is. The two-host test sets its own range, without it.
FASTDDS_PROFILE = Path(__file__).with_name('fastdds_udp_localhost.xml')
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SYSTEM_DEFAULT'
os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(FASTDDS_PROFILE)
os.environ.pop('ROS_LOCALHOST_ONLY', None)

_counter = itertools.count()


@pytest.fixture
def ros_domain_id():
    """A DDS domain id for this test alone (see ros_domains.leased_domain)."""
    with leased_domain(os.getpid() * 37 + next(_counter)) as domain_id:
        yield domain_id


@pytest.fixture
def another_ros_domain_id(ros_domain_id):
    """A second one, for a test that runs two graphs apart."""
    with leased_domain(ros_domain_id + 99) as domain_id:
        yield domain_id


@pytest.fixture(scope='module')
def lease_domain():
    """For module-scoped graphs: call it for a domain id, held until the module ends."""
    with contextlib.ExitStack() as stack:
        yield lambda: stack.enter_context(leased_domain())


# --- nothing of rclpy outlives the test that made it ---------------------------------------
# Every Node and Context the test process makes is remembered (weakly). A test that ends with
# a node not destroyed, a context not shut down, or a Fast DDS thread still running (a
# participant lives until the last node of its context is destroyed) fails in its teardown,
# naming what it left; the fixture then tears it down, so the next test starts clean. Why: a
# node left to the garbage collector is destroyed later, in whatever test runs then, or
# while the interpreter exits (rclpy issues #456, #1484; docs/development.md, "Teardown").
_NODES = weakref.WeakSet()
_CONTEXTS = weakref.WeakSet()


def _track_rclpy() -> None:
    try:
        from rclpy.context import Context
        from rclpy.node import Node
    except ImportError:  # no rclpy: nothing to track
        return
    node_init, context_init = Node.__init__, Context.init

    def tracked_node_init(self, *args, **kwargs):
        node_init(self, *args, **kwargs)
        _NODES.add(self)

    def tracked_context_init(self, *args, **kwargs):
        context_init(self, *args, **kwargs)
        _CONTEXTS.add(self)

    Node.__init__, Context.init = tracked_node_init, tracked_context_init


_track_rclpy()


def _live_nodes() -> list:
    live = []
    for node in list(_NODES):
        try:
            with node.handle:
                live.append(node)
        except Exception:  # InvalidHandle: destroyed (or being destroyed)
            pass
    return live


#: Fast DDS threads of the process, not of a participant (see _dds_threads)
PROCESS_DDS_THREADS = ('dds.shm.wdog', 'dds.log')


def _dds_threads() -> list[str]:
    """The names of this process's Fast DDS threads (they are named dds.*), but for the two
    that are the process's, not a participant's, and stay for good once started: the
    shared-memory watchdog (once a participant used shm) and the log thread (dds.log, Fast
    DDS's Log singleton, from its first log entry on, e.g. an shm port it could not lock;
    seen after test_reliability_isolation.py's parameter client)."""
    names = []
    for task in Path('/proc/self/task').iterdir():
        try:
            name = (task / 'comm').read_text().strip()
        except OSError:  # the thread ended meanwhile
            continue
        if name.startswith('dds.') and name not in PROCESS_DDS_THREADS:
            names.append(name)
    return sorted(names)


def _live_contexts() -> list:
    live = []
    for context in list(_CONTEXTS):
        try:
            if context.ok():
                live.append(context)
        except Exception:  # InvalidHandle: destroyed (executors.tear_down does)
            pass
    return live


@pytest.fixture(autouse=True)
def nothing_of_rclpy_left_behind():
    before_nodes = {id(n) for n in _live_nodes()}
    before_contexts = {id(c) for c in _live_contexts()}
    before_threads = _dds_threads()
    yield
    nodes = [n for n in _live_nodes() if id(n) not in before_nodes]
    contexts = [c for c in _live_contexts() if id(c) not in before_contexts]
    left = []
    if nodes:
        left.append(f'{len(nodes)} node(s) not destroyed: '
                    f'{sorted(n.get_fully_qualified_name() for n in nodes)}')
    if contexts:
        left.append(f'{len(contexts)} context(s) not shut down')
    for node in nodes:
        node.destroy_node()
    for context in contexts:
        context.try_shutdown()
    threads = _dds_threads()
    if threads != before_threads:
        left.append(f'DDS threads still running: {threads} (before the test: '
                    f'{before_threads})')
    if left:
        pytest.fail('the test left rclpy behind (tear down in order: executor.shutdown(), '
                    'every node, context.try_shutdown(); see executors.tear_down): '
                    + '; '.join(left), pytrace=False)


# --- Fast DDS shared memory ------------------------------------------------------------------
# A SIGKILLed process (the tests kill nodes, graphs, CLIs) leaves its shared-memory segments
# and port files in /dev/shm (73 after one CI run). `fastdds shm clean` removes the ones it
# can tell are abandoned and leaves the ones in use (another run beside this one) alone; it
# does not see port files without their lock file (docs/development.md, "Open").
FASTDDS_CLI = Path(sys.executable).parent.parent / 'tools' / 'fastdds' / 'fastdds.py'


def _clean_shm() -> None:
    # the session's own process only: not an rclpy child, not a pytest-xdist worker (the
    # controller cleans before its workers start and after they end)
    if (FASTDDS_CLI.exists() and not os.environ.get('UGC_RCLPY_CHILD_REPORTS')
            and not os.environ.get('PYTEST_XDIST_WORKER')):
        subprocess.run([sys.executable, str(FASTDDS_CLI), 'shm', 'clean'],
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=60,
                       check=False)


def pytest_sessionstart(session):
    _clean_shm()


def pytest_sessionfinish(session, exitstatus):
    _clean_shm()


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """faulthandler again after pytest's own is off: a crash while the interpreter exits
    (after the last test) prints every thread's stack (seen once: a segfault after
    '378 passed', with nothing to go on)."""
    faulthandler.enable(file=sys.__stderr__, all_threads=True)


# --- tiers by cost -----------------------------------------------------------------------------
#: the cost tiers registered in setup.cfg; every test carries at least one
TIERS = ('unit', 'rclpy', 'graph', 'cli', 'hosts', 'slow')


def pytest_collection_modifyitems(config, items):
    """A test without a tier marker would silently fall out of `pytest -m unit` and every
    other tier's run: refuse to run the session instead, naming it. A test with two tier
    markers (a module's `unit` and its own `slow`) is of the costlier tier only, for `-m`
    too: `-m unit` leaves it out, `-m slow` takes it (``_deselect_by_tier``)."""
    unmarked = [item.nodeid for item in items
                if not any(item.get_closest_marker(t) for t in TIERS)]
    if unmarked:
        raise pytest.UsageError(
            f'{len(unmarked)} test(s) without a tier marker ({", ".join(TIERS)}; '
            f'setup.cfg, docs/development.md "Tiers"): mark the module '
            f'(pytestmark = pytest.mark.unit) or the test: {unmarked[:10]}')
    _deselect_by_tier(config, items)
    _costliest_files_first(items)



def _costliest_files_first(items) -> None:
    """Order the test files by their costliest test's tier, costliest first, keeping each
    file's tests together and in their order (module fixtures are set up once). With the
    suite's workers (setup.cfg: pytest-xdist, a file per worker at a time, in this order)
    the long files start first and the short ones fill in at the end, instead of one long
    file running alone after the rest. Deterministic, so every worker collects the same."""
    rank: dict = {}
    for item in items:
        r = _COSTLIEST_FIRST.index(_tier(item))
        rank[item.path] = min(r, rank.get(item.path, r))
    first_seen = {path: i for i, path in enumerate(dict.fromkeys(i.path for i in items))}
    items.sort(key=lambda item: (rank[item.path], first_seen[item.path]))


def _deselect_by_tier(config, items) -> None:
    """Deselect what `-m EXPR` selected only through a tier marker that a costlier one of
    the same test overrides (pytest's own `-m` has already dropped the rest)."""
    if not config.option.markexpr:
        return
    from _pytest.mark import MarkMatcher
    from _pytest.mark.expression import Expression
    expression = Expression.compile(config.option.markexpr)
    keep, drop = [], []
    for item in items:
        tier = _tier(item)
        markers = [m for m in item.iter_markers() if m.name not in TIERS or m.name == tier]
        (keep if expression.evaluate(MarkMatcher.from_markers(markers)) else drop).append(item)
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = keep


# --- in-process rclpy tests in a child pytest per module -----------------------------------------
# The tests of the `rclpy` tier run DDS participants inside the test process: a hang there
# with the GIL held, or a crash (rclpy issues #1484, #1644), would take the whole session with
# it. So the parent hands a module's rclpy tests to one child pytest process and reports what
# that child reported, test by test (pytest's own report serialization, as pytest-xdist
# does); a child that crashes or hangs fails the tests it did not report, with its exit code
# and its last output. UGC_RCLPY_IN_PYTEST=1 runs them here instead (a debugger, -s).
CHILD_ENV = 'UGC_RCLPY_CHILD_REPORTS'
#: wall s a child gets per test (pytest-timeout stops a test inside it first) and to start
CHILD_TEST_S, CHILD_START_S = 900, 300
_child_reports: dict[str, list] = {}
_child_done: set[str] = set()


#: the tiers costliest first ('' for a test without one)
_COSTLIEST_FIRST = ('slow', 'hosts', 'cli', 'graph', 'rclpy', 'unit', '')


def _tier(item) -> str:
    return next((t for t in _COSTLIEST_FIRST if t and item.get_closest_marker(t)), '')


def _in_child(item) -> bool:
    return (_tier(item) == 'rclpy' and not os.environ.get(CHILD_ENV)
            and os.environ.get('UGC_RCLPY_IN_PYTEST') != '1')


def _run_child(item) -> None:
    """Run every rclpy test of ``item``'s module that this session selected in one child."""
    import json
    import tempfile
    ids = [i.nodeid for i in item.session.items
           if i.path == item.path and _in_child(i) and i.nodeid not in _child_done]
    with tempfile.NamedTemporaryFile('r', suffix='.jsonl', prefix='rclpy_child_') as f:
        # `-n 0`: the child runs its tests itself, not in workers of its own (setup.cfg)
        cmd = [sys.executable, '-X', 'faulthandler', '-m', 'pytest', '-q', '-n', '0', '-p',
               'no:cacheprovider', '-rN', '--rootdir', str(item.config.rootpath), *ids]
        env = dict(os.environ, **{CHILD_ENV: f.name})
        proc = procs.start(cmd, cwd=item.config.rootpath, env=env, text=True,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            output, _ = proc.communicate(timeout=CHILD_START_S + CHILD_TEST_S * len(ids))
            code = proc.returncode
        except subprocess.TimeoutExpired:
            output, _ = procs.kill(proc)
            code = 'none: killed after its time ran out'
        output = output or ''
        for line in f.read().splitlines():
            data = json.loads(line)
            _child_reports.setdefault(data['nodeid'], []).append(data)
    for nodeid in ids:
        _child_reports.setdefault(nodeid, []).append(
            {'child_end': True, 'code': code, 'output': output[-4000:]})


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_protocol(item, nextitem):
    if not _in_child(item):
        return None
    if item.nodeid not in _child_reports:
        _run_child(item)
    reports = _child_reports.pop(item.nodeid)
    end = reports.pop()
    if not reports:  # the child ended before this test began: a fresh child from here on
        _run_child(item)
        reports = _child_reports.pop(item.nodeid)
        end = reports.pop()
    _child_done.add(item.nodeid)
    hook = item.ihook
    hook.pytest_runtest_logstart(nodeid=item.nodeid, location=item.location)
    for data in reports:
        report = item.config.hook.pytest_report_from_serializable(config=item.config,
                                                                   data=data)
        if isinstance(report.longrepr, list):  # a skip's (path, line, reason), as JSON made it
            report.longrepr = tuple(report.longrepr)
        hook.pytest_runtest_logreport(report=report)
    if not any(d.get('when') == 'teardown' for d in reports):  # the child ended first
        from _pytest.reports import TestReport
        hook.pytest_runtest_logreport(report=TestReport(
            item.nodeid, item.location, {}, 'failed',
            f'the child pytest of {item.path.name} ended (exit {end["code"]}) before this '
            f'test reported its end; its last output:\n{end["output"]}', 'call', []))
    hook.pytest_runtest_logfinish(nodeid=item.nodeid, location=item.location)
    # the item before, run here, was torn down only as far as this item's chain (pytest's
    # runtestprotocol tears down towards the next item); this item set nothing up here, so
    # go on towards the one after it, as its own teardown would have (else a parent-run test
    # after it fails its setup: "previous item was not torn down properly", seen in CI
    # rehearsal after test_reliability_fuzz.py's last, child-run test)
    item.session._setupstate.teardown_exact(nextitem)
    return True


def pytest_runtest_logreport(report):
    """In a child: every report goes to the parent's file, one JSON line each."""
    path = os.environ.get(CHILD_ENV)
    if path and report.when in ('setup', 'call', 'teardown'):
        import json
        config = _child_config[0]
        data = config.hook.pytest_report_to_serializable(config=config, report=report)
        with open(path, 'a', encoding='utf-8') as f:
            f.write(json.dumps(data) + '\n')


_child_config = []


def pytest_configure(config):
    _child_config.append(config)
