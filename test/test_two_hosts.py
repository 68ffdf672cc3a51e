"""Two hosts on one machine: network namespaces joined by a veth pair (made here, removed after).

Each namespace has only its loopback and its veth end, addressed from 198.18.0.0/15 (RFC 2544's
benchmarking range), multicast routed to the veth (DDS discovery) and no route anywhere
else: every packet of these tests stays on the pair. A Ray head in one and a worker in the
other run a sensitivity sweep that must equal the in-process one; the ROS graph split into
its ground side (sim_clock, bs_agent, metrics) and its air side (channel, uav, target) must
write the records of the core env. Skipped where namespaces cannot be made (not root, no ``ip``).
"""

import collections
import json
import os
from pathlib import Path
import secrets
import shutil
import subprocess
import sys

import procs
import pytest
from rosbags.rosbag2 import Reader

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.policies import PController
from uav_goal_comm.graph import protocol
from uav_goal_comm.graph.reference import first_difference
from uav_goal_comm.graph.reference import reference_records

ROOT = Path(__file__).resolve().parents[1]
RUN_ALL = ROOT / 'launch_scripts' / 'run_all.sh'
BIN = Path(sys.executable).parent
GROUND = 'sim_clock,bs_agent,metrics'
AIR = 'channel,uav,target'
#: the two ends of the veth pair: a /30 of 198.18.0.0/15
ADDRESSES = ('198.18.0.1', '198.18.0.2')


def _ip(*args, check=True):
    return subprocess.run(['ip', *args], capture_output=True, text=True, check=check,
                          timeout=30)


class Host:
    """One namespace: its name, veth end and address; ``run``/``popen`` execute inside it."""

    def __init__(self, netns, veth, address):
        self.netns, self.veth, self.address = netns, veth, address

    def command(self, cmd):
        return ['ip', 'netns', 'exec', self.netns, *cmd]

    def veth_bytes(self):
        stats = json.loads(_ip('-n', self.netns, '-j', '-s', 'link', 'show', 'dev',
                               self.veth).stdout)[0]['stats64']
        return stats['rx']['bytes'] + stats['tx']['bytes']


def _skip_reason():
    if os.geteuid() != 0:
        return 'network namespaces need root (this test makes two, joined by a veth pair)'
    if shutil.which('ip') is None:
        return "no 'ip' command (iproute2) to make network namespaces"
    return None


def _remove(netns):
    """Stop every process left in the namespace (all started by this test), then delete it."""
    pids = _ip('netns', 'pids', netns, check=False).stdout.split()
    for pid in pids:
        try:
            os.kill(int(pid), 9)
        except (ProcessLookupError, ValueError):
            pass
    _ip('netns', 'del', netns, check=False)


@pytest.fixture(scope='module')
def two_hosts():
    reason = _skip_reason()
    if reason:
        pytest.skip(reason)
    tag = secrets.token_hex(3)  # unique: a leftover of another run never collides
    hosts = [Host(f'ugc{tag}{side}', f'ugc{tag}{side}', address)
             for side, address in zip('ab', ADDRESSES)]
    a, b = hosts
    made = []
    try:
        for host in hosts:
            proc = _ip('netns', 'add', host.netns, check=False)
            if proc.returncode != 0:
                pytest.skip(f'cannot make a network namespace: {proc.stderr.strip()}')
            made.append(host.netns)
        _ip('link', 'add', a.veth, 'netns', a.netns, 'type', 'veth', 'peer', 'name', b.veth,
            'netns', b.netns)
        for host in hosts:
            _ip('-n', host.netns, 'addr', 'add', f'{host.address}/30', 'dev', host.veth)
            _ip('-n', host.netns, 'link', 'set', 'lo', 'up')
            _ip('-n', host.netns, 'link', 'set', host.veth, 'up')
            # multicast (DDS discovery with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET) over the pair
            _ip('-n', host.netns, 'route', 'add', '224.0.0.0/4', 'dev', host.veth)
        yield a, b
    finally:
        for netns in made:
            _remove(netns)


@pytest.mark.hosts
def test_namespaces_are_removed_and_isolated(two_hosts):
    a, b = two_hosts
    routes = _ip('-n', a.netns, 'route', 'show').stdout
    assert [line.strip() for line in routes.strip().splitlines()] == [
        f'198.18.0.0/30 dev {a.veth} proto kernel scope link src {a.address}',
        f'224.0.0.0/4 dev {a.veth} scope link'], routes  # no default route: all on the pair
    listed = _ip('netns', 'list').stdout
    assert a.netns in listed and b.netns in listed


@pytest.mark.graph
def test_run_all_nodes_names_an_unknown_node():
    proc = subprocess.run(['bash', str(RUN_ALL), '--nodes', 'sim_clock,radar'],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    assert "--nodes: unknown node 'radar' (known: sim_clock channel uav target" in proc.stderr


# --- Ray: a head in one namespace, a worker in the other ------------------------------------

TINY = ['--dqn', 'total_updates=40', '--dqn', 'learning_starts=64', '--dqn', 'num_envs=16',
        '--dqn', 'hidden_sizes=[16, 16]', '--dqn', 'batch_size=16']
SENSITIVITY = ['sensitivity', '--values', 'urban', 'suburban', '--episodes', '20',
               '--no-plot'] + TINY
RAY_PORT = 6380
#: the nodes' own ports (inside fresh namespaces every port is free)
NODE_PORTS = [20001, 20002, 20003, 20004, 20005, 20006]


@pytest.mark.hosts
def test_ray_sweep_across_two_hosts_equals_in_process(two_hosts, tmp_path):
    pytest.importorskip('ray')
    from uav_goal_comm.experiments.sweep.ray_nodes import node_command
    from uav_goal_comm.experiments.sweep.ray_nodes import start_node
    from uav_goal_comm.experiments.sweep.ray_nodes import use_token_auth
    a, b = two_hosts
    use_token_auth()  # every node and the driver use the same token (~/.ray/auth_token)
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED='0')
    temp = Path(f'/tmp/ugc_{a.netns}')  # short: Ray's unix sockets
    nodes = []
    try:
        nodes.append(start_node(a.command(node_command(
            node_ip=a.address, num_cpus=1, temp_dir=str(temp / 'a'), head_port=RAY_PORT,
            ports=NODE_PORTS)), tmp_path / 'head.log', env=env))
        nodes.append(start_node(b.command(node_command(
            node_ip=b.address, num_cpus=1, temp_dir=str(temp / 'b'),
            head_address=f'{a.address}:{RAY_PORT}', ports=NODE_PORTS)),
            tmp_path / 'worker.log', env=env))
        driver = subprocess.run(a.command([
            str(BIN / 'uav-goal-comm'), *SENSITIVITY, '--ray-address', f'{a.address}:{RAY_PORT}',
            '--out-dir', str(tmp_path / 'cluster')]), capture_output=True, text=True,
            timeout=400, env=env)
    finally:
        for node in reversed(nodes):
            node.stop()
        shutil.rmtree(temp, ignore_errors=True)
    assert driver.returncode == 0, driver.stdout + driver.stderr[-4000:]
    # every task reports where it ran: both hosts did work
    done = [line for line in driver.stderr.splitlines() if ' done (' in line]
    assert len(done) == 14, driver.stderr[-4000:]
    assert any(f'on {a.address},' in line for line in done), done
    assert any(f'on {b.address},' in line for line in done), done
    local = subprocess.run([str(BIN / 'uav-goal-comm'), *SENSITIVITY, '--workers', '1',
                            '--no-progress',
                            '--out-dir', str(tmp_path / 'local')], capture_output=True,
                           text=True, timeout=400)
    assert local.returncode == 0, local.stderr[-4000:]
    rows = [json.loads((tmp_path / d / 'sensitivity.json').read_text())['rows']
            for d in ('cluster', 'local')]
    assert rows[0] == rows[1]


# --- ROS 2: the ground side in one namespace, the air side in the other ---------------------

@pytest.mark.hosts
def test_ros_graph_across_two_hosts_equals_core_env(two_hosts, tmp_path, ros_domain_id):
    a, b = two_hosts
    overrides = ['timing.episode_ttis=20']
    episodes, seed = 2, 5

    def run_all(host, subset, out):
        # multicast discovery on the pair (the fixture routes 224.0.0.0/4 to the veth), as
        # docs/explanation/ros_graph.md's two-host example does; not ROS_STATIC_PEERS: see there
        env = dict(os.environ, FASTDDS_BUILTIN_TRANSPORTS='UDPv4',
                   ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET')
        env.pop('ROS_STATIC_PEERS', None)
        env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)  # (conftest's: loopback only)
        cmd = ['bash', str(RUN_ALL), '--nodes', subset, '--domain-id', str(ros_domain_id),
               '--episodes', str(episodes), '--seed', str(seed), '--output-dir', str(out),
               '--timeout', '200']
        for o in overrides:
            cmd += ['--set', o]
        return procs.start(host.command(cmd), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, cwd=ROOT, env=env)

    before = a.veth_bytes()
    ground = run_all(a, GROUND, tmp_path / 'ground')
    air = run_all(b, AIR, tmp_path / 'air')
    try:
        air_out, air_err = procs.finish(air, 260, 'the air side')
        # the ground side closes the bag after the run (run_all.sh gives its recorder 120 s)
        ground_out, ground_err = procs.finish(ground, 200, 'the ground side')
    finally:
        procs.cleanup(air, ground)
    assert ground.returncode == 0, ground_out + ground_err
    assert air.returncode == 0, air_out + air_err
    assert 'P(success)' in ground_out and 'channel uav target finished' in air_out
    assert not (tmp_path / 'air' / 'ttis.jsonl').exists()  # metrics ran on the ground side
    # the graph's one recorder runs with the clock; the air side's publishers waited for it
    assert (tmp_path / 'ground' / 'bag' / 'metadata.yaml').is_file()
    assert not (tmp_path / 'air' / 'bag').exists()
    assert 'the run is recorded where sim_clock runs' in air_out
    with Reader(tmp_path / 'ground' / 'bag') as reader:  # both sides' messages, all of them
        counts = {c.topic: c.msgcount for c in reader.connections}
    sent = collections.Counter()
    for ledger in json.loads((tmp_path / 'ground' / 'summary.json').read_text())[
            'accounting'].values():
        sent.update(ledger['sent'])
    for key in ('bs_command', 'channel_ack', 'uav_pose', 'target_odom', 'metrics_tti'):
        name = '/' + protocol.TOPICS[key].name
        assert counts[name] == sent[key] >= episodes * 20, (name, counts[name], sent[key])
    records = [json.loads(line)
               for line in (tmp_path / 'ground' / 'ttis.jsonl').read_text().splitlines()]
    scenario = load_scenario(None, overrides + [f'seed={seed}'])
    assert first_difference(records, reference_records(scenario, PController(scenario),
                                                       episodes)) is None
    summary = json.loads((tmp_path / 'ground' / 'summary.json').read_text())
    assert summary['episodes'] == episodes and summary['rejected_messages'] == 0
    # the messages went over the veth pair (the only way between the namespaces)
    assert a.veth_bytes() - before > 100_000
