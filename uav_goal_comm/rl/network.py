"""The Q-network: features -> one Q-value per flat action of the scenario's action set."""

from __future__ import annotations

import torch
from torch import nn


class QNetwork(nn.Module):
    """Fully connected ReLU network; ``config()`` is what rebuilds it from a checkpoint."""

    def __init__(self, input_dim: int, n_actions: int, hidden_sizes=(256, 256)):
        super().__init__()
        self.input_dim = int(input_dim)
        self.n_actions = int(n_actions)
        self.hidden_sizes = tuple(int(h) for h in hidden_sizes)
        layers = []
        width = self.input_dim
        for h in self.hidden_sizes:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, self.n_actions))
        self.body = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)

    def config(self) -> dict:
        return {'input_dim': self.input_dim, 'n_actions': self.n_actions,
                'hidden_sizes': list(self.hidden_sizes)}
