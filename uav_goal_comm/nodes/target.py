"""target: the target trajectory (the core target model with B = 1 and its own stream).

It depends on nothing, so from the start of the run it goes ahead on its own, at most
protocol.TARGET_LEAD_TTIS TTIs ahead of the last TTI the metrics node closed (metrics/tti is
its credit): for TTI k it publishes its pose at the TTI start with the velocity it will fly
(target/odom), flies the TTI and publishes the L sub-sample positions (target/subsamples).
At the first TTI of every episode it resets exactly as ``BatchEnv.reset()`` does (the
stream continues; the reset draws the first velocity).
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Odometry

from uav_goal_comm.core.rng import stream
from uav_goal_comm.core.target import make_target

from . import cdr
from . import messages
from . import protocol
from .common import Participant
from .common import run_node


class TargetNode(Participant):
    role = 'target'

    def __init__(self, node_name: str | None = None, **kwargs):
        super().__init__(node_name, **kwargs)
        # the constructor draws once, like BatchEnv's, before the first reset() draws again
        self.target = make_target(self.scenario, 1, stream(self.scenario.seed, 'target'))
        # resumed: the stream as it is after the episodes before first_tti (an episode start)
        self.target.skip_episodes(self.first_tti // self.tti_clock.episode_ttis,
                                  self.tti_clock.episode_ttis)
        self.odom_pub = self.publisher('target_odom', Odometry)
        self.odom_writer = cdr.ODOMETRY.writer(messages.odometry(0, (0.0,) * 3, (0.0,) * 3))
        self.subsamples_writer = cdr.POSE_ARRAY.writer(messages.pose_array(
            0, [(0.0, 0.0, 0.0)] * self.scenario.timing.subsamples_per_tti))
        self.subsamples_pub = self.publisher('target_subsamples', PoseArray)
        self.subscription('metrics_tti', DiagnosticArray, self._on_credit, raw=True)
        self.inbox = protocol.Inbox(('metrics_tti',))
        self.inbox.expect('metrics_tti', self.first_tti)
        self.k = self.first_tti  # the next TTI to fly
        self.lead_ttis = protocol.TARGET_LEAD_TTIS

    def on_start(self) -> None:
        self._go_ahead()

    def _go_ahead(self) -> None:
        """Fly and publish every TTI up to the credit."""
        limit = min(self.progress_k + self.lead_ttis, self.total_ttis)
        while self.k < limit:
            k = self.k
            ns = self.tti_clock.stamp_ns(k)
            if k % self.tti_clock.episode_ttis == 0:
                self.target.reset()
            self.odom_writer.put(0, self.target.position_m[0].tolist())
            self.odom_writer.put(cdr.ODOMETRY_LINEAR.start, self.target.velocity_mps[0].tolist())
            self.odom_pub.publish(self.odom_writer.bytes(ns))
            # the scalar B = 1 path of the core target model (bit-identical to step)
            subsamples = self.target.step_one()
            self.subsamples_writer.put_rows(subsamples)
            self.subsamples_pub.publish(self.subsamples_writer.bytes(ns))
            self.k = k + 1

    def _on_credit(self, raw: bytes) -> None:
        k = self.take_diagnostic('metrics_tti', raw, 'tti', self._check_tti)
        if k is None:
            return
        self.inbox.expect('metrics_tti', k + 1)
        self.closed(k)
        if self.total_ttis is not None:
            self._go_ahead()

    def _check_tti(self, values: dict[str, str], k: int) -> None:
        """ValueError unless ``values`` are the metrics record of TTI k."""
        try:
            named = (int(values['episode']), int(values['tti']))
        except (KeyError, ValueError) as exc:
            raise ValueError(f'metrics/tti without a valid episode and tti: {exc}') from None
        if named != self.tti_clock.split(k):
            raise ValueError(f'metrics/tti stamped for TTI {k} names episode {named[0]} TTI '
                             f'{named[1]}')

def main(args=None) -> int:
    return run_node(TargetNode, args)
