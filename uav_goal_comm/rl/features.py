"""Observation -> Q-network input, batch-first, float32.

Two feature sets (``DQNConfig.features``):

* ``paper``: S_n = p^TG_{n-1} - p^U_{n-1}, the paper's state (3 numbers).
* ``history``: S_n plus what the BS legitimately knows from its observation history O_n
  (positions it measured, commands it sent, ACKs it got): the target's displacement over the
  last TTI (from two measured target positions), the last commanded velocity, the fraction of
  the last TTI that command had left to run into this one (from its ACK time; 0 if lost),
  and the last K_max. 11 numbers.

Never fed: ``target_velocity_mps`` (privileged, oracle only).

Scaling: positions and displacements are divided by the largest distance the UAV can fly
in one TTI (max speed x T, 2 m with the paper's set), velocities by the max speed, K_max by
the largest allowed K_max, so every input is O(1). The scales are stored in checkpoints.
"""

from __future__ import annotations

import numpy as np

from .config import FEATURE_SETS

FEATURE_DIMS = {'paper': 3, 'history': 11}


def feature_spec(name: str, scenario) -> dict:
    """The scales that define a feature set for ``scenario`` (stored in checkpoints)."""
    if name not in FEATURE_SETS:
        raise ValueError(f'unknown feature set {name!r}; known: {", ".join(FEATURE_SETS)}')
    a = scenario.actions
    speed = float(max(np.abs(np.asarray(a.vx_mps + a.vy_mps + a.vz_mps, dtype=float)).max(),
                      1e-9))
    tti_s = float(scenario.timing.tti_s)
    return {'name': name, 'dim': FEATURE_DIMS[name], 'velocity_scale_mps': speed,
            'position_scale_m': speed * tti_s, 'tti_s': tti_s,
            'command_duration_s': float(scenario.timing.command_duration_s),
            'k_max_scale': float(max(a.k_max))}


class FeatureEncoder:
    """Stateful encoder (``history`` remembers the last target position of each episode).

    Call ``encode`` once per observation, in order. A new episode is recognised by
    ``tti_index == 0`` (or a change of batch size), so the same encoder serves the trainer,
    ``evaluate_policy`` and a ROS node with B = 1.
    """

    def __init__(self, spec: dict):
        self.spec = dict(spec)
        self.name = spec['name']
        self.dim = int(spec['dim'])
        self._pos_scale = float(spec['position_scale_m'])
        self._vel_scale = float(spec['velocity_scale_mps'])
        self._tti_s = float(spec['tti_s'])
        self._tau_s = float(spec['command_duration_s'])
        self._k_scale = float(spec['k_max_scale'])
        self._previous_target = None

    def reset(self) -> None:
        self._previous_target = None

    def encode(self, observation) -> np.ndarray:
        relative = np.asarray(observation.relative_position_m, dtype=np.float64)
        if self.name == 'paper':
            return (relative / self._pos_scale).astype(np.float32)
        target = np.asarray(observation.target_position_m, dtype=np.float64)
        if (observation.tti_index == 0 or self._previous_target is None
                or self._previous_target.shape != target.shape):
            # The episode starts here: no displacement measured yet (the target starts at
            # rest in every scenario model, so 0 is also the right prior).
            displacement = np.zeros_like(target)
        else:
            displacement = target - self._previous_target
        self._previous_target = target.copy()
        decode = np.asarray(observation.previous_decode_time_s, dtype=np.float64)
        # The last command runs for tau_E from its decode time D, i.e. D + tau_E - T seconds
        # into this TTI; a lost command (inf) has nothing left.
        left = np.where(np.isfinite(decode), decode + self._tau_s - self._tti_s, 0.0)
        carry = np.clip(left / self._tti_s, 0.0, 1.0)
        parts = [relative / self._pos_scale, displacement / self._pos_scale,
                 np.asarray(observation.previous_velocity_mps, dtype=np.float64)
                 / self._vel_scale,
                 carry[:, None],
                 np.asarray(observation.previous_k_max, dtype=np.float64)[:, None]
                 / self._k_scale]
        return np.concatenate(parts, axis=1).astype(np.float32)
