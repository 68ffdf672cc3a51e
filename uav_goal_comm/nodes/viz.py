"""viz: ``visualization_msgs/MarkerArray`` on ``viz/markers`` for RViz or Foxglove: the BS
(green cube), the UAV (blue sphere), the target (red sphere) and the d_th circle around the
target (grey line strip), in the ``world`` frame, metres.

An observer, off the lock-step path: no node waits for its messages, it only reads ``uav/pose`` and
``target/odom`` (the positions at the start of each TTI) and publishes at most ``rate_hz``
times per wall second (the latest poses), so it does not slow the run down. run_all.sh
starts it with ``--viz`` (off by default).

So that even a run of a second is drawn (and recorded), run_all.sh --viz makes the publishers
of the poses wait for viz (their parameter ``viz_subscribers``), and with --record viz reads
the poses only once the recorder is subscribed to ``viz/markers`` (``markers_subscribers``):
the graph then starts only after both links exist.
"""

from __future__ import annotations

import math
import sys
import time

from geometry_msgs.msg import Point
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from visualization_msgs.msg import Marker
from visualization_msgs.msg import MarkerArray

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.config import ScenarioError

from . import protocol
from .observer import run_observer

#: the observer reads only the latest pose; depth 1, so it never holds the publishers back
VIZ_INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                           reliability=ReliabilityPolicy.BEST_EFFORT)
CIRCLE_POINTS = 48


def markers(bs_m, uav_m, target_m, d_th_m: float, stamp, frame_id: str = 'world') -> list:
    """The four markers (ids 0..3 of namespace uav_goal_comm) for one instant."""
    def marker(marker_id, kind, position, scale, rgb):
        m = Marker()
        m.header.stamp, m.header.frame_id = stamp, frame_id
        m.ns, m.id, m.type, m.action = 'uav_goal_comm', marker_id, kind, Marker.ADD
        m.pose.position = Point(x=float(position[0]), y=float(position[1]),
                                z=float(position[2]))
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = float(scale)
        m.color.r, m.color.g, m.color.b, m.color.a = (*rgb, 1.0)
        return m
    bs = marker(0, Marker.CUBE, bs_m, 2.0, (0.13, 0.53, 0.2))
    uav = marker(1, Marker.SPHERE, uav_m, 0.5, (0.27, 0.47, 0.67))
    target = marker(2, Marker.SPHERE, target_m, 0.5, (0.8, 0.2, 0.07))
    circle = marker(3, Marker.LINE_STRIP, target_m, 0.05, (0.47, 0.47, 0.47))
    circle.points = [Point(x=d_th_m * math.cos(2 * math.pi * i / CIRCLE_POINTS),
                           y=d_th_m * math.sin(2 * math.pi * i / CIRCLE_POINTS), z=0.0)
                     for i in range(CIRCLE_POINTS + 1)]
    return [bs, uav, target, circle]


class Viz(Node):
    role = 'viz'

    def __init__(self, **kwargs):
        super().__init__('viz', **kwargs)
        scenario_file = self.declare_parameter('scenario_file', '').value
        overrides = self.declare_parameter('scenario_overrides', ['']).value
        self.rate_hz = self.declare_parameter('rate_hz', 25.0).value
        if not (0 < self.rate_hz <= 1000):
            raise ValueError(f'parameter rate_hz: {self.rate_hz} is not in (0, 1000]')
        #: subscribers of viz/markers (run_all.sh --record: the recorder) to wait for before
        #: reading the poses
        self.markers_subscribers = self.declare_parameter('markers_subscribers', 0).value
        if not (0 <= self.markers_subscribers <= 16):
            raise ValueError(f'parameter markers_subscribers: {self.markers_subscribers} is '
                             'not in [0, 16]')
        scenario = load_scenario(scenario_file or None, [o for o in overrides if o])
        self.bs_m = scenario.geometry.bs_position_m
        self.d_th_m = scenario.task.distance_threshold_m
        self.uav = self.target = self.stamp = None
        self._last_s = 0.0
        self.published = 0
        self.pub = self.create_publisher(MarkerArray, 'viz/markers', 10)
        self.reading = False
        self._wait_timer = self.create_timer(0.05, self._read_when_heard)
        self._read_when_heard()

    def _read_when_heard(self) -> None:
        """Subscribe to the poses once viz/markers has its markers_subscribers."""
        if self.reading or self.pub.get_subscription_count() < self.markers_subscribers:
            return
        self.reading = True
        self.destroy_timer(self._wait_timer)
        self.create_subscription(PoseStamped, protocol.TOPICS['uav_pose'].name,
                                 self._on_uav, VIZ_INPUT_QOS)
        self.create_subscription(Odometry, protocol.TOPICS['target_odom'].name,
                                 self._on_target, VIZ_INPUT_QOS)
        self.get_logger().info(f'viz/markers has {self.pub.get_subscription_count()} '
                               'subscribers; reading the poses')

    def _on_uav(self, msg: PoseStamped) -> None:
        p = msg.pose.position
        self.uav, self.stamp = (p.x, p.y, p.z), msg.header.stamp
        self._maybe_publish()

    def _on_target(self, msg: Odometry) -> None:
        p = msg.pose.pose.position
        self.target = (p.x, p.y, p.z)
        self._maybe_publish()

    def _maybe_publish(self) -> None:
        now = time.monotonic()
        if self.uav is None or self.target is None or now - self._last_s < 1.0 / self.rate_hz:
            return
        self._last_s = now
        self.pub.publish(MarkerArray(markers=markers(self.bs_m, self.uav, self.target,
                                                     self.d_th_m, self.stamp)))
        self.published += 1


def main(args=None) -> int:
    return run_observer('viz', Viz, (ScenarioError, ValueError), args)


if __name__ == '__main__':
    sys.exit(main())
