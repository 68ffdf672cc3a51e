"""Gymnasium env ``UavGoalComm-v0``: the batch env with B = 1.

Observation: the paper's state S_n = p^TG_{n-1} - p^U_{n-1} (m), float64 (3,).
Action: ``Discrete(810)``, a flat index over (vx, vy, vz, K^max) as in ``ActionSpace``
(9 x 9 x 1 x 10 with the paper's sets). Reward: V(d_n) at the TTI end. Episodes are
truncated after N TTIs and never terminate early.

The simulation's randomness comes from the scenario's named streams (see ``rng``), seeded by
``reset(seed=...)``; ``self.np_random`` is seeded too, as Gymnasium expects, but unused.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from gymnasium import spaces
import numpy as np

from .config import load_scenario
from .config import Scenario
from .env import BatchEnv

ENV_ID = 'UavGoalComm-v0'


class UavGoalCommEnv(gym.Env):
    metadata = {'render_modes': []}

    def __init__(self, scenario: Scenario | None = None, scenario_path: str | None = None,
                 overrides: dict[str, Any] | None = None):
        if scenario is None:
            scenario = load_scenario(scenario_path, overrides)
        self.scenario = scenario
        self._env = BatchEnv(scenario, 1)
        self.action_table = self._env.action_space
        self.action_space = spaces.Discrete(self.action_table.n)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        observation = self._env.reset(seed=seed)
        return observation.relative_position_m[0].copy(), {}

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f'action {action!r} is not in {self.action_space}')
        result = self._env.step_index(np.array([int(action)]))
        repetition = result.info.channel.repetition
        info = {
            'decoded': bool(repetition.decoded[0]),
            'decode_time_s': float(repetition.decode_time_s[0]),
            'transmissions': int(repetition.transmissions[0]),
            'distances_m': result.info.distances_m[0].copy(),
            'success_fraction': float(np.mean(
                result.info.distances_m[0] <= self._env.distance_threshold_m)),
        }
        observation = result.observation.relative_position_m[0].copy()
        return observation, float(result.reward[0]), False, bool(result.done), info
