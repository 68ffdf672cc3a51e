"""Gymnasium env ``UavGoalComm-v0``: the batch env with B = 1.

Observation: the paper's state S_n = p^TG_{n-1} - p^U_{n-1} (m), float64 (3,).
Action: ``Discrete(810)``, a flat index over (vx, vy, vz, K^max) as in ``ActionSpace``
(9 x 9 x 1 x 10 with the paper's sets). Reward: V(d_n) at the TTI end. Episodes are
truncated after N TTIs and never terminate early.

The simulation's randomness comes from the scenario's named streams (see ``rng``), seeded by
``reset(seed=...)``; ``self.np_random`` is seeded too, as Gymnasium expects, but unused.

``render_mode='rgb_array'``: a (H, W, 3) uint8 frame of the BS, the UAV, the target and the
d_th circle around the target (so ``gymnasium.wrappers.RecordVideo`` works). The vector
form (``make_vec(..., vectorization_mode='vector_entry_point')``) is in ``gym_vector_env``.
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


#: frame size of render_mode 'rgb_array', pixels
FRAME_PX = 400
#: smallest half-width of the rendered window around the UAV-target midpoint, m (it grows
#: to keep both in view)
VIEW_HALF_WIDTH_M = 6.0


def render_frame(scenario: Scenario, uav_m, target_m, size_px: int = FRAME_PX) -> np.ndarray:
    """(size, size, 3) uint8 top view centred between UAV and target: the UAV (blue disc),
    the target (red disc), the d_th circle (task.distance_threshold_m) around the target, a
    1 m grid, and the BS (green square; at the border, in its direction, when out of view)."""
    frame = np.full((size_px, size_px, 3), 255, dtype=np.uint8)
    centre = (np.asarray(uav_m[:2]) + np.asarray(target_m[:2])) / 2
    d_th = scenario.task.distance_threshold_m
    half_m = max(VIEW_HALF_WIDTH_M,
                 0.5 * float(np.max(np.abs(np.subtract(uav_m[:2], target_m[:2])))) + d_th + 1)
    scale = size_px / (2 * half_m)  # px per m
    ys, xs = np.mgrid[0:size_px, 0:size_px]
    world_x = centre[0] + (xs - size_px / 2) / scale
    world_y = centre[1] - (ys - size_px / 2) / scale
    for g in range(-int(half_m) - 1, int(half_m) + 2):  # 1 m grid
        for axis, value in ((world_x, np.floor(centre[0]) + g),
                            (world_y, np.floor(centre[1]) + g)):
            frame[np.abs(axis - value) < 0.5 / scale] = (225, 225, 225)
    r = np.hypot(world_x - target_m[0], world_y - target_m[1])
    frame[np.abs(r - d_th) < 1.0 / scale] = (120, 120, 120)
    dot_m = 4.0 / scale + 0.1  # at least 4 px
    frame[r < dot_m] = (204, 51, 17)
    frame[np.hypot(world_x - uav_m[0], world_y - uav_m[1]) < dot_m] = (68, 119, 170)
    bs = np.asarray(scenario.geometry.bs_position_m[:2], dtype=np.float64)
    offset = (bs - centre) * scale
    if np.max(np.abs(offset)) > size_px / 2:  # out of view: a marker at the border
        edge = offset / np.max(np.abs(offset)) * (size_px / 2 - 8)
        px, py = int(size_px / 2 + edge[0]), int(size_px / 2 - edge[1])
        frame[max(py - 6, 0):py + 6, max(px - 6, 0):px + 6] = (34, 136, 51)
    else:
        px, py = int(size_px / 2 + offset[0]), int(size_px / 2 - offset[1])
        frame[max(py - 8, 0):py + 8, max(px - 8, 0):px + 8] = (34, 136, 51)
    return frame


class UavGoalCommEnv(gym.Env):
    metadata = {'render_modes': ['rgb_array'], 'render_fps': 25}

    def __init__(self, scenario: Scenario | None = None, scenario_path: str | None = None,
                 overrides: dict[str, Any] | None = None, render_mode: str | None = None):
        if scenario is None:
            scenario = load_scenario(scenario_path, overrides)
        if render_mode not in (None, 'rgb_array'):
            raise ValueError(f'render_mode {render_mode!r}: only None or rgb_array')
        self.render_mode = render_mode
        self.scenario = scenario
        self._env = BatchEnv(scenario, 1)
        self.action_table = self._env.action_space
        self.action_space = spaces.Discrete(self.action_table.n)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        observation = self._env.reset(seed=seed)
        self._positions = (observation.uav_position_m[0].copy(),
                           observation.target_position_m[0].copy())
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
        self._positions = (result.observation.uav_position_m[0].copy(),
                           result.observation.target_position_m[0].copy())
        return observation, float(result.reward[0]), False, bool(result.done), info

    def render(self):
        if self.render_mode != 'rgb_array':
            return None
        if getattr(self, '_positions', None) is None:
            raise RuntimeError('render() before reset()')
        return render_frame(self.scenario, *self._positions)
