"""The real ROS 2 command line (ros2cli, jazzy; `setup.sh --with-ros2cli`) against this
package on the pip route: the venv is an ament prefix, so `ros2 run uav_goal_comm <node>`
starts every node, and a graph started by run_all.sh is seen by `ros2 node list`,
`ros2 topic echo --once` (every topic of protocol.TOPICS), `ros2 topic info -v` (the QoS of
the topic table in docs/ros_graph.md), `ros2 param get` and `ros2 topic hz`.

One long run_all.sh graph is shared by the module (it is stopped at the end); every ros2
call uses --no-daemon, so no ros2 daemon is left behind."""

import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
import warnings

import procs
import pytest
from run_files import finish_short_run
from run_files import short_run_params

from uav_goal_comm.nodes import protocol

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
ROS2 = VENV / 'bin' / 'ros2'
RUN_ALL = ROOT / 'launch_scripts' / 'run_all.sh'
NODES = ('sim_clock', 'bs_agent', 'channel', 'uav', 'target', 'metrics')
#: wall s a CLI call gets for discovery on a loaded machine (`--spin-time`)
SPIN_S = '5'
#: wall s an `echo --once` that printed its message gets to exit after the run. Once (CI, 1 of
#: 14 echoes) one printed a complete message and was still alive 120 s later: the process,
#: not the graph, hung at its exit. Such a one gets SIGABRT (PYTHONFAULTHANDLER prints where
#: it hung, shown as a warning) and counts by what it printed.
ECHO_EXIT_S = 60

pytestmark = pytest.mark.skipif(
    not ROS2.exists(), reason='the ROS 2 CLI is not installed in this venv: run '
    'ROS2CLI_SRC=../shared/vendor/ros2cli-jazzy-src.tar.gz launch_scripts/setup.sh '
    '--with-ros2cli (CI does)')


def cli_env(domain_id, prefixes=(VENV,)):
    """What `source .venv/bin/activate` gives (plus this test's domain)."""
    return dict(os.environ, AMENT_PREFIX_PATH=os.pathsep.join(str(p) for p in prefixes),
                PATH=f'{VENV / "bin"}{os.pathsep}{os.environ["PATH"]}',
                ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')


def ros2(env, *args, timeout=120):
    return subprocess.run([str(ROS2), *args], env=env, capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def absolute(name):
    return '/' + name.lstrip('/')


def documented_qos():
    """topic -> the QoS column of the topic table in docs/ros_graph.md."""
    rows = {}
    for line in (ROOT / 'docs' / 'ros_graph.md').read_text().splitlines():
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
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        node = rclpy.create_node('cli_test_probe', context=context)
        wait_for(lambda: all(node.count_subscribers(t) >= 1 for t in topics), timeout_s,
                 f'a subscriber on each of {topics}')
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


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
    """A long run_all.sh graph for the live checks; stopped (SIGINT) afterwards."""
    domain_id = lease_domain()
    env = cli_env(domain_id)
    out = tmp_path_factory.mktemp('cli_graph')
    run = procs.start(
        ['bash', str(RUN_ALL), '--domain-id', str(domain_id), '--output-dir', str(out),
         '--episodes', '100000', '--set', 'timing.episode_ttis=20', '--no-record',
         '--no-plot', '--timeout', '900'], cwd=ROOT, env=env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    try:
        ttis = out / 'ttis.jsonl'
        wait_for(lambda: ttis.exists() and ttis.stat().st_size > 0 or run.poll() is not None,
                 180, 'the first TTI of the run')
        assert run.poll() is None, run.communicate()
        yield {'env': env, 'out': out, 'run': run}
    finally:
        procs.stop(run)


def test_ros2_node_list_sees_every_node(graph):
    want = sorted(f'/{n}' for n in NODES)
    for spin_s in (SPIN_S, '10', '20'):  # discovery takes longer on a busy machine
        proc = ros2(graph['env'], 'node', 'list', '--no-daemon', '--spin-time', spin_s)
        assert proc.returncode == 0, proc.stderr
        if sorted(proc.stdout.split()) == want:
            break
    assert sorted(proc.stdout.split()) == want, proc.stdout


def test_ros2_param_get(graph):
    proc = ros2(graph['env'], 'param', 'get', '--no-daemon', '--spin-time', SPIN_S,
                '/bs_agent', 'policy')
    assert proc.returncode == 0 and proc.stdout.strip() == 'String value is: p_controller', \
        proc.stdout + proc.stderr
    proc = ros2(graph['env'], 'param', 'get', '--no-daemon', '--spin-time', SPIN_S,
                '/sim_clock', 'use_sim_time')
    assert proc.stdout.strip() == 'Boolean value is: False', proc.stdout + proc.stderr
    proc = ros2(graph['env'], 'param', 'get', '--no-daemon', '--spin-time', SPIN_S,
                '/uav', 'use_sim_time')
    assert proc.stdout.strip() == 'Boolean value is: True', proc.stdout + proc.stderr


def test_ros2_topic_info_qos_as_documented(graph):
    documented = documented_qos()
    want = {'lock-step': ('RELIABLE', 'VOLATILE'), 'observer': ('RELIABLE', 'VOLATILE')}
    infos = {}
    for topic in protocol.TOPICS.values():
        name = absolute(topic.name)
        assert name in documented, f'{name} is not in the topic table of docs/ros_graph.md'
        infos[name] = procs.start(
            [str(ROS2), 'topic', 'info', '-v', '--no-daemon', '--spin-time', SPIN_S, name],
            env=graph['env'], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        outputs = {name: procs.finish(proc, 180) for name, proc in infos.items()}
    finally:
        procs.cleanup(*infos.values())
    for name, (stdout, stderr) in outputs.items():
        assert infos[name].returncode == 0, stderr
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


def test_ros2_topic_hz_channel_ack(graph):
    for wall_s in (15, 30, 60):  # start-up and discovery take longer on a busy machine
        proc = subprocess.run(['timeout', '-s', 'INT', str(wall_s), str(ROS2), 'topic', 'hz',
                               '--window', '20', '/channel/ack'], env=graph['env'],
                              capture_output=True, text=True, timeout=wall_s + 60)
        rates = [float(x) for x in re.findall(r'average rate: ([0-9.]+)', proc.stdout)]
        if rates:
            break
    assert graph['run'].poll() is None, 'the graph stopped'
    assert rates and all(r > 0 for r in rates), proc.stdout + proc.stderr
