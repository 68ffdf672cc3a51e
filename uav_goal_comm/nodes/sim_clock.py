"""sim_clock: the only publisher of /clock; it starts, observes and ends the run.

It waits until the five participants have announced (sim/ready) that all their endpoints
have matched and that they built the same scenario (and, with ``extra_subscribers``, until
that many recorders announced on sim/recorder that they matched every publisher), then
announces 'running' on sim/status.
It is not on the per-TTI path (the participants run the causal lock-step of protocol.py): it
learns every participant's progress from the stamp of its sim/ready heartbeat and publishes
/clock at the pace of the slowest, every HEARTBEAT_PERIOD_S (also its own sign of life). When
all five have sent sim/done after the last TTI it announces 'finished'. A participant that
vanishes from the graph or falls silent (no heartbeat for ``liveness_timeout_s``: killed,
even by SIGKILL, or hung), or a run that makes no progress for ``stall_timeout_s``, aborts
the run with a message naming the participants concerned; if the metrics node is the one
that died it writes the partial summary.json (``output_dir``) in its place.
"""

from __future__ import annotations

import json
from pathlib import Path
import time

from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header

from . import messages
from . import protocol
from .common import EXIT_ABORTED
from .common import HEARTBEAT_PERIOD_S
from .common import run_node
from .common import SimNode
from .common import StartupError
from .common import steady_clock
from .common import WATCHDOG_PERIOD_S
from .common import with_message_info

#: how often the graph is searched for vanished participants, s (wall)
PRESENCE_CHECK_PERIOD_S = 0.5


class SimClockNode(SimNode):
    role = protocol.CLOCK

    def __init__(self, node_name: str | None = None, **kwargs):
        super().__init__(node_name, **kwargs)
        self.episodes = self.param('episodes', 1, 'episodes to run, each of '
                                   'timing.episode_ttis TTIs', low=1, high=10 ** 9)
        self.stall_timeout_s = self.param('stall_timeout_s', 10.0, 'abort when no TTI closes '
                                          'for this long (wall time), s', low=0.1, high=3600.0)
        output_dir = self.param('output_dir', '', "if the metrics node dies, write the "
                                "partial summary.json here ('' = nowhere)", read_only=True)
        self.output_dir = Path(output_dir) if output_dir else None
        self.tolerated = tuple(self.param(
            'tolerated_publishers', Parameter.Type.STRING_ARRAY, 'node names allowed to '
            "publish on the guarded topics beside the announced nodes (a test's fuzzer); any "
            'other extra publisher refuses or aborts the run'))
        self.total_ttis = self.episodes * self.scenario.timing.episode_ttis
        if self.first_tti > self.total_ttis:
            raise StartupError(f'cannot resume: {self.resume_from} holds '
                               f'{self.first_tti} records, more than the {self.total_ttis} '
                               'TTIs of this run')
        if self.resume_from:
            self.get_logger().info(
                f'resuming the run at TTI {self.first_tti} (episode '
                f'{self.first_tti // self.scenario.timing.episode_ttis}): the records before it '
                'are kept, the episode that was cut is run again')
        self._set_t0()
        self.clock_pub = self.create_publisher(Clock, protocol.TOPICS['clock'].name,
                                               messages.CLOCK_QOS)
        self.status_pub = self.publisher('status', DiagnosticArray)
        self.subscription('ready', Header, self._on_ready, messages.OBSERVER_QOS)
        self.subscription('done', Header, self._on_done)
        self._statuses_sent: list[str] = []  # the text of each status this node published
        self._watch_status()
        self.ready: dict[str, protocol.ReadyInfo] = {}
        self.started = False
        self.k = -1  # the slowest participant's progress (the TTI it works on next)
        self.progress: dict[str, int] = {}  # role -> its progress, from its heartbeats
        self.done_roles: set[str] = set()
        self.started_wall_s: float | None = None
        self.finished_wall_s: float | None = None
        self._created_s = self._progress_s = self._presence_s = time.monotonic()
        self._pulse_s = self._created_s
        self.last_heard: dict[str, float] = {}  # role -> wall time of its last heartbeat
        self._done_topic = self.resolve_topic_name(protocol.TOPICS['done'].name)
        self._guarded = {key: self.resolve_topic_name(protocol.TOPICS[key].name)
                         for key in protocol.GUARDED_TOPICS}
        self._unsettled_since: float | None = None  # an endpoint's node name is not known yet
        #: the recorders that announced they matched every publisher (protocol.RECORDER_READY):
        #: the run starts after extra_subscribers of them
        self.recorders: dict[str, float] = {}  # node name -> when last heard, wall s
        if self.extra_subscribers:
            self.create_subscription(Header, protocol.RECORDER_READY.name, self._on_recorder,
                                     messages.OBSERVER_QOS)
        self.create_timer(WATCHDOG_PERIOD_S, self._on_watchdog, clock=steady_clock())

    def _set_t0(self) -> None:
        """TTI 0 is stamped protocol.RUN_EPOCH_NS (announced in 'running'); the run's last
        stamp must fit a header."""
        self.tti_clock.start(protocol.RUN_EPOCH_NS)
        try:
            self.tti_clock.last_stamp_ns(self.total_ttis)
        except ValueError as exc:
            raise StartupError(f'parameter episodes = {self.episodes}: {exc}') from None

    # start ----------------------------------------------------------------------------

    def _on_ready(self, msg: Header) -> None:
        try:
            info = protocol.parse_ready(msg.frame_id)
        except ValueError as exc:
            self.reject('ready', str(exc))
            return
        if self.started:  # a heartbeat: only from the node that joined under this role
            joined = self.ready[info.role]
            if info._replace(waiting='') != joined._replace(waiting=''):
                self.reject('ready', f'heartbeat {info} does not match the {info.role} '
                            f'that joined the run ({joined.namespace}/{joined.node_name})')
                return
            if messages.stamp_ns(msg) == 0:
                # its last announcement before it heard 'running' (those have no stamp: a
                # participant knows no t0 before it): alive, no progress yet
                self.accept('ready')
                self.last_heard[info.role] = time.monotonic()
                return
            try:
                k = self.tti_clock.index(messages.stamp_ns(msg))
            except ValueError as exc:
                self.reject('ready', f'heartbeat of {info.role}: {exc}')
                return
            if k > self.total_ttis:
                self.reject('ready', f'heartbeat of {info.role} at TTI {k}, after the end of '
                            f'the run ({self.total_ttis} TTIs)')
                return
            # (a heartbeat sent before the node's sim/done may arrive after it: not newer)
            self.accept('ready')
            self.last_heard[info.role] = time.monotonic()
            if k > self.progress[info.role]:
                self.progress[info.role] = k
                slowest = min(self.progress.values())
                if slowest > self.k:
                    self.k = slowest
                    self._progress_s = time.monotonic()
            return
        self.accept('ready')
        if info.fingerprint != self.fingerprint:
            self.abort(f'{info.role} ({info.namespace}/{info.node_name}) built a different '
                       f'scenario (fingerprint {info.fingerprint}, mine {self.fingerprint}): '
                       'give every node the same scenario_file and scenario_overrides')
            return
        self.ready[info.role] = info

    def _on_recorder(self, msg: Header) -> None:
        if not self.started and msg.frame_id:
            self.recorders[msg.frame_id] = time.monotonic()

    def recorders_matched(self, now: float) -> list[str]:
        """The recorders whose announcement still holds (heard within four periods, 1 s: one
        that stops announcing has lost a publisher's match; a slow one only delays the start)."""
        fresh_s = 4 * protocol.RECORDER_ANNOUNCE_PERIOD_S + WATCHDOG_PERIOD_S
        return sorted(name for name, heard in self.recorders.items() if now - heard <= fresh_s)

    def _start(self) -> None:
        # before the run's clocks start: a node's first log line costs rclpy ~20 ms of CPU
        # (its caller lookup reads source files), and the participants wait for 'running'
        self.get_logger().info(f'all participants matched; running {self.episodes} episodes '
                               f'x {self.scenario.timing.episode_ttis} TTIs')
        self.started = True
        self.started_wall_s = time.monotonic()
        self.mark_run_start()
        self.last_heard = {role: self.started_wall_s for role in protocol.PARTICIPANTS}
        self.progress = {role: self.first_tti for role in protocol.PARTICIPANTS}
        self.k = self.first_tti
        self._progress_s = self._pulse_s = self.started_wall_s
        self.clock_pub.publish(Clock(clock=messages.stamp(self.tti_clock.stamp_ns(self.k))))
        # with the clock's identity (and the tolerated node names): a participant accepts
        # 'finished' only when sim/status has no other publisher
        self.status_pub.publish(self._status('running', {
            'ttis': self.total_ttis, 't0_ns': self.tti_clock.t0_ns, 'node': self.get_name(),
            'namespace': self.get_namespace(), 'tolerated': ','.join(self.tolerated),
            'first_tti': self.first_tti}))

    # the end ---------------------------------------------------------------------------

    def _on_done(self, msg: Header) -> None:
        try:
            k = self.tti_clock.index(messages.stamp_ns(msg))
        except ValueError as exc:
            self.reject('done', str(exc))
            return
        role = msg.frame_id
        if role not in protocol.PARTICIPANTS:
            self.reject('done', f'unknown participant {role!r}')
            return
        if not self.started or k != self.total_ttis - 1 or self.finished.done():
            self.reject('done', f'{role} reported done at TTI {k}; the run ends with TTI '
                        f'{self.total_ttis - 1}')
            return
        if role in self.done_roles:
            self.reject('done', f'duplicate done from {role}')
            return
        self.accept('done')
        self.done_roles.add(role)
        self.progress[role] = self.total_ttis
        if len(self.done_roles) == len(protocol.PARTICIPANTS):
            self._end()

    def _end(self) -> None:
        self.finished_wall_s = time.monotonic()
        self.k = self.total_ttis - 1  # 'finished' is stamped with the last TTI
        ns = self.tti_clock.stamp_ns(self.total_ttis)
        self.clock_pub.publish(Clock(clock=messages.stamp(ns)))
        self.publish_accounting(self.tti_clock.stamp_ns(self.total_ttis - 1))  # final ledger
        self.status_pub.publish(self._status('finished', {'ttis': self.total_ttis}))
        # the participants stop on this message: make sure it reached them before we go
        self.status_pub.wait_for_all_acked(Duration(seconds=2.0))
        self.finish(0, f'finished {self.total_ttis} TTIs in '
                    f'{self.finished_wall_s - self.started_wall_s:.3f} s wall time')

    def abort(self, reason: str, gone=()) -> None:
        """End the run with ``reason``; ``gone``: roles known dead or hung (if metrics is
        one of them, this node writes the partial summary in its place)."""
        if self.finished.done():
            return
        if 'metrics' in gone and self.output_dir is not None:
            self._write_partial_summary(reason)
        self.status_pub.publish(self._status(f'aborted: {reason}', {},
                                             DiagnosticStatus.ERROR))
        self.status_pub.wait_for_all_acked(Duration(seconds=1.0))
        self.finish(EXIT_ABORTED, f'aborted: {reason}')

    def interrupt(self, signal_name: str) -> None:
        self.abort(f'sim_clock interrupted by {signal_name}')

    def _write_partial_summary(self, reason: str) -> None:
        if (self.output_dir / 'summary.json').exists():
            return  # the metrics node wrote its own before it went (e.g. on SIGINT)
        records = self.output_dir / 'ttis.jsonl'
        try:
            recorded = sum(1 for line in records.open(encoding='utf-8') if line.endswith('\n'))
        except OSError:
            recorded = 0
        summary = {
            'complete': False, 'failed': True, 'written_by': self.role,
            'failure': [f'aborted: {reason}'], 'ttis_planned': self.total_ttis,
            'ttis_closed': max(self.k, 0), 'ttis_recorded': recorded,
            'records': str(records), 'accounting': {self.role: self.ledger()},
            'seed': self.scenario.seed, 'scenario': self.scenario.to_dict(),
            'scenario_fingerprint': self.fingerprint}
        try:
            self.output_dir.mkdir(parents=True, exist_ok=True)
            (self.output_dir / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n',
                                                          encoding='utf-8')
        except OSError as exc:
            self.get_logger().error(f'cannot write the partial summary: {exc}')

    # forged statuses -------------------------------------------------------------------

    def _watch_status(self) -> None:
        """The clock hears sim/status too (its own reader, counted in ``own_readers``): a
        status that is not one it sent (by its writer's number and text) is forged; it is
        counted and its publisher named. It changes nothing: the participants refuse it."""
        self.own_readers['status'] = 1

        def deliver(msg, info=None):
            if info is None and type(msg) is tuple:
                msg, info = msg
            self._on_status_heard(msg, info['publication_sequence_number'] if info else None)
        with_message_info(self.subscription('status', DiagnosticArray, deliver))

    def _on_status_heard(self, msg: DiagnosticArray, publication: int | None) -> None:
        text = msg.status[0].message if msg.status else ''
        if publication is None or (1 <= publication <= len(self._statuses_sent) and
                                   self._statuses_sent[publication - 1] == text):
            self.accept('status')  # its own (an rmw without numbers: nothing to tell)
            return
        topic = self.resolve_topic_name(protocol.TOPICS['status'].name)
        others = [f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                  for i in self.get_publishers_info_by_topic(topic)
                  if (i.node_namespace, i.node_name) != self.identity(self.role)]
        self.reject('status', f'forged status {text[:60]!r} (publication {publication} of a '
                    f"writer that is not this node's) from "
                    f'{others or "a publisher already gone"}', 'foreign')
        self.get_logger().error(f'forged status {text[:60]!r} on {topic}, from a publisher '
                                'the handshake did not announce (refused by the '
                                'participants); publishers there now besides this node: '
                                f'{others or "none (it is gone)"}')

    def _status(self, message: str, values: dict, level=DiagnosticStatus.OK) -> DiagnosticArray:
        self._statuses_sent.append(message)
        return messages.diagnostic_array(self.tti_clock.stamp_ns(max(self.k, 0)), 'sim_clock',
                                         message, values, level)

    # the graph ------------------------------------------------------------------------

    def identity(self, role: str) -> tuple[str, str]:
        """(namespace, node name) of ``role`` as announced (the clock: its own)."""
        if role == self.role:
            return self.get_namespace(), self.get_name()
        info = self.ready[role]
        return info.namespace, info.node_name

    def graph_intruders(self) -> list[str]:
        """Publishers on the guarded topics that are not the announced nodes (one endpoint
        each); see protocol.intruders."""
        publishers, allowed = {}, {}
        for key, topic in self._guarded.items():
            publishers[topic] = [(i.node_namespace, i.node_name)
                                 for i in self.get_publishers_info_by_topic(topic)]
            allowed[topic] = [self.identity(r) for r in protocol.TOPICS[key].publishers]
        return protocol.intruders(publishers, allowed, self.tolerated)

    def _check_intruders(self, now: float) -> list[str]:
        """The intruders to act on, as texts naming node, namespace and topic. An endpoint
        whose node name is not discovered yet (rmw learns names after endpoints) is given
        liveness_timeout_s to get one; meanwhile ``_unsettled_since`` is set."""
        found = self.graph_intruders()
        unknown = [f for f in found if f[1] == protocol.UNKNOWN_NODE_NAME]
        if not unknown:
            self._unsettled_since = None
        elif self._unsettled_since is None:
            self._unsettled_since = now
        if unknown and now - self._unsettled_since <= self.liveness_timeout_s:
            found = [f for f in found if f[1] != protocol.UNKNOWN_NODE_NAME]
        return [protocol.intruder_text(f) for f in found]

    # watchdog -------------------------------------------------------------------------

    def _on_watchdog(self) -> None:
        if self.finished.done():
            return
        now = time.monotonic()
        if not self.started:
            unheard = [r for r in protocol.PARTICIPANTS if r not in self.ready]
            waiting = {r: i.waiting for r, i in self.ready.items() if i.waiting}
            unmatched = self.unmatched()
            recorders = self.recorders_matched(now)
            if not unheard and not waiting and not unmatched and \
                    len(recorders) >= self.extra_subscribers:
                found = self._check_intruders(now)
                if found:
                    self.abort(f'refusing to start: publishers the handshake did not announce '
                               f'(a second instance of a node, a ros2 topic pub, ...): '
                               f'{"; ".join(found)}')
                elif self._unsettled_since is None:
                    self._start()
            elif now - self._created_s > self.start_timeout_s:
                self.abort(f'not started after start_timeout_s = {self.start_timeout_s} s: '
                           f'never heard from {unheard or "none"}; participants waiting for '
                           f'matches: {waiting or "none"}; clock endpoints unmatched: '
                           f'{unmatched or "none"}; recorders matched: '
                           f'{len(recorders)}/{self.extra_subscribers} '
                           f'({recorders or "none"}; see recorder.log)')
            return
        if now - self._pulse_s >= HEARTBEAT_PERIOD_S:  # the participants' sign of life
            self._pulse_s = now
            self.clock_pub.publish(Clock(clock=messages.stamp(self.tti_clock.stamp_ns(self.k))))
        silent = [r for r, t in self.last_heard.items() if now - t > self.liveness_timeout_s]
        if silent:
            names = [f'{r} ({self.ready[r].namespace.rstrip("/")}/{self.ready[r].node_name})'
                     for r in silent]
            self.abort(f'participant(s) silent for more than liveness_timeout_s = '
                       f'{self.liveness_timeout_s} s during TTI {self.k} (killed or hung?): '
                       f'{names}', gone=silent)
            return
        if now - self._progress_s > self.stall_timeout_s:
            waiting = [r for r in protocol.PARTICIPANTS if self.progress[r] == self.k]
            self.abort(f'TTI {self.k} did not close within stall_timeout_s = '
                       f'{self.stall_timeout_s} s; stuck at it: {waiting}')
            # not gone=waiting: they are alive (the liveness check above passed), and metrics
            # writes its own partial summary on the abort; two writers would race
            return
        if now - self._presence_s > PRESENCE_CHECK_PERIOD_S:
            self._presence_s = now
            found = self._check_intruders(now)
            if found:
                self.abort(f'intruder(s) during TTI {self.k}: publishers the handshake did not '
                           f'announce: {"; ".join(found)}')
                return
            present = {(i.node_namespace, i.node_name)
                       for i in self.get_publishers_info_by_topic(self._done_topic)}
            if any(name == protocol.UNKNOWN_NODE_NAME for _, name in present):
                return  # a name not discovered yet: look again next time
            gone = [f'{info.role} ({info.namespace.rstrip("/")}/{info.node_name})'
                    for info in self.ready.values()
                    if (info.namespace, info.node_name) not in present]
            if gone:
                self.abort(f'participant(s) disappeared during TTI {self.k}: {gone}',
                           gone=[g.split(' ')[0] for g in gone])


def main(args=None) -> int:
    return run_node(SimClockNode, args)
