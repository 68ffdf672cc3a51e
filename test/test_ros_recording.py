"""run_all.sh records the run as a rosbag2 bag (metadata.yaml + MCAP) and draws its PNGs;
the bag is read back with rosbags, an independent reader, whose types come only from the
ros2msg schemas stored in the bag."""

import json
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_types_from_msg
from rosbags.typesys import get_typestore
from rosbags.typesys import Stores
from test_ros_multiprocess import OVERRIDES
from test_ros_multiprocess import read_records
from test_ros_multiprocess import run_all

from uav_goal_comm.bag import BagError
from uav_goal_comm.bag import BagWriter
from uav_goal_comm.bag import message_definition
from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.experiments.plot_cli import PLOTS
from uav_goal_comm.nodes import protocol

ROOT = Path(__file__).resolve().parents[1]
# 1,000 TTIs: long enough (about a second on a quiet machine) for viz, which publishes at
# most 25 times a second, to reach the recorder during the run
EPISODES = 50


def typestore_from_bag(reader):
    """A typestore that knows only what the bag's schemas define."""
    store = get_typestore(Stores.EMPTY)
    for conn in reader.connections:
        if conn.msgcount:
            store.register(_types_of(conn.msgtype, conn.msgdef.data))
    return store


def _types_of(msgtype, text):
    """rosbags' parser takes one definition at a time: split the MSG: sections."""
    types = {}
    sections = text.split('=' * 80 + '\n')
    types.update(get_types_from_msg(sections[0], msgtype))
    for section in sections[1:]:
        header, _, body = section.partition('\n')
        assert header.startswith('MSG: '), header
        package, name = header[5:].split('/')
        types.update(get_types_from_msg(body, f'{package}/msg/{name}'))
    return types


@pytest.fixture(scope='module')
def recorded_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('recorded')
    domain_id = 1 + (__import__('os').getpid() * 37 + 152) % 200
    proc = run_all(out, domain_id, '--episodes', str(EPISODES), '--seed', '4', '--viz',
                   plot=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f'bag (MCAP) of every topic in {out}/bag' in proc.stdout
    return out


def test_bag_counts_match_the_message_ledgers(recorded_run):
    summary = json.loads((recorded_run / 'summary.json').read_text())
    sent = {}
    for ledger in summary['accounting'].values():
        for key, count in ledger['sent'].items():
            sent[key] = sent.get(key, 0) + count
    ttis = summary['ttis']
    assert ttis == EPISODES * 20
    with Reader(recorded_run / 'bag') as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert reader.ros_distro == 'jazzy'
        total = sum(1 for _ in reader.messages())
    assert total == sum(counts.values())
    assert set(counts) == {'/' + t.name.lstrip('/') for t in protocol.TOPICS.values()} | {
        '/viz/markers'}
    for key, topic in protocol.TOPICS.items():
        name = '/' + topic.name.lstrip('/')
        if key in ('ready', 'status', 'diagnostics', 'clock'):
            # heartbeats sent before the recorder matched, a final status and ledgers after
            # a node took its ledger, /clock outside the ledgers: at least one each
            assert counts[name] >= 1, name
        else:
            assert counts[name] == sent[key], f'{name}: bag {counts[name]}, sent {sent[key]}'
            # sim/done: once per participant per run; metrics/episode: every episode; the
            # data topics: every TTI
            least = {'done': 5, 'metrics_episode': EPISODES}.get(key, EPISODES * 20)
            assert counts[name] >= least, name


def test_bag_poses_equal_ttis_jsonl(recorded_run):
    scenario = load_scenario(None, OVERRIDES + ['seed=4'])
    clock = protocol.TtiClock(scenario.timing.tti_s, scenario.timing.episode_ttis,
                              protocol.RUN_EPOCH_NS)
    records = {(r['episode'], r['tti']): r for r in read_records(recorded_run)}
    # the pose topics by their keys in TOPICS: the UAV's and the target's pose at TTI start
    geometry = scenario.geometry
    pose_topics = {'/' + protocol.TOPICS['uav_pose'].name: ('uav_m', geometry.uav_start_m),
                   '/' + protocol.TOPICS['target_odom'].name:
                   ('target_m', geometry.target_start_m)}
    seen = {topic: 0 for topic in pose_topics}
    with Reader(recorded_run / 'bag') as reader:
        store = typestore_from_bag(reader)
        conns = [c for c in reader.connections if c.topic in pose_topics]
        for conn, _, raw in reader.messages(connections=conns):
            msg = store.deserialize_cdr(raw, conn.msgtype)
            pose = msg.pose if conn.msgtype.endswith('PoseStamped') else msg.pose.pose
            position = [pose.position.x, pose.position.y, pose.position.z]
            k = clock.index(protocol.stamp_to_ns(msg.header.stamp.sec, msg.header.stamp.nanosec))
            episode, n = clock.split(k)
            field, start = pose_topics[conn.topic]
            want = list(start) if n == 0 else records[(episode, n - 1)][field][-1]
            assert position == want, (conn.topic, episode, n, position, want)
            seen[conn.topic] += 1
    assert seen == {topic: EPISODES * 20 for topic in pose_topics}


def test_viz_markers_show_bs_uav_target_and_the_d_th_circle(recorded_run):
    scenario = load_scenario(None, OVERRIDES + ['seed=4'])
    with Reader(recorded_run / 'bag') as reader:
        store = typestore_from_bag(reader)
        poses = {}
        arrays = []
        for conn, _, raw in reader.messages():
            if conn.topic == '/uav/pose':
                msg = store.deserialize_cdr(raw, conn.msgtype)
                p = msg.pose.position
                poses[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = (p.x, p.y, p.z)
            elif conn.topic == '/viz/markers':
                arrays.append(store.deserialize_cdr(raw, conn.msgtype))
    assert arrays, 'no MarkerArray recorded'
    for array in arrays:
        bs, uav, target, circle = array.markers
        assert [m.id for m in array.markers] == [0, 1, 2, 3]
        assert [bs.pose.position.x, bs.pose.position.y, bs.pose.position.z] == \
            list(scenario.geometry.bs_position_m)
        stamp = (uav.header.stamp.sec, uav.header.stamp.nanosec)
        assert (uav.pose.position.x, uav.pose.position.y, uav.pose.position.z) == poses[stamp]
        radii = {round((p.x ** 2 + p.y ** 2) ** 0.5, 9) for p in circle.points}
        assert radii == {scenario.task.distance_threshold_m}
        assert circle.pose.position == target.pose.position


def test_run_all_draws_the_plots(recorded_run):
    for name in PLOTS:
        path = recorded_run / 'plots' / name
        assert path.stat().st_size > 10_000, path
        assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_message_definition_has_every_nested_type():
    text = message_definition('nav_msgs/msg/Odometry')
    nested = [line[5:] for line in text.splitlines() if line.startswith('MSG: ')]
    assert nested == ['std_msgs/Header', 'builtin_interfaces/Time',
                      'geometry_msgs/PoseWithCovariance', 'geometry_msgs/Pose',
                      'geometry_msgs/Point', 'geometry_msgs/Quaternion',
                      'geometry_msgs/TwistWithCovariance', 'geometry_msgs/Twist',
                      'geometry_msgs/Vector3']
    with pytest.raises(BagError, match='no nav_msgs/msg/Nothing.msg'):
        message_definition('nav_msgs/msg/Nothing')
    with pytest.raises(BagError, match='not a message type name'):
        message_definition('Odometry')


def test_bag_writer_refuses_a_non_empty_directory(tmp_path):
    (tmp_path / 'x').write_text('keep me')
    with pytest.raises(BagError, match='not empty'):
        BagWriter(tmp_path)
    assert (tmp_path / 'x').read_text() == 'keep me'
