"""UAV kinematics: piecewise-constant velocity driven by decoded commands.

A command decoded ``D`` seconds after the start of a TTI takes effect at ``D`` and runs for
tau_E; until then (and if nothing decodes) the previous command keeps running until its own
tau_E expires, after which the UAV hovers. Positions are reported at the L sub-samples
t_l = l T / L, l = 1..L, of each TTI (Eq. 9); the last one is the TTI's end.
"""

from __future__ import annotations

import numpy as np

from .config import Scenario


def subsample_offsets_s(scenario: Scenario) -> np.ndarray:
    """(L,) sub-sample times l T / L after the TTI start; the last equals T exactly."""
    L = scenario.timing.subsamples_per_tti
    return scenario.timing.tti_s * (np.arange(1, L + 1, dtype=np.float64) / L)


class UavKinematics:
    """Batch of UAVs. State: position, the active command and when it expires."""

    def __init__(self, scenario: Scenario, batch_size: int):
        self.tti_s = scenario.timing.tti_s
        self.command_duration_s = scenario.timing.command_duration_s
        self.start_m = np.asarray(scenario.geometry.uav_start_m, dtype=np.float64)
        self.offsets_s = subsample_offsets_s(scenario)
        self.batch_size = batch_size
        self.reset()

    def reset(self) -> None:
        B = self.batch_size
        self.position_m = np.tile(self.start_m, (B, 1))
        #: velocity of the command now running (0 when hovering), m/s
        self.active_velocity_mps = np.zeros((B, 3))
        #: time after the current TTI's start at which the running command expires, s
        self.active_expiry_s = np.zeros(B)

    def step(self, command_velocity_mps: np.ndarray, decode_time_s: np.ndarray) -> np.ndarray:
        """Fly one TTI. Returns the (B, L, 3) sub-sample positions; updates the state.

        Args:
          command_velocity_mps: (B, 3) velocity of this TTI's command.
          decode_time_s: (B,) when it was decoded after the TTI start, +inf if it was not.
        """
        t = self.offsets_s[None, :]                                      # (1, L)
        decoded = np.isfinite(decode_time_s)
        # An undecoded command is treated as decoded at T: it then runs for no sub-sample.
        decode = np.where(decoded, decode_time_s, self.tti_s)            # (B,)
        old_end = np.minimum(self.active_expiry_s, decode)[:, None]      # >= 0
        old_time = np.minimum(t, old_end)                                 # (B, L), >= 0
        new_time = np.maximum(np.minimum(t, (decode + self.command_duration_s)[:, None])
                              - decode[:, None], 0.0)
        command_velocity_mps = np.asarray(command_velocity_mps, dtype=np.float64)
        # Axis-major (3, B, L) layout: contiguous per-axis arithmetic is several times faster
        # than broadcasting over a trailing axis of 3; callers get a (B, L, 3) view.
        axis_major = np.empty((3,) + old_time.shape)
        for axis in range(3):
            axis_major[axis] = (self.position_m[:, axis, None]
                                + self.active_velocity_mps[:, axis, None] * old_time
                                + command_velocity_mps[:, axis, None] * new_time)
        subsamples = axis_major.transpose(1, 2, 0)
        self.position_m = subsamples[:, -1, :].copy()
        expiry = np.where(decoded, decode + self.command_duration_s,
                          self.active_expiry_s) - self.tti_s
        velocity = np.where(decoded[:, None], command_velocity_mps, self.active_velocity_mps)
        running = expiry > 0.0
        self.active_expiry_s = np.where(running, expiry, 0.0)
        self.active_velocity_mps = np.where(running[:, None], velocity, 0.0)
        return subsamples
