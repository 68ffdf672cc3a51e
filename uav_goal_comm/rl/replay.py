"""Uniform replay memory M over flat numpy arrays (one row per transition)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class ReplaySample(NamedTuple):
    features: np.ndarray        #: (batch, F) float32, S_n
    actions: np.ndarray         #: (batch,) int64 flat action index A_n
    rewards: np.ndarray         #: (batch,) float32 R_n
    next_features: np.ndarray   #: (batch, F) float32, S_{n+1}


class ReplayBuffer:
    """Circular buffer; ``add`` takes a batch of B transitions at once."""

    def __init__(self, capacity: int, feature_dim: int):
        if capacity < 1:
            raise ValueError(f'replay capacity must be >= 1, got {capacity}')
        self.capacity = int(capacity)
        self.features = np.zeros((capacity, feature_dim), dtype=np.float32)
        self.next_features = np.zeros((capacity, feature_dim), dtype=np.float32)
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.size = 0
        self._next = 0

    def __len__(self) -> int:
        return self.size

    def add(self, features, actions, rewards, next_features) -> None:
        n = len(actions)
        if n > self.capacity:
            raise ValueError(f'cannot add {n} transitions to a replay of capacity '
                             f'{self.capacity}')
        index = (self._next + np.arange(n)) % self.capacity
        self.features[index] = features
        self.actions[index] = actions
        self.rewards[index] = rewards
        self.next_features[index] = next_features
        self._next = int((self._next + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> ReplaySample:
        if self.size == 0:
            raise ValueError('cannot sample from an empty replay buffer')
        index = rng.integers(0, self.size, batch_size)
        return ReplaySample(self.features[index], self.actions[index], self.rewards[index],
                            self.next_features[index])
