"""recorder: writes every topic of the run into a rosbag2 bag (metadata.yaml + MCAP), as
``ros2 bag record -s mcap`` would (rosbag2 itself is not on PyPI).

It is an observer, off the lock-step path: no participant waits for its messages, and it
takes the serialized CDR bytes (``raw=True``) without deserializing them. Its one
publication is ``sim/recorder`` (protocol.RECORDER_READY): while every subscription has
matched the publishers ``protocol.TOPICS`` names, it announces so, and the clock starts the
run only after that (with ``extra_subscribers`` set), so the bag misses nothing.
The topics are those of ``protocol.TOPICS`` (plus any ``extra_topics``), under the node's
namespace. run_all.sh starts it before the simulation. Once ``sim/status`` says the run
finished or aborted (unless ``stop_after_abort`` is false: run_all.sh --respawn may resume
it), it goes on until no message has come for ``quiet_s`` wall seconds (it may lag behind the
graph on a loaded machine: its queue is drained first), then closes the bag, writes
``metadata.yaml`` and exits; SIGINT / SIGTERM do the same at once.
"""

from __future__ import annotations

import importlib
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Header

from uav_goal_comm.bag import BagError
from uav_goal_comm.bag import BagWriter
from uav_goal_comm.bag import qos_dict

from . import messages
from . import protocol
from .common import steady_clock
from .observer import run_observer

#: what the recorder asks for: it matches every RELIABLE publisher and loses nothing
RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)


#: with stop_after_abort false: after an 'aborted', wall s without any message (no resumed
#: run) after which the recorder closes the bag anyway
RESUME_WAIT_S = 60.0


def message_class(type_name: str):
    """'geometry_msgs/msg/PoseStamped' -> the rclpy message class."""
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def _policy_name(policy) -> str:
    return policy.name.lower()


def offered_qos(profile) -> dict:
    """A publisher's QoS as the graph reports it, in the metadata.yaml form (the graph knows no
    history and depth of a remote endpoint: 'unknown' and 0, as ``ros2 bag record`` writes)."""
    return qos_dict(
        _policy_name(profile.reliability), _policy_name(profile.durability),
        _policy_name(profile.history), profile.depth, deadline_ns=profile.deadline.nanoseconds,
        lifespan_ns=profile.lifespan.nanoseconds, liveliness=_policy_name(profile.liveliness),
        liveliness_lease_duration_ns=profile.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions)


class Recorder(Node):
    role = 'recorder'

    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)
        bag_dir = self.declare_parameter('bag_dir', '').value
        extra = self.declare_parameter('extra_topics', ['']).value
        self.quiet_s = self.declare_parameter('quiet_s', 1.0).value
        #: false under run_all.sh --respawn: an aborted run may be resumed (the bag then goes
        #: on; run_all.sh stops the recorder if the run is not resumed)
        self.stop_after_abort = self.declare_parameter('stop_after_abort', True).value
        self._aborted = False  # an 'aborted' was seen (and stop_after_abort is false)
        if not bag_dir:
            raise BagError('parameter bag_dir is empty: where should the bag go?')
        topics = {t.name: t.type_name for t in protocol.TOPICS.values()}
        #: topic name -> publishers to match before announcing (extra topics: none waited for)
        wanted = {t.name: len(t.publishers) for t in protocol.TOPICS.values()}
        for item in extra:
            if item:
                name, _, type_name = item.partition(':')
                if not type_name:
                    raise BagError(f'extra_topics item {item!r}: want name:pkg/msg/Type')
                topics[name] = type_name
        self.bag = BagWriter(bag_dir)
        self._resolved = {}
        self._qos_known = set()
        self._status_topic = self.resolve_topic_name(protocol.TOPICS['status'].name)
        self.run_over = False
        self.done = False
        self._last_message_s = time.monotonic()
        self.create_timer(0.1, self._check_done, clock=steady_clock())
        self._matching = []  # (subscription, resolved name, publishers wanted)
        for name, type_name in topics.items():
            resolved = self.resolve_topic_name(name)
            self._resolved[resolved] = name
            self.bag.add_topic(resolved, type_name, [])
            sub = self.create_subscription(
                message_class(type_name), name,
                lambda data, topic=resolved: self._on_message(topic, data), RECORD_QOS, raw=True)
            if wanted.get(name):
                self._matching.append((sub, resolved, wanted[name]))
        self.matched = False  # every subscription has matched its publishers (now)
        self._ready_pub = self.create_publisher(Header, protocol.RECORDER_READY.name,
                                                messages.OBSERVER_QOS)
        self.create_timer(protocol.RECORDER_ANNOUNCE_PERIOD_S, self._announce,
                          clock=steady_clock())
        self.get_logger().info(f'recording {len(topics)} topics into {bag_dir}')

    def unmatched(self) -> list[str]:
        """The subscriptions that have matched fewer publishers than the protocol puts there
        (matched on this reader's side: what a publisher's count cannot tell)."""
        counts = [(topic, sub.get_publisher_count(), want) for sub, topic, want in self._matching]
        return [f'{topic}: {got}/{want} publishers' for topic, got, want in counts if got < want]

    def _announce(self) -> None:
        if self.run_over:  # nothing more to start
            return
        missing = self.unmatched()
        if missing:
            if self.matched:
                self.get_logger().info('fewer publishers than the protocol names (the run '
                                       f'ended, or nodes restart): {", ".join(missing)}')
            else:
                self.get_logger().info(f'waiting for publishers: {", ".join(missing)}',
                                       throttle_duration_sec=5.0)
            self.matched = False
            return
        if not self.matched:
            self.matched = True
            self.get_logger().info('every subscription has matched its publishers; '
                                   f'announcing it on {protocol.RECORDER_READY.name}')
        self._ready_pub.publish(Header(frame_id=self.get_fully_qualified_name()))

    def _check_done(self) -> None:
        quiet_s = time.monotonic() - self._last_message_s
        if self.run_over and quiet_s >= self.quiet_s:
            self.done = True
        # not resumed after all (run_all.sh gone without stopping it): do not record forever
        if self._aborted and quiet_s >= RESUME_WAIT_S:
            self.done = True

    def _on_message(self, topic: str, data: bytes) -> None:
        now_ns = time.time_ns()
        self._last_message_s = time.monotonic()
        if topic == self._status_topic:
            status = deserialize_message(data, DiagnosticArray).status
            ends = ('finished', 'aborted') if self.stop_after_abort else ('finished',)
            if status and status[0].message.startswith(ends) and not self.run_over:
                self.run_over = True
                self.get_logger().info(
                    f'the run is over ({status[0].message!r} on sim/status): closing the bag '
                    f'after {self.quiet_s:g} s without a message')
            self._aborted = bool(status) and status[0].message.startswith('aborted')
        if topic not in self._qos_known:  # the publishers' offered QoS, while they exist
            self._qos_known.add(topic)
            infos = self.get_publishers_info_by_topic(topic)
            self.bag.set_qos(topic, [offered_qos(i.qos_profile) for i in infos],
                             str(infos[0].topic_type_hash) if infos else '')
        self.bag.write(topic, data, now_ns)

    def close(self) -> None:
        path = self.bag.close()
        counts = self.bag.counts()
        # printed: after SIGINT the context (and /rosout) is gone
        print(f'recorder: bag closed: {sum(counts.values())} messages on '
              f'{sum(1 for c in counts.values() if c)} topics, {path}', flush=True)


def main(args=None) -> int:
    return run_observer('recorder', Recorder, (BagError,), args, done=lambda node: node.done,
                        close=lambda node: node.close())


if __name__ == '__main__':
    sys.exit(main())
