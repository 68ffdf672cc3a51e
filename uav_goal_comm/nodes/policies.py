"""The BS agent's policies by name. The DQN is imported lazily, so the P-controller runs
without importing torch."""

from __future__ import annotations

#: policy name -> what it is (the README lists these)
POLICY_NAMES = {
    'p_controller': "the paper's baseline, Kp and K_max from the scenario's p_controller",
    'dqn': 'DeepP or DeepP+, a trained Q-network (checkpoint parameter; default: the best '
           'shipped agent, DeepP+ deepp_plus_learned.pt)',
    'velocity_oracle': 'reference only: knows the target velocity (target/odom twist)',
}


class PolicyError(Exception):
    """The policy cannot be built (unknown name, missing or bad checkpoint)."""


def make_policy(name: str, scenario, checkpoint: str = '', k_max: int = 0):
    """Build the policy ``name`` for ``scenario``; ``k_max`` 0 = the policy's default."""
    if name == 'p_controller':
        from uav_goal_comm.core.policies import PController
        return PController(scenario, k_max=k_max or None)
    if name == 'velocity_oracle':
        from uav_goal_comm.core.policies import VelocityOracle
        return VelocityOracle(scenario, k_max=k_max or None)
    if name == 'dqn':
        return _load_dqn(scenario, checkpoint)
    raise PolicyError(f'unknown policy {name!r}; choose one of {sorted(POLICY_NAMES)}')


def _load_dqn(scenario, checkpoint: str):
    try:
        import torch

        from uav_goal_comm.rl.policy import policy_for_scenario
    except ImportError as exc:
        raise PolicyError(f'policy dqn needs uav_goal_comm.rl (torch): {exc}') from None
    # one small forward pass per TTI: a thread pool costs ~20x more than it saves (measured)
    torch.set_num_threads(1)
    try:
        # the same loader as `uav-goal-comm evaluate --policy dqn` (accepts a K_max = 1 agent)
        return policy_for_scenario(scenario, checkpoint or None)
    except FileNotFoundError as exc:
        raise PolicyError(f'DQN checkpoint not found: {exc}') from None
    except Exception as exc:  # torch/pickle raise many types for a corrupt file
        where = checkpoint or 'the shipped checkpoint'
        raise PolicyError(f'cannot load DQN checkpoint {where}: {type(exc).__name__}: '
                          f'{exc}') from None
