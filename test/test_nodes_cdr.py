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


@pytest.mark.parametrize('frame', ['', 'world', 'a_longer_frame_name'])
def test_decode_values_and_put_agree_with_the_numpy_block(frame):
    """The struct path of the nodes (decode_values, positions, put, put_rows) reads and
    writes the same float64 as the numpy block, bit for bit, with the same checks."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        positions = [_values(rng, 3) for _ in range(10)]
        msg = messages.pose_array(NS, positions)
        msg.header.frame_id = frame
        raw = serialize_message(msg)
        ns, values = cdr.POSE_ARRAY.decode_values(raw, 'poses', count=10)
        _, block = cdr.POSE_ARRAY.decode(raw, 'poses', count=10)
        assert ns == NS and values == tuple(block.ravel().tolist())
        assert cdr.positions(block, 'poses') == positions
        p, v = _values(rng, 3), _values(rng, 3)
        msg = messages.odometry(NS, p, v)
        msg.header.frame_id = frame
        ns, values = cdr.ODOMETRY.decode_values(serialize_message(msg), 'odom')
        assert values[:3] == tuple(p) and values[cdr.ODOMETRY_LINEAR] == tuple(v)
    writer = cdr.POSE_ARRAY.writer(messages.pose_array(0, [(0.0, 0.0, 0.0)] * 10))
    writer.put_rows([tuple(row) for row in positions])
    msg = deserialize_message(writer.bytes(NS), PoseArray)
    assert messages.pose_array_positions(msg, 10, 'x').tolist() == positions
    assert all(pose.orientation.w == 1.0 for pose in msg.poses)
    writer = cdr.ODOMETRY.writer(messages.odometry(0, (0.0,) * 3, (0.0,) * 3))
    writer.put(cdr.ODOMETRY_LINEAR.start, (4.0, 5.0, -math.inf))
    msg = deserialize_message(writer.bytes(NS), Odometry)
    assert (msg.twist.twist.linear.x, msg.twist.twist.linear.z) == (4.0, -math.inf)
    assert msg.pose.pose.orientation.w == 1.0
    raw = serialize_message(messages.pose_array(NS, [(1.0, 2.0, 3.0)] * 9))
    with pytest.raises(ValueError, match='expected 10 poses, got 9'):
        cdr.POSE_ARRAY.decode_values(raw, 'uav/subsamples', count=10)
    with pytest.raises(ValueError, match='bytes, expected'):
        cdr.POSE_ARRAY.decode_values(raw[:-8], 'uav/subsamples', count=9)
    with pytest.raises(ValueError, match='non-finite'):
        cdr.positions(np.array([[1.0, math.nan, 0.0, 0.0, 0.0, 0.0, 1.0]]), 'x')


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


def test_diagnostic_arrays_read_as_rclpy_wrote_them():
    from diagnostic_msgs.msg import DiagnosticArray
    from diagnostic_msgs.msg import DiagnosticStatus
    from diagnostic_msgs.msg import KeyValue
    ack = messages.ack_message(NS, 0.0003, [False, True], 3)
    ns, statuses = cdr.diagnostic_statuses(serialize_message(ack), 'channel/ack')
    assert ns == NS and cdr.diagnostic_values(statuses, 'downlink', 'x') == \
        messages.diagnostic_values(ack, 'downlink')
    msg = DiagnosticArray(header=messages.header(NS, 'främe'), status=[
        DiagnosticStatus(level=DiagnosticStatus.ERROR, name='a', message='ü' * 7,
                         hardware_id='hw', values=[KeyValue(key='k', value='')] * 3),
        DiagnosticStatus()])
    ns, statuses = cdr.diagnostic_statuses(serialize_message(msg), 'x')
    assert statuses == [(2, 'a', 'ü' * 7, 'hw', {'k': ''}), (0, '', '', '', {})]
    raw = serialize_message(ack)
    for cut in range(4, len(raw) - 1, 7):
        try:
            cdr.diagnostic_statuses(raw[:cut], 'x')
        except ValueError:
            continue
        raise AssertionError(f'a DiagnosticArray cut at {cut} bytes was read')
    with pytest.raises(ValueError, match='no status named'):
        cdr.diagnostic_values(statuses, 'downlink', 'x')


def _cdr_diagnostic_array(ns, name, message, values, level, hardware_id):
    """XCDR1 of a one-status DiagnosticArray with frame_id '', written out field by field
    (zero padding; rclpy leaves its padding bytes unset, so its bytes are not comparable)."""
    import struct
    out = bytearray(b'\x00\x01\x00\x00') + struct.pack('<iI', *divmod(ns, 10 ** 9))

    def align4():
        out.extend(b'\x00' * (-(len(out) - 4) % 4))

    def string(text):
        align4()
        data = text.encode()
        out.extend(struct.pack('<I', len(data) + 1) + data + b'\x00')
    string('')
    align4()
    out.extend(struct.pack('<I', 1) + level)
    for text in (name, message, hardware_id):
        string(text)
    align4()
    out.extend(struct.pack('<I', len(values)))
    for key, value in values.items():
        string(key)
        string(str(value))
    return bytes(out)


def test_diagnostic_array_bytes_at_every_alignment_and_again():
    """Strings of every length mod 4 at every offset mod 4, twice (the second time from
    the writer's remembered chunks): the message's bytes, read back as written."""
    from diagnostic_msgs.msg import DiagnosticArray
    rng = np.random.default_rng(4)
    for _ in range(300):
        texts = [''.join(rng.choice(list('abü_7'), int(rng.integers(0, 9))))
                 for _ in range(int(rng.integers(3, 12)))]
        name, message, hardware_id, *rest = texts
        values = {f'{k}{i}': v for i, (k, v) in enumerate(zip(rest[::2], rest[1::2]))}
        want = _cdr_diagnostic_array(NS, name, message, values, b'\x01', hardware_id)
        for _ in range(2):
            raw = cdr.diagnostic_array_bytes(NS, name, message, values, b'\x01', hardware_id)
            assert raw == want
        assert deserialize_message(raw, DiagnosticArray) == messages.diagnostic_array(
            NS, name, message, values, b'\x01', hardware_id)


def test_diagnostic_array_bytes_are_the_message_rclpy_would_send():
    from diagnostic_msgs.msg import DiagnosticArray
    from diagnostic_msgs.msg import DiagnosticStatus
    for values, level in (({}, DiagnosticStatus.OK), ({'a': 1, 'bb': 'ccc', 'ü': 2.5},
                                                     DiagnosticStatus.WARN)):
        for text in ('', 'x', 'lost', 'episode 3 TTI 99'):
            raw = cdr.diagnostic_array_bytes(NS, 'downlink', text, values, level, 'hw')
            want = messages.diagnostic_array(NS, 'downlink', text, values, level, 'hw')
            assert deserialize_message(raw, DiagnosticArray) == want
            assert cdr.diagnostic_statuses(raw, 'x')[1] == [
                (level[0], 'downlink', text, 'hw', {k: str(v) for k, v in values.items()})]
