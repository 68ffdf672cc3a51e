"""The vectorized batch environment: B episodes of the tracking task in lock-step.

One TTI n (``step``):
  1. the policy has seen ``Observation`` with S_n = p^TG_{n-1} - p^U_{n-1} and chose
     (velocity, K^max);
  2. the channel sends the command with up to K^max repetitions from the UAV position at the
     TTI start -> decode time or nothing, ACK/NACK per repetition;
  3. the UAV flies the TTI (old command, hover, new command from its decode time);
  4. the target flies the TTI;
  5. distances at the L sub-samples; reward R_n = V(d_n) at the TTI end (Eqs. 13-14).

The same components, with B = 1, are what the ROS 2 nodes wrap.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .actions import ActionSpace
from .channel import ChannelOutcome
from .channel import DownlinkChannel
from .config import Scenario
from .kinematics import UavKinematics
from .reward import distance_value
from .rng import stream
from .target import make_target


class Observation(NamedTuple):
    """What the BS knows at the start of a TTI, batch-first.

    ``relative_position_m`` is the paper's state S_n. The BS also knows what it sent and
    the ACKs it got back (``previous_*``). ``target_velocity_mps`` is privileged: the target's
    true velocity over the coming TTI, for the velocity-oracle reference only.
    """

    relative_position_m: np.ndarray        #: (B, 3) p^TG_{n-1} - p^U_{n-1}
    uav_position_m: np.ndarray             #: (B, 3) p^U_{n-1}
    target_position_m: np.ndarray          #: (B, 3) p^TG_{n-1}
    tti_index: int                         #: n - 1, TTIs already flown in this episode
    previous_velocity_mps: np.ndarray      #: (B, 3) velocity commanded in TTI n-1 (0 at start)
    previous_k_max: np.ndarray             #: (B,) K^max used in TTI n-1 (0 at start)
    previous_decode_time_s: np.ndarray     #: (B,) its decode time, +inf if lost or at start
    target_velocity_mps: np.ndarray        #: (B, 3) privileged, see above


class StepInfo(NamedTuple):
    distances_m: np.ndarray                #: (B, L) UAV-target distance at the sub-samples
    uav_subsamples_m: np.ndarray           #: (B, L, 3)
    target_subsamples_m: np.ndarray        #: (B, L, 3)
    channel: ChannelOutcome


class StepResult(NamedTuple):
    observation: Observation
    reward: np.ndarray                     #: (B,) R_n = V(d_n) at the TTI end
    done: bool                             #: the episode (all B of them) reached N TTIs
    info: StepInfo


def subsample_distances(uav_subsamples_m: np.ndarray,
                        target_subsamples_m: np.ndarray) -> np.ndarray:
    """(B, L) Euclidean distances d_{n,l} (Eq. 9) of (B, L, 3) positions, summed per axis."""
    total = np.zeros(uav_subsamples_m.shape[:-1])
    for axis in range(3):
        gap = uav_subsamples_m[..., axis] - target_subsamples_m[..., axis]
        total += gap * gap
    return np.sqrt(total)


def subsample_distances_one(uav_subsamples_m, target_subsamples_m) -> list[float]:
    """``subsample_distances`` of one episode in Python floats: the L distances of two
    sequences of L positions (x, y, z), bit-identical (the same float64 operations: the sum
    starts at 0.0 + x, which is x exactly)."""
    out = []
    for (ux, uy, uz), (tx, ty, tz) in zip(uav_subsamples_m, target_subsamples_m):
        gx, gy, gz = ux - tx, uy - ty, uz - tz
        out.append(math.sqrt(gx * gx + gy * gy + gz * gz))
    return out


class BatchEnv:
    """B independent episodes advancing together; every episode lasts N TTIs."""

    def __init__(self, scenario: Scenario, batch_size: int, seed: int | None = None,
                 distance_threshold_m: float | None = None):
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) \
                or batch_size < 1:
            raise ValueError(f'batch_size must be a positive integer, got {batch_size!r}')
        self.scenario = scenario
        self.batch_size = int(batch_size)
        self.action_space = ActionSpace(scenario.actions)
        self.episode_ttis = scenario.timing.episode_ttis
        self.k_cap = scenario.k_cap
        self.distance_threshold_m = (scenario.task.distance_threshold_m
                                     if distance_threshold_m is None else distance_threshold_m)
        self.uav = UavKinematics(scenario, self.batch_size)
        self._seed(scenario.seed if seed is None else seed)
        self._needs_reset = True

    def _seed(self, seed: int) -> None:
        self.seed = seed
        self.channel = DownlinkChannel(self.scenario, stream(seed, 'channel'))
        self.target = make_target(self.scenario, self.batch_size, stream(seed, 'target'))

    def reset(self, seed: int | None = None) -> Observation:
        """Start B new episodes. A seed restarts every stream; without one they continue."""
        if seed is not None:
            self._seed(seed)
        else:
            self.target.reset()
        self.uav.reset()
        self.tti_index = 0
        B = self.batch_size
        self._previous_velocity = np.zeros((B, 3))
        self._previous_k_max = np.zeros(B, dtype=np.int64)
        self._previous_decode = np.full(B, np.inf)
        self._needs_reset = False
        return self.observe()

    def observe(self) -> Observation:
        uav = self.uav.position_m.copy()
        target = self.target.position_m.copy()
        return Observation(target - uav, uav, target, self.tti_index,
                           self._previous_velocity, self._previous_k_max,
                           self._previous_decode, self.target.velocity_mps.copy())

    def step(self, velocity_mps: np.ndarray, k_max: np.ndarray) -> StepResult:
        """Fly one TTI with the commanded (B, 3) velocities and (B,) K^max."""
        if self._needs_reset:
            raise RuntimeError('BatchEnv.step called before reset() or after the episode ended')
        velocity_mps = np.asarray(velocity_mps, dtype=np.float64)
        k_max = np.asarray(k_max)
        B = self.batch_size
        if velocity_mps.shape != (B, 3) or not np.all(np.isfinite(velocity_mps)):
            raise ValueError(f'velocity_mps must be a finite ({B}, 3) array, got shape '
                             f'{velocity_mps.shape}')
        if k_max.shape != (B,) or not np.issubdtype(k_max.dtype, np.integer) or \
                k_max.min() < 1 or k_max.max() > self.k_cap:
            raise ValueError(f'k_max must be a ({B},) integer array in 1..{self.k_cap}, got '
                             f'shape {k_max.shape}, dtype {k_max.dtype}')
        channel = self.channel.transmit(self.uav.position_m, k_max)
        decode_time = channel.repetition.decode_time_s
        uav_sub = self.uav.step(velocity_mps, decode_time)
        target_sub = self.target.step()
        distances = subsample_distances(uav_sub, target_sub)
        reward = distance_value(distances[:, -1], self.distance_threshold_m)
        self.tti_index += 1
        self._previous_velocity = velocity_mps.copy()
        self._previous_k_max = k_max.astype(np.int64)
        self._previous_decode = decode_time
        done = self.tti_index >= self.episode_ttis
        self._needs_reset = done
        info = StepInfo(distances, uav_sub, target_sub, channel)
        return StepResult(self.observe(), reward, done, info)

    def step_index(self, action_index: np.ndarray) -> StepResult:
        """``step`` with flat action indices (B,) into ``action_space``."""
        velocity, k_max = self.action_space.decode(action_index)
        return self.step(velocity, k_max)
