"""uav: the UAV kinematics (the core ``UavKinematics`` with B = 1).

On sim/open for TTI k it publishes its position at the TTI start (uav/pose); when the
downlink's verdict for TTI k arrives (channel/command: the command and its decode time,
+inf if no repetition decoded) it flies the TTI and publishes the L sub-sample positions
(uav/subsamples). At the first TTI of every episode it resets like ``BatchEnv.reset()``.
"""

from __future__ import annotations

import math

from geometry_msgs.msg import PoseArray
from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import TwistStamped
import numpy as np
from std_msgs.msg import Header

from uav_goal_comm.core.kinematics import UavKinematics

from . import messages
from . import protocol
from .common import Participant
from .common import run_node


class UavNode(Participant):
    role = 'uav'

    def __init__(self, node_name: str | None = None, **kwargs):
        super().__init__(node_name, **kwargs)
        self.uav = UavKinematics(self.scenario, 1)
        self.tti_s = self.scenario.timing.tti_s
        self.pose_pub = self.publisher('uav_pose', PoseStamped)
        self.subsamples_writer = messages.PoseArrayWriter(
            self.scenario.timing.subsamples_per_tti)
        self.subsamples_pub = self.publisher('uav_subsamples', PoseArray)
        self.subscription('open', Header, self._on_open)
        self.subscription('channel_command', TwistStamped, self._on_command)
        self.inbox = protocol.Inbox(('open', 'channel_command'))
        self.inbox.expect('open', 0)

    def _index(self, key: str, header: Header) -> int | None:
        try:
            return self.tti_clock.index(messages.stamp_ns(header))
        except ValueError as exc:
            self.reject(key, str(exc))
            return None

    def _on_open(self, msg: Header) -> None:
        k = self._index('open', msg)
        if k is None:
            return
        problem = self.inbox.offer('open', k, msg)
        if problem:
            self.reject('open', problem)
            return
        self.accept('open')
        self.inbox.expect('open', None)
        if k % self.tti_clock.episode_ttis == 0:
            self.uav.reset()
        self.pose_pub.publish(messages.pose_stamped(self.tti_clock.stamp_ns(k),
                                                    self.uav.position_m[0]))
        self.inbox.expect('channel_command', k)

    def _on_command(self, msg: TwistStamped) -> None:
        k = self._index('channel_command', msg.header)
        if k is None:
            return
        try:
            velocity = protocol.finite_vector(messages.twist_linear(msg), 3, 'velocity_mps')
            decode_time_s = msg.twist.angular.x
            if math.isnan(decode_time_s) or not 0.0 <= decode_time_s:
                raise ValueError(f'decode time {decode_time_s!r} s is not in [0, inf]')
            if math.isfinite(decode_time_s) and decode_time_s > self.tti_s:
                raise ValueError(f'decode time {decode_time_s!r} s is after the TTI end')
        except ValueError as exc:
            self.reject('channel_command', str(exc))
            return
        problem = self.inbox.offer('channel_command', k, msg)
        if problem:
            self.reject('channel_command', problem)
            return
        self.accept('channel_command')
        subsamples = self.uav.step(velocity[None, :], np.array([decode_time_s]))
        self.subsamples_pub.publish(self.subsamples_writer.fill(self.tti_clock.stamp_ns(k),
                                                        subsamples[0]))
        self.inbox.expect('channel_command', None)
        self.inbox.expect('open', k + 1)
        self.done(k)


def main(args=None) -> int:
    return run_node(UavNode, args)
