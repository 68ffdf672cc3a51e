"""Intruders named, never silent: an extra publisher on a lock-step or control topic refuses
the run before the start and aborts it during the run, naming node, namespace and topic; a
forged 'finished' status is refused by every participant."""

import time

from geometry_msgs.msg import PoseStamped
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from uav_goal_comm_interfaces.msg import RunStatus

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.policies import PController
from uav_goal_comm.graph import protocol
from uav_goal_comm.graph.reference import first_difference
from uav_goal_comm.graph.reference import reference_records
from uav_goal_comm.nodes import messages
from uav_goal_comm.nodes.inprocess import run_in_process

pytestmark = pytest.mark.rclpy

OVERRIDES = ['timing.episode_ttis=20']
#: the runs (20 episodes, 400 TTIs)
EPISODES = 20
#: a run an intruder or a forger joins is held before this TTI (the target's hold_at_tti,
#: test/held_runs.py): still going when the clock's graph check looks (every 0.5 s wall),
#: however slow the machine, instead of long enough to be; a tolerated forger's run is
#: released once every reader counted the forgery
HOLD_AT_TTI = 40
HELD = {'hold_at_tti': HOLD_AT_TTI}


def _run(domain_id, clock=None, episodes=EPISODES, liveness_timeout_s=3.0, target=None,
         **kwargs):
    return run_in_process({'scenario_overrides': OVERRIDES, 'start_timeout_s': 30.0,
                           'liveness_timeout_s': liveness_timeout_s},
                          {'sim_clock': {'episodes': episodes} | (clock or {}),
                           'target': target or {}},
                          domain_id=domain_id, timeout_s=120.0, **kwargs)


#: for the cases that must end in a complete run: a process starved for seconds on a loaded
#: machine must not pass for a dead one (liveness is not what they test)
PATIENT_S = 30.0


def _pose_publisher(context, name):
    node = Node(name, context=context)
    pub = node.create_publisher(PoseStamped, protocol.TOPICS['uav_pose'].name,
                                messages.LOCKSTEP_QOS)
    pub.publish(PoseStamped())  # a default pose: stamp 0, the first TTI's
    return node


def _release(nodes) -> bool:
    """Let the held run go on (the target's hold_at_tti = -1); whether the target took it."""
    return nodes['target'].set_parameters([Parameter('hold_at_tti', value=-1)])[0].successful


def _clock_reason(run):
    return run.nodes['sim_clock'].reason


def _assert_completed_unchanged(run):
    """Every node exited 0 and the records equal the core env's (EPISODES, P-controller)."""
    assert set(run.exit_codes.values()) == {0}, (run.exit_codes, _clock_reason(run))
    scenario = load_scenario(None, OVERRIDES)
    assert first_difference(run.records, reference_records(
        scenario, PController(scenario), EPISODES)) is None


def _uav_pose_counts(run) -> dict:
    """role -> its uav/pose counts, for each reader of the topic (bs_agent, channel)."""
    return {role: run.nodes[role].accounting['uav_pose']
            for role in protocol.TOPICS['uav_pose'].subscribers}


def test_an_extra_publisher_before_the_start_refuses_the_run(ros_domain_id):
    run = _run(ros_domain_id, before_spin=lambda nodes, context: [
        _pose_publisher(context, 'intruder')])
    assert set(run.exit_codes.values()) == {1}, run.exit_codes
    reason = _clock_reason(run)
    assert 'refusing to start' in reason and "node 'intruder' (namespace '/')" in reason
    assert 'publishes on /uav/pose' in reason
    assert run.records == [] and run.nodes['sim_clock'].started is False
    for role in protocol.PARTICIPANTS:
        assert 'refusing to start' in run.nodes[role].reason, role


@pytest.mark.parametrize('name', ['intruder', 'uav'])  # 'uav': a second instance of a node
def test_an_extra_publisher_during_the_run_aborts_it_naming_the_intruder(ros_domain_id, name):
    added = []

    def on_spin(nodes, executor):
        if not added and len(nodes['metrics'].records) >= 10:
            added.append(_pose_publisher(nodes['uav'].context, name))
            executor.add_node(added[0])

    try:
        run = _run(ros_domain_id, on_spin=on_spin, target=HELD)
    finally:
        for node in added:
            node.destroy_node()
    assert added, 'the run ended before the intruder came'
    assert set(run.exit_codes.values()) == {1}, run.exit_codes
    reason = _clock_reason(run)
    assert 'intruder(s) during TTI' in reason, reason
    assert f"node '{name}' (namespace '/') publishes on /uav/pose" in reason
    assert 10 <= len(run.records) <= HOLD_AT_TTI  # aborted while held
    summary = run.summary
    assert summary['complete'] is False and summary['failed'] is True
    assert any(f"node '{name}'" in f for f in summary['failure']), summary['failure']


class Forger(Node):
    """Publishes a 'finished' status on sim/status, stamped with the run's last TTI and with
    the clock's values, in the middle of the run."""

    def __init__(self, context, tti_clock, total_ttis):
        super().__init__('forger', context=context)
        self.total_ttis = total_ttis
        self.pub = self.create_publisher(RunStatus, protocol.TOPICS['status'].name,
                                         messages.LOCKSTEP_QOS)
        self.tti_clock = tti_clock
        self.sent = 0

    def forge(self):
        if self.pub.get_subscription_count() < len(protocol.PARTICIPANTS):
            return  # not matched yet: it would reach no one
        self.pub.publish(messages.run_status(
            self.tti_clock.stamp_ns(self.total_ttis - 1), RunStatus.FINISHED,
            ttis=self.total_ttis))
        self.sent += 1


def _forged_run(domain_id, clock=None, release=False):
    """The forger joins after 10 TTIs and sends 3 forged 'finished' while the run is held
    before TTI HOLD_AT_TTI. ``release``: the run is let go, once every participant counted
    all 3 as rejected in its own ledger (the delivery, not the forger's matched count)."""
    forgers, released = [], []

    def on_spin(nodes, executor):
        if not forgers and len(nodes['metrics'].records) >= 10:
            forgers.append(Forger(nodes['uav'].context, nodes['uav'].tti_clock,
                                  nodes['sim_clock'].total_ttis))
            executor.add_node(forgers[0])
        elif forgers and forgers[0].sent < 3:
            forgers[0].forge()
        elif release and forgers and not released and all(
                nodes[role].accounting['status'].get('rejected', 0) >= 3
                for role in protocol.PARTICIPANTS):
            released.append(_release(nodes))

    try:
        run = _run(domain_id, clock, on_spin=on_spin, target=HELD)
    finally:
        for node in forgers:
            node.destroy_node()
    assert forgers, 'the run ended before the forger came'
    assert released == ([True] if release else [])
    return run, forgers[0]


def test_a_forged_finished_is_refused_and_the_forger_named(ros_domain_id):
    run, forger = _forged_run(ros_domain_id)
    assert forger.sent > 0
    assert set(run.exit_codes.values()) == {1}, run.exit_codes  # not a clean 'finished'
    assert len(run.records) <= HOLD_AT_TTI  # aborted while held
    reason = _clock_reason(run)
    assert "node 'forger' (namespace '/') publishes on /sim/status" in reason, reason


def test_a_forged_finished_is_refused_by_every_participant(ros_domain_id):
    # the clock lets the forger through: the participants' own check is what stops it
    run, forger = _forged_run(ros_domain_id, {'tolerated_publishers': ['forger']},
                              release=True)
    assert forger.sent == 3
    _assert_completed_unchanged(run)
    for role in protocol.PARTICIPANTS:  # all 3 reached every participant, each refused
        counts = run.nodes[role].accounting['status']
        assert counts['rejected'] == 3 and counts['accepted'] == 2, (role, counts)
    for role in protocol.PARTICIPANTS:
        assert run.nodes[role].accounting['status']['rejected'] >= 1, role


class OneShot(Node):
    """Publishes one message on a topic once ``ready()`` holds and it has ``matched``
    subscribers, then leaves the graph: a `ros2 topic pub --once`."""

    def __init__(self, context, name, key, msg_type):
        super().__init__(name, context=context)
        self.pub = self.create_publisher(msg_type, protocol.TOPICS[key].name,
                                         messages.LOCKSTEP_QOS)
        self.sent = 0


def test_inputs_before_the_start_are_ignored_and_counted(ros_domain_id):
    """A default PoseStamped() (stamp 0) reaches bs_agent and channel before the run is
    'running': it is held, then rejected as early against the announced t0; TTI 0 is the real
    uav's and nobody blames it."""
    shots = []

    def before_spin(nodes, context):
        # nothing spins yet, so the run cannot start; DDS matches on its own threads
        shot = OneShot(context, 'early', 'uav_pose', PoseStamped)
        shots.append(shot)
        deadline = time.monotonic() + 60
        while shot.pub.get_subscription_count() < 2:
            assert time.monotonic() < deadline, 'bs_agent and channel did not match'
            time.sleep(0.05)
        shot.pub.publish(PoseStamped())
        shot.sent += 1
        return shots

    # tolerated: the clock would otherwise refuse to start while it is still in the graph
    run = _run(ros_domain_id, {'tolerated_publishers': ['early']}, EPISODES, PATIENT_S,
               before_spin=before_spin)
    assert shots[0].sent == 1
    _assert_completed_unchanged(run)
    for role, counts in _uav_pose_counts(run).items():
        assert counts == {'accepted': EPISODES * 20, 'rejected': 1, 'early': 1}, (role, counts)
    assert run.nodes['sim_clock'].tti_clock.stamp_ns(0) == protocol.RUN_EPOCH_NS != 0


class Echo(Node):
    """On every pose of TTI k the uav sends, at once sends a copy stamped TTI k + 1 -- the
    pose bs_agent and channel take next, before the uav has flown TTI k: right topic, type,
    stamp and content, only the writer is not the announced one."""

    def __init__(self, context, tti_clock, limit):
        super().__init__('echo', context=context)
        self.pub = self.create_publisher(PoseStamped, protocol.TOPICS['uav_pose'].name,
                                         messages.LOCKSTEP_QOS)
        self.create_subscription(PoseStamped, protocol.TOPICS['uav_pose'].name, self._on_pose,
                                 messages.LOCKSTEP_QOS)
        self.tti_clock, self.limit, self.sent = tti_clock, limit, 0

    def _on_pose(self, msg):
        if self.sent >= self.limit or msg.header.frame_id != messages.WORLD_FRAME:
            return
        k = self.tti_clock.index(messages.stamp_ns(msg.header))
        msg.header.stamp = messages.stamp(self.tti_clock.stamp_ns(k + 1))
        msg.header.frame_id = 'echo'  # (not heard back as the uav's)
        self.pub.publish(msg)
        self.sent += 1


def test_a_well_stamped_message_from_an_unannounced_writer_is_rejected(ros_domain_id):
    echoes = []

    def before_spin(nodes, context):
        echoes.append(Echo(context, nodes['uav'].tti_clock, 50))
        return echoes

    run = _run(ros_domain_id, {'tolerated_publishers': ['echo']}, EPISODES, PATIENT_S,
               before_spin=before_spin)
    assert echoes[0].sent == 50
    _assert_completed_unchanged(run)
    for role, counts in _uav_pose_counts(run).items():
        assert counts['accepted'] == EPISODES * 20, (role, counts)
        # every echo that reached it is refused by its writer, whatever its timing
        assert counts['foreign'] == counts['rejected'] >= 1, (role, counts)


def test_a_forged_aborted_does_not_stop_the_run_and_the_clock_names_it(ros_domain_id):
    """The run is held before TTI HOLD_AT_TTI (the target's hold_at_tti) until the clock and
    every participant counted the forged 'aborted' as rejected (their own ledgers: the
    delivery, not the writer's matched count), then released to its end."""
    forgers, released = [], []
    readers = protocol.PARTICIPANTS + (protocol.CLOCK,)

    def on_spin(nodes, executor):
        if not forgers and len(nodes['metrics'].records) >= 10:
            forgers.append(OneShot(nodes['uav'].context, 'forger', 'status', RunStatus))
            executor.add_node(forgers[0])
        elif forgers and not forgers[0].sent and \
                forgers[0].pub.get_subscription_count() >= len(protocol.PARTICIPANTS) + 1:
            forgers[0].pub.publish(messages.run_status(
                nodes['uav'].tti_clock.stamp_ns(0), RunStatus.ABORTED, 'forged'))
            forgers[0].sent += 1
        elif forgers and forgers[0].sent and not released and all(
                nodes[role].accounting['status'].get('rejected', 0) >= 1 for role in readers):
            released.append(_release(nodes))

    try:
        run = _run(ros_domain_id, {'tolerated_publishers': ['forger']}, EPISODES, PATIENT_S,
                   target=HELD, on_spin=on_spin)
    finally:
        for node in forgers:
            node.destroy_node()
    assert forgers and forgers[0].sent == 1 and released == [True]
    assert set(run.exit_codes.values()) == {0}, (run.exit_codes, _clock_reason(run))
    assert len(run.records) == EPISODES * 20
    for role in protocol.PARTICIPANTS:
        counts = run.nodes[role].accounting['status']
        assert counts == {'accepted': 2, 'rejected': 1, 'foreign': 1}, (role, counts)
    clock = run.nodes['sim_clock'].accounting['status']  # (it may stop before it hears its
    assert clock['rejected'] == clock['foreign'] == 1, clock  # own 'finished')
