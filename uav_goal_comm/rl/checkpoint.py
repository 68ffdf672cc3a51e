"""Checkpoint I/O: ``state_dict`` + the network config + the feature spec + the scenario.

A checkpoint is a plain dict saved with ``torch.save`` and read back with
``torch.load(..., map_location='cpu', weights_only=True)`` (no pickled code). Anything wrong
with it -- unreadable bytes, a missing key, a network that does not match its own config, an
action set or feature set other than the caller's -- raises :class:`CheckpointError` naming
the file and the mismatch.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from .network import QNetwork

FORMAT = 'uav_goal_comm.dqn'
FORMAT_VERSION = 1
#: network kinds (optional key 'kind', default 'deepp': version-1 files stay readable)
KINDS = ('deepp', 'deepp_plus')
REQUIRED_KEYS = ('format', 'format_version', 'state_dict', 'network', 'features',
                 'action_set', 'scenario', 'dqn_config', 'training')


class CheckpointError(ValueError):
    """A DQN checkpoint cannot be used; the message names the file and the reason."""


def action_set_of(scenario) -> dict[str, list]:
    a = scenario.actions
    return {'vx_mps': [float(v) for v in a.vx_mps], 'vy_mps': [float(v) for v in a.vy_mps],
            'vz_mps': [float(v) for v in a.vz_mps], 'k_max': [int(k) for k in a.k_max]}


def save_checkpoint(path: str | Path, network: QNetwork, feature_spec: dict, scenario,
                    dqn_config: dict, training: dict, kind: str = 'deepp') -> Path:
    """``kind`` 'deepp' (one Q-value per flat action) or 'deepp_plus' (residual actions,
    ``rl/deepp_plus.py``); older checkpoints without the key are 'deepp'."""
    if kind not in KINDS:
        raise ValueError(f'unknown checkpoint kind {kind!r}; known: {KINDS}')
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        'format': FORMAT, 'format_version': FORMAT_VERSION,
        'state_dict': {k: v.detach().cpu().clone() for k, v in network.state_dict().items()},
        'network': network.config(), 'features': dict(feature_spec),
        'action_set': action_set_of(scenario), 'scenario': scenario.to_dict(),
        'dqn_config': dict(dqn_config), 'training': dict(training), 'kind': kind,
    }
    tmp = path.with_name(path.name + '.tmp')
    torch.save(payload, tmp)
    tmp.replace(path)  # atomic: a crash never leaves a half-written checkpoint behind
    return path


def load_checkpoint(path: str | Path, scenario=None, features: str | None = None
                    ) -> tuple[QNetwork, dict[str, Any]]:
    """Load a checkpoint -> (network in eval mode, the payload dict).

    Args:
      scenario: if given, its action set must equal the checkpoint's.
      features: if given, the checkpoint's feature set must be this one.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f'checkpoint {path}: no such file')
    try:
        payload = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as exc:  # torch raises many types for truncated / foreign bytes
        raise CheckpointError(f'checkpoint {path}: not a readable torch checkpoint '
                              f'(truncated or corrupt?): {type(exc).__name__}: {exc}') from exc
    if not isinstance(payload, dict):
        raise CheckpointError(f'checkpoint {path}: expected a dict, got '
                              f'{type(payload).__name__}')
    missing = [k for k in REQUIRED_KEYS if k not in payload]
    if missing:
        raise CheckpointError(f'checkpoint {path}: missing key(s) {missing}')
    if payload['format'] != FORMAT or payload['format_version'] != FORMAT_VERSION:
        raise CheckpointError(f'checkpoint {path}: format {payload["format"]!r} version '
                              f'{payload["format_version"]!r}, expected {FORMAT!r} version '
                              f'{FORMAT_VERSION}')
    net_cfg = payload['network']
    spec = payload['features']
    try:
        network = QNetwork(net_cfg['input_dim'], net_cfg['n_actions'], net_cfg['hidden_sizes'])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f'checkpoint {path}: bad network config {net_cfg!r}: '
                              f'{exc}') from exc
    if not isinstance(spec, dict) or spec.get('dim') != network.input_dim:
        raise CheckpointError(f'checkpoint {path}: feature spec {spec!r} does not match the '
                              f'network input size {network.input_dim}')
    stored_actions = payload['action_set']
    kind = payload.get('kind', 'deepp')
    if kind not in KINDS:
        raise CheckpointError(f'checkpoint {path}: unknown kind {kind!r}; known: {KINDS}')
    if kind == 'deepp':
        n_stored = (len(stored_actions.get('vx_mps', [])) * len(stored_actions.get('vy_mps', []))
                    * len(stored_actions.get('vz_mps', []))
                    * len(stored_actions.get('k_max', [])))
    else:  # residual: 9 grid offsets x the K_max values
        n_stored = len(spec.get('offsets', [])) * len(stored_actions.get('k_max', []))
    if n_stored != network.n_actions:
        raise CheckpointError(f'checkpoint {path}: action set of {n_stored} actions but the '
                              f'network has {network.n_actions} outputs')
    try:
        network.load_state_dict(payload['state_dict'])
    except (RuntimeError, KeyError, TypeError) as exc:
        raise CheckpointError(f'checkpoint {path}: state_dict does not match its network '
                              f'config {net_cfg}: {exc}') from exc
    if features is not None and spec.get('name') != features:
        raise CheckpointError(f'checkpoint {path}: feature set {spec.get("name")!r}, expected '
                              f'{features!r}')
    if scenario is not None:
        wanted = action_set_of(scenario)
        if wanted != stored_actions:
            diff = {k: (stored_actions.get(k), wanted[k]) for k in wanted
                    if stored_actions.get(k) != wanted[k]}
            raise CheckpointError(f'checkpoint {path}: action set mismatch (checkpoint vs '
                                  f'scenario): {diff}')
    network.eval()
    return network, payload
