"""What every node of the graph shares: parameters, the scenario, message accounting, the
ready/done handshake of a participant, and ``main``.
"""

from __future__ import annotations

import sys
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
from rclpy.task import Future
from std_msgs.msg import Header

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.config import ScenarioError

from . import messages
from . import protocol

#: exit code of a node that could not start (bad parameter, params file, checkpoint, ...)
EXIT_STARTUP = 2
#: exit code of a run that was aborted (a participant vanished, the run stalled, ...)
EXIT_ABORTED = 1

#: wall-clock period of the handshake/watchdog timers; not a model number
WATCHDOG_PERIOD_S = 0.05


#: executors a node process can spin with (measured in experiments/bench_ros.py)
EXECUTORS = ('events', 'single_threaded')


def make_executor(name: str, context=None):
    if name == 'single_threaded':
        return SingleThreadedExecutor(context=context)
    if name == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    raise ValueError(f'unknown executor {name!r}; choose one of {list(EXECUTORS)}')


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
        self._publishers_by_key = {}
        self._subscriptions_by_key = {}
        scenario_file = self.param('scenario_file', '', 'scenario YAML merged over the '
                                   "packaged config/scenario.yaml ('' = the packaged one)",
                                   read_only=True)
        overrides = self.param('scenario_overrides', Parameter.Type.STRING_ARRAY,
                               "scenario overrides 'section.key=value', applied last",
                               read_only=True) or []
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
        try:
            self.scenario = load_scenario(scenario_file or None, list(overrides))
            self.tti_clock = protocol.TtiClock(self.scenario.timing.tti_s,
                                               self.scenario.timing.episode_ttis)
        except (ScenarioError, ValueError) as exc:
            raise StartupError(f'bad scenario: {exc}') from None
        self.fingerprint = protocol.scenario_fingerprint(self.scenario)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, 'diagnostics',
                                                     messages.OBSERVER_QOS)

    # parameters ---------------------------------------------------------------------

    def param(self, name: str, default, description: str, *, low=None, high=None,
              read_only: bool = False):
        """Declare one parameter with a descriptor (and range) and return its value."""
        descriptor = ParameterDescriptor(description=description, read_only=read_only)
        if low is not None and isinstance(default, float):
            descriptor.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                                  to_value=float(high))]
        elif low is not None and isinstance(default, int):
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                     step=1)]
        try:
            return self.declare_parameter(name, default, descriptor).value
        except Exception as exc:  # rclpy raises several types for a bad override
            raise StartupError(f'parameter {name!r}: {exc}') from None

    # endpoints ------------------------------------------------------------------------

    def publisher(self, key: str, msg_type, qos=messages.LOCKSTEP_QOS):
        pub = self.create_publisher(msg_type, protocol.TOPICS[key].name, qos)
        self._publishers_by_key[key] = pub
        return pub

    def subscription(self, key: str, msg_type, callback, qos=messages.LOCKSTEP_QOS):
        self.accounting[key] = {'accepted': 0, 'rejected': 0}
        sub = self.create_subscription(msg_type, protocol.TOPICS[key].name, callback, qos)
        self._subscriptions_by_key[key] = sub
        return sub

    def unmatched(self) -> list[str]:
        """Endpoints of this node that have not yet matched every peer of the protocol."""
        publishes, subscribes = protocol.expected_matches(self.role)
        missing = []
        for key, count in publishes.items():
            if key in self._publishers_by_key:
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

    def reject(self, key: str, reason: str) -> None:
        """Count and log (throttled) a rejected message; the node keeps running."""
        self.accounting[key]['rejected'] += 1
        self.get_logger().warning(
            f'rejected a message on {protocol.TOPICS[key].name} '
            f'({self.accounting[key]["rejected"]} so far): {reason}',
            throttle_duration_sec=1.0)

    def rejected_total(self) -> int:
        return sum(a['rejected'] for a in self.accounting.values())

    def publish_accounting(self, ns: int = 0) -> None:
        values = {f'{protocol.TOPICS[k].name}.{field}': n for k, a in self.accounting.items()
                  for field, n in a.items()}
        level = DiagnosticStatus.WARN if self.rejected_total() else DiagnosticStatus.OK
        self.diagnostics_pub.publish(messages.diagnostic_array(
            ns, f'{self.get_name()}: message accounting',
            f'{self.rejected_total()} rejected', values, level, hardware_id=self.role))

    # ending ---------------------------------------------------------------------------

    def finish(self, exit_code: int, reason: str = '') -> None:
        if self.finished.done():
            return
        self.exit_code = exit_code
        self.reason = reason
        if reason:
            log = self.get_logger().info if exit_code == 0 else self.get_logger().error
            log(reason)
        self.publish_accounting()
        self.finished.set_result(exit_code)


class Participant(SimNode):
    """A node the clock waits for: it announces itself on sim/ready once all its endpoints
    have matched, reports sim/done for every TTI it has consumed, and stops on sim/status."""

    def __init__(self, node_name: str | None = None, **kwargs):
        overrides = list(kwargs.pop('parameter_overrides', None) or [])
        if not any(p.name == 'use_sim_time' for p in overrides):
            # every node but the clock runs on the simulated clock
            overrides.append(Parameter('use_sim_time', value=True))
        super().__init__(node_name, parameter_overrides=overrides, **kwargs)
        self.started = False
        self.ready_pub = self.publisher('ready', Header, messages.OBSERVER_QOS)
        self.done_pub = self.publisher('done', Header)
        self.subscription('status', DiagnosticArray, self._on_status)
        self._ready_info = protocol.ReadyInfo(self.role, self.get_name(), self.get_namespace(),
                                              self.fingerprint)
        self._created_s = time.monotonic()
        self._watchdog = self.create_timer(WATCHDOG_PERIOD_S, self._on_watchdog,
                                           clock=steady_clock())

    def done(self, k: int) -> None:
        self.done_pub.publish(Header(stamp=messages.stamp(self.tti_clock.stamp_ns(k)),
                                     frame_id=self.role))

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
        if clock_publishers == 0:  # it was matched when it announced the start
            self.finish(EXIT_ABORTED, 'sim_clock disappeared (no publisher on '
                        f'{protocol.TOPICS["status"].name}); stopping')

    def _on_status(self, msg: DiagnosticArray) -> None:
        try:
            status = msg.status[0]
        except IndexError:
            self.reject('status', 'empty DiagnosticArray')
            return
        self.accept('status')
        if status.message == 'running':
            self.started = True
            self.on_start()
        elif status.message == 'finished':
            self.finish(0, f'run finished: {status.values and status.values[0].value}')
        elif status.message.startswith('aborted'):
            self.finish(EXIT_ABORTED, f'run {status.message}')

    def on_start(self) -> None:
        """Hook: the clock announced the start of the run."""


def run_node(node_class, args=None) -> int:
    """``main`` of every node: start, spin until the run ends, return the exit code."""
    try:
        rclpy.init(args=args)
    except Exception as exc:  # rcl reports a bad --params-file / --ros-args here
        print(f'{node_class.role}: cannot start: {exc}', file=sys.stderr)
        return EXIT_STARTUP
    node = None
    try:
        try:
            node = node_class()
        except StartupError as exc:
            print(f'{node_class.role}: cannot start: {exc}', file=sys.stderr)
            return EXIT_STARTUP
        executor = make_executor(node.executor_name)
        executor.add_node(node)
        # spin_once in a loop: EventsExecutor.spin_until_future_complete (rclpy 7.1.6)
        # busy-waits without running timers, and a loop also notices an external shutdown
        while not node.finished.done() and rclpy.ok():
            executor.spin_once(timeout_sec=WATCHDOG_PERIOD_S)
        return node.exit_code if node.exit_code is not None else EXIT_ABORTED
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
