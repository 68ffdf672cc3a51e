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
  it with a reason;
- a run is not made long to be still going when the test acts on it (it is held:
  held_runs.py): no episode count of LONG_RUN_EPISODES or more (after an ``'--episodes'``
  argument, in an ``episodes:=`` or ``episodes:`` text, or as the ``episodes`` argument of a
  function of the same file), unless ALLOWED_LONG_RUNS names it with a reason.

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
#: an episode count from which a run counts as made long (the longest run a test needs to its
#: end is 50 episodes)
LONG_RUN_EPISODES = 1000
#: (file, function) -> why a run there is long, not held
ALLOWED_LONG_RUNS = {
    ('test_reliability_isolation.py', 'test_two_simultaneous_runs_do_not_see_each_other'):
        "run a's lock-step traffic must flow while run b runs to its end inside it (both are "
        'held while the other starts); a is stopped with Ctrl-C',
    ('test_ros_cli.py', 'graph'): 'held; the rate check releases it, and `ros2 topic hz` '
                                  'needs the traffic flowing until the module ends',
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


def _value(node):
    """The integer ``node`` spells (``100000``, ``'100000'``, ``10 ** 6``, ``str(10 ** 6)``),
    else None."""
    if isinstance(node, ast.Constant):
        if isinstance(node.value, int) and not isinstance(node.value, bool):
            return node.value
        if isinstance(node.value, str) and node.value.isdigit():
            return int(node.value)
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
        base, power = _value(node.left), _value(node.right)
        return None if base is None or power is None or power > 64 else base ** power
    if isinstance(node, ast.Call) and getattr(node.func, 'id', '') == 'str' and \
            len(node.args) == 1:
        return _value(node.args[0])
    return None


def _episode_counts(tree):
    """(node, function) for every episode count ``tree`` spells: after an '--episodes'
    argument, in an f-string that says ``episodes:`` or ``episodes:=``, or as the
    ``episodes`` argument of a function defined in the same file."""
    params = {}  # function name -> the position of its 'episodes' parameter
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            names = [a.arg for a in node.args.args]
            if 'episodes' in names:
                params[node.name] = names.index('episodes')
    found = []
    for node, function, _ in _calls(tree):
        items = node.elts if isinstance(node, (ast.List, ast.Tuple)) else \
            node.args if isinstance(node, ast.Call) else []
        for first, second in zip(items, items[1:]):
            if isinstance(first, ast.Constant) and first.value == '--episodes':
                found.append((second, function))
        if isinstance(node, ast.JoinedStr):
            text = ''
            for part in node.values:
                if isinstance(part, ast.Constant):
                    text += str(part.value)
                elif text.rstrip().endswith(('episodes:', 'episodes:=')):
                    found.append((part.value, function))
        if isinstance(node, ast.Call):
            name = getattr(node.func, 'id', '')
            if name in params and len(node.args) > params[name]:
                found.append((node.args[params[name]], function))
            found += [(k.value, function) for k in node.keywords if k.arg == 'episodes']
    return found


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
        for node, function in _episode_counts(tree):
            count = _value(node)
            if count is not None and count >= LONG_RUN_EPISODES and \
                    (path.name, function) not in ALLOWED_LONG_RUNS:
                found.append(f'{path.name}:{node.lineno}: a run of {count} episodes made long '
                             f'to be still going, not held, in {function}()')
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
                   '    pub.get_subscription_count()\n'
                   "    run(['run_all.sh', '--episodes', str(10 ** 6)])\n")
    good = tmp_path / 'test_good.py'
    good.write_text('import time\n'
                    'def test_b():\n'
                    '    while not done():\n'
                    '        time.sleep(0.1)\n'
                    "    ros2_until(env, seen, 'node', 'list', '--spin-time', '1')\n"
                    '    while pub.get_subscription_count() < 1:\n'
                    '        pass\n'
                    '    pub.wait_for_all_acked()\n'
                    "    run(['run_all.sh', '--episodes', '3', '--params', held])\n")
    found = waits_against_the_rule([bad, good])
    assert [f.split(':')[0] for f in found] == ['test_bad.py'] * 4, found
    assert 'time.sleep outside a poll loop' in found[0]
    assert '--spin-time' in found[1]
    assert 'a run of 1000000 episodes made long' in found[2]
    assert 'writer-side' in found[3]


def test_the_rule_finds_every_spelling_of_a_long_run(tmp_path):
    bad = tmp_path / 'test_long.py'
    bad.write_text('def _start(out, episodes):\n'
                   '    pass\n'
                   'def test_a(out):\n'
                   "    _start(out, 10 ** 6)\n"
                   "    _launch(out, f'episodes:={10 ** 6}')\n"
                   "    yaml = f'sim_clock:\\n  episodes: {100000}\\n'\n"
                   "    run(episodes=5000)\n"
                   "    ok = ['--episodes', '50', f'episodes:={3}']\n")
    found = waits_against_the_rule([bad])
    assert [int(f.split(':')[1]) for f in found] == [4, 5, 6, 7], found
