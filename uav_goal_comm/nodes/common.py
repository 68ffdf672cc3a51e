"""What every node of the graph shares: parameters, the scenario, message accounting, the
ready/done handshake of a participant, and ``main``.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Header

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.config import ScenarioError

from . import accounting
from . import cdr
from . import messages
from . import protocol
from . import resume

#: exit code of a node that could not start (bad parameter, params file, checkpoint, ...)
EXIT_STARTUP = 2
#: exit code of a run that was aborted (a participant vanished, the run stalled, ...)
EXIT_ABORTED = 1
#: exit code of a node stopped by SIGINT / SIGTERM (128 + SIGINT, the shell's convention)
EXIT_INTERRUPTED = 130

#: wall-clock period of the handshake/watchdog timers; not a model number
WATCHDOG_PERIOD_S = 0.05
#: wall s a node's teardown (executor shutdown, destroy_node, rclpy shutdown) may take once
#: its part of the run is over (TeardownWatchdog); a healthy one takes well under 1 s
TEARDOWN_TIMEOUT_S = 10.0
#: wall-clock period of the liveness heartbeats during a run (participants on sim/ready, the
#: clock on /clock); the silence that counts as death is the parameter liveness_timeout_s
HEARTBEAT_PERIOD_S = 0.25


#: the input topics a participant holds until the run is 'running': a legitimate message of
#: TTI 0 may arrive before the status (it comes from another writer), so they are judged on
#: 'running', against the t0 it announces; anything sent before the start is then rejected
#: and counted as ``early`` (a bare PoseStamped() names no TTI of the run)
HELD_BEFORE_START = tuple(k for k in accounting.AUDITED if k != 'done')
#: messages held per topic before the start, at most (a legitimate publisher sends at most
#: protocol.TARGET_LEAD_TTIS before this node hears 'running'); more are rejected at once
EARLY_HOLD = 64

#: start of the log line with the process CPU time a node used during the run (bench_ros)
CPU_LINE = 'process CPU time during the run:'

#: executors a node process can spin with (measured in experiments/bench_ros.py)
EXECUTORS = ('events', 'single_threaded')


def make_executor(name: str, context=None):
    if name == 'single_threaded':
        return SingleThreadedExecutor(context=context)
    if name == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    raise ValueError(f'unknown executor {name!r}; choose one of {list(EXECUTORS)}')


class CountingPublisher:
    """A publisher that counts what it sends: the 'sent' column of the node's ledger."""

    def __init__(self, publisher, counts: dict, key: str):
        self._publisher, self._counts, self._key = publisher, counts, key

    def publish(self, msg) -> None:
        self._publisher.publish(msg)
        self._counts[self._key] += 1

    def __getattr__(self, name):
        return getattr(self._publisher, name)


class StartupError(Exception):
    """The node cannot start; the message says what to fix."""


def steady_clock() -> Clock:
    return Clock(clock_type=ClockType.STEADY_TIME)


class SimNode(Node):
    """A node of the simulation: builds the scenario from the shared YAML and counts every
    message it accepts or rejects per input topic."""

    role = 'sim'

    def __init__(self, node_name: str | None = None, **kwargs):
        super().__init__(node_name or self.role, **kwargs)
        self.finished = Future()
        self.exit_code: int | None = None
        self.reason = ''
        self.accounting: dict[str, dict[str, int]] = {}
        self.sent_counts: dict[str, int] = {}  # publisher topic key -> messages sent
        self._publishers_by_key = {}
        self._subscriptions_by_key = {}
        #: publisher topic key -> this node's own readers of it (not peers to wait for)
        self.own_readers: dict[str, int] = {}
        scenario_file = self.param('scenario_file', '', 'scenario YAML merged over the '
                                   "packaged config/scenario.yaml ('' = the packaged one)",
                                   read_only=True)
        overrides = self.param('scenario_overrides', Parameter.Type.STRING_ARRAY,
                               "scenario overrides 'section.key=value', applied last")
        self.executor_name = self.param('executor', 'events', "executor of this node's "
                                        "process: 'events' (rclpy.experimental."
                                        "EventsExecutor) or 'single_threaded'",
                                        read_only=True)
        if self.executor_name not in EXECUTORS:
            raise StartupError(f'parameter executor: {self.executor_name!r} is not one of '
                               f'{list(EXECUTORS)}')
        self.start_timeout_s = self.param('start_timeout_s', 60.0, 'wall time to wait for the '
                                          'other nodes to match before giving up, s',
                                          low=0.1, high=3600.0)
        self.extra_subscribers = self.param(
            'extra_subscribers', 0, 'recorders (run_all.sh --record) every publisher of this '
            'node waits for before the run starts; the clock also waits until that many '
            f'announced on {protocol.RECORDER_READY.name} that they matched every publisher '
            '(their side of the match), so the bag misses nothing', low=0, high=16,
            read_only=True)
        self.observer_subscribers = self.param(
            'observer_subscribers', 0, 'more subscribers (run_all.sh --wait-subscribers, '
            'e.g. ros2 topic echo) every publisher of this node but sim/ready waits for '
            'before the run starts. Not sim/ready: its pre-run messages are the handshake '
            'itself, one per participant as it is matched, so an observer that stops after '
            f'one message would leave the others waiting; during the run it is a heartbeat '
            f'every {HEARTBEAT_PERIOD_S} s, which a late observer still sees', low=0, high=15,
            read_only=True)
        self.viz_subscribers = self.param(
            'viz_subscribers', 0, 'viz observers (run_all.sh --viz) the publishers of '
            f'{", ".join(protocol.TOPICS[k].name for k in protocol.VIZ_INPUTS)} wait for '
            'before the run starts, so even a short run is drawn', low=0, high=16,
            read_only=True)
        self.resume_from = self.param(
            'resume_from', '', "the episode record (ttis.jsonl) of an interrupted run to "
            "resume ('' = a new run; run_all.sh sets it when it restarts the graph): the run "
            'starts at the first episode it does not hold completely, and every node builds '
            'its state for that TTI before the handshake (streams skipped, records reloaded)',
            read_only=True)
        self.liveness_timeout_s = self.param(
            'liveness_timeout_s', 3.0, 'during a run, a node silent for this long (wall time) '
            'counts as dead: the clock aborts naming it, participants stop if the clock is '
            f'silent; heartbeats every {HEARTBEAT_PERIOD_S} s', low=0.5, high=3600.0)
        try:
            self.scenario = load_scenario(scenario_file or None, list(overrides))
            self.tti_clock = protocol.TtiClock(self.scenario.timing.tti_s,
                                               self.scenario.timing.episode_ttis)
        except (ScenarioError, ValueError) as exc:
            raise StartupError(f'bad scenario: {exc}') from None
        self.fingerprint = protocol.scenario_fingerprint(self.scenario)
        #: the TTI the run starts at: 0, or (resume_from) the episode start it resumes at
        self.first_tti = self._resume_point()
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, 'diagnostics',
                                                     messages.OBSERVER_QOS)
        self._run_cpu_start_s: float | None = None  # process CPU time when the run started
        #: process CPU time from the start of the run to this node's last TTI (mark_run_end)
        self.run_cpu_s: float | None = None

    def _resume_point(self) -> int:
        if not self.resume_from:
            return 0
        try:
            episodes = resume.recorded_episodes(self.resume_from,
                                                self.scenario.timing.episode_ttis)
        except resume.ResumeError as exc:
            raise StartupError(f'cannot resume: {exc}') from None
        first = episodes * self.scenario.timing.episode_ttis
        self.get_logger().info(f'resuming at TTI {first} (episode {episodes}) from '
                               f'{self.resume_from}')
        return first

    def mark_run_start(self) -> None:
        """The run has started: from now on this process's CPU time counts as the run's."""
        self._run_cpu_start_s = time.process_time()

    def mark_run_end(self) -> None:
        """This node's part of the run is over (a participant: its last TTI consumed and
        sent; else at finish): the run's CPU time ends here, as the probe's does (bench_ros).
        What follows happens once per run, not per TTI (waiting for 'finished', the
        metrics summary, a first log line, which costs rclpy ~20 ms of CPU)."""
        if self._run_cpu_start_s is not None and self.run_cpu_s is None:
            self.run_cpu_s = time.process_time() - self._run_cpu_start_s

    # parameters ---------------------------------------------------------------------

    def param(self, name: str, default, description: str, *, low=None, high=None,
              read_only: bool = True):
        """Declare one parameter with a descriptor (and range) and return its value.

        Every parameter of the nodes is read once, at construction: it is read-only, so
        ``ros2 param set`` is refused with a reason instead of being ignored. ``default`` is a
        value, or a ``Parameter.Type`` of an array for an empty array of that type (rclpy
        types a bare ``[]`` as a byte array); either way the parameter has a value, so
        ``ros2 param dump`` / get_parameters show it.
        """
        descriptor = ParameterDescriptor(description=description, read_only=read_only)
        if low is not None and isinstance(default, float):
            descriptor.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                                  to_value=float(high))]
        elif low is not None and isinstance(default, int):
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                     step=1)]
        try:
            if not isinstance(default, Parameter.Type):
                return self.declare_parameter(name, default, descriptor).value
            # declared by type (writable for a moment), given an empty value of that type if
            # no override gave one, then made read-only
            writable = ParameterDescriptor(description=description)
            value = self.declare_parameter(name, default, writable).value
            if value is None:
                result = self.set_parameters([Parameter(name, default, [])])[0]
                if not result.successful:
                    raise ValueError(result.reason)
            descriptor.type = default.value
            self.set_descriptor(name, descriptor)
            return self.get_parameter(name).value
        except Exception as exc:  # rclpy raises several types for a bad override
            raise StartupError(f'parameter {name!r}: {exc}') from None

    # endpoints ------------------------------------------------------------------------

    def publisher(self, key: str, msg_type, qos=messages.LOCKSTEP_QOS):
        pub = CountingPublisher(self.create_publisher(msg_type, protocol.TOPICS[key].name, qos),
                                self.sent_counts, key)
        # a resumed run's ledger starts where an uninterrupted run's is at its first TTI
        self.sent_counts[key] = resume.count_at(key, self.first_tti,
                                                self.tti_clock.episode_ttis)
        self._publishers_by_key[key] = pub
        return pub

    def subscription(self, key: str, msg_type, callback, qos=messages.LOCKSTEP_QOS,
                     raw: bool = False):
        """``raw``: the callback gets the serialized bytes (see cdr.py)."""
        self.accounting[key] = {'accepted': resume.count_at(key, self.first_tti,
                                                            self.tti_clock.episode_ttis),
                                'rejected': 0}
        sub = self.create_subscription(msg_type, protocol.TOPICS[key].name, callback, qos,
                                       raw=raw)
        self._subscriptions_by_key[key] = sub
        return sub

    def unmatched(self) -> list[str]:
        """Endpoints of this node that have not yet matched every peer of the protocol."""
        publishes, subscribes = protocol.expected_matches(self.role)
        missing = []
        for key in self._publishers_by_key:
            # + the recorder (it subscribes to every topic) and other announced observers
            count = publishes.get(key, 0) + self.extra_subscribers + self.own_readers.get(key, 0)
            if key != 'ready':
                count += self.observer_subscribers
            if key in protocol.VIZ_INPUTS:
                count += self.viz_subscribers
            if count:
                got = self._publishers_by_key[key].get_subscription_count()
                if got < count:
                    missing.append(f'{protocol.TOPICS[key].name}: {got}/{count} subscribers')
        for key, count in subscribes.items():
            if key in self._subscriptions_by_key:
                got = self._subscriptions_by_key[key].get_publisher_count()
                if got < count:
                    missing.append(f'{protocol.TOPICS[key].name}: {got}/{count} publishers')
        return missing

    # accounting -----------------------------------------------------------------------

    def accept(self, key: str) -> None:
        self.accounting[key]['accepted'] += 1

    def reject(self, key: str, reason: str, cause: str = '') -> None:
        """Count and log (throttled) a rejected message; the node keeps running. ``cause``
        (one of accounting.RECEIVED_FIELDS after 'rejected') is counted as well."""
        counts = self.accounting[key]
        counts['rejected'] += 1
        if cause:
            counts[cause] = counts.get(cause, 0) + 1
        self.get_logger().warning(
            f'rejected a message on {protocol.TOPICS[key].name} '
            f'({self.accounting[key]["rejected"]} so far): {reason}',
            throttle_duration_sec=1.0)

    def rejected_total(self) -> int:
        return sum(a['rejected'] for a in self.accounting.values())

    def ledger(self) -> dict:
        """This node's counts: {'sent': {key: n}, 'received': {key: {accepted, rejected}}}."""
        return {'sent': dict(self.sent_counts),
                'received': {k: dict(a) for k, a in self.accounting.items()}}

    def publish_accounting(self, ns: int = 0) -> None:
        values = accounting.ledger_values(self.sent_counts, self.accounting)
        level = DiagnosticStatus.WARN if self.rejected_total() else DiagnosticStatus.OK
        self.diagnostics_pub.publish(messages.diagnostic_array(
            ns, f'{self.get_name()}: {accounting.STATUS_NAME}',
            f'{self.rejected_total()} rejected', values, level, hardware_id=self.role))

    # ending ---------------------------------------------------------------------------

    def interrupt(self, signal_name: str) -> None:
        """SIGINT / SIGTERM: end this node's part as an aborted run (the metrics node writes
        its partial summary, the clock tells the others)."""
        self.finish(EXIT_ABORTED, f'interrupted by {signal_name}; stopping')

    def finish(self, exit_code: int, reason: str = '') -> None:
        if self.finished.done():
            return
        self.exit_code = exit_code
        self.reason = reason
        if self._run_cpu_start_s is not None:  # bench_ros reads this line
            self.mark_run_end()
            self.get_logger().info(f'{CPU_LINE} {self.run_cpu_s:.6f} s')
        if reason:
            log = self.get_logger().info if exit_code == 0 else self.get_logger().error
            log(reason)
        self.publish_accounting()
        self.finished.set_result(exit_code)


class Participant(SimNode):
    """A node the clock waits for: it announces itself on sim/ready once all its endpoints
    have matched and keeps sending it during the run as a heartbeat stamped with its
    progress (the TTI it works on next); after its last TTI it sends its final ledger and
    sim/done; it stops on sim/status or when the clock falls silent."""

    def __init__(self, node_name: str | None = None, **kwargs):
        super().__init__(node_name, **kwargs)
        # every node but the clock runs on the simulated clock, unless the user says otherwise
        # (-p, a params file or parameter_overrides): then their value stands (the nodes use
        # the TTI stamps of the messages, not their clock, so the run is the same)
        if 'use_sim_time' not in self._parameter_overrides:
            self.set_parameters([Parameter('use_sim_time', value=True)])
        elif not self.get_parameter('use_sim_time').value:
            self.get_logger().info('use_sim_time is false as set: this node logs in wall time')
        self.started = False
        self.total_ttis: int | None = None  # from the clock's 'running' status
        self.clock_identity: tuple[str, str] | None = None  # (namespace, name), from it too
        self.tolerated_publishers: tuple[str, ...] = ()  # node names the clock lets through
        # the TTI this node works on next (all before it are consumed)
        self.progress_k = self.first_tti
        self._held: list[tuple] = []  # (topic key, message, publication) before 'running'
        self._held_per_key: dict[str, int] = {}
        self._inputs: dict[str, object] = {}  # key -> the node's callback
        self._replaying = False  # the held messages are being judged
        #: the writer's number of the message being handled (see ``subscription``)
        self.publication: int | None = None
        self._status_publication = 0  # the number of the clock's last status accepted
        self.ready_pub = self.publisher('ready', Header, messages.OBSERVER_QOS)
        self.done_pub = self.publisher('done', Header)
        self.subscription('status', DiagnosticArray, self._on_status)
        self._ready_info = protocol.ReadyInfo(self.role, self.get_name(), self.get_namespace(),
                                              self.fingerprint)
        self._created_s = self._heartbeat_s = self._clock_heard_s = time.monotonic()
        self._watchdog = self.create_timer(WATCHDOG_PERIOD_S, self._on_watchdog,
                                           clock=steady_clock())
        # the clock's pulse: it republishes /clock every HEARTBEAT_PERIOD_S during a run
        self.create_subscription(ClockMsg, protocol.TOPICS['clock'].name, self._on_clock_pulse,
                                 messages.CLOCK_QOS)
        self._guard_time_source()

    def _guard_time_source(self) -> None:
        """rclpy's TimeSource raises inside the executor on a /clock message with negative
        seconds, which kills the process: drop such messages first (and count them)."""
        sub = getattr(getattr(self, '_time_source', None), '_clock_sub', None)
        if sub is None:
            return
        self.accounting['clock'] = {'accepted': 0, 'rejected': 0}
        original = sub.callback

        def guarded(msg):
            if msg.clock.sec < 0:
                self.reject('clock', f'negative time {msg.clock.sec} s')
                return
            self.accept('clock')
            original(msg)
        sub.callback = guarded

    # inputs: the writer of each message, and what comes before the start ---------------

    def subscription(self, key: str, msg_type, callback, qos=messages.LOCKSTEP_QOS,
                     raw: bool = False):
        """Every input of a participant also gets its message info: ``self.publication`` is
        the number its writer gave the message being handled (1, 2, ...; None if the rmw
        numbers none), which the writer check of ``_offer`` and ``status_problem`` use. The
        lock-step inputs (HELD_BEFORE_START) are held until the run is 'running'."""
        held = key in HELD_BEFORE_START

        def deliver(msg, info=None):
            # the EventsExecutor of rclpy 7.1.6 hands a WithMessageInfo callback the (message,
            # info) pair as one argument, the other executors two arguments
            if info is None and type(msg) is tuple:
                msg, info = msg
            publication = info['publication_sequence_number'] if info is not None else None
            if held and not self.started:
                self._hold(key, msg, publication)
                return
            self.publication = publication
            callback(msg)
        self._inputs[key] = callback
        sub = super().subscription(key, msg_type, deliver, qos, raw)
        with_message_info(sub)
        return sub

    def _hold(self, key: str, msg, publication) -> None:
        held = self._held_per_key.get(key, 0)
        if held >= EARLY_HOLD:
            self.reject(key, f'delivered before the run is running, with {held} others '
                        'held already', 'early')
            return
        self._held_per_key[key] = held + 1
        self._held.append((key, msg, publication))

    def _release_held(self) -> None:
        """'running' is in: judge what was held, in the order it came, as if it came now;
        what the run did not send is rejected and counted as early."""
        held, self._held = self._held, []
        self._replaying = True
        try:
            for key, msg, publication in held:
                if self.finished.done():
                    break
                self.publication = publication
                self._inputs[key](msg)
        finally:
            self._replaying = False

    def _count_unreleased(self) -> None:
        """The run ends without having started: whatever was held is early."""
        for key, _, _ in self._held:
            self.reject(key, 'delivered before the run, which never started', 'early')
        self._held = []

    def finish(self, exit_code: int, reason: str = '') -> None:
        if not self.started and not self.finished.done():
            self._count_unreleased()
        super().finish(exit_code, reason)

    def reject(self, key: str, reason: str, cause: str = '') -> None:
        if self._replaying and cause != 'early':  # (held, then judged on 'running')
            counts = self.accounting[key]
            counts['early'] = counts.get('early', 0) + 1
            reason = f'delivered before the run was running: {reason}'
        super().reject(key, reason, cause)

    def _publishers_on(self, key: str) -> str:
        """'; publishers on <topic> now: ...' (who may have sent it), for a log line."""
        topic = self.resolve_topic_name(protocol.TOPICS[key].name)
        names = [f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                 for i in self.get_publishers_info_by_topic(topic)]
        return f'; publishers on {topic} now: {names}'

    def _on_clock_pulse(self, msg) -> None:
        self._clock_heard_s = time.monotonic()

    def take(self, key: str, header, parse) -> int | None:
        """Validate one input message and put it in ``self.inbox``: the TTI k its stamp
        names, or None after counting and logging why it was rejected. ``parse()`` returns the
        value to store or raises ValueError."""
        try:
            k = self.tti_clock.index(messages.stamp_ns(header))
            value = parse()
        except ValueError as exc:
            self.reject(key, str(exc))
            return None
        return self._offer(key, k, value)

    def take_raw(self, key: str, raw: bytes, layout, parse, count: int = 1) -> int | None:
        """``take`` for a message received as bytes of a cdr.Layout: ``parse(block)`` gets
        its float64 block (count, doubles) and returns the value or raises ValueError."""
        return self._take_layout(key, raw, layout.decode, parse, count)

    def take_values(self, key: str, raw: bytes, layout, parse, count: int = 1) -> int | None:
        """``take_raw`` with the block as Python floats: ``parse(values)`` gets the count x
        doubles float64 of a cdr.Layout message, flat (cdr.Layout.decode_values)."""
        return self._take_layout(key, raw, layout.decode_values, parse, count)

    def _take_layout(self, key: str, raw: bytes, decode, parse, count: int) -> int | None:
        try:
            ns, decoded = decode(raw, protocol.TOPICS[key].name, count)
            k = self.tti_clock.index(ns)
            value = parse(decoded)
        except ValueError as exc:
            self.reject(key, str(exc))
            return None
        return self._offer(key, k, value)

    def take_diagnostic(self, key: str, raw: bytes, status: str, parse) -> int | None:
        """``take`` for a DiagnosticArray received as bytes: ``parse(values, k)`` gets the
        values of its status named ``status`` and the TTI its stamp names."""
        what = protocol.TOPICS[key].name
        try:
            ns, statuses = cdr.diagnostic_statuses(raw, what)
            k = self.tti_clock.index(ns)
            value = parse(cdr.diagnostic_values(statuses, status, what), k)
        except ValueError as exc:
            self.reject(key, str(exc))
            return None
        return self._offer(key, k, value)

    def _offer(self, key: str, k: int, value) -> int | None:
        # the announced writer of a lock-step topic sends one message per TTI from its first
        # one: TTI k is its publication k - first + 1, whatever else anyone sends
        publication = self.publication
        if publication is not None and publication != k - self.first_tti + 1:
            self.reject(key, f'a publisher the handshake did not announce: TTI {k} as its '
                        f'publication {publication}, the announced one numbers it '
                        f'{k - self.first_tti + 1}{self._publishers_on(key)}',
                        'foreign')
            return None
        problem = self.inbox.offer(key, k, value)
        if problem:
            self.reject(key, problem)
            return None
        self.accept(key)
        return k

    def closed(self, k: int) -> None:
        """This node has consumed (and sent) everything of TTI k."""
        self.progress_k = k + 1
        if self.progress_k == self.total_ttis:
            self._done()

    def _done(self) -> None:
        # every lock-step message of this node is sent and consumed: sim/done (the clock ends
        # the run when all five are in), then the final ledger, which counts it
        self.mark_run_end()
        ns = self.tti_clock.stamp_ns(self.total_ttis - 1)
        self.done_pub.publish(Header(stamp=messages.stamp(ns), frame_id=self.role))
        self.publish_accounting(ns)

    def _on_watchdog(self) -> None:
        if self.finished.done():
            return
        clock_publishers = self._subscriptions_by_key['status'].get_publisher_count()
        if not self.started:
            missing = self.unmatched()
            # announced also while waiting, so the clock can say what everyone waits for
            self.ready_pub.publish(Header(frame_id=protocol.ready_text(
                self._ready_info._replace(waiting=', '.join(missing)))))
            if missing and time.monotonic() - self._created_s > self.start_timeout_s:
                self.finish(EXIT_ABORTED, f'gave up after start_timeout_s = '
                            f'{self.start_timeout_s} s; unmatched: {"; ".join(missing)}')
            return
        now = time.monotonic()
        if now - self._heartbeat_s >= HEARTBEAT_PERIOD_S:  # 'alive' for the clock
            self._heartbeat_s = now
            self.ready_pub.publish(Header(
                stamp=messages.stamp(self.tti_clock.stamp_ns(self.progress_k)),
                frame_id=protocol.ready_text(self._ready_info)))
        if clock_publishers == 0:  # it was matched when it announced the start
            self.finish(EXIT_ABORTED, 'sim_clock disappeared (no publisher on '
                        f'{protocol.TOPICS["status"].name}); stopping')
        elif now - self._clock_heard_s > self.liveness_timeout_s:
            self.finish(EXIT_ABORTED, 'sim_clock silent (no /clock heartbeat) for more than '
                        f'liveness_timeout_s = {self.liveness_timeout_s} s: killed or hung? '
                        'stopping')

    # sim/status: only from the clock ---------------------------------------------------

    def _on_status(self, msg: DiagnosticArray) -> None:
        problem, cause = self.status_problem(msg)
        if problem:
            text = msg.status[0].message if msg.status else ''
            self.reject('status', f'status {text[:60]!r} refused: {problem}', cause)
            return
        self.accept('status')
        self._status_publication = self.publication or self._status_publication + 1
        status = msg.status[0]
        if status.message == 'running':
            self._on_running(messages.diagnostic_values(msg, protocol.CLOCK))
        elif status.message == 'finished':
            self.finish(0, f'run finished: {status.values and status.values[0].value}')
        else:  # aborted
            self.finish(EXIT_ABORTED, f'run {status.message}')

    def status_problem(self, msg: DiagnosticArray) -> tuple[str, str]:
        """Why a sim/status message is not the clock's next status of this run, and the
        cause to count ('foreign' or ''); ('', '') if it is. The one acceptance function of
        sim/status, for every kind of status.

        Per message: the clock's status writer numbers its messages 1, 2, ... and this node
        matched it before the start, so it hears every one: a message numbered otherwise is
        another writer's (a ``ros2 topic pub --once`` is always number 1; the clock's
        'running' is 1, so anything after it is 2 or more), however briefly its publisher
        existed. Per kind: 'running' once, with valid values, from the node it names;
        'finished' only after this node's last TTI and stamped with it; for both, sim/status
        must have no publisher but the clock (and the node names it tolerates) when they
        come, as a second writer could have sent a message numbered right."""
        publication = self.publication
        if publication is not None and publication != self._status_publication + 1:
            return (f"not the clock's next status: publication {publication} of its writer, "
                    f"the clock's next is {self._status_publication + 1}"
                    f'{self._publishers_on("status")}', 'foreign')
        if not msg.status:
            return 'empty DiagnosticArray', ''
        text = msg.status[0].message
        if text == 'running':
            if self.started:  # a replay must not restart anything
                return 'repeated running status', ''
            try:
                values = messages.diagnostic_values(msg, protocol.CLOCK)
                self._announced_start(values, int(values['ttis']))
                protocol.TtiClock(self.scenario.timing.tti_s, 1).start(int(values['t0_ns']))
                clock = (values['namespace'], values['node'])
            except (KeyError, ValueError) as exc:
                return (f'running status without valid ttis / first_tti / t0_ns / node values: '
                        f'{exc}'), ''
            return self._status_publishers_problem(clock, _names(values.get('tolerated', ''))), ''
        if text == 'finished':
            if not self.started:
                return 'the run has not started', ''
            if self.progress_k != self.total_ttis:
                return f'this node is at TTI {self.progress_k} of {self.total_ttis}', ''
            last_ns = self.tti_clock.stamp_ns(self.total_ttis - 1)
            if messages.stamp_ns(msg.header) != last_ns:
                return (f'stamped {messages.stamp_ns(msg.header)} ns, not the last TTI '
                        f'({last_ns} ns)'), ''
            return self._status_publishers_problem(self.clock_identity,
                                                   self.tolerated_publishers), ''
        if text.startswith('aborted'):
            return '', ''
        return f'unknown status {text[:60]!r}', ''

    def _status_publishers_problem(self, clock: tuple[str, str], tolerated) -> str:
        """'' if sim/status has no publisher but ``clock`` (namespace, node) and the node
        names ``tolerated`` (see protocol.status_publishers_problem); else what it has."""
        topic = self.resolve_topic_name(protocol.TOPICS['status'].name)
        endpoints = [(i.node_namespace, i.node_name)
                     for i in self.get_publishers_info_by_topic(topic)]
        return protocol.status_publishers_problem(topic, endpoints, clock, tolerated)

    def _on_running(self, values: dict[str, str]) -> None:
        self.started = True
        self.total_ttis = int(values['ttis'])
        first = self._announced_start(values, self.total_ttis)  # checked by status_problem
        self.tti_clock.start(int(values['t0_ns']))
        self.clock_identity = (values['namespace'], values['node'])
        self.tolerated_publishers = _names(values.get('tolerated', ''))
        self._clock_heard_s = time.monotonic()
        self.mark_run_start()
        if first != self.first_tti:
            self.finish(EXIT_ABORTED, f'the clock starts the run at TTI {first}, this node '
                        f'was built for TTI {self.first_tti} (resume_from '
                        f'{self.resume_from!r}): every node must resume from the same '
                        'episode record')
            return
        self.on_start()
        if self.progress_k == self.total_ttis:
            self._done()  # a resumed run whose every record was in: nothing to wait for
            return
        self._release_held()

    def on_start(self) -> None:
        """Hook: the clock announced the start of the run."""

    # resuming -------------------------------------------------------------------------

    def _announced_start(self, values: dict, total: int) -> int:
        """The TTI the 'running' status starts the run at (``first_tti``, 0 if absent: a new
        run); ValueError unless it is an episode start in 0..total (total: a resumed run
        whose every record was in, which only has to end)."""
        first = int(values.get('first_tti', '0'))
        if not 0 <= first <= total or first % self.tti_clock.episode_ttis:
            raise ValueError(f'first_tti {first} is not an episode start in 0..{total}')
        return first


def _names(text: str) -> tuple[str, ...]:
    """The node names of a comma-separated list."""
    return tuple(t for t in text.split(',') if t)


def with_message_info(sub) -> None:
    """Have the executors hand ``sub``'s callback the message info as well (the callback
    takes the message, and the info as an optional second argument or in a pair)."""
    sub._callback_type = Subscription.CallbackType.WithMessageInfo


def log_startup_error(role: str, exc: Exception) -> None:
    """Log why a node cannot start through a node's logger, so it also reaches /rosout (the
    node that failed is gone: a stand-in of the same name and namespace reports it)."""
    try:
        reporter = rclpy.create_node(role)
    except Exception:  # e.g. a name rcl refuses: the console logger still says it
        rclpy.logging.get_logger(role).error(f'cannot start: {exc}')
        return
    reporter.get_logger().error(f'cannot start: {exc}')
    reporter.destroy_node()


class TeardownWatchdog:
    """Armed before a node's teardown, disarmed after it. Seen in CI and under load, rarely:
    a node whose part of the run was over stuck in rclpy / Fast DDS teardown, forever (with
    `ros2 run` nothing stops it; run_all.sh's supervisor SIGKILLs it after --grace). A
    teardown that takes longer than ``timeout_s`` wall s says so on stderr with every
    thread's traceback and ends the process with the node's own exit code: what the node had
    to do and write is done; only its goodbye to DDS is lost (its peers see it leave when its
    lease ends). If the hang holds the GIL, so that no Python thread can run, faulthandler's
    C thread prints the tracebacks and exits with code 1 five seconds later; run_all.sh's
    supervisor recognizes that after a finished run (its ``TEARDOWN_BACKSTOP``). Seen so in CI:
    the hang was inside rclpy's ``destroy_node`` (``destroy_when_not_in_use``)."""

    def __init__(self, name: str, exit_code: int, timeout_s: float = TEARDOWN_TIMEOUT_S):
        self.name, self.exit_code, self.timeout_s = name, exit_code, timeout_s
        self._timer = threading.Timer(timeout_s, self._expire)
        self._timer.daemon = True

    def __enter__(self) -> TeardownWatchdog:
        self._timer.start()
        faulthandler.dump_traceback_later(self.timeout_s + 5.0, exit=True)
        return self

    def __exit__(self, *exc) -> None:
        faulthandler.cancel_dump_traceback_later()
        self._timer.cancel()

    def _expire(self) -> None:
        faulthandler.cancel_dump_traceback_later()
        try:
            print(f'[{self.name}] teardown did not end within {self.timeout_s:g} s (rclpy / '
                  f'DDS): exiting with code {self.exit_code}; where every thread was:',
                  file=sys.stderr, flush=True)
            faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
            sys.stdout.flush()
        finally:
            os._exit(self.exit_code)


def teardown(name: str, exit_code: int, node, executor) -> None:
    """End a node process's ROS side, under a TeardownWatchdog: the executor first (before
    destroy_node: an executor still holding the node's events made destroy_node spin in
    EventHandler.__exit__ after a finished run, seen in CI), then the node, then rclpy."""
    with TeardownWatchdog(name, exit_code):
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def run_node(node_class, args=None) -> int:
    """``main`` of every node: start, spin until the run ends, return the exit code."""
    # SIGINT / SIGTERM are this function's, not rclpy's (which would shut the context down
    # at once): the node ends its part of the run while it can still publish (the clock
    # announces the abort, metrics writes its partial summary); a second signal stops it hard
    signals = []

    def on_signal(signum, frame):
        if signals:
            raise KeyboardInterrupt
        signals.append(signal.Signals(signum).name)

    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rcl reports a bad --params-file / --ros-args here
        # no context, so no node and no /rosout: the console logger only
        rclpy.logging.get_logger(node_class.role).error(f'cannot start: {exc}')
        return EXIT_STARTUP
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = executor = None
    code = EXIT_ABORTED  # what an unexpected exception leaves
    try:
        try:
            node = node_class()
        except StartupError as exc:
            log_startup_error(node_class.role, exc)
            code = EXIT_STARTUP
            return code
        executor = make_executor(node.executor_name)
        executor.add_node(node)
        # spin_once in a loop: EventsExecutor.spin_until_future_complete (rclpy 7.1.6)
        # busy-waits without running timers, and a loop also notices an external shutdown
        interrupted = False
        while not node.finished.done() and rclpy.ok():
            if signals and not interrupted:
                interrupted = True
                node.interrupt(signals[0])
                continue
            executor.spin_once(timeout_sec=WATCHDOG_PERIOD_S)
        if signals:
            code = EXIT_INTERRUPTED
        elif node.exit_code is not None:
            code = node.exit_code
        return code
    except (KeyboardInterrupt, ExternalShutdownException):
        code = EXIT_INTERRUPTED
        return code
    finally:
        teardown(node_class.role, code, node, executor)
        for signum, handler in previous.items():
            signal.signal(signum, handler)
