"""The lock-step protocol of the ROS 2 graph, without rclpy (plain functions, plain tests).

Time base. TTI k of a run (k = 0, 1, ... over all episodes; episode e = k // N, index in the
episode n = k % N) starts at sim time t_k = k T. Every message that belongs to TTI k carries
t_k in its header stamp, so a stamp alone names the episode and the TTI.

One TTI k, in causal order (each arrow is one RELIABLE/KEEP_ALL topic):

  sim_clock --/clock (t_k), sim/open(t_k)--> uav, target
  uav       (n == 0: reset)  --uav/pose--> bs_agent, channel
  target    (n == 0: reset)  --target/odom--> bs_agent
            flies the TTI --target/subsamples--> metrics
  bs_agent  poses (+ the ACK of TTI k-1) -> Observation -> policy --bs/command--> channel
  channel   core channel draw --channel/command (decode time)--> uav, --channel/ack--> bs, metrics
  uav       flies the TTI --uav/subsamples--> metrics
  metrics   distances, V(d), success --metrics/tti (, metrics/episode)-->
  every participant, when it has consumed all of TTI k: --sim/done(t_k)--> sim_clock

sim_clock opens TTI k + 1 only after all five participants reported done for TTI k, so no
message of TTI k + 1 exists before every message of TTI k has been consumed: each node
expects exactly one stamp per input topic at any time and rejects every other stamp.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Iterable
from typing import NamedTuple

import numpy as np

#: the clock / coordinator and the five participants it waits for, by role
CLOCK = 'sim_clock'
PARTICIPANTS = ('bs_agent', 'channel', 'uav', 'target', 'metrics')

NS_PER_S = 1_000_000_000

#: how many TTIs the target (which depends on nothing) may publish ahead of the last TTI the
#: metrics node closed; bounds every KEEP_ALL queue of the graph. A protocol setting, not a
#: model number: the results do not depend on it
TARGET_LEAD_TTIS = 4


class Topic(NamedTuple):
    name: str          #: relative topic name (a namespace applies), except /clock
    type_name: str     #: package/msg/Type
    publishers: tuple  #: roles that publish
    subscribers: tuple  #: roles that subscribe (the lock-step waits until all matched)
    meaning: str


#: Every topic of the graph: the single source for the match checks and for the topic table
#: in docs/ros_graph.md.
TOPICS = {
    'clock': Topic('/clock', 'rosgraph_msgs/msg/Clock', (CLOCK,), (), 'sim time t_k'),
    'open': Topic('sim/open', 'std_msgs/msg/Header', (CLOCK,), ('uav', 'target'),
                  'opens TTI k: stamp = t_k'),
    'ready': Topic('sim/ready', 'std_msgs/msg/Header', PARTICIPANTS, (CLOCK,),
                   'a participant has matched all its endpoints'),
    'done': Topic('sim/done', 'std_msgs/msg/Header', PARTICIPANTS, (CLOCK,),
                  'a participant consumed all of TTI k'),
    'status': Topic('sim/status', 'diagnostic_msgs/msg/DiagnosticArray', (CLOCK,),
                    PARTICIPANTS, 'run state: running / finished / aborted'),
    'uav_pose': Topic('uav/pose', 'geometry_msgs/msg/PoseStamped', ('uav',),
                      ('bs_agent', 'channel'), 'UAV position at the start of TTI k'),
    'target_odom': Topic('target/odom', 'nav_msgs/msg/Odometry', ('target',), ('bs_agent',),
                         'target position at the start of TTI k and its velocity over TTI k'),
    'bs_command': Topic('bs/command', 'geometry_msgs/msg/TwistStamped', ('bs_agent',),
                        ('channel',), 'C&C command of TTI k: velocity and K_max'),
    'channel_command': Topic('channel/command', 'geometry_msgs/msg/TwistStamped',
                             ('channel',), ('uav',), 'the command as the UAV decodes it'),
    'channel_ack': Topic('channel/ack', 'diagnostic_msgs/msg/DiagnosticArray', ('channel',),
                         ('bs_agent', 'metrics'), 'per-repetition ACK/NACK and decode time'),
    'uav_subsamples': Topic('uav/subsamples', 'geometry_msgs/msg/PoseArray', ('uav',),
                            ('metrics',), 'UAV position at the L sub-samples of TTI k'),
    'target_subsamples': Topic('target/subsamples', 'geometry_msgs/msg/PoseArray',
                               ('target',), ('metrics',),
                               'target position at the L sub-samples of TTI k'),
    'metrics_tti': Topic('metrics/tti', 'diagnostic_msgs/msg/DiagnosticArray', ('metrics',),
                         (), 'distance, V(d), decode outcome of TTI k'),
    'metrics_episode': Topic('metrics/episode', 'diagnostic_msgs/msg/DiagnosticArray',
                             ('metrics',), (), 'per-episode and running success'),
    'diagnostics': Topic('diagnostics', 'diagnostic_msgs/msg/DiagnosticArray',
                         (CLOCK,) + PARTICIPANTS, ('metrics',),
                         'message accounting per node (metrics puts every ledger in the '
                         'summary)'),
}


def expected_matches(role: str) -> tuple[dict[str, int], dict[str, int]]:
    """(publisher topic -> subscribers to wait for, subscription topic -> publishers to wait
    for) of ``role``. /clock is excluded: rclpy's TimeSource reads it BEST_EFFORT."""
    publishes, subscribes = {}, {}
    for key, topic in TOPICS.items():
        if key == 'clock':
            continue
        if role in topic.publishers and topic.subscribers:
            publishes[key] = len(topic.subscribers)
        if role in topic.subscribers:
            subscribes[key] = len(topic.publishers)
    return publishes, subscribes


class TtiClock:
    """Conversions between the run's TTI index k, (episode, n) and stamps in nanoseconds."""

    def __init__(self, tti_s: float, episode_ttis: int):
        tti_ns = round(tti_s * NS_PER_S)
        if tti_ns < 1 or not math.isclose(tti_ns, tti_s * NS_PER_S, rel_tol=1e-9, abs_tol=0):
            raise ValueError(f'timing.tti_s = {tti_s!r} s is not a whole number of nanoseconds; '
                             f'header stamps could not name TTIs exactly')
        self.tti_ns = tti_ns
        self.episode_ttis = int(episode_ttis)

    def stamp_ns(self, k: int) -> int:
        return k * self.tti_ns

    def index(self, stamp_ns: int) -> int:
        """The TTI k a stamp names; ValueError if it names none (not on the TTI grid)."""
        if stamp_ns < 0 or stamp_ns % self.tti_ns:
            raise ValueError(f'stamp {stamp_ns} ns is not the start of a TTI '
                             f'(a multiple of {self.tti_ns} ns)')
        return stamp_ns // self.tti_ns

    def split(self, k: int) -> tuple[int, int]:
        """(episode, n) of TTI k."""
        return divmod(k, self.episode_ttis)


def stamp_to_ns(sec: int, nanosec: int) -> int:
    return int(sec) * NS_PER_S + int(nanosec)


def ns_to_stamp(ns: int) -> tuple[int, int]:
    return divmod(int(ns), NS_PER_S)


class Inbox:
    """The inputs a node needs for its current TTI, one slot per input, filled once each.

    ``offer`` returns None when the message was taken, else the reason it was rejected
    (wrong TTI, duplicate). Whatever arrives, the slots only ever hold messages of the
    expected TTI, so the order in which callbacks run does not matter.
    """

    def __init__(self, slots: Iterable[str]):
        self.slots = tuple(slots)
        self.expected: dict[str, int | None] = {s: None for s in self.slots}
        self.values: dict[str, object] = {}

    def expect(self, slot: str, k: int | None) -> None:
        """Expect TTI k on ``slot`` (None: expect nothing) and clear what it held."""
        self.expected[slot] = k
        self.values.pop(slot, None)

    def offer(self, slot: str, k: int, value: object) -> str | None:
        want = self.expected[slot]
        if want is None:
            return f'stamped for TTI {k} while no message is expected on it'
        if k != want:
            return f'stamped for TTI {k}, expected TTI {want}'
        if slot in self.values:
            return f'duplicate message for TTI {k}'
        self.values[slot] = value
        return None

    def ready(self, *slots: str) -> bool:
        return all(s in self.values for s in (slots or self.slots))


def finite_vector(values, length: int, what: str) -> np.ndarray:
    """float64 array of ``length`` finite values, else ValueError naming ``what``."""
    array = np.asarray(values, dtype=np.float64)
    if array.shape != (length,):
        raise ValueError(f'{what}: expected {length} values, got shape {array.shape}')
    if not np.all(np.isfinite(array)):
        raise ValueError(f'{what}: non-finite value in {array.tolist()}')
    return array


def check_command(velocity_mps, k_max_value: float, low_mps: np.ndarray, high_mps: np.ndarray,
                  k_cap: int) -> tuple[np.ndarray, int]:
    """Validate a C&C command: finite velocity inside the action set's per-axis range and an
    integer K_max in 1..k_cap. Returns (velocity (3,), K_max); ValueError says what is wrong."""
    velocity = finite_vector(velocity_mps, 3, 'velocity_mps')
    if np.any(velocity < low_mps) or np.any(velocity > high_mps):
        raise ValueError(f'velocity_mps {velocity.tolist()} outside the action set range '
                         f'{low_mps.tolist()}..{high_mps.tolist()}')
    if not math.isfinite(k_max_value) or k_max_value != int(k_max_value) or \
            not 1 <= int(k_max_value) <= k_cap:
        raise ValueError(f'k_max {k_max_value!r} is not an integer in 1..{k_cap}')
    return velocity, int(k_max_value)


def float_text(x: float) -> str:
    """repr of a float: float(float_text(x)) == x exactly (also for inf)."""
    return repr(float(x))


def scenario_fingerprint(scenario) -> str:
    """Short hash of the scenario every node built; the clock refuses to start on a mismatch."""
    text = json.dumps(scenario.to_dict(), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class ReadyInfo(NamedTuple):
    """What a participant announces on sim/ready until the run starts."""

    role: str
    node_name: str
    namespace: str
    fingerprint: str
    waiting: str = ''  #: its endpoints still unmatched ('' = ready)


def ready_text(info: ReadyInfo) -> str:
    return '|'.join(info)


def parse_ready(text: str) -> ReadyInfo:
    parts = text.split('|')
    if len(parts) != len(ReadyInfo._fields) or parts[0] not in PARTICIPANTS:
        raise ValueError(f'malformed ready message {text!r}')
    return ReadyInfo(*parts)
