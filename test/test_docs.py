"""The docs cannot go stale: the generated reference pages are current, and every option,
ROS parameter and scenario key the user docs name exists in the code."""

import argparse
from pathlib import Path
import re
import shlex
import subprocess
import sys

import pytest

from uav_goal_comm.experiments.commands import reference

pytestmark = pytest.mark.rclpy  # the parameter page builds the nodes (no spin, no graph)

ROOT = Path(__file__).resolve().parents[1]
#: the user docs: everything but the generated pages
DOCS = sorted([ROOT / 'README.md', ROOT / 'CHANGELOG.md', ROOT / 'uav_goal_comm/data/README.md',
               *(p for p in (ROOT / 'docs').rglob('*.md') if 'reference' not in p.parts)])
#: options of tools that are not ours (ros2, colcon, pip, Ray, pytest, ...), as the docs use
EXTERNAL_FLAGS = {
    '--ros-args', '--params-file', '--remap', '--log-level', '--no-daemon', '--spin-time',
    '--once', '--include-hidden-topics', '--verbose', '--clock', '--rate', '--times',
    '--qos-reliability', '--qos-durability', '--qos-depth', '--field',
    '--wait-matching-subscriptions',
    '--keep-alive', '--max-wait-time-secs', '--packages-select', '--symlink-install',
    '--base-paths', '--merge-install', '--cmake-args', '--event-handlers', '--install-base',
    '--head', '--port', '--address', '--node-ip-address', '--include-dashboard', '--num-cpus',
    '--logdir', '--native', '--pid', '--quiet', '--disable-pip-version-check', '--upgrade',
    '--no-deps', '--no-build-isolation', '--editable', '--requirement', '--help', '--version',
    '--durations', '--collect-only', '--deselect', '--timeout', '--kill-after', '--foreground',
    '--no-cov', '--exitfirst', '--maxfail', '--full', '--all', '--sort', '--signal',
    '--no-print-directory', '--show-topics', '--output', '--format', '--count',
    '--dump', '--ignore-scripts', '--dist', '--pdb', '--no-loadscope-reorder',
}
#: name:= keys run_all.sh takes besides the nodes' parameters, and rcl's special remaps
RUN_ALL_ASSIGNMENTS = {'policy', 'checkpoint', 'episodes', 'seed', 'kp', 'persistence',
                       'k_max', 'k_by_speed'}
SPECIAL_REMAPS = {'__ns', '__node', '__name', '__log_level'}
#: the launch arguments of launch/uav_goal_comm.launch.py (its ARGUMENTS), for `ros2 launch`
LAUNCH_FILE = ROOT / 'launch' / 'uav_goal_comm.launch.py'
LAUNCH_ASSIGNMENTS = set(re.findall(r"^    '(\w+)': \('", LAUNCH_FILE.read_text(), re.M))
CONFIG_ROOTS = ('seed', 'timing', 'geometry', 'channel', 'environments', 'actions', 'target',
                'task', 'p_controller', 'fleet')


def _code_texts(text: str) -> list[str]:
    """Every code block line and every inline code span of a markdown text."""
    out, in_block = [], False
    for line in text.splitlines():
        if line.lstrip().startswith('```'):
            in_block = not in_block
            continue
        if in_block:
            out.append(line.split(' #')[0])
        else:
            out += re.findall(r'`([^`]+)`', line)
    return out


def _tokens(text: str) -> list[str]:
    try:
        return shlex.split(text, comments=True)
    except ValueError:  # an inline span with one quote
        return text.split()


def _options(parser: argparse.ArgumentParser) -> set[str]:
    return {s for a in parser._actions for s in a.option_strings if s.startswith('--')}


@pytest.fixture(scope='module')
def known():
    from uav_goal_comm.cli import build_parser
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    commands = {name: _options(p) for name, p in sub.choices.items()}
    helps = reference.cli_helps(build_parser())
    scripts = {s: set(re.findall(r'(?<![\w-])--[a-z][a-z0-9-]*', helps[f'launch_scripts/{s}']))
               for s in ('run_all.sh', 'setup.sh')}
    # the `python -m uav_goal_comm....` modules the docs name, by their own --help
    named = {m for path in DOCS for m in re.findall(r'python -m (uav_goal_comm[\w.]+)',
                                                    path.read_text(encoding='utf-8'))}
    modules = {m: _module_options(m) for m in sorted(named)}
    ours = set().union(*commands.values(), *scripts.values(), *modules.values())
    parameters = [*reference.node_parameters().values(),
                  *reference.node_parameters(fleet_graph=True).values()]
    return {'commands': commands, 'scripts': scripts, 'ours': ours, 'modules': modules,
            'parameters': {name for rows in parameters for name, *_ in rows},
            'config': set(reference.config_keys())}


def test_the_generated_reference_pages_are_current():
    from uav_goal_comm.cli import build_parser
    pages = reference.generate(build_parser())
    stale = reference.stale_pages(ROOT / 'docs' / 'reference', pages)
    assert not stale, (f'{stale} not current: run `uav-goal-comm reference --write '
                       'docs/reference` and commit the result')


def _segments(code: str) -> list[list[str]]:
    """The commands of a shell line (split at &&, ||, |, ;), each as its tokens."""
    return [_tokens(part) for part in re.split(r'&&|\|\||[|;]', code)]


def _module_options(module: str) -> set[str]:
    """The options a `python -m module` prints in its --help."""
    out = subprocess.run([sys.executable, '-m', module, '--help'], capture_output=True,
                         text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, f'python -m {module} --help: {out.stderr[-500:]}'
    return set(re.findall(r'(?<![\w-])--[a-z][a-z0-9-]*', out.stdout))


def test_every_option_the_docs_name_exists(known):
    wrong = []
    modules = dict(known['modules'])
    for path in DOCS:
        for code in _code_texts(path.read_text(encoding='utf-8')):
            for tokens in _segments(code):
                flags = [t.split('=')[0] for t in tokens
                         if re.fullmatch(r'--[a-z][a-z0-9-]*(=.*)?', t)]
                if not flags:
                    continue
                allowed = known['ours'] | EXTERNAL_FLAGS
                if 'uav-goal-comm' in tokens[:-1]:
                    command = tokens[tokens.index('uav-goal-comm') + 1]
                    if command in known['commands']:
                        allowed = known['commands'][command] | {'--help'}
                for script in ('run_all.sh', 'setup.sh'):
                    if any(t.endswith(script) for t in tokens):
                        allowed = known['scripts'][script] | {'--help'}
                module = next((t for t in tokens if t.startswith('uav_goal_comm.')), None)
                if module and 'uav-goal-comm' not in tokens:
                    if module not in modules:
                        modules[module] = _module_options(module)
                    allowed = modules[module] | {'--help'}
                wrong += [f'{path.relative_to(ROOT)}: {f} in `{code.strip()}`' for f in flags
                          if f not in allowed]
    assert not wrong, 'options the docs name that do not exist:\n' + '\n'.join(wrong)


def test_every_parameter_and_config_key_the_docs_name_exists(known):
    wrong = []
    for path in DOCS:
        where = path.relative_to(ROOT)
        for code in _code_texts(path.read_text(encoding='utf-8')):
            tokens = _tokens(code)
            for i, token in enumerate(tokens):
                assignment = re.fullmatch(r'([A-Za-z_][\w]*):=.*', token)
                if assignment:
                    name = assignment.group(1)
                    ok = name in known['parameters'] | SPECIAL_REMAPS | (
                        RUN_ALL_ASSIGNMENTS if any(t.endswith('run_all.sh') for t in tokens)
                        else set()) | (LAUNCH_ASSIGNMENTS if LAUNCH_FILE.name in tokens
                                       else set())
                    if not ok:
                        wrong.append(f'{where}: parameter {name} in `{code.strip()}`')
                key = token.split('=')[0]
                if key.split('.')[0] in CONFIG_ROOTS and '.' in key and \
                        re.fullmatch(r'[a-z_]+(\.[a-z_0-9]+)+', key) and \
                        (i > 0 and tokens[i - 1] in ('--set', '--key') or '=' in token):
                    if not any(k == key or k.startswith(key + '.') for k in known['config']):
                        wrong.append(f'{where}: config key {key} in `{code.strip()}`')
    assert not wrong, 'names the docs use that do not exist:\n' + '\n'.join(wrong)


def test_the_checks_above_can_fail(known, tmp_path):
    """The scanners find a made-up option, parameter and key (so a pass means something)."""
    text = ('```bash\nbash launch_scripts/run_all.sh --no-such-flag rate_hzz:=1\n'
            'uav-goal-comm evaluate --set channel.no_such_key=1 --workers 2\n```\n')
    codes = _code_texts(text)
    flags = [t for c in codes for t in _tokens(c) if t.startswith('--')]
    assert '--no-such-flag' not in known['scripts']['run_all.sh']
    assert '--workers' not in known['commands']['evaluate']  # evaluate has no workers
    assert 'rate_hzz' not in known['parameters']
    assert not any(k.startswith('channel.no_such_key') for k in known['config'])
    assert flags == ['--no-such-flag', '--set', '--workers']


def test_the_add_a_policy_example_runs():
    """docs/how-to/add-a-policy.md's example policy, as written, acts in the batch env."""
    from uav_goal_comm.core.config import load_scenario
    from uav_goal_comm.core.env import BatchEnv
    text = (ROOT / 'docs' / 'how-to' / 'add-a-policy.md').read_text(encoding='utf-8')
    code = re.search(r'```python\n(.*?)```', text, re.S).group(1)
    namespace: dict = {}
    exec(compile(code, 'add-a-policy.md', 'exec'), namespace)  # noqa: S102 -- our own doc
    scenario = load_scenario()
    policy = namespace['Hover'](scenario, k_max=2)
    env = BatchEnv(scenario, 4, seed=0)
    obs = env.reset()
    action = policy.act(obs)
    assert action.k_max.tolist() == [2] * 4 and not action.velocity_mps.any()
    env.step(action.velocity_mps, action.k_max)


#: the README's budget (issue 16): what it is, the two commands, the result, the links
README_MAX_BYTES = 4096


def test_the_readme_is_short_and_starts_with_the_two_commands():
    readme = (ROOT / 'README.md').read_bytes()
    assert len(readme) <= README_MAX_BYTES, (
        f'README.md is {len(readme)} bytes, over {README_MAX_BYTES}: move detail to docs/')
    commands = readme.decode().split('```bash\n', 1)[1].split('```', 1)[0].splitlines()
    assert commands[0].startswith('bash launch_scripts/setup.sh && ') and \
        commands[1].startswith('.venv/bin/python -m pytest -q'), commands
