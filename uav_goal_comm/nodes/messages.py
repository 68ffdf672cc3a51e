"""QoS profiles and conversions between core arrays and standard ROS 2 messages.

Every number crosses the graph as a float64 message field (or, in DiagnosticArray values,
as its ``repr``, which converts back to the same float64), so the ROS run and the in-process
core run see bit-identical inputs. Field meanings are in docs/ros_graph.md (topic table).
"""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from geometry_msgs.msg import Pose
from geometry_msgs.msg import PoseArray
from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from std_msgs.msg import Header

from . import protocol

#: Inside the emulation: nothing may be lost or overwritten (the emulated channel is the only
#: loss). The lock-step keeps at most one message per topic in flight, so KEEP_ALL stays small.
LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
#: Handshakes repeated until seen (ready) and observer topics (metrics, diagnostics).
OBSERVER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
#: /clock: rclpy's TimeSource subscribes BEST_EFFORT depth 1; a RELIABLE writer serves it and
#: also `ros2 topic echo /clock` with its default (RELIABLE) profile.
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)

#: frame of every position (the scenario's world frame, BS at its geometry.bs_position_m)
WORLD_FRAME = 'world'


def stamp(ns: int) -> Time:
    sec, nanosec = protocol.ns_to_stamp(ns)
    return Time(sec=sec, nanosec=nanosec)


def stamp_ns(header: Header) -> int:
    return protocol.stamp_to_ns(header.stamp.sec, header.stamp.nanosec)


def header(ns: int, frame_id: str = WORLD_FRAME) -> Header:
    return Header(stamp=stamp(ns), frame_id=frame_id)


def _pose(position) -> Pose:
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in position)
    pose.orientation.w = 1.0
    return pose


def position_of(pose: Pose, what: str) -> np.ndarray:
    p = pose.position
    return protocol.finite_vector((p.x, p.y, p.z), 3, what)


def pose_stamped(ns: int, position) -> PoseStamped:
    return PoseStamped(header=header(ns), pose=_pose(position))


def odometry(ns: int, position, velocity_mps) -> Odometry:
    msg = Odometry(header=header(ns), child_frame_id='target')
    msg.pose.pose = _pose(position)
    msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.linear.z = (
        float(v) for v in velocity_mps)
    return msg


def odometry_velocity(msg: Odometry) -> np.ndarray:
    v = msg.twist.twist.linear
    return protocol.finite_vector((v.x, v.y, v.z), 3, 'target velocity')


def pose_array(ns: int, positions) -> PoseArray:
    return PoseArray(header=header(ns), poses=[_pose(p) for p in positions])


def pose_array_positions(msg: PoseArray, count: int, what: str) -> np.ndarray:
    """(count, 3) float64 positions; ValueError if the count is wrong or a value non-finite."""
    if len(msg.poses) != count:
        raise ValueError(f'{what}: expected {count} poses, got {len(msg.poses)}')
    out = np.array([(p.position.x, p.position.y, p.position.z) for p in msg.poses],
                   dtype=np.float64).reshape(count, 3)
    if not np.isfinite(out).all():
        raise ValueError(f'{what}: non-finite position in {out.tolist()}')
    return out


def twist_stamped(ns: int, velocity_mps, angular_x: float) -> TwistStamped:
    """bs/command (angular.x = K_max) and channel/command (angular.x = decode time, s)."""
    msg = TwistStamped(header=header(ns, frame_id=''))
    msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = (float(v) for v in velocity_mps)
    msg.twist.angular.x = float(angular_x)
    return msg


def twist_linear(msg: TwistStamped) -> tuple[float, float, float]:
    v = msg.twist.linear
    return (v.x, v.y, v.z)


def diagnostic_array(ns: int, name: str, message: str, values: dict,
                     level: bytes = DiagnosticStatus.OK, hardware_id: str = '') -> DiagnosticArray:
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    return DiagnosticArray(header=header(ns, frame_id=''), status=[status])


def diagnostic_values(msg: DiagnosticArray, name: str) -> dict[str, str]:
    for status in msg.status:
        if status.name == name:
            return {kv.key: kv.value for kv in status.values}
    raise ValueError(f'no status named {name!r} in the DiagnosticArray')


# channel/ack ---------------------------------------------------------------------------

ACK_STATUS = 'downlink'


def ack_message(ns: int, decode_time_s: float, ack, k_max: int) -> DiagnosticArray:
    """ACK/NACK of every repetition sent in TTI k (in order) and the decode time."""
    return diagnostic_array(ns, ACK_STATUS, *ack_fields(decode_time_s, ack, k_max))


def ack_fields(decode_time_s: float, ack, k_max: int) -> tuple[str, dict, bytes]:
    """(message, values, level) of the channel/ack status."""
    decoded = math.isfinite(decode_time_s)
    values = {
        'decoded': 'true' if decoded else 'false',
        'decode_time_s': protocol.float_text(decode_time_s),
        'transmissions': len(ack),
        'k_max': int(k_max),
        'ack': ','.join('ACK' if a else 'NACK' for a in ack),
    }
    level = DiagnosticStatus.OK if decoded else DiagnosticStatus.WARN
    return 'decoded' if decoded else 'lost', values, level


def parse_ack(msg: DiagnosticArray, k_cap: int) -> dict:
    """The fields of a channel/ack message, checked for consistency."""
    return parse_ack_values(diagnostic_values(msg, ACK_STATUS), k_cap)


def parse_ack_values(values: dict[str, str], k_cap: int) -> dict:
    """``parse_ack`` of the values of the channel/ack status."""
    try:
        decode_time = float(values['decode_time_s'])
        transmissions = int(values['transmissions'])
        k_max = int(values['k_max'])
        ack_text = values['ack']
        decoded_text = values['decoded']
    except (KeyError, ValueError) as exc:
        raise ValueError(f'malformed channel/ack values {values}: {exc}') from None
    ack = [a == 'ACK' for a in ack_text.split(',')] if ack_text else []
    if ack_text and not set(ack_text.split(',')) <= {'ACK', 'NACK'}:
        raise ValueError(f'channel/ack: ack must be ACK/NACK items, got {ack_text!r}')
    decoded = math.isfinite(decode_time)
    if not 1 <= k_max <= k_cap or not 1 <= transmissions <= k_max or len(ack) != transmissions \
            or decoded != (decoded_text == 'true') or decoded != any(ack) or \
            math.isnan(decode_time) or decode_time < 0:
        raise ValueError(f'inconsistent channel/ack values {values}')
    return {'decoded': bool(decoded), 'decode_time_s': decode_time,
            'transmissions': transmissions, 'k_max': k_max, 'ack': ack}
