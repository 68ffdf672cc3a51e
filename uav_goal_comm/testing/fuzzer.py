"""fuzzer: a hostile extra node that floods every input topic of a running simulation with
seeded, randomized bad messages. Not part of the simulation: the clock does not wait for it.

While the run is in progress (from the clock's 'running' status to 'finished'), on every TTI
k that the uav opens (its uav/pose of TTI k) it publishes ``messages_per_tti`` messages drawn
from a generator seeded with (``seed``, k), each on a random input topic and of a random
kind:

- ``malformed``: the current TTI's stamp with content every receiver must refuse (NaN or
  infinite numbers, wrong pose counts, K_max 0 / above the cap, a velocity outside the
  action set, another tau_E, a negative or late decode time, a decoded flag or ACK list
  that contradicts the decode time, typed fields (tti, uav_id, first_slot, episode) that
  name another TTI, UAV or slot than the stamp, unknown roles on sim/done, an unknown or
  untimely sim/status state, unparsable sim/ready);
- ``stamp``: otherwise plausible content stamped off the TTI grid, for a TTI every receiver
  has closed, past the end of the run, with a negative time or a non-normalized
  (sec, nanosec);
- ``replay``: an exact copy of a legitimate message seen earlier in the run (of a TTI every
  receiver has closed, or a 'running' status) -- and, with probability
  ``duplicate_probability`` per legitimate message, an immediate duplicate of it (same TTI);
- ``type_confusion``: a message of another type on the topic's name (DDS does not match
  it: the fuzzer counts how many readers matched it, expected 0).

/clock also gets random times (``clock`` kind), negative ones included (rclpy's TimeSource
raises on those; the participants drop them first): every timer of the graph runs on the
steady clock and every stamp comes from the TTI index, so sim time is never trusted.

What it never sends: a well-formed message for the current TTI from an impostor (e.g. a
finite pose stamped t_k, a valid 'finished' status, a sim/done of a real role for the last
TTI). rclpy 7.1.6 exposes no publisher identity per message, so such a message cannot be
told from a legitimate one (SROS2 / DDS security is the answer; see the README).

It counts what it published per topic and kind; with ``output_file`` it writes those counts
as JSON when the run ends, and it stops fuzzing ``margin_ttis`` TTIs before the end so that
what it sent has been consumed before the receivers stop.
"""

from __future__ import annotations

from collections import Counter
from collections import defaultdict
import json
import math
from pathlib import Path

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
import numpy as np
import rclpy
from rclpy.serialization import deserialize_message
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header
from std_msgs.msg import String
from uav_goal_comm_interfaces.msg import Ack
from uav_goal_comm_interfaces.msg import Command
from uav_goal_comm_interfaces.msg import DecodedCommand
from uav_goal_comm_interfaces.msg import RunStatus
from uav_goal_comm_interfaces.msg import TtiRecord

from uav_goal_comm.core.actions import ActionSpace
from uav_goal_comm.graph import accounting
from uav_goal_comm.graph import fields
from uav_goal_comm.graph import protocol
from uav_goal_comm.graph.protocol import WATCHDOG_PERIOD_S
from uav_goal_comm.nodes import cdr
from uav_goal_comm.nodes import messages
from uav_goal_comm.nodes.executors import steady_clock
from uav_goal_comm.nodes.executors import tear_down
from uav_goal_comm.nodes.process import run_node
from uav_goal_comm.nodes.sim_node import SimNode
from uav_goal_comm.nodes.sim_node import StartupError

#: input topics of the graph (subscribed by a node) and their message types
INPUT_TOPICS = {
    'ready': Header, 'done': Header, 'status': RunStatus,
    'uav_pose': PoseStamped, 'target_odom': Odometry, 'bs_command': Command,
    'channel_command': DecodedCommand, 'channel_ack': Ack,
    'uav_subsamples': PoseArray, 'target_subsamples': PoseArray,
    'metrics_tti': TtiRecord,  # the target's credit
    'diagnostics': DiagnosticArray,  # the ledgers the metrics node collects
}
#: topics whose legitimate messages the fuzzer records for replays
REPLAYED = tuple(k for k in INPUT_TOPICS if k not in ('ready', 'diagnostics'))
KINDS = ('malformed', 'stamp', 'replay', 'duplicate', 'type_confusion', 'clock')
#: legitimate messages kept per topic for replays (the most recent ones)
REPLAY_MEMORY = 64
#: logged once every input topic's writer has matched all the graph's readers of it (a test
#: holding the run waits for it before it lets the run go on: from then on, nothing the fuzz
#: sends is skipped as unmatched)
MATCHED_LINE = 'every input topic matched all its readers'


class FuzzerNode(SimNode):
    role = 'fuzzer'

    def __init__(self, node_name: str | None = None, **kwargs):
        super().__init__(node_name, **kwargs)
        self.seed = self.param('seed', 0, 'seed of the fuzz generator', low=0,
                               high=2 ** 31 - 1, read_only=True)
        self.per_tti = self.param('messages_per_tti', 4, 'fuzz messages per opened TTI',
                                  low=0, high=1000, read_only=True)
        self.duplicate_probability = self.param(
            'duplicate_probability', 0.2, 'chance that a legitimate message is duplicated '
            'at once', low=0.0, high=1.0, read_only=True)
        self.margin_ttis = self.param('margin_ttis', 3, 'stop fuzzing this many TTIs before '
                                      'the end of the run', low=0, high=10 ** 6, read_only=True)
        kinds = self.param('kinds', list(KINDS), f'kinds of fuzz to send, of {list(KINDS)}',
                           read_only=True)
        if not kinds or set(kinds) - set(KINDS):
            raise StartupError(f'parameter kinds: {kinds} must be a non-empty subset of '
                               f'{list(KINDS)}')
        self.kinds = tuple(k for k in KINDS if k in kinds)
        output_file = self.param('output_file', '', "write the counts here as JSON when the "
                                 "run ends ('' = no file)", read_only=True)
        self.output_file = Path(output_file) if output_file else None
        self.L = self.scenario.timing.subsamples_per_tti
        self.k_cap = self.scenario.k_cap
        self.tti_s = self.scenario.timing.tti_s
        self.tau_e_s = self.scenario.timing.command_duration_s
        space = ActionSpace(self.scenario.actions)
        self.velocity_high_mps = max(float(np.max(np.abs(v))) for v in (
            space.vx_mps, space.vy_mps, space.vz_mps))
        episodes = self.param('episodes', 0, "the run's episodes (0 = unknown: fuzz to the "
                              'end, without a margin)', low=0, high=10 ** 9, read_only=True)
        self.total_ttis = episodes * self.scenario.timing.episode_ttis or None
        self.tti_clock.start(protocol.RUN_EPOCH_NS)  # the documented t0 of every run
        self.sent: dict[str, Counter] = defaultdict(Counter)  # topic key -> kind -> count
        self.type_confusion_matched = 0
        self.legit: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
        self._own = Counter()  # serialized messages this node published and will hear back
        self.running = False
        self.open_k = -1  # the TTI the uav opened last
        #: per topic, the last TTI seen (observing the topics that say who closed what)
        self.last_seen: dict[str, int] = {}
        self.fuzzed_ttis = 0
        self.first_fuzzed_tti: int | None = None  # the TTI of the first pose it fuzzed
        self._observed = 0
        self.unmatched_skipped = 0
        self.negative_clock = 0  # /clock messages with a negative time (rclpy chokes)
        self.pubs = {}
        self.confused = {}
        self._types_context = None
        # Only /clock until the run has started: the participants wait for a COUNT of
        # matched endpoints, so an extra reader or writer on a lock-step topic while they
        # match could stand in for a real peer that has not matched yet (the run would then
        # stall on a lost message). /clock is outside that check, and its first message
        # is sent after every participant matched.
        self.clock_pub = self.create_publisher(Clock, protocol.TOPICS['clock'].name,
                                               messages.CLOCK_QOS)
        self._clock_sub = self.create_subscription(Clock, protocol.TOPICS['clock'].name,
                                                   self._on_clock, messages.CLOCK_QOS,
                                                   raw=True)
        self._clock_seen = False  # the clock's sim/status publisher was in the graph
        self._all_matched = False  # MATCHED_LINE logged
        self.create_timer(WATCHDOG_PERIOD_S, self._on_watchdog, clock=steady_clock())
        self.get_logger().info(f'waiting for {protocol.TOPICS["clock"].name}: the fuzz '
                               'starts with the run')

    def _on_clock(self, raw: bytes) -> None:
        if self._own[raw]:
            self._own[raw] -= 1
            return
        if not self.pubs and not self.finished.done():
            self._arm()

    def _arm(self) -> None:
        self.running = True
        qos = messages.LOCKSTEP_QOS
        self.pubs = {key: self.create_publisher(t, protocol.TOPICS[key].name, qos)
                     for key, t in INPUT_TOPICS.items()}
        for key in REPLAYED:
            self.create_subscription(INPUT_TOPICS[key], protocol.TOPICS[key].name,
                                     lambda raw, key=key: self._observe(key, raw), qos,
                                     raw=True)
        # the start status the clock sent before this node listened (it is deterministic)
        running = messages.run_status(self.tti_clock.stamp_ns(0), RunStatus.RUNNING,
                                      ttis=self.total_ttis or 0, t0_ns=self.tti_clock.t0_ns,
                                      node_name=protocol.CLOCK)
        if self.total_ttis:
            self.legit['status'].append((0, serialize_message(running)))
        # another message type under an input topic's name, from a second DDS participant
        # (one participant refuses two types on one topic name): DDS must not match it
        self._types_context = rclpy.Context()
        rclpy.init(context=self._types_context, domain_id=self.context.get_domain_id())
        node = rclpy.create_node(self.get_name() + '_types', namespace=self.get_namespace(),
                                 context=self._types_context,
                                 start_parameter_services=False)
        for key, wrong in (('uav_pose', String), ('bs_command', String),
                           ('done', PoseStamped), ('channel_ack', String)):
            self.confused[key] = node.create_publisher(wrong, protocol.TOPICS[key].name, qos)
        self._types_node = node
        self.get_logger().info('the run is going: fuzzing every input topic')

    def _on_watchdog(self) -> None:
        if self.pubs and not self._all_matched and all(
                self._matched(key) for key in self.pubs):
            self._all_matched = True
            self.get_logger().info(f'{MATCHED_LINE} ({len(self.pubs)} topics)')
        statuses = self.count_publishers(protocol.TOPICS['status'].name)
        # the clock gone (killed, or the run ended unseen): stop as well
        if self.running and self.pubs and statuses <= 1:
            self.running = False
            self.finish(0, 'sim_clock disappeared; stopping')
        # not armed yet (no sim/status publisher of its own): a run that ended before this
        # node heard /clock (a short run, a slow start) must not leave it waiting forever
        if not self.pubs and not self.finished.done():
            if statuses:
                self._clock_seen = True
            elif self._clock_seen:
                self.finish(0, 'sim_clock disappeared before this node heard /clock: the run '
                            'ended unfuzzed (fuzzed 0 TTIs)')

    # observing the legitimate traffic ------------------------------------------------

    def _observe(self, key: str, raw: bytes) -> None:
        if self._own[raw]:
            self._own[raw] -= 1  # our own message coming back
            return
        msg = deserialize_message(raw, INPUT_TOPICS[key])
        if key == 'status':
            self._on_status(msg, raw)
            return
        try:
            k = self.tti_clock.index(messages.stamp_ns(
                msg if isinstance(msg, Header) else msg.header))
        except ValueError:
            return  # an off-grid message is not the graph's (another fuzzer?)
        memory = self.legit[key]
        memory.append((k, raw))
        del memory[:-REPLAY_MEMORY]
        self.last_seen[key] = max(k, self.last_seen.get(key, -1))
        # the uav opens TTIs in order (a fuzzer started late takes the first it sees)
        if key == 'uav_pose' and (self.open_k < 0 or k == self.open_k + 1):
            self.open_k = k
            self._fuzz(k)
        self._observed += 1
        if self._fuzzing(self.open_k):
            rng = np.random.default_rng([self.seed, 1, self._observed])
            if 'duplicate' in self.kinds and rng.random() < self.duplicate_probability:
                self._publish_raw(key, raw, 'duplicate')

    def _on_status(self, msg: RunStatus, raw: bytes) -> None:
        text = messages.status_text(msg)
        if text == 'finished' or text.startswith('aborted'):
            self.running = False
            self.finish(0, f'run ended ({text[:60]}); fuzzed {self.fuzzed_ttis} TTIs, sent '
                        f'{self.total_sent()} messages')

    def closed_ttis(self) -> int:
        """TTIs 0 .. n - 1 are closed for every receiver: metrics published their record, the
        bs_agent acted on the next TTI (it had the ACK), the target flew past the credit."""
        seen = self.last_seen.get
        return max(0, min(seen('metrics_tti', -1) + 1, seen('bs_command', -1),
                          seen('target_odom', -1) + 1 - protocol.TARGET_LEAD_TTIS))

    def _fuzzing(self, k: int) -> bool:
        if not self.running or k < 0 or self.finished.done():
            return False
        return self.total_ttis is None or k < self.total_ttis - self.margin_ttis

    # publishing ----------------------------------------------------------------------

    def _publish(self, key: str, msg, kind: str) -> None:
        raw = serialize_message(msg)
        self._publish_raw(key, raw, kind)

    def _matched(self, key: str) -> bool:
        """Whether the writer of ``key`` has matched every reader of it in the graph."""
        own_readers = 1 if key in REPLAYED else 0  # this node's observer counts as well
        return (self.pubs[key].get_subscription_count() >=
                len(protocol.TOPICS[key].subscribers) + own_readers)

    def _publish_raw(self, key: str, raw: bytes, kind: str) -> None:
        pub = self.pubs[key]
        # count only what reaches every receiver: a writer drops what it sends before its
        # readers have matched
        if not self._matched(key):
            self.unmatched_skipped += 1
            return
        self._own[raw] += 1
        pub.publish(raw)
        self.sent[key][kind] += 1

    def total_sent(self) -> int:
        return sum(sum(c.values()) for c in self.sent.values())

    def _fuzz(self, k: int) -> None:
        if not self._fuzzing(k):
            return
        self.fuzzed_ttis += 1
        if self.first_fuzzed_tti is None:
            self.first_fuzzed_tti = k
        rng = np.random.default_rng([self.seed, 0, k])
        keys = list(INPUT_TOPICS)
        for _ in range(self.per_tti):
            key = keys[int(rng.integers(len(keys)))]
            kinds = [k for k in self.kinds if k != 'duplicate'] or ['duplicate']
            kind = kinds[int(rng.integers(len(kinds)))]
            if kind == 'duplicate':
                continue  # duplicates follow the legitimate traffic (see _observe)
            if kind == 'replay':
                self._replay(key, k, rng)
            elif kind == 'type_confusion':
                self._confuse(rng)
            elif kind == 'clock':
                sec = int(rng.integers(-2 ** 31, 2 ** 31))
                self.clock_pub.publish(Clock(clock=Time(sec=sec, nanosec=int(
                    rng.integers(0, 10 ** 9)))))
                self.sent['clock']['clock'] += 1
                self.negative_clock += sec < 0
            else:
                ns = self._bad_stamp(k, rng) if kind == 'stamp' else self.tti_clock.stamp_ns(k)
                msg = self._message(key, ns, rng, malformed=kind == 'malformed')
                if isinstance(ns, Time):
                    (msg if isinstance(msg, Header) else msg.header).stamp = ns
                self._publish(key, msg, kind)

    def _replay(self, key: str, k: int, rng) -> None:
        """An exact copy of a legitimate message of a closed TTI (or the 'running' status)."""
        closed = min(k, self.closed_ttis())
        old = [raw for j, raw in self.legit[key] if j < closed or key == 'status']
        if not old:
            key = 'status' if self.legit['status'] else key
            old = [raw for j, raw in self.legit[key] if j < closed or key == 'status']
        if old:
            self._publish_raw(key, old[int(rng.integers(len(old)))], 'replay')

    def _confuse(self, rng) -> None:
        if not self.confused:
            return
        key = sorted(self.confused)[int(rng.integers(len(self.confused)))]
        pub = self.confused[key]
        self.type_confusion_matched += pub.get_subscription_count()
        pub.publish(pub.msg_type())
        self.sent[key]['type_confusion'] += 1

    def _bad_stamp(self, k: int, rng):
        """A stamp no receiver may take while the uav is at TTI k: ns, or a raw Time."""
        tti = self.tti_clock.tti_ns
        k = min(k, self.closed_ttis())  # TTIs before it are closed for every receiver
        choice = int(rng.integers(5))
        if choice == 0:  # off the TTI grid, near t_k
            return self.tti_clock.stamp_ns(k) + int(rng.integers(1, tti))
        if choice == 1 and k > 0:  # a TTI already closed
            return self.tti_clock.stamp_ns(int(rng.integers(0, k)))
        if choice == 2 and self.total_ttis is not None:  # after the end of the run
            return self.tti_clock.stamp_ns(self.total_ttis + int(rng.integers(0, 10 ** 6)))
        if choice == 3:  # negative time
            return Time(sec=-int(rng.integers(1, 2 ** 31)), nanosec=0)
        # (sec, nanosec) not normalized, naming a closed TTI (or an off-grid time at k = 0)
        past = self.tti_clock.stamp_ns(int(rng.integers(0, k))) if k > 0 else 1
        sec, nanosec = protocol.ns_to_stamp(past)
        if sec == 0:
            return Time(sec=0, nanosec=nanosec)
        return Time(sec=sec - 1, nanosec=nanosec + protocol.NS_PER_S)

    # message generators ---------------------------------------------------------------

    def _bad_number(self, rng) -> float:
        return (math.nan, math.inf, -math.inf)[int(rng.integers(3))]

    def _vector(self, rng, malformed: bool) -> list[float]:
        v = rng.normal(0.0, 50.0, 3).tolist()
        if malformed:
            v[int(rng.integers(3))] = self._bad_number(rng)
        return v

    def _message(self, key: str, ns, rng, malformed: bool):
        ns = ns if isinstance(ns, int) else 0
        if key == 'done':
            roles = ('intruder', '', 'UAV', 'uav ', protocol.CLOCK, 'metrics/', 'fuzzer')
            if malformed or rng.random() < 0.5:
                role = roles[int(rng.integers(len(roles)))]
            else:  # a real role, but not at the last TTI (the fuzzing stops before it)
                role = protocol.PARTICIPANTS[int(rng.integers(len(protocol.PARTICIPANTS)))]
            return messages.header(ns, frame_id=role)
        k = max(ns - self.tti_clock.t0_ns, 0) // self.tti_clock.tti_ns  # the TTI it names
        if key == 'metrics_tti':
            return self._tti_record(ns, k, rng, malformed)
        if key == 'ready':
            texts = ('', 'uav', '|'.join(['intruder'] * 5), 'uav|uav|/|0' + '|x' * 3,
                     'x' * int(rng.integers(1, 500)))
            return Header(stamp=messages.stamp(ns), frame_id=texts[int(rng.integers(5))])
        if key == 'status':  # no state, an unknown one, or a start or end that is not due
            states = (0, 4, 255, RunStatus.RUNNING, RunStatus.FINISHED)
            return messages.run_status(ns, states[int(rng.integers(len(states)))],
                                       ttis=int(rng.integers(2)), node_name='intruder')
        # without ``malformed`` the content is valid: only the stamp makes it wrong
        if key == 'diagnostics':  # a ledger of a real role with values that do not parse
            return self._bad_ledger(ns, rng)
        if key == 'uav_pose':
            return messages.pose_stamped(ns, self._vector(rng, malformed))
        if key == 'target_odom':
            spoil = int(rng.integers(2)) if malformed else -1
            return messages.odometry(ns, self._vector(rng, spoil == 0),
                                     self._vector(rng, spoil == 1))
        if key == 'bs_command':
            return (self._bad_command(ns, k, rng) if malformed else messages.typed(
                cdr.COMMAND, ns, fields.command_values(k, (0.0,) * 3, self.tau_e_s, 1)))
        if key == 'channel_command':
            return (self._bad_downlink_command(ns, k, rng) if malformed else messages.typed(
                cdr.DECODED_COMMAND, ns, fields.decoded_command_values(k, (0.0,) * 3, 1, 0.0)))
        if key == 'channel_ack':
            return self._bad_ack(ns, k, rng) if malformed else self._ack(ns, k)
        count = self.L
        positions = [self._vector(rng, False) for _ in range(count)]
        if not malformed:
            pass
        elif rng.random() < 0.5:
            count = int(rng.choice([0, self.L - 1, self.L + 1, 3 * self.L]))
            positions = [self._vector(rng, False) for _ in range(count)]
        else:
            positions[int(rng.integers(count))] = self._vector(rng, True)
        return messages.pose_array(ns, positions)

    def _bad_command(self, ns: int, k: int, rng) -> Command:
        velocity = [0.0, 0.0, 0.0]
        k_max, tau_e_s = 1, self.tau_e_s
        values = None
        choice = int(rng.integers(6))
        if choice == 0:
            velocity[int(rng.integers(3))] = self._bad_number(rng)
        elif choice == 1:  # outside the action set
            velocity[int(rng.integers(3))] = self.velocity_high_mps * (1.0 + rng.random()) + 1e-6
        elif choice == 2:
            k_max = int(rng.choice([0, self.k_cap + 1, 255]))
        elif choice == 3:  # another tau_E
            tau_e_s = float(rng.choice([0.0, 2 * self.tau_e_s, self._bad_number(rng)]))
        else:  # another TTI, UAV or first slot in the fields than the stamp names
            values = list(fields.command_values(k, velocity, tau_e_s, k_max))
            field = (0, 1, 7)[int(rng.integers(3))]
            values[field] += 1 + int(rng.integers(5))
        return messages.typed(cdr.COMMAND, ns, values or fields.command_values(
            k, velocity, tau_e_s, k_max))

    def _bad_downlink_command(self, ns: int, k: int, rng) -> DecodedCommand:
        choice = int(rng.integers(4))
        if choice == 0:
            values = fields.decoded_command_values(k, self._vector(rng, True), 1, 0.0)
        elif choice == 3:  # decoded, but at no time / the TTI of another message
            values = list(fields.decoded_command_values(k, (0.0,) * 3, 1, 0.0))
            if rng.random() < 0.5:
                values[-2] = False
            else:
                values[0] += 1 + int(rng.integers(5))
        else:
            decode_time_s = (-rng.random() * self.tti_s - 1e-12 if choice == 1
                             else self.tti_s * (1.0 + rng.random()) + 1e-12)
            if rng.random() < 0.2:
                decode_time_s = math.nan
            values = fields.decoded_command_values(k, (0.0,) * 3, 1, decode_time_s)
        return messages.typed(cdr.DECODED_COMMAND, ns, values)

    def _tti_record(self, ns: int, k: int, rng, malformed: bool) -> TtiRecord:
        episode, n = self.tti_clock.split(k)
        ack = {'decoded': True, 'decode_time_s': 0.5 * self.tti_s, 'k_max': 2,
               'transmissions': 2}
        values = list(fields.tti_record_values(k, episode, n, 1.0, 0.5, True, ack))
        if malformed:  # another episode, TTI or UAV in the fields than the stamp names
            field = (0, 1, 2, 3)[int(rng.integers(4))]
            values[field] += 1 + int(rng.integers(5))
        return messages.typed(cdr.TTI_RECORD, ns, values)

    def _ack(self, ns: int, k: int) -> Ack:
        return messages.typed(cdr.ACK, ns, fields.ack_values(k, 0.5 * self.tti_s, 2),
                              [False, True])

    def _bad_ledger(self, ns: int, rng) -> DiagnosticArray:
        roles = [r for r in (protocol.CLOCK,) + protocol.PARTICIPANTS if r != 'metrics']
        role = roles[int(rng.integers(len(roles)))] if rng.random() < 0.8 else 'intruder'
        values = {'uav/pose.sent': 3}
        choice = int(rng.integers(3))
        if choice == 0:
            values = {'uav/pose.sent': -1}
        elif choice == 1:
            values = {'no/such/topic.accepted': 1}
        else:
            values = {'uav/pose.sent': 'many'}
        return messages.diagnostic_array(ns, f'{role}: {accounting.STATUS_NAME}', '', values,
                                         hardware_id=role)

    def _bad_ack(self, ns: int, k: int, rng) -> Ack:
        values = list(fields.ack_values(k, 0.5 * self.tti_s, 2))
        items = [False, True]
        choice = int(rng.integers(7))
        if choice == 0:  # no repetition, or more than K_max
            items = [] if rng.random() < 0.5 else [False, False, True]
        elif choice == 1:  # K_max over the cap
            values[2] = self.k_cap + 1
            items = [False] * self.k_cap + [True]
        elif choice == 2:  # decoded but no ACK / not decoded but an ACK
            items = [False, False]
        elif choice == 3:
            values[4] = False
        elif choice == 4:  # another TTI, UAV or first slot in the fields than the stamp names
            field = (0, 1, 3)[int(rng.integers(3))]
            values[field] += 1 + int(rng.integers(5))
        elif choice == 5:  # a decode time after the TTI end
            values[5] = self.tti_s * (1.0 + rng.random()) + 1e-12
        else:  # a NaN decode time
            values[5] = math.nan
        return messages.typed(cdr.ACK, ns, values, items)
    def counts(self) -> dict:
        return {'seed': self.seed, 'fuzzed_ttis': self.fuzzed_ttis,
                'first_fuzzed_tti': self.first_fuzzed_tti,
                'total_sent': self.total_sent(),
                'sent': {key: dict(c) for key, c in sorted(self.sent.items())},
                'type_confusion_matched': self.type_confusion_matched,
                'skipped_unmatched': self.unmatched_skipped,
                'negative_clock': self.negative_clock}

    def publish_accounting(self, ns: int = 0) -> None:
        """Not on `diagnostics`: the metrics node would count the fuzzer's own ledger as one
        more rejected message that the fuzz counts do not include (a race at the end of the
        run). The fuzzer's counts go to ``output_file`` instead."""

    def destroy_node(self) -> None:
        """The second participant's node and context go with this node, in the teardown
        order (executors.tear_down), not from a callback when the fuzz ends."""
        if self._types_context is not None:
            tear_down(None, [self._types_node], self._types_context)
            self._types_context = None
        super().destroy_node()

    def finish(self, exit_code: int, reason: str = '') -> None:
        if self.finished.done():
            return
        if self.output_file is not None:
            self.output_file.parent.mkdir(parents=True, exist_ok=True)
            self.output_file.write_text(json.dumps(self.counts(), indent=2) + '\n',
                                        encoding='utf-8')
        super().finish(exit_code, reason)


def main(args=None) -> int:
    return run_node(FuzzerNode, args)


if __name__ == '__main__':
    import sys
    sys.exit(main())
