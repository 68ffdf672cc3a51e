"""The waiting rule of docs/development.md ("Waiting: the rule"), checked on test/ itself so
it cannot rot: a test waits for the event it needs, never for time.

- every ``time.sleep(...)`` called in test/*.py is inside a ``while`` loop (the poll interval
  of a wait for an event, with a deadline), unless ALLOWED_SLEEPS names it with a reason;
- every ``'--spin-time'`` (a `ros2` call's fixed discovery window) is inside a ``while`` loop
  or an argument of ``ros2_until`` (the call is repeated until it sees what it must), unless
  ALLOWED_SPIN_TIMES names it with a reason;
- a writer-side match count (``get_subscription_count``, ``count_subscribers``, `ros2 topic
  pub -w`) is only a gate before a publish: a file that has one also waits for delivery
  (``wait_for_all_acked``, or the readers' own log lines), unless ALLOWED_WRITER_COUNTS names
  it with a reason.

Sleeps inside a child process's script (a string) stand in for a hang or a slow task there
and are not calls of this process: not checked."""

import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

TEST_DIR = Path(__file__).resolve().parent

#: (file, function) -> why a sleep outside a poll loop is right there
ALLOWED_SLEEPS = {
    ('test_experiments_sweep_ray.py', '_slow_square'):
        'the sweep task itself takes time (what the Ray test schedules); nothing waits on it',
}
#: (file, function or '<module>') -> why a `--spin-time` outside a retry is right there
ALLOWED_SPIN_TIMES = {
    ('test_docs.py', '<module>'): 'a list of the flags a doc may name; no call',
}
#: file -> why its writer-side match counts are not taken as delivery
ALLOWED_WRITER_COUNTS = {
    'test_ros_cli.py': "a probe's count_subscribers waits until the `ros2 topic echo` readers "
                       'exist before the run starts; their delivery is what the test checks '
                       '(each echo printed a message)',
    'test_docs.py': 'a list of the flags a doc may name; no call',
}
WRITER_COUNTS = ('get_subscription_count(', 'count_subscribers(', "'-w'",
                 '--wait-matching-subscriptions')
DELIVERY = ('wait_for_all_acked', 'rejected a message on', 'refused')


def _calls(tree):
    """(node, enclosing function name, inside a while loop) for every node of ``tree``."""
    out = []

    def walk(node, function, looped):
        for child in ast.iter_child_nodes(node):
            name, inside = function, looped
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name, inside = child.name, False
            elif isinstance(child, ast.While):
                inside = True
            out.append((child, name, inside))
            walk(child, name, inside)
    walk(tree, '<module>', False)
    return out


def _is_sleep(node):
    if not isinstance(node, ast.Call):
        return False
    func = node.func
    return (isinstance(func, ast.Attribute) and func.attr == 'sleep' and
            isinstance(func.value, ast.Name) and func.value.id == 'time') or \
        (isinstance(func, ast.Name) and func.id == 'sleep')


def _retried(tree):
    """The ids of the '--spin-time' constants that are arguments of a ros2_until call."""
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, 'id', '') == 'ros2_until':
            ids |= {id(a) for a in ast.walk(node)}
    return ids


def _files():
    """test/*.py but this file (its examples are what it forbids)."""
    return sorted(p for p in TEST_DIR.glob('*.py') if p.name != Path(__file__).name)


def waits_against_the_rule(files):
    """What in ``files`` breaks the rule, as 'file:line: why' texts."""
    found = []
    for path in files:
        text = path.read_text()
        tree = ast.parse(text)
        retried = _retried(tree)
        for node, function, looped in _calls(tree):
            where = f'{path.name}:{getattr(node, "lineno", "?")}'
            if _is_sleep(node) and not looped and (path.name, function) not in ALLOWED_SLEEPS:
                found.append(f'{where}: time.sleep outside a poll loop in {function}()')
            if isinstance(node, ast.Constant) and node.value == '--spin-time' and \
                    not looped and id(node) not in retried and \
                    (path.name, function) not in ALLOWED_SPIN_TIMES:
                found.append(f'{where}: a fixed --spin-time window, not repeated until seen, '
                             f'in {function}()')
        if any(w in text for w in WRITER_COUNTS) and not any(d in text for d in DELIVERY) \
                and path.name not in ALLOWED_WRITER_COUNTS:
            found.append(f'{path.name}: a writer-side match count and no wait for delivery')
    return found


def test_no_test_waits_for_time():
    assert waits_against_the_rule(_files()) == []


def test_the_rule_finds_what_it_forbids(tmp_path):
    """The checker itself: each kind of fixed wait is found, its poll-loop form is not."""
    bad = tmp_path / 'test_bad.py'
    bad.write_text('import time\n'
                   'def test_a():\n'
                   '    time.sleep(5)\n'
                   "    run(['ros2', 'node', 'list', '--spin-time', '5'])\n"
                   '    pub.get_subscription_count()\n')
    good = tmp_path / 'test_good.py'
    good.write_text('import time\n'
                    'def test_b():\n'
                    '    while not done():\n'
                    '        time.sleep(0.1)\n'
                    "    ros2_until(env, seen, 'node', 'list', '--spin-time', '1')\n"
                    '    while pub.get_subscription_count() < 1:\n'
                    '        pass\n'
                    '    pub.wait_for_all_acked()\n')
    found = waits_against_the_rule([bad, good])
    assert [f.split(':')[0] for f in found] == ['test_bad.py'] * 3, found
    assert 'time.sleep outside a poll loop' in found[0]
    assert '--spin-time' in found[1]
    assert 'writer-side' in found[2]
