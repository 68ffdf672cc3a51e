"""target: the target trajectory (the core target model with B = 1 and its own stream).

On sim/open for TTI k it publishes its pose at the TTI start with the velocity it will fly
(target/odom), flies the TTI and publishes the L sub-sample positions (target/subsamples).
At the first TTI of every episode it resets exactly as ``BatchEnv.reset()`` does (the
stream continues; the reset draws the first velocity).
"""

from __future__ import annotations

from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Odometry
from std_msgs.msg import Header

from uav_goal_comm.core.rng import stream
from uav_goal_comm.core.target import make_target

from . import messages
from .common import Participant
from .common import run_node


class TargetNode(Participant):
    role = 'target'

    def __init__(self, node_name: str | None = None, **kwargs):
        super().__init__(node_name, **kwargs)
        # the constructor draws once, like BatchEnv's, before the first reset() draws again
        self.target = make_target(self.scenario, 1, stream(self.scenario.seed, 'target'))
        self.odom_pub = self.publisher('target_odom', Odometry)
        self.subsamples_writer = messages.PoseArrayWriter(
            self.scenario.timing.subsamples_per_tti)
        self.subsamples_pub = self.publisher('target_subsamples', PoseArray)
        self.subscription('open', Header, self._on_open)
        self.k = 0  # the TTI whose sim/open this node expects

    def _on_open(self, msg: Header) -> None:
        try:
            k = self.tti_clock.index(messages.stamp_ns(msg))
        except ValueError as exc:
            self.reject('open', str(exc))
            return
        if k != self.k:
            self.reject('open', f'stamped for TTI {k}, expected TTI {self.k}')
            return
        self.accept('open')
        ns = self.tti_clock.stamp_ns(k)
        if k % self.tti_clock.episode_ttis == 0:
            self.target.reset()
        self.odom_pub.publish(messages.odometry(ns, self.target.position_m[0],
                                                self.target.velocity_mps[0]))
        subsamples = self.target.step()
        self.subsamples_pub.publish(self.subsamples_writer.fill(ns, subsamples[0]))
        self.k = k + 1
        self.done(k)


def main(args=None) -> int:
    return run_node(TargetNode, args)
