"""The numpy CDR reader/writer of the stamped geometry messages against rclpy's own
serialization (no graph)."""

import math

from geometry_msgs.msg import PoseArray
from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from rclpy.serialization import serialize_message

from uav_goal_comm.nodes import cdr
from uav_goal_comm.nodes import messages

NS = 3 * 10 ** 9 + 7 * 10 ** 6  # 3.007 s


def _values(rng, n):
    return (rng.normal(0.0, 1e3, n) * rng.choice([1e-300, 1e-9, 1.0, 1e300], n)).tolist()


@pytest.mark.parametrize('frame', ['', 'w', 'world', 'a_longer_frame_name'])
def test_decode_reads_what_rclpy_wrote_bit_for_bit(frame):
    rng = np.random.default_rng(1)
    for _ in range(50):
        p, v = _values(rng, 3), _values(rng, 3)
        msg = messages.pose_stamped(NS, p)
        msg.header.frame_id = frame
        ns, block = cdr.POSE_STAMPED.decode(serialize_message(msg), 'pose')
        assert ns == NS and block[0, :3].tolist() == p and block[0, 6] == 1.0
        msg = messages.twist_stamped(NS, v, p[0])
        msg.header.frame_id = frame
        ns, block = cdr.TWIST_STAMPED.decode(serialize_message(msg), 'twist')
        assert block[0, :3].tolist() == v and block[0, 3] == p[0]
        msg = messages.odometry(NS, p, v)
        msg.header.frame_id, msg.child_frame_id = frame, frame[::-1] + 'x'
        ns, block = cdr.ODOMETRY.decode(serialize_message(msg), 'odom')
        assert block[0, :3].tolist() == p and block[0, cdr.ODOMETRY_LINEAR].tolist() == v
        positions = [_values(rng, 3) for _ in range(10)]
        msg = messages.pose_array(NS, positions)
        msg.header.frame_id = frame
        ns, block = cdr.POSE_ARRAY.decode(serialize_message(msg), 'poses', count=10)
        assert ns == NS and block[:, :3].tolist() == positions


def test_writer_bytes_are_what_rclpy_reads():
    writer = cdr.POSE_ARRAY.writer(messages.pose_array(0, [(0.0, 0.0, 0.0)] * 10))
    positions = np.random.default_rng(2).normal(0.0, 100.0, (10, 3))
    writer.block[:, :3] = positions
    raw = writer.bytes(NS)
    msg = deserialize_message(raw, PoseArray)
    assert messages.stamp_ns(msg.header) == NS and msg.header.frame_id == 'world'
    assert messages.pose_array_positions(msg, 10, 'x').tolist() == positions.tolist()
    assert all(p.orientation.w == 1.0 for p in msg.poses)
    writer = cdr.POSE_STAMPED.writer(messages.pose_stamped(0, (0.0, 0.0, 0.0)))
    writer.block[0, :3] = (1.5, -2.25, math.pi)
    msg = deserialize_message(writer.bytes(NS + 1), PoseStamped)
    assert (msg.pose.position.x, msg.pose.position.y, msg.pose.position.z) == (
        1.5, -2.25, math.pi) and messages.stamp_ns(msg.header) == NS + 1
    writer = cdr.ODOMETRY.writer(messages.odometry(0, (0.0,) * 3, (0.0,) * 3))
    writer.block[0, cdr.ODOMETRY_LINEAR] = (4.0, 5.0, 6.0)
    msg = deserialize_message(writer.bytes(NS), Odometry)
    assert messages.odometry_velocity(msg).tolist() == [4.0, 5.0, 6.0]
    assert msg.child_frame_id == 'target'
    writer = cdr.TWIST_STAMPED.writer(messages.twist_stamped(0, (0.0,) * 3, 0.0))
    writer.block[0, 3] = math.inf
    assert deserialize_message(writer.bytes(NS), TwistStamped).twist.angular.x == math.inf


def test_bad_bytes_are_refused_with_a_reason():
    raw = serialize_message(messages.pose_array(NS, [(1.0, 2.0, 3.0)] * 9))
    with pytest.raises(ValueError, match='expected 10 poses, got 9'):
        cdr.POSE_ARRAY.decode(raw, 'uav/subsamples', count=10)
    with pytest.raises(ValueError, match='bytes, expected'):
        cdr.POSE_ARRAY.decode(raw[:-8], 'uav/subsamples', count=9)
    with pytest.raises(ValueError, match='not a little-endian CDR'):
        cdr.POSE_STAMPED.decode(b'\x00\x00' + raw[2:], 'uav/pose')
    with pytest.raises(ValueError, match='truncated'):
        cdr.POSE_STAMPED.decode(raw[:14] + b'\xff\xff\xff\x7f' + raw[18:], 'uav/pose')
    with pytest.raises(ValueError):  # another type's bytes
        cdr.POSE_STAMPED.decode(serialize_message(messages.twist_stamped(NS, (0.0,) * 3, 1.0)),
                                'uav/pose')
    with pytest.raises(ValueError, match='non-finite'):
        cdr.finite([1.0, math.nan], 'x')
