"""``gymnasium.make_vec('UavGoalComm-v0', num_envs=N, vectorization_mode='vector_entry_point')``:
the batch env as a ``gymnasium.vector.VectorEnv`` (B = N episodes in one numpy step).

Conventions of Gymnasium 1.x: batched spaces of the single env (``Discrete(810)`` ->
``MultiDiscrete``, ``Box(3,)`` -> ``Box(N, 3)``); ``reset(seed=s)`` restarts every stream of
the batch from s (for N = 1 exactly what ``UavGoalCommEnv.reset(seed=s)`` does); ``info`` a
dict of (N,) arrays, each with its ``_key`` mask, the keys of the single env's info.
Autoreset: ``next_step`` (the default, as ``SyncVectorEnv``'s): the step after an episode's
last one ignores the actions and returns the reset observation with reward 0; or
``same_step``: the last step returns the reset observation and puts the last one in
``info['final_obs']`` (an object array, as ``SyncVectorEnv``; ``final_info`` too). All N
episodes last N TTIs, so they end together.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
import numpy as np

from .config import load_scenario
from .config import Scenario
from .env import BatchEnv
from .gym_env import render_frame
from .gym_env import UavGoalCommEnv


class UavGoalCommVectorEnv(gym.vector.VectorEnv):
    metadata = {'render_modes': ['rgb_array'], 'render_fps': 25,
                'autoreset_mode': AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, scenario: Scenario | None = None,
                 scenario_path: str | None = None, overrides: dict[str, Any] | None = None,
                 render_mode: str | None = None,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP, **kwargs):
        if kwargs:
            raise TypeError(f'unknown arguments {sorted(kwargs)}')
        if scenario is None:
            scenario = load_scenario(scenario_path, overrides)
        mode = AutoresetMode(autoreset_mode)
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f'autoreset_mode {mode.value!r}: only next_step and same_step')
        if render_mode not in (None, 'rgb_array'):
            raise ValueError(f'render_mode {render_mode!r}: only None or rgb_array')
        self.scenario = scenario
        self.num_envs = int(num_envs)
        self._env = BatchEnv(scenario, self.num_envs)  # validates num_envs
        self.action_table = self._env.action_space
        self.single_action_space = spaces.Discrete(self.action_table.n)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(3,),
                                                   dtype=np.float64)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, autoreset_mode=mode)
        self._autoreset = mode
        self._needs_reset = False
        self._last = None  # (uav_m, target_m) (N, 3) for render

    def reset(self, *, seed: int | list | None = None, options: dict[str, Any] | None = None):
        if isinstance(seed, (list, tuple)):
            raise ValueError('one seed for the batch (its streams are shared), not a list')
        super().reset(seed=seed)
        observation = self._env.reset(seed=seed)
        self._needs_reset = False
        self._remember(observation)
        return observation.relative_position_m.copy(), {}

    def step(self, actions):
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,) or not self.action_space.contains(
                actions.astype(np.int64)):
            raise ValueError(f'actions {actions!r} are not in {self.action_space}')
        if self._needs_reset and self._autoreset == AutoresetMode.NEXT_STEP:
            observation, info = self.reset()
            zeros = np.zeros(self.num_envs, dtype=np.bool_)
            return observation, np.zeros(self.num_envs), zeros, zeros.copy(), info
        result = self._env.step_index(actions.astype(np.int64))
        repetition = result.info.channel.repetition
        info = {'decoded': repetition.decoded.copy(),
                'decode_time_s': repetition.decode_time_s.astype(np.float64),
                'transmissions': repetition.transmissions.astype(np.int64),
                'distances_m': result.info.distances_m.copy(),
                'success_fraction': np.mean(
                    result.info.distances_m <= self._env.distance_threshold_m, axis=1)}
        for key in list(info):
            info['_' + key] = np.ones(self.num_envs, dtype=np.bool_)
        observation = result.observation.relative_position_m.copy()
        self._remember(result.observation)
        terminated = np.zeros(self.num_envs, dtype=np.bool_)
        truncated = np.full(self.num_envs, bool(result.done))
        if result.done:
            if self._autoreset == AutoresetMode.SAME_STEP:
                final_obs = np.empty(self.num_envs, dtype=object)  # as SyncVectorEnv
                for i in range(self.num_envs):
                    final_obs[i] = observation[i]
                final_info = info
                observation, _ = self.reset()
                info = {'final_obs': final_obs, '_final_obs': truncated.copy(),
                        'final_info': final_info, '_final_info': truncated.copy()}
            else:
                self._needs_reset = True
        return observation, result.reward.astype(np.float64), terminated, truncated, info

    def _remember(self, observation) -> None:
        uav = observation.uav_position_m.copy()
        self._last = (uav, observation.target_position_m.copy())

    def render(self):
        """rgb_array: a tuple of one frame per sub-env (as SyncVectorEnv)."""
        if self.render_mode != 'rgb_array':
            return None
        if self._last is None:
            raise RuntimeError('render() before the first step')
        uav, target = self._last
        return tuple(render_frame(self.scenario, uav[i], target[i])
                     for i in range(self.num_envs))


def make_vector(num_envs: int = 1, **kwargs) -> UavGoalCommVectorEnv:
    """Gymnasium's ``vector_entry_point``; ``make_vec`` passes num_envs and the kwargs."""
    kwargs.pop('max_episode_steps', None)
    return UavGoalCommVectorEnv(num_envs=num_envs, **kwargs)


__all__ = ['UavGoalCommEnv', 'UavGoalCommVectorEnv', 'make_vector']
