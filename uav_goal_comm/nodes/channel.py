"""channel: the lossy downlink with proactive repetition and ACK/NACK (the core
``DownlinkChannel`` with B = 1 and its own stream).

For TTI k it takes the UAV position at the TTI start (uav/pose) and the BS's command
(bs/command: velocity, K_max), decides every repetition's fate with the core channel, and
publishes the command as the UAV receives it with its decode time (channel/command) and the
per-repetition ACK/NACK (channel/ack) for the BS and the metrics.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import TwistStamped
import numpy as np

from uav_goal_comm.core.actions import ActionSpace
from uav_goal_comm.core.channel import DownlinkChannel
from uav_goal_comm.core.rng import stream

from . import cdr
from . import messages
from . import protocol
from .common import Participant
from .common import run_node


class ChannelNode(Participant):
    role = 'channel'

    def __init__(self, node_name: str | None = None, **kwargs):
        super().__init__(node_name, **kwargs)
        self.channel = DownlinkChannel(self.scenario, stream(self.scenario.seed, 'channel'))
        # resumed: the stream as it is after transmitting TTIs 0 .. first_tti - 1
        self.channel.skip_ttis(self.first_tti)
        self.velocity_low_mps, self.velocity_high_mps = ActionSpace(
            self.scenario.actions).velocity_bounds_mps()
        self.k_cap = self.scenario.k_cap
        self.command_pub = self.publisher('channel_command', TwistStamped)
        self.ack_pub = self.publisher('channel_ack', DiagnosticArray)
        self.command_writer = cdr.TWIST_STAMPED.writer(messages.twist_stamped(0, (0.0,) * 3,
                                                                              0.0))
        self.subscription('uav_pose', PoseStamped, self._on_pose, raw=True)
        self.subscription('bs_command', TwistStamped, self._on_command, raw=True)
        self.inbox = protocol.Inbox(('uav_pose', 'bs_command'))
        self._expect(self.first_tti)

    def _expect(self, k: int) -> None:
        self.inbox.expect('uav_pose', k)
        self.inbox.expect('bs_command', k)

    def _take(self, key: str, raw: bytes, layout, parse) -> None:
        k = self.take_raw(key, raw, layout, parse)
        if k is not None and self.inbox.ready():
            self._transmit(k)

    def _on_pose(self, raw: bytes) -> None:
        self._take('uav_pose', raw, cdr.POSE_STAMPED,
                   lambda block: protocol.finite_vector(block[0, :3], 3, 'uav/pose'))

    def _on_command(self, raw: bytes) -> None:
        self._take('bs_command', raw, cdr.TWIST_STAMPED, lambda block: protocol.check_command(
            block[0, :3], float(block[0, 3]), self.velocity_low_mps, self.velocity_high_mps,
            self.k_cap))

    def _transmit(self, k: int) -> None:
        position = self.inbox.value('uav_pose')
        velocity, k_max = self.inbox.value('bs_command')
        outcome = self.channel.transmit(position[None, :], np.array([k_max], dtype=np.int64))
        repetition = outcome.repetition
        decode_time_s = float(repetition.decode_time_s[0])
        ns = self.tti_clock.stamp_ns(k)
        self.command_writer.block[0, :3] = velocity
        self.command_writer.block[0, 3] = decode_time_s
        self.command_pub.publish(self.command_writer.bytes(ns))
        sent = repetition.sent[0]
        fields = messages.ack_fields(decode_time_s, repetition.ack[0][sent].tolist(), k_max)
        self.ack_pub.publish(cdr.diagnostic_array_bytes(ns, messages.ACK_STATUS, *fields))
        self._expect(k + 1)
        self.closed(k)


def main(args=None) -> int:
    return run_node(ChannelNode, args)
