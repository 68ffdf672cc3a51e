"""``uav-goal-comm reproduce``: the paper's Fig. 2 -- success probability vs d_th.

Curves: P-controller with K_max = 1 and with K_max = the repetition limit, the best
classical controller at both (best of P and predictive over a gain grid, chosen on the
validation seed; ``experiments/studies/classical.py``), DeepP with
K_max = 1 (81 actions) and with learned K_max (810 actions), and the velocity oracle (a
privileged bound, for context). DeepP agents are trained here (or reused from the cache
when a checkpoint of the same scenario, config, seed and d_th exists).

``--agents per_threshold`` (full profile): one agent per d_th and variant, as the paper's
reward V(d) -- shaped by d_th -- implies; each is evaluated at its own d_th.
``--agents shared`` (quick profile): one agent per variant trained at the scenario's d_th and
evaluated at every d_th.

Writes ``table.csv``, ``table.json`` (means and 95% CI half-widths) and ``fig2.png`` into
``--out-dir`` and prints the ratios at d_th = 2 m next to the paper's.
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass
import json
from pathlib import Path
import time
from typing import Any

import numpy as np

from uav_goal_comm.core.evaluation import evaluate_policy
from uav_goal_comm.core.policies import PController
from uav_goal_comm.core.policies import VelocityOracle
from uav_goal_comm.core.reward import REPORTED_THRESHOLDS_M
from uav_goal_comm.experiments.args import add_scenario_arguments
from uav_goal_comm.experiments.args import scenario_from_args
from uav_goal_comm.experiments.dqn_args import add_dqn_arguments
from uav_goal_comm.experiments.dqn_args import command_line
from uav_goal_comm.experiments.dqn_args import DEFAULT_TRAIN_SEED
from uav_goal_comm.experiments.dqn_args import dqn_config_from_args
from uav_goal_comm.experiments.dqn_args import ratio
from uav_goal_comm.experiments.dqn_args import variant_scenario
from uav_goal_comm.experiments.dqn_args import VARIANTS
from uav_goal_comm.experiments.sweep.engine import add_sweep_arguments
from uav_goal_comm.experiments.sweep.engine import run_tasks
from uav_goal_comm.experiments.sweep.engine import sweep_session
from uav_goal_comm.experiments.sweep.engine import Task
from uav_goal_comm.rl.checkpoint import CheckpointError
from uav_goal_comm.rl.checkpoint import load_checkpoint
from uav_goal_comm.rl.policy import DQNPolicy
from uav_goal_comm.rl.run_log import RunLog
from uav_goal_comm.rl.trainer import LOG_FIELDS
from uav_goal_comm.rl.trainer import train

#: The paper's claims at d_th = 2 m (Section IV): DeepP / P-controller with K_max = 1.
PAPER_RATIOS_AT_2M = {'deepp_kmax1': 1.54, 'deepp_learned': 2.06}
#: profile -> (episodes, agents mode, DQN overrides applied over the preset)
PROFILES = {
    'full': {'episodes': 1000, 'agents': 'per_threshold', 'dqn': {}},
    'quick': {'episodes': 200, 'agents': 'shared',
              'dqn': {'total_updates': 3000, 'learning_starts': 1000, 'eval_interval': 0}},
}
CURVES = ('p_controller_kmax1', 'p_controller_kmax_limit', 'best_classical_kmax1',
          'best_classical_kmax_limit', 'deepp_kmax1', 'deepp_learned', 'velocity_oracle')
LABELS = {'p_controller_kmax1': 'P-controller, K_max = 1',
          'p_controller_kmax_limit': 'P-controller, K_max = {k}',
          'best_classical_kmax1': 'best classical, K_max = 1',
          'best_classical_kmax_limit': 'best classical, K_max = {k}',
          'deepp_kmax1': 'DeepP, K_max = 1', 'deepp_learned': 'DeepP, learned K_max',
          'velocity_oracle': 'velocity oracle (privileged bound)'}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--profile', choices=sorted(PROFILES), default='full',
                        help='full: 1000 episodes, one agent per d_th; quick: 200 episodes, '
                        'one small-budget agent per variant (demos, CI smoke tests)')
    parser.add_argument('--episodes', type=int, default=None,
                        help="evaluation episodes per curve (default: the profile's)")
    parser.add_argument('--agents', choices=('per_threshold', 'shared'), default=None,
                        help="one agent per d_th, or one per variant (default: the profile's)")
    parser.add_argument('--d-th', type=float, nargs='+', default=list(REPORTED_THRESHOLDS_M),
                        metavar='M')
    parser.add_argument('--train-seed', type=int, default=DEFAULT_TRAIN_SEED,
                        help='seed of every training run; must differ from the evaluation '
                        "seed (--seed, default the scenario's)")
    parser.add_argument('--out-dir', type=Path, default=None,
                        help='default results/reproduce/<profile>')
    parser.add_argument('--retrain', action='store_true', help='ignore cached checkpoints')
    parser.add_argument('--no-plot', action='store_true',
                        help='write no PNG: neither fig2.png nor the training curves of each '
                        'agent trained (its CSV and TensorBoard logs are written)')
    parser.add_argument('--no-progress', action='store_true')
    add_dqn_arguments(parser)
    add_sweep_arguments(parser)
    add_scenario_arguments(parser)


def run(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    scenario = scenario_from_args(args)
    profile = PROFILES[args.profile]
    episodes = args.episodes or profile['episodes']
    agents = args.agents or profile['agents']
    config = dqn_config_from_args(args)
    if profile['dqn']:
        config = config.with_overrides({k: v for k, v in profile['dqn'].items()
                                        if not any(o.startswith(k + '=')
                                                   for o in args.dqn_overrides)})
    if args.train_seed == scenario.seed:
        raise ValueError(f'--train-seed {args.train_seed} equals the evaluation seed '
                         f'{scenario.seed}: the agents would be scored on their training '
                         'episodes')
    thresholds = tuple(float(t) for t in args.d_th)
    if any(not np.isfinite(t) or t <= 0 for t in thresholds):
        raise ValueError(f'--d-th values must be positive and finite, got {args.d_th}')
    out_dir = args.out_dir or Path('results/reproduce') / args.profile
    ckpt_dir = out_dir / 'checkpoints'
    print(f'reproduce ({args.profile}): {episodes} episodes per curve, evaluation seed '
          f'{scenario.seed}, training seed {args.train_seed}, environment '
          f'{scenario.channel.environment}, preset {args.preset}, features {config.features},'
          f' {config.total_updates} updates per agent, agents {agents}')

    k_limit = scenario.k_cap
    rows, train_wall = compute_curves(scenario, config, thresholds, agents, args.train_seed,
                                      episodes, ckpt_dir, args.retrain, not args.no_progress,
                                      workers=args.workers, ray_address=args.ray_address,
                                      plot_logs=not args.no_plot)

    table = _table(rows, thresholds, scenario, config, args, episodes, agents, k_limit)
    table['train_wall_s'] = train_wall
    table['wall_s'] = round(time.perf_counter() - start, 2)
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_csv(out_dir / 'table.csv', rows, thresholds)
    (out_dir / 'table.json').write_text(json.dumps(table, indent=2) + '\n')
    _print(rows, thresholds, table, k_limit)
    if not args.no_plot:
        _plot(out_dir / 'fig2.png', rows, thresholds, k_limit, scenario, episodes)
        print(f'wrote {out_dir / "fig2.png"}')
    print(f'wrote {out_dir / "table.csv"}, {out_dir / "table.json"} '
          f'({table["wall_s"]:.0f} s)')
    return 0


@dataclass(frozen=True)
class CurveJob:
    """Every curve of Fig. 2 for one scenario: what :func:`compute_curves_many` computes."""

    scenario: Any
    config: Any
    thresholds: tuple
    agents: str            #: 'per_threshold' or 'shared'
    train_seed: int
    episodes: int
    ckpt_dir: Path
    retrain: bool = False
    prefix: str = ''       #: prepended to the sweep keys (several jobs in one sweep)


def compute_curves(scenario, config, thresholds, agents: str, train_seed: int, episodes: int,
                   ckpt_dir: Path, retrain: bool = False, progress: bool = False, *,
                   workers: int | None = 1, ray_address: str | None = None,
                   plot_logs: bool = True) -> tuple[dict, dict]:
    """Every curve of Fig. 2 -> ({curve: {success_mean, success_ci95, ...}}, train wall s).

    DeepP agents are trained (``train_seed``) or reused from ``ckpt_dir``; every curve is
    evaluated on the same ``episodes`` episodes of ``scenario.seed`` (paired comparison: the
    K_max = 1 agent acts in the full scenario's env, whose channel draws K_cap repetitions
    per TTI whatever K_max is asked, so it sees the very draws the other curves see).
    Each training and each evaluation is a task of the sweep engine (``workers``,
    ``ray_address``: see :func:`uav_goal_comm.experiments.sweep.engine.run_tasks`);
    ``plot_logs``: also the PNG of each trained agent's curves (matplotlib: ~1.5 CPU s each).
    """
    job = CurveJob(scenario, config, tuple(thresholds), agents, train_seed, episodes,
                   Path(ckpt_dir), retrain)
    rows, train_wall = compute_curves_many([job], progress, workers=workers,
                                           ray_address=ray_address, plot_logs=plot_logs)[0]
    rows.update(_best_classical_curves(scenario, thresholds, agents, episodes,
                                       Path(ckpt_dir).parent / 'front'))
    return rows, train_wall


def compute_curves_many(jobs, progress: bool = False, *, workers: int | None = 1,
                        ray_address: str | None = None, plot_logs: bool = True
                        ) -> list[tuple[dict, dict]]:
    """:func:`compute_curves` for several jobs in one sweep: two rounds of tasks.

    Round 1: the trainings of every agent not in the cache (longest first: learned K_max,
    then K_max = 1) and the baselines' evaluations. The driver saves each trained agent
    (checkpoint and CSV log) as today. Round 2: the DeepP evaluations. Results are keyed,
    so the tables do not depend on the order in which tasks finish.
    """
    in_process = workers == 1 and ray_address is None
    trainings, evaluations, agents = [], [], []
    for n, job in enumerate(jobs):
        scenario, thresholds = job.scenario, tuple(job.thresholds)
        baselines = {
            'p_controller_kmax1': PController(scenario, k_max=1),
            'p_controller_kmax_limit': PController(scenario, k_max=scenario.k_cap),
            'velocity_oracle': VelocityOracle(scenario),
        }
        for name, policy in baselines.items():
            evaluations.append(Task(f'{job.prefix}evaluate {name}', evaluate_curve,
                                    {'policy': policy, 'scenario': scenario,
                                     'episodes': job.episodes, 'thresholds': thresholds}))
        train_thresholds = thresholds if job.agents == 'per_threshold' else (
            float(scenario.task.distance_threshold_m),)
        for variant in VARIANTS:
            vscenario = variant_scenario(scenario, variant)
            for d_th in train_thresholds:
                path = job.ckpt_dir / f'deepp_{variant}_dth{d_th:g}.pt'
                key = f'{job.prefix}train {variant} d_th={d_th:g}'
                policy = None if job.retrain else _cached(path, vscenario, job.config,
                                                          job.train_seed, d_th)
                if policy is not None:
                    print(f'  reusing {path}')
                else:
                    trainings.append((VARIANTS.index(variant), Task(key, train_agent, {
                        'scenario': vscenario, 'config': job.config, 'seed': job.train_seed,
                        'distance_threshold_m': d_th,
                        'progress': progress and in_process})))
                agents.append((n, variant, d_th, path, key, policy))
    # learned-K_max agents take ~3x as long as K_max = 1 ones: start them first
    trainings = [task for _, task in sorted(trainings, key=lambda pair: pair[0])]
    sweep = {'workers': workers, 'ray_address': ray_address, 'progress': progress}
    with sweep_session(workers, ray_address):
        done = run_tasks(trainings + evaluations, desc='reproduce: train/evaluate', **sweep)
        train_wall = [{} for _ in jobs]
        policies = {}
        for n, variant, d_th, path, key, policy in agents:
            if policy is None:
                result = done[key]
                result.save(path, command=command_line())
                write_run_log(path.with_suffix('.csv'), result.history,
                              f'{path.stem}: d_th = {d_th:g} m, seed {job.train_seed}',
                              plot=plot_logs)
                train_wall[n][f'{variant}@{d_th:g}'] = round(result.wall_s, 2)
                print(f'  trained {path.name}: {result.wall_s:.1f} s')
                policy = result.policy()
            policies[n, variant, d_th] = policy
        deepp = []
        for n, job in enumerate(jobs):
            thresholds = tuple(job.thresholds)
            for variant in VARIANTS:
                if job.agents == 'shared':
                    d_th = float(job.scenario.task.distance_threshold_m)
                    points = [(f'{job.prefix}evaluate deepp_{variant}', d_th, thresholds)]
                else:
                    points = [(f'{job.prefix}evaluate deepp_{variant} d_th={t:g}', t, (t,))
                              for t in thresholds]
                for key, d_th, at in points:
                    deepp.append(Task(key, evaluate_curve, {
                        'policy': policies[n, variant, d_th], 'scenario': job.scenario,
                        'episodes': job.episodes, 'thresholds': at}))
        done.update(run_tasks(deepp, desc='reproduce: evaluate DeepP', **sweep))
    out = []
    for n, job in enumerate(jobs):
        rows = {name: done[f'{job.prefix}evaluate {name}']
                for name in ('p_controller_kmax1', 'p_controller_kmax_limit', 'velocity_oracle')}
        for variant in VARIANTS:
            name = f'deepp_{variant}'
            if job.agents == 'shared':
                rows[name] = done[f'{job.prefix}evaluate {name}']
            else:
                per = [done[f'{job.prefix}evaluate {name} d_th={t:g}'] for t in job.thresholds]
                rows[name] = {field: [p[field][0] for p in per] for field in per[0]}
        out.append((rows, train_wall[n]))
    return out


def train_agent(scenario, config, seed: int, distance_threshold_m: float,
                progress: bool = False):
    """One sweep task: train one DeepP agent (the driver saves it)."""
    return train(scenario, config, seed, distance_threshold_m=distance_threshold_m,
                 progress=progress)


def evaluate_curve(policy, scenario, episodes: int, thresholds) -> dict:
    """One sweep task: one curve (or one point of it) on ``episodes`` episodes."""
    return _curve(evaluate_policy(policy, scenario, episodes, list(thresholds)))


def write_run_log(path: Path, history: list, title: str, plot: bool = True) -> None:
    """The log a training run writes with ``log_csv`` (CSV, TensorBoard events, PNG of the
    curves unless ``plot`` is false: ``rl/run_log.py``), written by the driver from the
    run's history."""
    log = RunLog(path, LOG_FIELDS, title=title)
    try:
        for row in history:
            log.write(row)
    finally:
        log.close()
    if plot:
        log.plot()


def _best_classical_curves(scenario, thresholds, agents: str, episodes: int,
                           cache: Path | None = None) -> dict:
    """Best of P and predictive over the front's gain grid (Kp and the feed-forward gain a:
    stage 1 of ``studies/front.py``), chosen on the validation seed: per d_th for
    ``per_threshold``, at the scenario's d_th for ``shared`` (like the agents); the
    selections are cached in ``cache``."""
    from uav_goal_comm.experiments.studies.classical import make_classical
    from uav_goal_comm.experiments.studies.classical import select_best_classical
    k_limit = scenario.k_cap
    out = {}
    if agents == 'shared':
        table = select_best_classical(scenario, [1, k_limit], cache=cache)
        for name, k in (('best_classical_kmax1', 1), ('best_classical_kmax_limit', k_limit)):
            spec = table['per_k_max'][k]['spec']
            out[name] = _curve(evaluate_policy(make_classical(scenario, spec), scenario,
                                               episodes, thresholds)) | {'specs': [spec]}
        return out
    per = {t: select_best_classical(scenario, [1, k_limit], d_th=t, cache=cache)
           for t in thresholds}
    for name, k in (('best_classical_kmax1', 1), ('best_classical_kmax_limit', k_limit)):
        specs = [per[t]['per_k_max'][k]['spec'] for t in thresholds]
        results = [evaluate_policy(make_classical(scenario, sp), scenario, episodes, [t])
                   for sp, t in zip(specs, thresholds)]
        out[name] = {'success_mean': [float(r.success_mean[0]) for r in results],
                     'success_ci95': [float(r.success_ci95[0]) for r in results],
                     'transmissions_per_tti': [r.transmissions_per_tti for r in results],
                     'decode_rate': [r.decode_rate for r in results], 'specs': specs}
    return out


def _curve(result) -> dict:
    n = len(result.thresholds_m)
    return {'success_mean': result.success_mean.tolist(),
            'success_ci95': result.success_ci95.tolist(),
            'transmissions_per_tti': [result.transmissions_per_tti] * n,
            'decode_rate': [result.decode_rate] * n}


def _cached(path: Path, scenario, config, seed: int, d_th: float):
    """The checkpoint at ``path`` if it was trained exactly like this, else None."""
    if not path.is_file():
        return None
    try:
        _, payload = load_checkpoint(path, scenario=scenario, features=config.features)
    except CheckpointError as exc:
        print(f'  not reusing {path}: {exc}')
        return None
    training = payload['training']
    if (payload['dqn_config'] != config.to_dict() or payload['scenario'] != scenario.to_dict()
            or training.get('seed') != seed
            or training.get('distance_threshold_m') != d_th):
        print(f'  not reusing {path}: trained with another config, scenario, seed or d_th')
        return None
    return DQNPolicy.from_checkpoint(path, scenario=scenario)


def _table(rows, thresholds, scenario, config, args, episodes, agents, k_limit) -> dict:
    at2 = {}
    if 2.0 in thresholds:
        i = thresholds.index(2.0)
        base = rows['p_controller_kmax1']['success_mean'][i]
        at2 = {name: ratio(rows[name]['success_mean'][i], base) for name in rows}
    return {
        'figure': 'Fig. 2: probability of successful tracking vs d_th',
        'thresholds_m': list(thresholds), 'episodes': episodes,
        'evaluation_seed': scenario.seed, 'train_seed': args.train_seed,
        'profile': args.profile, 'agents': agents, 'dqn_preset': args.preset,
        'dqn_config': config.to_dict(), 'k_max_limit': k_limit,
        'curves': rows, 'ratios_at_2m_vs_p_controller_kmax1': at2,
        'paper_ratios_at_2m': PAPER_RATIOS_AT_2M,
        'scenario': scenario.to_dict(), 'command': command_line(),
    }


def _write_csv(path: Path, rows, thresholds) -> None:
    with path.open('w', newline='') as f:
        w = csv.writer(f)
        w.writerow(['curve', 'd_th_m', 'success_mean', 'success_ci95', 'transmissions_per_tti',
                    'decode_rate'])
        for name in CURVES:
            r = rows[name]
            for i, t in enumerate(thresholds):
                w.writerow([name, t, f'{r["success_mean"][i]:.5f}', f'{r["success_ci95"][i]:.5f}',
                            f'{r["transmissions_per_tti"][i]:.4f}',
                            f'{r["decode_rate"][i]:.4f}'])


def _print(rows, thresholds, table, k_limit) -> None:
    print(f'{"curve":<26}' + ''.join(f'{t:>16.1f}' for t in thresholds) + '   tx/TTI')
    for name in CURVES:
        r = rows[name]
        cells = ''.join(f'{m:>9.3f}+-{c:.3f}' for m, c in zip(r['success_mean'],
                                                              r['success_ci95']))
        label = name.replace('kmax_limit', f'kmax{k_limit}')
        print(f'{label:<26}{cells}   {np.mean(r["transmissions_per_tti"]):.3f}')
    at2 = table['ratios_at_2m_vs_p_controller_kmax1']
    if at2:
        print('ratio to the P-controller with K_max = 1 at d_th = 2 m (ours vs paper):')
        print(f'  DeepP K_max = 1:       {at2["deepp_kmax1"]:.2f}x   (paper 1.54x)')
        print(f'  DeepP learned K_max:   {at2["deepp_learned"]:.2f}x   (paper 2.06x)')
        print(f'  P-controller K_max={k_limit}: {at2["p_controller_kmax_limit"]:.2f}x')
        print(f'  best classical K_max = 1: {at2["best_classical_kmax1"]:.2f}x, K_max='
              f'{k_limit}: {at2["best_classical_kmax_limit"]:.2f}x (gains on the validation '
              'seed)')


def _plot(path: Path, rows, thresholds, k_limit, scenario, episodes) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    styles = {'p_controller_kmax1': ('tab:blue', 'o', '--'),
              'p_controller_kmax_limit': ('tab:blue', 's', '-'),
              'best_classical_kmax1': ('tab:green', 'v', '--'),
              'best_classical_kmax_limit': ('tab:green', 'P', '-'),
              'deepp_kmax1': ('tab:red', '^', '--'), 'deepp_learned': ('tab:red', 'D', '-'),
              'velocity_oracle': ('0.5', None, ':')}
    fig, ax = plt.subplots(figsize=(6, 4.2))
    for name in CURVES:
        color, marker, line = styles[name]
        r = rows[name]
        ax.errorbar(thresholds, r['success_mean'], yerr=r['success_ci95'], color=color,
                    marker=marker, linestyle=line, capsize=3,
                    label=LABELS[name].format(k=k_limit))
    ax.set_xlabel('threshold distance $d^{th}$ [m]')
    ax.set_ylabel('probability of successful tracking')
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title(f'{scenario.channel.environment}, {episodes} episodes per point, 95% CI',
                 fontsize=9)
    ax.legend(fontsize=8, loc='lower right')
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
