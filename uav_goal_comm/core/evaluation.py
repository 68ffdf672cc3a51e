"""Monte-Carlo evaluation of a policy: tracking success probability for many d_th at once.

Every policy evaluated with the same seed sees the same channel and target draws (the
streams do not depend on the actions), so comparisons between policies are paired.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .config import Scenario
from .env import BatchEnv
from .reward import success_probability

Z_95 = 1.959963984540054


@dataclass(frozen=True)
class EvaluationResult:
    policy: str
    thresholds_m: tuple[float, ...]
    episodes: int
    seed: int
    success: np.ndarray                 #: (episodes, M) per-episode success probability
    mean_reward: float                  #: mean R_n = V(d_n) at the scenario's d_th
    transmissions_per_tti: float        #: mean repetitions sent per TTI
    decode_rate: float                  #: fraction of TTIs whose command was decoded

    @property
    def success_mean(self) -> np.ndarray:
        return self.success.mean(axis=0)

    @property
    def success_ci95(self) -> np.ndarray:
        """Half-width of the normal-approximation 95% confidence interval of the mean."""
        if self.episodes < 2:
            return np.full(len(self.thresholds_m), np.nan)
        return Z_95 * self.success.std(axis=0, ddof=1) / np.sqrt(self.episodes)

    def as_dict(self) -> dict:
        return {
            'policy': self.policy, 'episodes': self.episodes, 'seed': self.seed,
            'thresholds_m': list(self.thresholds_m),
            'success_mean': self.success_mean.tolist(),
            'success_ci95': self.success_ci95.tolist(),
            'mean_reward': self.mean_reward,
            'transmissions_per_tti': self.transmissions_per_tti,
            'decode_rate': self.decode_rate,
        }


def evaluate_policy(policy, scenario: Scenario, episodes: int = 1000,
                    thresholds_m: Sequence[float] | None = None, batch_size: int = 1000,
                    seed: int | None = None,
                    distance_threshold_m: float | None = None) -> EvaluationResult:
    """Run ``episodes`` episodes of ``policy`` (anything with ``act(observation)``).

    Episodes run ``batch_size`` at a time (``batch_size=1`` draws exactly what a ROS run of
    the same seed draws); the success probability (our reading of Eq. 12: the share of
    sub-samples with d <= d_th) is computed for every threshold in ``thresholds_m``
    (default: the scenario's d_th). ``distance_threshold_m`` is the d_th
    of the reward V(d) (default: the scenario's). When ``episodes`` is not a multiple of
    ``batch_size`` the last batch's surplus episodes are simulated but not counted.
    """
    if episodes < 1:
        raise ValueError(f'episodes must be >= 1, got {episodes}')
    thresholds = tuple(float(t) for t in (thresholds_m if thresholds_m is not None
                                          else [scenario.task.distance_threshold_m]))
    seed = scenario.seed if seed is None else seed
    batch = min(batch_size, episodes)
    env = BatchEnv(scenario, batch, seed=seed, distance_threshold_m=distance_threshold_m)
    N, L = scenario.timing.episode_ttis, scenario.timing.subsamples_per_tti
    results, rewards, transmissions, decoded = [], [], 0.0, 0.0
    done_episodes = 0
    while done_episodes < episodes:
        observation = env.reset()
        if hasattr(policy, 'reset'):
            policy.reset(batch)
        take = min(batch, episodes - done_episodes)  # rows of this batch that are counted
        distances = np.empty((batch, N, L))
        reward_sum = np.zeros(batch)
        for n in range(N):
            action = policy.act(observation)
            step = env.step(action.velocity_mps, action.k_max)
            observation = step.observation
            distances[:, n, :] = step.info.distances_m
            reward_sum += step.reward
            transmissions += step.info.channel.repetition.transmissions[:take].sum()
            decoded += step.info.channel.repetition.decoded[:take].sum()
        results.append(success_probability(distances[:take], thresholds))
        rewards.append(reward_sum[:take] / N)
        done_episodes += take
    total_ttis = N * episodes
    return EvaluationResult(
        policy=getattr(policy, 'name', type(policy).__name__), thresholds_m=thresholds,
        episodes=episodes, seed=seed, success=np.concatenate(results, axis=0),
        mean_reward=float(np.concatenate(rewards).mean()),
        transmissions_per_tti=float(transmissions / total_ttis),
        decode_rate=float(decoded / total_ttis))


@dataclass(frozen=True)
class PairedDifference:
    """Success of A minus success of B on the same episodes (same seed, same count)."""

    policy_a: str
    policy_b: str
    threshold_m: float
    episodes: int
    seed: int
    mean: float                  #: mean paired difference of per-episode success
    ci95: float                  #: half-width of its normal-approximation 95% CI
    success_a: float
    success_b: float
    transmissions_a: float       #: transmissions per TTI of A
    transmissions_b: float

    @property
    def lower95(self) -> float:
        return self.mean - self.ci95

    @property
    def upper95(self) -> float:
        return self.mean + self.ci95

    def as_dict(self) -> dict:
        return {'policy_a': self.policy_a, 'policy_b': self.policy_b,
                'threshold_m': self.threshold_m, 'episodes': self.episodes, 'seed': self.seed,
                'mean': self.mean, 'ci95': self.ci95, 'lower95': self.lower95,
                'upper95': self.upper95, 'success_a': self.success_a,
                'success_b': self.success_b, 'transmissions_a': self.transmissions_a,
                'transmissions_b': self.transmissions_b}


def paired_difference(a: EvaluationResult, b: EvaluationResult,
                      threshold_m: float | None = None) -> PairedDifference:
    """A - B per episode at ``threshold_m`` (default: the first threshold of both).

    Valid only for results of the same seed and episode count: every policy then sees the
    same channel and target draws, so the per-episode differences remove the variance the
    two share (a much tighter CI than two independent means).
    """
    if a.seed != b.seed or a.episodes != b.episodes:
        raise ValueError(f'a paired difference needs the same episodes: {a.policy} has seed '
                         f'{a.seed}, {a.episodes} episodes; {b.policy} has seed {b.seed}, '
                         f'{b.episodes} episodes')
    t = a.thresholds_m[0] if threshold_m is None else float(threshold_m)
    if t not in a.thresholds_m or t not in b.thresholds_m:
        raise ValueError(f'd_th = {t} m was not evaluated for both policies '
                         f'({a.thresholds_m} vs {b.thresholds_m})')
    diff = a.success[:, a.thresholds_m.index(t)] - b.success[:, b.thresholds_m.index(t)]
    ci = (Z_95 * float(diff.std(ddof=1)) / np.sqrt(len(diff)) if len(diff) > 1
          else float('nan'))
    return PairedDifference(a.policy, b.policy, t, a.episodes, a.seed, float(diff.mean()), ci,
                            float(a.success[:, a.thresholds_m.index(t)].mean()),
                            float(b.success[:, b.thresholds_m.index(t)].mean()),
                            a.transmissions_per_tti, b.transmissions_per_tti)
