"""Classical baselines: the predictive controller's law, best-classical selection, paired CI."""

import numpy as np
import pytest

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.env import Observation
from uav_goal_comm.core.evaluation import evaluate_policy
from uav_goal_comm.core.evaluation import paired_difference
from uav_goal_comm.core.policies import PController
from uav_goal_comm.core.policies import PredictiveController
from uav_goal_comm.core.policies import speed_levels_mps
from uav_goal_comm.core.policies import SpeedTieredController
from uav_goal_comm.core.policies import target_persistence
from uav_goal_comm.experiments.adaptive_k import rule_grid
from uav_goal_comm.experiments.adaptive_k import validation_front
from uav_goal_comm.experiments.classical import select_best_classical


def _observation(tti, uav, target, privileged_velocity=(9e9, 9e9, 0.0)):
    uav, target = np.array([uav], float), np.array([target], float)
    return Observation(target - uav, uav, target, tti, np.zeros((1, 3)), np.zeros(1, int),
                       np.full(1, np.inf), np.array([privileged_velocity], float))


def test_predictive_command_by_hand():
    scenario = load_scenario()  # Gauss-Markov a = 0.8, T = 1 ms, 500 m/s velocity grid
    policy = PredictiveController(scenario, kp=1.0)
    assert policy.persistence == 0.8 and policy.k_max == 10
    # TTI 0: no target displacement yet; v = 1 * (0.3, -0.2) m / 1 ms = (300, -200) m/s,
    # quantized to the nearest grid values (500, 0)
    a0 = policy.act(_observation(0, (69.7, 70.2, 50.0), (70.0, 70.0, 50.0)))
    assert a0.velocity_mps.tolist() == [[500.0, 0.0, 0.0]] and a0.k_max.tolist() == [10]
    # TTI 1: the target moved (0.9, -0.5) m; gap (0.4, 0.1) m:
    # v = (0.4 + 0.8 * 0.9, 0.1 - 0.8 * 0.5) / 1 ms = (1120, -300) m/s -> (1000, -500);
    # the privileged target velocity (9e9) is never read
    a1 = policy.act(_observation(1, (70.5, 69.4, 50.0), (70.9, 69.5, 50.0)))
    assert a1.velocity_mps.tolist() == [[1000.0, -500.0, 0.0]]
    # a new episode forgets the last target position
    a2 = policy.act(_observation(0, (69.7, 70.2, 50.0), (70.0, 70.0, 50.0)))
    assert a2.velocity_mps.tolist() == [[500.0, 0.0, 0.0]]


def test_persistence_of_the_target_models():
    scenario = load_scenario()
    assert target_persistence(scenario) == 0.8
    turns = scenario.with_overrides({'target.model': 'random_turns'})
    # 1 - p + p sin(m) / m with p = 0.1, m = 90 degrees
    assert target_persistence(turns) == pytest.approx(0.9 + 0.1 * 2 / np.pi)
    with pytest.raises(ValueError, match='k_max=11'):
        PredictiveController(scenario, k_max=11)
    with pytest.raises(ValueError, match='kp'):
        PredictiveController(scenario, kp=0.0)


def test_predictive_beats_p_with_a_tight_paired_ci():
    scenario = load_scenario()
    pred = evaluate_policy(PredictiveController(scenario, kp=1.0), scenario, 300, [2.0],
                           batch_size=300)
    p = evaluate_policy(PController(scenario, kp=1.0, k_max=10), scenario, 300, [2.0],
                        batch_size=300)
    diff = paired_difference(pred, p)
    assert diff.mean == pytest.approx(pred.success_mean[0] - p.success_mean[0])
    assert diff.lower95 > 0
    # pairing removes the shared variance: tighter than either mean's own interval
    assert diff.ci95 < pred.success_ci95[0] + p.success_ci95[0]
    other = evaluate_policy(PController(scenario, k_max=10), scenario, 300, [2.0],
                            batch_size=300, seed=5)
    with pytest.raises(ValueError, match='same episodes'):
        paired_difference(pred, other)


def test_best_classical_is_chosen_on_the_validation_seed():
    scenario = load_scenario()
    with pytest.raises(ValueError, match='validation seed'):
        select_best_classical(scenario, [1], validation_seed=0, episodes=50)
    table = select_best_classical(scenario, [1, 3], validation_seed=1000, episodes=100)
    for k in (1, 3):
        row = table['per_k_max'][k]
        assert row['spec']['k_max'] == k and row['validation']['seed'] == 1000
        same_k = [c for c in table['candidates'] if c['spec']['k_max'] == k]
        assert row['validation']['success'] == max(c['success'] for c in same_k)
    assert table['overall']['spec']['k_max'] == 3


def test_speed_tiered_k_max_by_hand():
    scenario = load_scenario()
    assert speed_levels_mps(scenario).tolist() == [0.0, 500.0, 1000.0, 1500.0, 2000.0]
    policy = SpeedTieredController(scenario, [1, 1, 2, 3, 4], kp=1.0)
    # the predictive command of test_predictive_command_by_hand: (500, 0) m/s -> level 1, then
    # (1000, -500) m/s -> level 2: K_max 1, then 2; the velocity is the predictive one
    a0 = policy.act(_observation(0, (69.7, 70.2, 50.0), (70.0, 70.0, 50.0)))
    assert a0.velocity_mps.tolist() == [[500.0, 0.0, 0.0]] and a0.k_max.tolist() == [1]
    a1 = policy.act(_observation(1, (70.5, 69.4, 50.0), (70.9, 69.5, 50.0)))
    assert a1.velocity_mps.tolist() == [[1000.0, -500.0, 0.0]] and a1.k_max.tolist() == [2]
    # a 2 m gap: 2000 m/s, the top level
    a2 = policy.act(_observation(0, (68.0, 70.0, 50.0), (70.0, 70.0, 50.0)))
    assert a2.k_max.tolist() == [4] and policy.name == 'speed_tiered_kp1_k1-1-2-3-4'
    with pytest.raises(ValueError, match='one K_max per speed level'):
        SpeedTieredController(scenario, [1, 2, 3])
    with pytest.raises(ValueError, match=r'\[11\] not in the action set'):
        SpeedTieredController(scenario, [1, 1, 2, 3, 11])


def test_speed_tiered_validation_front_is_monotone():
    assert rule_grid(3, [2, 1]) == [(1, 1, 1), (1, 1, 2), (1, 2, 2), (2, 2, 2)]
    scenario = load_scenario()
    rows, front = validation_front(scenario, [1, 2], episodes=60)
    assert len(rows) == 6 and front[0]['k_by_speed'] == [1, 1, 1, 1, 1]
    tx = [r['transmissions_per_tti'] for r in front]
    success = [r['success'] for r in front]
    assert tx == sorted(tx) and all(b > a for a, b in zip(success, success[1:]))
    # never chosen on the test seed
    with pytest.raises(ValueError, match='validation seed'):
        validation_front(scenario, [1, 2], episodes=60, validation_seed=scenario.seed)
