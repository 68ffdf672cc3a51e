"""The DQN trainer on the vectorized batch env (B episodes in lock-step).

Per batch-env step: encode the B observations, pick epsilon-greedy actions (exploration
from ``stream(seed, 'policy')``), step the env, store the B transitions, then run
``updates_per_step`` gradient updates on replay samples (``stream(seed, 'training')``): the
update-to-data ratio is ``updates_per_step / B`` (``DQNConfig.update_to_data_ratio``).
The env's channel and target streams come from the same seed; torch is seeded with
``torch.manual_seed(seed)``. The whole run is a function of (scenario, config, seed, d_th):
two runs give identical ``state_dict``s.

Episodes have a fixed length N and the state carries no clock, so the end of an episode is
a time limit, not a terminal state: the last transition bootstraps from S_{N+1} like the
others (with gamma = 0.1 this changes targets by at most ~10% at one TTI in N).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import time
from typing import Callable

import numpy as np
import torch
from torch import nn

from uav_goal_comm.core.env import BatchEnv
from uav_goal_comm.core.evaluation import evaluate_policy
from uav_goal_comm.core.rng import stream

from .checkpoint import save_checkpoint
from .config import DQNConfig
from .features import feature_spec
from .features import FeatureEncoder
from .network import QNetwork
from .policy import DQNPolicy
from .replay import ReplayBuffer
from .run_log import RunLog

LOG_FIELDS = ('updates', 'env_steps', 'wall_s', 'epsilon', 'losses/td_loss', 'losses/q_mean',
              'charts/train_reward', 'eval/success', 'eval/success_ci95', 'eval/reward')


@dataclass
class TrainResult:
    network: QNetwork
    feature_spec: dict
    scenario: object
    config: DQNConfig
    seed: int
    distance_threshold_m: float
    updates: int
    env_steps: int
    wall_s: float
    update_s: float            #: wall time spent in gradient updates
    history: list              #: one dict per log row (LOG_FIELDS)
    selected_updates: int = 0  #: updates of the returned network (< updates if select_best)
    cpu_s: float = 0.0         #: CPU time of the process during training (robust to load)

    def policy(self, name: str | None = None) -> DQNPolicy:
        return DQNPolicy(self.network, self.feature_spec, self.scenario, name=name)

    def training_record(self, command: str | None = None) -> dict:
        return {'seed': self.seed, 'distance_threshold_m': self.distance_threshold_m,
                'updates': self.updates, 'selected_updates': self.selected_updates,
                'env_steps': self.env_steps,
                # UTD as configured, and as run (no updates before learning_starts)
                'update_to_data_ratio': self.config.update_to_data_ratio,
                'updates_per_env_step': round(self.updates / max(1, self.env_steps), 6),
                'wall_s': round(self.wall_s, 3), 'cpu_s': round(self.cpu_s, 3),
                'update_s': round(self.update_s, 3), 'command': command,
                'torch': str(torch.__version__)}

    def save(self, path, command: str | None = None) -> Path:
        return save_checkpoint(path, self.network, self.feature_spec, self.scenario,
                               self.config.to_dict(), self.training_record(command))


def epsilon_at(config: DQNConfig, updates: int) -> float:
    horizon = max(1.0, config.epsilon_decay_fraction * config.total_updates)
    frac = min(1.0, updates / horizon)
    return config.epsilon_start + frac * (config.epsilon_end - config.epsilon_start)


def learning_rate_at(config: DQNConfig, updates: int) -> float:
    frac = min(1.0, updates / config.total_updates)
    return config.learning_rate * (1.0 - frac * (1.0 - config.learning_rate_final_fraction))


def train(scenario, config: DQNConfig, seed: int, distance_threshold_m: float | None = None,
          eval_seed: int | None = None, log_csv: str | Path | None = None,
          progress: bool = False, on_log: Callable[[dict], None] | None = None
          ) -> TrainResult:
    """Train DeepP on ``scenario`` (its action set; d_th default: the scenario's).

    ``eval_seed`` (default ``seed + 1``) seeds the periodic greedy evaluations; it must
    differ from ``seed`` so the agent is never scored on the episodes it trained on.
    """
    d_th = float(scenario.task.distance_threshold_m if distance_threshold_m is None
                 else distance_threshold_m)
    eval_seed = seed + 1 if eval_seed is None else int(eval_seed)
    if eval_seed == seed:
        raise ValueError(f'eval_seed must differ from the training seed {seed}')
    threads = torch.get_num_threads()
    torch.set_num_threads(config.torch_threads)
    try:
        return _train(scenario, config, int(seed), d_th, eval_seed, log_csv, progress, on_log)
    finally:
        torch.set_num_threads(threads)


def _train(scenario, config, seed, d_th, eval_seed, log_csv, progress, on_log):
    start = time.perf_counter()
    cpu_start = time.process_time()
    torch.manual_seed(seed)
    explore_rng = stream(seed, 'policy')
    replay_rng = stream(seed, 'training')
    env = BatchEnv(scenario, config.num_envs, seed=seed, distance_threshold_m=d_th)
    n_actions = env.action_space.n
    spec = feature_spec(config.features, scenario)
    encoder = FeatureEncoder(spec)
    online = QNetwork(spec['dim'], n_actions, config.hidden_sizes)
    target = QNetwork(spec['dim'], n_actions, config.hidden_sizes)
    target.load_state_dict(online.state_dict())
    target.eval()
    if config.optimizer == 'rmsprop':
        optimizer = torch.optim.RMSprop(online.parameters(), lr=config.learning_rate)
    else:
        optimizer = torch.optim.Adam(online.parameters(), lr=config.learning_rate)
    loss_fn = nn.SmoothL1Loss(beta=config.huber_delta)
    replay = ReplayBuffer(config.replay_capacity, spec['dim'])
    B = config.num_envs

    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=config.total_updates, unit='upd', desc=f'DeepP d_th={d_th:g}',
                   dynamic_ncols=True)
    # CSV + TensorBoard events beside it, and a PNG of the curves at the end (rl/run_log.py)
    run_log = None
    if log_csv is not None:
        run_log = RunLog(log_csv, LOG_FIELDS, title=f'{Path(log_csv).stem}: d_th = {d_th:g} m, '
                         f'seed {seed}, UTD {config.updates_per_step}/{B}')

    history = []
    best = (-1.0, 0, None)  # (validation success, updates, state_dict) for select_best
    updates = env_steps = 0
    update_s = 0.0
    losses, qs, rewards = [], [], []
    observation = env.reset()
    encoder.reset()
    features = encoder.encode(observation)
    log_every = config.log_interval or config.eval_interval or max(1, config.total_updates
                                                                   // 10)
    try:
        while updates < config.total_updates:
            epsilon = epsilon_at(config, updates)
            explore = explore_rng.random(B) < epsilon
            random_actions = explore_rng.integers(0, n_actions, B)
            with torch.no_grad():
                greedy = online(torch.from_numpy(features)).argmax(dim=1).numpy()
            actions = np.where(explore, random_actions, greedy)
            step = env.step_index(actions)
            next_features = encoder.encode(step.observation)
            replay.add(features, actions, step.reward, next_features)
            rewards.append(float(step.reward.mean()))
            env_steps += B
            if step.done:
                observation = env.reset()
                encoder.reset()
                features = encoder.encode(observation)
            else:
                features = next_features
            if len(replay) < max(config.learning_starts, config.batch_size):
                continue
            t0 = time.perf_counter()
            for _ in range(config.updates_per_step):
                for group in optimizer.param_groups:
                    group['lr'] = learning_rate_at(config, updates)
                loss, q_mean = _update(online, target, optimizer, loss_fn, replay, replay_rng,
                                       config)
                updates += 1
                losses.append(loss)
                qs.append(q_mean)
                if updates % config.target_update_interval == 0:
                    target.load_state_dict(online.state_dict())
                if updates % log_every == 0 or updates == config.total_updates:
                    update_s += time.perf_counter() - t0
                    row = _log_row(updates, env_steps, start, epsilon, losses, qs, rewards)
                    if config.eval_interval and (updates % config.eval_interval == 0
                                                 or updates == config.total_updates):
                        policy = DQNPolicy(online, spec, scenario)
                        result = evaluate_policy(policy, scenario, config.eval_episodes, [d_th],
                                                 batch_size=config.eval_episodes,
                                                 seed=eval_seed, distance_threshold_m=d_th)
                        online.train()
                        if config.select_best and result.success_mean[0] > best[0]:
                            best = (float(result.success_mean[0]), updates,
                                    {k: v.clone() for k, v in online.state_dict().items()})
                        row.update({'eval/success': float(result.success_mean[0]),
                                    'eval/success_ci95': float(result.success_ci95[0]),
                                    'eval/reward': result.mean_reward})
                    losses, qs, rewards = [], [], []
                    history.append(row)
                    if run_log is not None:
                        run_log.write(row, {'charts/learning_rate':
                                            learning_rate_at(config, updates)})
                    if on_log:
                        on_log(row)
                    if bar is not None:
                        postfix = {'eps': f'{epsilon:.2f}'}
                        if row['eval/success'] != '':  # '' when eval_interval = 0
                            postfix['success'] = f'{row["eval/success"]:.3f}'
                        bar.set_postfix(postfix)
                    t0 = time.perf_counter()
                if updates >= config.total_updates:
                    break
            update_s += time.perf_counter() - t0
            if bar is not None:
                bar.update(updates - bar.n)
    finally:
        if bar is not None:
            bar.close()
        if run_log is not None:
            run_log.close()
    if run_log is not None:
        run_log.plot()
    selected = updates
    if config.select_best and best[2] is not None:
        online.load_state_dict(best[2])
        selected = best[1]
    online.eval()
    return TrainResult(online, spec, scenario, config, seed, d_th, updates, env_steps,
                       time.perf_counter() - start, update_s, history, selected,
                       time.process_time() - cpu_start)


def _update(online, target, optimizer, loss_fn, replay, rng, config):
    return dqn_update(online, target, optimizer, loss_fn, replay, rng,
                      batch_size=config.batch_size, gamma=config.gamma,
                      double_dqn=config.double_dqn, max_grad_norm=config.max_grad_norm)


def dqn_update(online, target, optimizer, loss_fn, replay, rng, *, batch_size: int,
               gamma: float, double_dqn: bool, max_grad_norm: float) -> tuple[float, float]:
    """One gradient step on a replay minibatch: the (double) DQN target
    ``r + gamma * Q*(s', a')`` (``a'`` the online argmax if ``double_dqn``, else the target
    network's max), the loss, a gradient-norm clip (off when ``max_grad_norm`` is 0).
    Returns (loss, mean Q of the batch). Shared by DeepP (trainer) and DeepP+."""
    sample = replay.sample(batch_size, rng)
    s = torch.from_numpy(sample.features)
    a = torch.from_numpy(sample.actions)
    r = torch.from_numpy(sample.rewards)
    s2 = torch.from_numpy(sample.next_features)
    with torch.no_grad():
        if double_dqn:
            best = online(s2).argmax(dim=1, keepdim=True)
            next_q = target(s2).gather(1, best).squeeze(1)
        else:
            next_q = target(s2).max(dim=1).values
        y = r + gamma * next_q
    q = online(s).gather(1, a.unsqueeze(1)).squeeze(1)
    loss = loss_fn(q, y)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if max_grad_norm > 0:
        nn.utils.clip_grad_norm_(online.parameters(), max_grad_norm)
    optimizer.step()
    return float(loss.detach()), float(q.detach().mean())


def _log_row(updates, env_steps, start, epsilon, losses, qs, rewards):
    return {'updates': updates, 'env_steps': env_steps,
            'wall_s': round(time.perf_counter() - start, 3), 'epsilon': round(epsilon, 5),
            'losses/td_loss': float(np.mean(losses)) if losses else float('nan'),
            'losses/q_mean': float(np.mean(qs)) if qs else float('nan'),
            'charts/train_reward': float(np.mean(rewards)) if rewards else float('nan'),
            'eval/success': '', 'eval/success_ci95': '', 'eval/reward': ''}
