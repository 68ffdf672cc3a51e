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
        self.k_max = scenario.k_cap if k_max is None else int(k_max)
        if self.k_max not in self.action_space.k_max_values:
            raise ValueError(f'velocity oracle k_max={self.k_max} is not in the action set '
                             f'{self.action_space.k_max_values.tolist()}')
        self.tti_s = scenario.timing.tti_s

    def act(self, observation: Observation) -> Action:
        raw = observation.relative_position_m / self.tti_s + observation.target_velocity_mps
        velocity = np.clip(raw, self.low_mps, self.high_mps)
        return Action(velocity, np.full(velocity.shape[0], self.k_max, dtype=np.int64))


class RandomPolicy(Policy):
    """Uniform over the flat action set (a floor for learning tests)."""

    name = 'random'

    def __init__(self, scenario: Scenario, rng: np.random.Generator):
        self.action_space = ActionSpace(scenario.actions)
        self.rng = rng

    def act(self, observation: Observation) -> Action:
        index = self.rng.integers(0, self.action_space.n, observation.relative_position_m.shape[0])
        return Action(*self.action_space.decode(index))
