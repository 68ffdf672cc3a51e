"""Policies with one interface: ``act(observation) -> Action(velocity_mps, k_max)``.

All are batch-first and ROS-free; the BS node calls them with B = 1.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .actions import ActionSpace
from .config import Scenario
from .env import Observation


class Action(NamedTuple):
    velocity_mps: np.ndarray   #: (B, 3)
    k_max: np.ndarray          #: (B,) int


class Policy:
    """Base class. ``name`` labels results; ``privileged`` marks reference-only policies."""

    name = 'policy'
    privileged = False

    def act(self, observation: Observation) -> Action:
        raise NotImplementedError


class PController(Policy):
    """The paper's baseline: v = Kp (p^TG - p^U) / T, quantized to the action set.

    A P-term in velocity that closes Kp of the gap per TTI, with a fixed K^max.
    """

    name = 'p_controller'

    def __init__(self, scenario: Scenario, kp: float | None = None, k_max: int | None = None):
        self.action_space = ActionSpace(scenario.actions)
        self.kp = scenario.p_controller.kp if kp is None else float(kp)
        if not (np.isfinite(self.kp) and self.kp > 0):
            raise ValueError(f'P-controller kp must be positive and finite, got {kp!r}')
        self.k_max = scenario.p_controller.k_max if k_max is None else int(k_max)
        if self.k_max not in self.action_space.k_max_values:
            raise ValueError(f'P-controller k_max={self.k_max} is not in the action set '
                             f'{self.action_space.k_max_values.tolist()}')
        self.tti_s = scenario.timing.tti_s
        self.name = f'p_controller_kmax{self.k_max}'
        if self.kp != scenario.p_controller.kp:
            self.name += f'_kp{self.kp:g}'

    def act(self, observation: Observation) -> Action:
        raw = self.kp * observation.relative_position_m / self.tti_s
        velocity = self.action_space.quantize_velocity(raw)
        return Action(velocity, np.full(velocity.shape[0], self.k_max, dtype=np.int64))

    def act_one(self, relative_position_m, target_velocity_mps=None) -> tuple[tuple, int]:
        """``act`` of one episode in Python floats: ((vx, vy, vz), K_max) from S_n = p^TG -
        p^U (x, y, z), bit-identical to ``act`` at B = 1 (a ROS node's case)."""
        kp, tti_s = self.kp, self.tti_s
        return self.action_space.quantize_velocity_one(
            [kp * float(r) / tti_s for r in relative_position_m]), self.k_max


def target_persistence(scenario: Scenario) -> float:
    """E[v_n | v_{n-1}] = a v_{n-1}: the persistence a of the scenario's target velocity.

    Gauss-Markov: its ``memory`` a, exactly. Random turns: the speed is constant and with
    probability p the heading turns by theta ~ U(-m, m), whose mean rotation shrinks a vector
    by E[cos theta] = sin(m) / m (E[sin theta] = 0), so E[v_n | v_{n-1}] = (1 - p + p sin(m) /
    m) v_{n-1}: an estimate, because the conditional mean of a turning target is not the best
    command for a tracker that is scored on distance.
    """
    target = scenario.target
    if target.model == 'gauss_markov':
        return float(target.gauss_markov.memory)
    if target.model == 'random_turns':
        p = float(target.random_turns.turn_probability)
        m = float(np.radians(target.random_turns.max_turn_deg))
        shrink = np.sin(m) / m if m > 0 else 1.0
        return float(1.0 - p + p * shrink)
    raise ValueError(f'no target persistence for target model {target.model!r}')


class PredictiveController(Policy):
    """P-term plus a feed-forward of the target velocity the BS can measure.

    v = Kp (p^TG_{n-1} - p^U_{n-1}) / T + a (p^TG_{n-1} - p^TG_{n-2}) / T, quantized to the
    action set, with a fixed K^max. The target displacement over the last TTI comes from two
    measured target positions (0 at an episode's first TTI: every target model starts at
    rest or, for random turns, is unknown); a is the target's persistence
    (:func:`target_persistence`) unless given. No privileged input: the observation's
    ``target_velocity_mps`` is never read.
    """

    name = 'predictive'

    def __init__(self, scenario: Scenario, kp: float = 1.0, k_max: int | None = None,
                 persistence: float | None = None):
        self.action_space = ActionSpace(scenario.actions)
        self.kp = float(kp)
        if not (np.isfinite(self.kp) and self.kp > 0):
            raise ValueError(f'predictive controller kp must be positive and finite, got {kp!r}')
        self.k_max = scenario.k_cap if k_max is None else int(k_max)
        if self.k_max not in self.action_space.k_max_values:
            raise ValueError(f'predictive controller k_max={self.k_max} is not in the action '
                             f'set {self.action_space.k_max_values.tolist()}')
        self.persistence = (target_persistence(scenario) if persistence is None
                            else float(persistence))
        if not (np.isfinite(self.persistence) and 0.0 <= self.persistence <= 1.0):
            raise ValueError(f'predictive controller persistence must be in [0, 1], got '
                             f'{persistence!r}')
        self.tti_s = scenario.timing.tti_s
        self.name = f'predictive_kmax{self.k_max}_kp{self.kp:g}'
        self._previous_target = None

    def reset(self, batch_size: int | None = None) -> None:
        self._previous_target = None

    def raw_velocity_mps(self, observation: Observation) -> np.ndarray:
        """(B, 3) the unquantized command (stateful: call once per observation, in order)."""
        target = np.asarray(observation.target_position_m, dtype=np.float64)
        if (observation.tti_index == 0 or self._previous_target is None
                or self._previous_target.shape != target.shape):
            displacement = np.zeros_like(target)
        else:
            displacement = target - self._previous_target
        self._previous_target = target.copy()
        return (self.kp * observation.relative_position_m
                + self.persistence * displacement) / self.tti_s

    def act(self, observation: Observation) -> Action:
        velocity = self.action_space.quantize_velocity(self.raw_velocity_mps(observation))
        return Action(velocity, np.full(velocity.shape[0], self.k_max, dtype=np.int64))


def speed_levels_mps(scenario: Scenario) -> np.ndarray:
    """The distinct per-axis speeds |v| of the horizontal velocity grid, ascending (m/s)."""
    space = ActionSpace(scenario.actions)
    return np.unique(np.abs(np.concatenate([space.vx_mps, space.vy_mps])))


class SpeedTieredController(Policy):
    """The predictive controller's velocity with a K^max chosen by the commanded speed.

    ``k_by_speed[i]`` is the K^max sent when the quantized command's largest per-axis speed
    max(|vx|, |vy|) is the i-th smallest speed level of the action grid (0, 500, ..., 2000 m/s
    by default: five entries). The reasoning it encodes: the UAV hovers when a command is
    lost, which costs little when the command is slow and much when it is fast. A classical
    state-dependent repetition rule, no learning, no privileged input.
    """

    name = 'speed_tiered'

    def __init__(self, scenario: Scenario, k_by_speed, kp: float = 1.5,
                 persistence: float | None = None):
        space = ActionSpace(scenario.actions)
        self.speed_levels_mps = speed_levels_mps(scenario)
        ks = [int(k) for k in k_by_speed]
        if len(ks) != len(self.speed_levels_mps):
            raise ValueError(f'speed-tiered k_by_speed={list(k_by_speed)!r}: needs one K_max '
                             f'per speed level {self.speed_levels_mps.tolist()} m/s '
                             f'({len(self.speed_levels_mps)} values)')
        bad = [k for k in ks if k not in space.k_max_values]
        if bad:
            raise ValueError(f'speed-tiered k_by_speed={ks}: {bad} not in the action set '
                             f'{space.k_max_values.tolist()}')
        self.k_by_speed = np.asarray(ks, dtype=np.int64)
        self.base = PredictiveController(scenario, kp=kp, k_max=max(ks),
                                         persistence=persistence)
        self.kp = self.base.kp
        self.name = f'speed_tiered_kp{self.kp:g}_k{"-".join(map(str, ks))}'

    def reset(self, batch_size: int | None = None) -> None:
        self.base.reset()

    def act(self, observation: Observation) -> Action:
        velocity = self.base.act(observation).velocity_mps
        speed = np.abs(velocity[:, :2]).max(axis=1)
        level = np.searchsorted(self.speed_levels_mps, speed)  # the grid holds every speed
        return Action(velocity, self.k_by_speed[level])


class VelocityOracle(Policy):
    """Upper reference, not a realizable policy: knows the target's true velocity.

    Commands the target's velocity for the coming TTI plus the velocity that closes the
    whole gap in one TTI, clipped per axis to the action set's range (not quantized), with
    the largest K^max (or a given one from the set). It still suffers every channel loss and
    decode delay.
    """

    name = 'velocity_oracle'
    privileged = True

    def __init__(self, scenario: Scenario, k_max: int | None = None):
        self.action_space = ActionSpace(scenario.actions)
        self.low_mps, self.high_mps = self.action_space.velocity_bounds_mps()
        self._low, self._high = self.low_mps.tolist(), self.high_mps.tolist()
        self.k_max = scenario.k_cap if k_max is None else int(k_max)
        if self.k_max not in self.action_space.k_max_values:
            raise ValueError(f'velocity oracle k_max={self.k_max} is not in the action set '
                             f'{self.action_space.k_max_values.tolist()}')
        self.tti_s = scenario.timing.tti_s

    def act(self, observation: Observation) -> Action:
        raw = observation.relative_position_m / self.tti_s + observation.target_velocity_mps
        velocity = np.clip(raw, self.low_mps, self.high_mps)
        return Action(velocity, np.full(velocity.shape[0], self.k_max, dtype=np.int64))

    def act_one(self, relative_position_m, target_velocity_mps) -> tuple[tuple, int]:
        """``act`` of one episode in Python floats, bit-identical at B = 1 (see
        PController.act_one)."""
        out = []
        for r, v, low, high in zip(relative_position_m, target_velocity_mps, self._low,
                                   self._high):
            raw = float(r) / self.tti_s + float(v)
            out.append(high if raw > high else low if raw < low else raw)  # np.clip
        return tuple(out), self.k_max


class RandomPolicy(Policy):
    """Uniform over the flat action set (a floor for learning tests)."""

    name = 'random'

    def __init__(self, scenario: Scenario, rng: np.random.Generator):
        self.action_space = ActionSpace(scenario.actions)
        self.rng = rng

    def act(self, observation: Observation) -> Action:
        index = self.rng.integers(0, self.action_space.n, observation.relative_position_m.shape[0])
        return Action(*self.action_space.decode(index))
