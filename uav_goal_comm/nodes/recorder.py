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

Time: every message's log time is the run's sim time, so the bag's clock is the one of
the header stamps (``ros2 bag play --clock`` publishes it): for the topics of
``protocol.TOPICS`` (each of their types starts with a builtin_interfaces/Time: a header
stamp, /clock's clock; tf: its first transform's header stamp) that time; for a message
stamped before t_0 (a sim/ready heartbeat before the start, stamped 0) and for the
``extra_topics`` (no stamp to read), the latest sim time recorded so far (t_0 =
protocol.RUN_EPOCH_NS at first). The wall time it was received is kept as each message's
MCAP publish time.

A topic on which only publishers outside the run remain (a stray ``ros2 topic pub``: none
of the writers the guarded topics had when the run started) does not keep it waiting: its
messages are recorded, but its quiet is not waited for. The warning at the close names
them; a stray whose node name rmw has not resolved yet is looked up again for up to
STRAY_NAME_WAIT_S first.

It believes ``sim/status`` only from the clock's writer: a status must be the clock's next
publication (the message info's number; 'running' numbered 1 is a new clock: a resumed
graph) and in the clock's words ('running', 'finished' with the TTIs 'running' announced,
'aborted: ...'), so a forged 'finished' or 'aborted' is recorded but does not end the
bag. A recorder that joined after the first statuses (one started by hand, not waited for)
believes the first it hears if sim/status has one publisher then.
"""

from __future__ import annotations

import importlib
import struct
import sys
import time

from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Header
from uav_goal_comm_interfaces.msg import RunStatus

from uav_goal_comm.graph import protocol
from uav_goal_comm.graph.bag import BagError
from uav_goal_comm.graph.bag import BagWriter
from uav_goal_comm.graph.bag import qos_dict
from uav_goal_comm.nodes import messages
from uav_goal_comm.nodes.executors import steady_clock
from uav_goal_comm.nodes.observer import run_observer
from uav_goal_comm.nodes.sim_node import command_line_wins
from uav_goal_comm.nodes.sim_node import with_message_info

_STAMP = struct.Struct('<iI')  # builtin_interfaces/Time, little-endian CDR

#: what the recorder asks for: it matches every RELIABLE publisher and loses nothing
RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)


#: with stop_after_abort false: after an 'aborted', wall s without any message (no resumed
#: run) after which the recorder closes the bag anyway
RESUME_WAIT_S = 60.0
#: wall s a closing recorder looks again for the node name of a stray publisher that rmw has
#: not resolved yet (protocol.UNKNOWN_NODE_NAME: its participant's discovery information is
#: still to come), so that the warning names it; then it closes the bag anyway
STRAY_NAME_WAIT_S = 2.0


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
        command_line_wins(self)
        def fixed(description):
            return ParameterDescriptor(read_only=True, description=description)
        bag_dir = self.declare_parameter('bag_dir', '', fixed(
            'directory of the bag (metadata.yaml + MCAP); must not hold files yet')).value
        extra = self.declare_parameter('extra_topics', [''], fixed(
            "more topics to record, 'name:pkg/msg/Type' each")).value
        # honoured when set (ros2 param set /recorder quiet_s 3.0): _on_set
        self.quiet_s = self.declare_parameter('quiet_s', 1.0, ParameterDescriptor(
            description='wall s without a message from the run, once it is over, before the '
            'bag is closed (settable)')).value
        self._check_quiet_s(self.quiet_s, startup=True)
        self.add_on_set_parameters_callback(self._on_set)
        #: false under run_all.sh --respawn: an aborted run may be resumed (the bag then goes
        #: on; run_all.sh stops the recorder if the run is not resumed)
        self.stop_after_abort = self.declare_parameter('stop_after_abort', True, fixed(
            "close the bag after an 'aborted' too (false: a resumed run may go on)")).value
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
        #: the topics whose messages carry a stamp (those of the protocol) -> its offset in
        #: the CDR bytes: after the encapsulation (4), for tf after the transforms' count too
        #: (its first transform's header), and the latest sim time recorded (the log time of
        #: what has none)
        self._stamped = {self.resolve_topic_name(t.name): 8 if key == 'tf' else 4
                         for key, t in protocol.TOPICS.items()}
        self._sim_ns = protocol.RUN_EPOCH_NS
        self.run_over = False
        self.done = False
        self._unnamed_since: float | None = None  # since when a stray's name is unresolved
        self._last_message_s = time.monotonic()
        self._last_on: dict[str, float] = {}  # resolved topic -> when it last had a message
        #: (namespace, node) of the publishers on the guarded topics when the run started
        self._run_writers: set[tuple[str, str]] = set()
        self._status_publication = 0  # the number of the clock's last status believed
        #: the graph lost publishers (a restart, the run's end) since the last status
        #: believed: only then can a 'running' numbered 1 be a new (resumed) clock's
        self._graph_broke = False
        self._run_ttis: str | None = None  # the TTIs its 'running' announced
        self.create_timer(0.1, self._check_done, clock=steady_clock())
        self._matching = []  # (subscription, resolved name, publishers wanted)
        for name, type_name in topics.items():
            resolved = self.resolve_topic_name(name)
            self._resolved[resolved] = name
            self.bag.add_topic(resolved, type_name, [])
            sub = self.create_subscription(
                message_class(type_name), name,
                lambda data, info=None, topic=resolved: self._on_message(topic, data, info),
                RECORD_QOS, raw=True)
            if resolved == self._status_topic:
                with_message_info(sub)
            if wanted.get(name):
                self._matching.append((sub, resolved, wanted[name]))
        self.matched = False  # every subscription has matched its publishers (now)
        self._ready_pub = self.create_publisher(Header, protocol.RECORDER_READY.name,
                                                messages.OBSERVER_QOS)
        self.create_timer(protocol.RECORDER_ANNOUNCE_PERIOD_S, self._announce,
                          clock=steady_clock())
        self.get_logger().info(f'recording {len(topics)} topics into {bag_dir}')

    @staticmethod
    def _check_quiet_s(value, startup: bool = False) -> str:
        problem = '' if isinstance(value, float) and 0 <= value <= 3600 else \
            f'quiet_s must be a double in [0, 3600], got {value!r}'
        if problem and startup:
            raise BagError(f'parameter {problem}')
        return problem

    def _on_set(self, parameters) -> SetParametersResult:
        """quiet_s takes effect at once; the others are read-only (rclpy refuses them)."""
        for parameter in parameters:
            if parameter.name == 'quiet_s':
                problem = self._check_quiet_s(parameter.value)
                if problem:
                    return SetParametersResult(successful=False, reason=problem)
        for parameter in parameters:
            if parameter.name == 'quiet_s':
                self.quiet_s = parameter.value
                self.get_logger().info(f'quiet_s set to {self.quiet_s:g} s')
        return SetParametersResult(successful=True)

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
                self._graph_broke = True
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

    def _publishers_of(self, topic: str) -> set[tuple[str, str]]:
        return {(i.node_namespace, i.node_name) for i in self.get_publishers_info_by_topic(topic)}

    def _check_done(self) -> None:
        now = time.monotonic()
        quiet_s = now - self._last_message_s
        if self.run_over:
            # quiet on every topic but those only strays publish on now (not the run's)
            waited = []
            for topic in self._resolved:
                publishers = self._publishers_of(topic)
                if publishers and not publishers & self._run_writers:
                    continue
                waited.append(now - self._last_on.get(topic, self._last_message_s))
            if min(waited, default=quiet_s) >= self.quiet_s:
                found = {(ns, name, t) for t in self._resolved
                         for ns, name in self._publishers_of(t) - self._run_writers}
                if any(name == protocol.UNKNOWN_NODE_NAME for _, name, _ in found):
                    # a stray's node name not discovered yet: look again, for a while
                    if self._unnamed_since is None:
                        self._unnamed_since = now
                    if now - self._unnamed_since < STRAY_NAME_WAIT_S:
                        return
                strays = sorted(f'{ns.rstrip("/")}/{name} on {t}' for ns, name, t in found)
                if strays:
                    self.get_logger().warning(
                        'closing the bag; still publishing, not of the run (not waited '
                        f'for): {", ".join(strays)}')
                self.done = True
        # not resumed after all (run_all.sh gone without stopping it): do not record forever
        if self._aborted and quiet_s >= RESUME_WAIT_S:
            self.done = True

    def sim_log_time(self, topic: str, data: bytes) -> int:
        """The sim time a message is logged at (see the module docstring)."""
        offset = self._stamped.get(topic)
        if offset and len(data) >= offset + 8 and data[:2] == b'\x00\x01':
            sec, nanosec = _STAMP.unpack_from(data, offset)
            if 0 <= nanosec < protocol.NS_PER_S:
                ns = protocol.stamp_to_ns(sec, nanosec)
                if ns >= protocol.RUN_EPOCH_NS:
                    self._sim_ns = max(self._sim_ns, ns)
                    return ns
        return self._sim_ns

    def _clock_status(self, data: bytes, publication: int | None) -> str | None:
        """The text of a sim/status message if it is the clock's next status, else None."""
        msg = deserialize_message(data, RunStatus)
        text = messages.status_text(msg)
        values = messages.running_values(msg) if msg.state != RunStatus.ABORTED else {}
        # the clock's own words only (as the participants take them): 'running' with its
        # TTIs, 'finished' naming the same, 'aborted: <reason>'; anything else is not its
        # and does not count as one of its publications
        if not (text == 'running' and 'ttis' in values or text.startswith('aborted: ') or
                text == 'finished' and 'ttis' in values and
                values['ttis'] == (self._run_ttis or values['ttis'])):  # (None: joined late)
            self.get_logger().warning(f'recorded, not believed: status {text[:60]!r} on '
                                      f"{self._status_topic} is not one of the clock's",
                                      throttle_duration_sec=1.0)
            return None
        if publication is not None:
            # The clock sends one 'running' per graph, its writer's first publication. So a
            # 'running' numbered 1 is a new (resumed) clock's only after the graph broke
            # (the supervisor restarts every node) or an 'aborted'; any other 'running'
            # comes from another writer: a copy (a fuzzer's replay of the clock's, or a
            # 'running' of its own numbered as the clock's next) once reset or advanced the
            # count, the clock's own 'finished' was then refused and the bag stayed open
            # until run_all.sh stopped the recorder.
            if text == 'running' and publication == 1 and (self._graph_broke or self._aborted):
                self._status_publication = 0
            late = self._status_publication == 0 and \
                len(self._publishers_of(self._status_topic)) == 1
            if text == 'running' and self._status_publication > 0:
                self.get_logger().warning(
                    f'recorded, not believed: a second status {text!r} on '
                    f'{self._status_topic} (publication {publication} of its writer) while '
                    f"the clock's run goes on; publishers there now: "
                    f'{sorted(self._publishers_of(self._status_topic))}',
                    throttle_duration_sec=1.0)
                return None
            # (late: a recorder that joined after the clock's first statuses -- no
            # extra_subscribers for it -- believes the one writer sim/status has)
            if publication != self._status_publication + 1 and not late:
                self.get_logger().warning(
                    f'recorded, not believed: status {text[:60]!r} on {self._status_topic} '
                    f"is publication {publication} of its writer, the clock's next is "
                    f'{self._status_publication + 1}; publishers there now: '
                    f'{sorted(self._publishers_of(self._status_topic))}',
                    throttle_duration_sec=1.0)
                return None
            self._status_publication = publication
            self._graph_broke = False
        if text == 'running':
            self._run_ttis = values['ttis']
        return text

    def _on_message(self, topic: str, data: bytes, info=None) -> None:
        if info is None and type(data) is tuple:  # (EventsExecutor: one argument)
            data, info = data
        now_ns = time.time_ns()
        self._last_message_s = self._last_on[topic] = time.monotonic()
        if topic == self._status_topic:
            text = self._clock_status(
                data, info['publication_sequence_number'] if info is not None else None)
            if text == 'running':  # the writers on the guarded topics: the run's (the clock's
                # graph check admits no other there, but tolerated_publishers)
                self._run_writers = set().union(*(
                    self._publishers_of(self.resolve_topic_name(protocol.TOPICS[k].name))
                    for k in protocol.GUARDED_TOPICS))
            ends = ('finished', 'aborted') if self.stop_after_abort else ('finished',)
            if text is not None and text.startswith(ends) and not self.run_over:
                self.run_over = True
                self.get_logger().info(
                    f'the run is over ({text!r} on sim/status): closing the bag after '
                    f'{self.quiet_s:g} s without a message from the run')
            if text is not None:
                self._aborted = text.startswith('aborted')
        if topic not in self._qos_known:  # the publishers' offered QoS, while they exist
            self._qos_known.add(topic)
            infos = self.get_publishers_info_by_topic(topic)
            self.bag.set_qos(topic, [offered_qos(i.qos_profile) for i in infos],
                             str(infos[0].topic_type_hash) if infos else '')
        self.bag.write(topic, data, self.sim_log_time(topic, data), now_ns)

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
