"""The real ROS 2 command line (ros2cli, jazzy; `setup.sh --with-ros2cli`) against this
package on the pip route: the venv is an ament prefix, so `ros2 run uav_goal_comm <node>`
starts every node, and a graph started by run_all.sh is seen by `ros2 node list`,
`ros2 topic echo --once` (every topic of protocol.TOPICS), `ros2 topic info -v` (the QoS of
the topic table in docs/explanation/ros_graph.md), `ros2 param get` and `ros2 topic hz`.

One run_all.sh graph is shared by the module's live checks, held (held_runs.py) while they
look at it, so it costs no CPU meanwhile; it is stopped at the end. Every ros2 call uses
--no-daemon, so no ros2 daemon is left behind; a call's discovery window (`--spin-time`) is
short and the call is repeated until it sees what it must (the nodes, a parameter, the
topic's publishers), instead of one long window."""

import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
import warnings

from held_runs import HELD_LINE
from held_runs import held_params
from held_runs import set_parameter
from held_runs import wait_for_text
import procs
import pytest
from run_files import finish_short_run
from run_files import short_run_params

from uav_goal_comm.graph import protocol

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
ROS2 = VENV / 'bin' / 'ros2'
RUN_ALL = ROOT / 'launch_scripts' / 'run_all.sh'
NODES = ('sim_clock', 'bs_agent', 'channel', 'uav', 'target', 'metrics')
#: wall s of one CLI call's discovery window (`--spin-time`); the call is repeated until it
#: sees what it must (``ros2_until``), within DISCOVERY_S
SPIN_S = '1'
DISCOVERY_S = 120
#: wall s an `echo --once` that printed its message gets to exit after the run. Once (CI, 1 of
#: 14 echoes) one printed a complete message and was still alive 120 s later: the process,
#: not the graph, hung at its exit. Such a one gets SIGABRT (PYTHONFAULTHANDLER prints where
#: it hung, shown as a warning) and counts by what it printed.
ECHO_EXIT_S = 60

pytestmark = [pytest.mark.cli, pytest.mark.skipif(
    not ROS2.exists(), reason='the ROS 2 CLI is not installed in this venv: run '
    'ROS2CLI_SRC=../shared/vendor/ros2cli-jazzy-src.tar.gz launch_scripts/setup.sh '
    '--with-ros2cli (CI does)')]


def cli_env(domain_id, prefixes=(VENV,)):
    """What `source .venv/bin/activate` gives (plus this test's domain)."""
    return dict(os.environ, AMENT_PREFIX_PATH=os.pathsep.join(str(p) for p in prefixes),
                PATH=f'{VENV / "bin"}{os.pathsep}{os.environ["PATH"]}',
                ROS_DOMAIN_ID=str(domain_id))


def ros2(env, *args, timeout=120):
    return subprocess.run([str(ROS2), *args], env=env, capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def ros2_until(env, seen, *args, timeout_s=DISCOVERY_S):
    """``ros2 *args`` again and again until ``seen(proc)`` (what it printed shows that its
    discovery found what the check needs); the last call. A poll of an event: each call's
    own window is SPIN_S."""
    deadline = time.monotonic() + timeout_s
    while True:
        proc = ros2(env, *args)
        if seen(proc) or time.monotonic() > deadline:
            return proc


def found(proc):
    """A `ros2 param` call that found its node (it says 'Node not found' otherwise)."""
    return 'Node not found' not in proc.stdout + proc.stderr


def publishers_seen(count):
    """A `ros2 topic info` call that saw the topic and ``count`` publishers of it (one whose
    window was too short for the topic says 'Unknown topic' and exits 1: called again)."""
    def seen(proc):
        match = re.search(r'Publisher count: (\d+)', proc.stdout)
        return proc.returncode == 0 and bool(match and int(match.group(1)) >= count)
    return seen


def absolute(name):
    return '/' + name.lstrip('/')


def documented_qos():
    """topic -> the QoS column of the topic table in docs/explanation/ros_graph.md."""
    rows = {}
    for line in (ROOT / 'docs' / 'explanation' / 'ros_graph.md').read_text().splitlines():
        m = re.match(r'^\| `([^`]+)` \| [^|]+ \| ([^|]+) \|', line)
        if m:
            rows[absolute(m.group(1))] = m.group(2).strip()
    return rows


def wait_for(predicate, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.2)
    raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')


def wait_for_subscribers(domain_id, topics, timeout_s):
    """Until every topic has a subscriber in the graph (seen by a node of this process)."""
    import rclpy

    from uav_goal_comm.nodes.executors import tear_down
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = None
    try:
        node = rclpy.create_node('cli_test_probe', context=context)
        wait_for(lambda: all(node.count_subscribers(t) >= 1 for t in topics), timeout_s,
                 f'a subscriber on each of {topics}')
    finally:
        tear_down(None, [node], context)


def test_ros2_run_starts_every_node(tmp_path, ros_domain_id):
    """A whole graph from `ros2 run uav_goal_comm <node>` alone (no run_all.sh). First in
    the module: the long graph of the live checks is not running yet."""
    env = cli_env(ros_domain_id)
    prefix = ros2(env, 'pkg', 'prefix', 'uav_goal_comm')
    assert prefix.stdout.strip() == str(VENV), prefix.stdout + prefix.stderr
    executables = ros2(env, 'pkg', 'executables', 'uav_goal_comm').stdout.split()
    assert set(NODES) <= set(executables[1::2]), executables
    run_params = short_run_params(tmp_path)
    params = ['--ros-args', '--params-file', str(ROOT / 'config' / 'ros_params.yaml'),
              '--params-file', str(run_params)]
    nodes = {}
    for node in NODES:
        nodes[node] = procs.start([str(ROS2), 'run', 'uav_goal_comm', node, *params],
                                  env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True, cwd=tmp_path)
    finish_short_run(nodes, tmp_path)


@pytest.fixture(scope='module')
def echoed_run(tmp_path_factory, lease_domain):
    """`ros2 topic echo --once` on every topic of protocol.TOPICS, started first, then a
    short recorded run_all.sh run: every topic, sim/status and the final diagnostics
    included, has a message during it."""
    domain_id = lease_domain()
    env = cli_env(domain_id)
    out = tmp_path_factory.mktemp('echoed_run')
    echo_env = dict(env, PYTHONFAULTHANDLER='1')
    echoes = {}
    try:
        for topic in protocol.TOPICS.values():
            name = absolute(topic.name)
            echoes[name] = procs.start(
                [str(ROS2), 'topic', 'echo', '--once', '--no-daemon', '--timeout', '600',
                 name, topic.type_name], env=echo_env, stdout=subprocess.PIPE,
                stderr=subprocess.PIPE, text=True, cwd=ROOT)
        wait_for_subscribers(domain_id, list(echoes), 180)
        run = subprocess.run(
            ['bash', str(RUN_ALL), '--domain-id', str(domain_id), '--output-dir', str(out),
             '--episodes', '50', '--set', 'timing.episode_ttis=20', '--no-record', '--no-plot',
             '--wait-subscribers', '1', '--timeout', '300'],
            cwd=ROOT, env=env, capture_output=True, text=True, timeout=360)
        assert run.returncode == 0, run.stdout + run.stderr
        results = {}
        deadline = time.monotonic() + ECHO_EXIT_S
        for name, proc in echoes.items():
            try:
                stdout, stderr = proc.communicate(timeout=max(1.0, deadline - time.monotonic()))
                results[name] = (proc.returncode, stdout, stderr)
            except subprocess.TimeoutExpired:
                # the faulthandler traceback goes to stderr
                stdout, stderr = procs.stop(proc, 30, signal.SIGABRT)
                results[name] = ('hung at exit', stdout, stderr)
        yield {'out': out, 'echo': results, 'stdout': run.stdout}
    finally:
        procs.cleanup(*echoes.values())


@pytest.fixture(scope='module')
def graph(tmp_path_factory, lease_domain):
    """A run_all.sh graph for the live checks, held before TTI 20 (its nodes idle, the graph
    complete); the rate check releases it. Stopped (SIGINT) afterwards."""
    domain_id = lease_domain()
    env = cli_env(domain_id)
    out = tmp_path_factory.mktemp('cli_graph')
    run = procs.start(
        ['bash', str(RUN_ALL), '--domain-id', str(domain_id), '--output-dir', str(out),
         '--episodes', '100000', '--set', 'timing.episode_ttis=20', '--no-record',
         '--no-plot', '--timeout', '900', '--params', str(held_params(out, 20))], cwd=ROOT,
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_for_text(out / 'sim_clock.log', HELD_LINE, run), run.communicate()
        yield {'env': env, 'out': out, 'run': run, 'domain_id': domain_id}
    finally:
        procs.stop(run)


def test_ros2_node_list_sees_every_node(graph):
    want = sorted(f'/{n}' for n in NODES)
    proc = ros2_until(graph['env'], lambda p: sorted(p.stdout.split()) == want,
                      'node', 'list', '--no-daemon', '--spin-time', SPIN_S)
    assert proc.returncode == 0, proc.stderr
    assert sorted(proc.stdout.split()) == want, proc.stdout


def test_ros2_param_get(graph):
    def get(node, name):
        # `--timeout`: ros2 param's own wait for the node's discovery (default 1 s, which
        # under load missed it: a whole new call each time); it returns once it is found
        return ros2_until(graph['env'], found, 'param', 'get', '--no-daemon', '--spin-time',
                          SPIN_S, '--timeout', str(DISCOVERY_S), node, name)
    proc = get('/bs_agent', 'policy')
    assert proc.returncode == 0 and proc.stdout.strip() == 'String value is: p_controller', \
        proc.stdout + proc.stderr
    proc = get('/sim_clock', 'use_sim_time')
    assert proc.stdout.strip() == 'Boolean value is: False', proc.stdout + proc.stderr
    proc = get('/uav', 'use_sim_time')
    assert proc.stdout.strip() == 'Boolean value is: True', proc.stdout + proc.stderr


def test_ros2_topic_info_qos_as_documented(graph):
    documented = documented_qos()
    want = {'lock-step': ('RELIABLE', 'VOLATILE'), 'observer': ('RELIABLE', 'VOLATILE')}
    for topic in protocol.TOPICS.values():
        assert absolute(topic.name) in documented, \
            f'{absolute(topic.name)} is not in the topic table of docs/explanation/ros_graph.md'
    # every topic's `ros2 topic info -v` at once, again for those that did not see every
    # publisher yet
    pending = {absolute(t.name): publishers_seen(len(t.publishers))
               for t in protocol.TOPICS.values()}
    outputs = {}
    deadline = time.monotonic() + DISCOVERY_S
    while pending:
        calls = {name: procs.start([str(ROS2), 'topic', 'info', '-v', '--no-daemon',
                                    '--spin-time', SPIN_S, name], env=graph['env'],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for name in pending}
        try:
            for name, proc in calls.items():
                stdout, stderr = procs.finish(proc, 180)
                outputs[name] = subprocess.CompletedProcess(proc.args, proc.returncode,
                                                            stdout, stderr)
        finally:
            procs.cleanup(*calls.values())
        pending = {name: seen for name, seen in pending.items()
                   if not seen(outputs[name]) and time.monotonic() < deadline}
    for name, proc in outputs.items():
        stdout, stderr = proc.stdout, proc.stderr
        assert proc.returncode == 0, stderr
        qos = documented[name]
        publishers = stdout.split('Subscription count:')[0]
        reliability = re.findall(r'Reliability: (\w+)', publishers)
        durability = re.findall(r'Durability: (\w+)', publishers)
        assert reliability and durability, f'{name}: no publisher seen\n{stdout}'
        expected = want.get(qos, ('RELIABLE', 'VOLATILE') if qos.startswith('RELIABLE')
                            else None)
        assert expected is not None, f'{name}: unknown QoS {qos!r} in the table'
        assert set(reliability) == {expected[0]} and set(durability) == {expected[1]}, \
            f'{name}: documented {qos!r}, ros2 topic info -v says {stdout}'
        topic = next(t for t in protocol.TOPICS.values() if absolute(t.name) == name)
        assert f'Type: {topic.type_name}' in stdout


def test_ros2_topic_echo_once_on_every_topic(echoed_run):
    assert set(echoed_run['echo']) == {absolute(t.name) for t in protocol.TOPICS.values()}
    for name, (returncode, stdout, stderr) in echoed_run['echo'].items():
        assert stdout.strip().endswith('---'), f'{name}: {stdout!r} {stderr}'
        if returncode == 'hung at exit':  # printed its message, then did not exit: see above
            warnings.warn(f'ros2 topic echo --once {name} printed its message and was still '
                          f'alive {ECHO_EXIT_S} s after the run; where it hung: '
                          f'{stderr[-4000:]}', stacklevel=1)
        else:
            assert returncode == 0, f'{name}: {stderr}'
        if name == '/uav/pose':
            assert re.search(r'frame_id: world', stdout) and 'position:' in stdout, stdout
        if name == '/bs/command':  # the typed message's named fields (uav_goal_comm_interfaces)
            for field in (r'k_max: \d+', r'tti: \d+', r'uav_id: 0', r'tau_e_s: 0\.001',
                          r'velocity_mps:\n  x: -?[0-9.]+', r'frame_id: world'):
                assert re.search(field, stdout), f'{field!r} not in {stdout}'
        if name == '/channel/ack':
            assert re.search(r'decode_time_s: ', stdout) and re.search(r'ack:\n- (true|false)',
                                                                        stdout), stdout


def test_ros2_topic_hz_channel_ack(graph):
    """The held graph is released (it runs on, 2,000,000 TTIs) and `ros2 topic hz` runs
    until it has printed a rate over a window of 20 messages (then it is stopped)."""
    set_parameter(graph['domain_id'], '/target', 'hold_at_tti', -1)
    hz = procs.start([str(ROS2), 'topic', 'hz', '--window', '20', '/channel/ack'],
                     env=dict(graph['env'], PYTHONUNBUFFERED='1'), stdout=subprocess.PIPE,
                     stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    lines = []
    try:
        deadline = time.monotonic() + DISCOVERY_S
        while not any('average rate' in line for line in lines):
            line = hz.stdout.readline()  # it prints a rate once a second
            assert line and time.monotonic() < deadline, ''.join(lines)
            lines.append(line)
    finally:
        procs.stop(hz, 30)
    assert graph['run'].poll() is None, 'the graph stopped'
    rates = [float(x) for x in re.findall(r'average rate: ([0-9.]+)', ''.join(lines))]
    assert rates and all(r > 0 for r in rates), ''.join(lines)
