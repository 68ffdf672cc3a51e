"""The discrete action set A = vx x vy x vz x K^max and its flat index."""

from __future__ import annotations

import bisect

import numpy as np

from .config import ActionsConfig


class ActionSpace:
    """Flat index <-> (velocity, K^max).

    index = ((ix * n_vy + iy) * n_vz + iz) * n_k + ik, so all K^max variants of one velocity
    are adjacent. With the paper's sets: 9 x 9 x 1 x 10 = 810 actions.
    """

    def __init__(self, actions: ActionsConfig):
        self.vx_mps = np.asarray(actions.vx_mps, dtype=np.float64)
        self.vy_mps = np.asarray(actions.vy_mps, dtype=np.float64)
        self.vz_mps = np.asarray(actions.vz_mps, dtype=np.float64)
        self.k_max_values = np.asarray(actions.k_max, dtype=np.int64)
        self.shape = (len(self.vx_mps), len(self.vy_mps), len(self.vz_mps),
                      len(self.k_max_values))
        self.n = int(np.prod(self.shape))
        ix, iy, iz, ik = np.unravel_index(np.arange(self.n), self.shape)
        #: (n, 3) velocity of every flat action, m/s
        self.velocities_mps = np.stack([self.vx_mps[ix], self.vy_mps[iy], self.vz_mps[iz]], 1)
        #: (n,) K^max of every flat action
        self.k_max = self.k_max_values[ik]
        self._axes = tuple(v.tolist() for v in (self.vx_mps, self.vy_mps, self.vz_mps))

    def decode(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat indices (B,) -> velocity (B, 3) in m/s and K^max (B,)."""
        index = np.asarray(index)
        if index.size and (index.min() < 0 or index.max() >= self.n):
            raise ValueError(f'action index out of range 0..{self.n - 1}: '
                             f'{index[(index < 0) | (index >= self.n)][:5].tolist()}')
        return self.velocities_mps[index], self.k_max[index]

    def encode(self, velocity_mps: np.ndarray, k_max: np.ndarray) -> np.ndarray:
        """(velocity (B, 3), K^max (B,)) that lie exactly in the set -> flat indices (B,)."""
        velocity_mps = np.asarray(velocity_mps, dtype=np.float64)
        axes = []
        for values, column, name in ((self.vx_mps, velocity_mps[:, 0], 'vx'),
                                     (self.vy_mps, velocity_mps[:, 1], 'vy'),
                                     (self.vz_mps, velocity_mps[:, 2], 'vz'),
                                     (self.k_max_values, np.asarray(k_max), 'k_max')):
            pos = np.clip(np.searchsorted(values, column), 0, len(values) - 1)
            bad = values[pos] != column
            if np.any(bad):
                raise ValueError(f'{name} not in the action set {values.tolist()}: '
                                 f'{column[bad][:5].tolist()}')
            axes.append(pos)
        return np.ravel_multi_index(tuple(axes), self.shape)

    def quantize_velocity(self, velocity_mps: np.ndarray) -> np.ndarray:
        """Nearest allowed value per axis (so also clipped to the set's range), (B, 3)."""
        velocity_mps = np.asarray(velocity_mps, dtype=np.float64)
        out = np.empty_like(velocity_mps)
        for axis, values in enumerate((self.vx_mps, self.vy_mps, self.vz_mps)):
            out[:, axis] = _nearest(values, velocity_mps[:, axis])
        return out

    def quantize_velocity_one(self, velocity_mps) -> tuple[float, float, float]:
        """``quantize_velocity`` of one velocity (x, y, z) in Python floats, bit-identical
        (it only compares and picks values of the set)."""
        return tuple(_nearest_one(values, float(x)) for values, x in zip(self._axes,
                                                                            velocity_mps))

    def velocity_bounds_mps(self) -> tuple[np.ndarray, np.ndarray]:
        """((3,) lowest, (3,) highest) allowed velocity per axis."""
        axes = (self.vx_mps, self.vy_mps, self.vz_mps)
        return np.array([v.min() for v in axes]), np.array([v.max() for v in axes])


def _nearest(values: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Nearest element of sorted ``values``; a tie goes to the smaller magnitude, so the
    rounding is symmetric about 0 (250 -> 0 and -250 -> 0 on a 500-step grid)."""
    if len(values) == 1:
        return np.full_like(x, values[0])
    pos = np.clip(np.searchsorted(values, x), 1, len(values) - 1)
    lower, upper = values[pos - 1], values[pos]
    below, above = x - lower, upper - x
    take_lower = (below < above) | ((below == above) & (np.abs(lower) <= np.abs(upper)))
    return np.where(take_lower, lower, upper)


def _nearest_one(values: list, x: float) -> float:
    """``_nearest`` of one value (``values`` a sorted list), the same choice."""
    if len(values) == 1:
        return values[0]
    pos = min(max(bisect.bisect_left(values, x), 1), len(values) - 1)  # np.searchsorted
    lower, upper = values[pos - 1], values[pos]
    below, above = x - lower, upper - x
    if below < above or (below == above and abs(lower) <= abs(upper)):
        return lower
    return upper
