"""The bs_agent's policy loader accepts what `uav-goal-comm evaluate --policy dqn` accepts."""

import numpy as np
import pytest

from uav_goal_comm.core.actions import ActionSpace
from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.env import BatchEnv
from uav_goal_comm.nodes.policies import make_policy
from uav_goal_comm.nodes.policies import PolicyError

torch = pytest.importorskip('torch')


def test_a_kmax1_checkpoint_runs_in_the_bs_agent(tmp_path):
    from uav_goal_comm.rl.checkpoint import save_checkpoint
    from uav_goal_comm.rl.features import feature_spec
    from uav_goal_comm.rl.network import QNetwork
    scenario = load_scenario()
    kmax1 = scenario.with_overrides({'actions.k_max': [1]})
    torch.manual_seed(0)
    spec = feature_spec('paper', kmax1)
    path = tmp_path / 'kmax1.pt'
    save_checkpoint(path, QNetwork(spec['dim'], ActionSpace(kmax1.actions).n, (16,)), spec,
                    kmax1, {}, {})
    policy = make_policy('dqn', scenario, str(path), 0)
    action = policy.act(BatchEnv(scenario, 1).reset())
    assert action.k_max.tolist() == [1]
    assert np.all(np.isfinite(action.velocity_mps))


def test_bad_checkpoints_and_k_max_are_startup_errors(tmp_path):
    scenario = load_scenario()
    with pytest.raises(PolicyError, match='nope.pt'):
        make_policy('dqn', scenario, str(tmp_path / 'nope.pt'), 0)
    with pytest.raises(ValueError, match='k_max=11'):
        make_policy('velocity_oracle', scenario, '', 11)
