"""``uav-goal-comm sensitivity``: how the d_th = 2 m ratios move when one assumption moves.

For each value of one scenario key (default: the environment preset; e.g. also
``channel.bandwidth_hz`` = B^CC, ``timing.repetition_interval_s`` = T_rep), trains both DeepP
variants at d_th (shared agents, the reproduce quick-profile idea with the preset's full
budget) and evaluates them with both P-controllers on the same episodes. With
``--checkpoint FILE`` (repeatable) it trains nothing: it evaluates those agents, as trained,
under every value (how a deployed policy copes when the assumption moves). Every value is
validated before anything runs; a value that makes the scenario invalid is an error naming
it. Prints a table and writes ``sensitivity.json`` (git-ignored ``results/``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import time

from uav_goal_comm.core.config import parse_yaml
from uav_goal_comm.core.config import ScenarioError
from uav_goal_comm.core.evaluation import evaluate_policy
from uav_goal_comm.core.policies import PController
from uav_goal_comm.core.policies import VelocityOracle
from uav_goal_comm.experiments.args import add_scenario_arguments
from uav_goal_comm.experiments.args import scenario_from_args
from uav_goal_comm.experiments.dqn_args import add_dqn_arguments
from uav_goal_comm.experiments.dqn_args import command_line
from uav_goal_comm.experiments.dqn_args import DEFAULT_TRAIN_SEED
from uav_goal_comm.experiments.dqn_args import dqn_config_from_args
from uav_goal_comm.experiments.dqn_args import ratio
from uav_goal_comm.experiments.studies.reproduce import compute_curves_many
from uav_goal_comm.experiments.studies.reproduce import CurveJob
from uav_goal_comm.experiments.sweep.engine import add_sweep_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--key', default='channel.environment',
                        help='dotted scenario key to sweep (default channel.environment)')
    parser.add_argument('--values', nargs='+',
                        default=['suburban', 'urban', 'dense_urban', 'highrise_urban'],
                        help='values of --key (YAML scalars)')
    parser.add_argument('--d-th', type=float, default=2.0, metavar='M')
    parser.add_argument('--episodes', type=int, default=1000)
    parser.add_argument('--train-seed', type=int, default=DEFAULT_TRAIN_SEED)
    parser.add_argument('--out-dir', type=Path, default=Path('results/sensitivity'))
    parser.add_argument('--retrain', action='store_true')
    parser.add_argument('--checkpoint', type=Path, action='append', default=[],
                        metavar='FILE', help='evaluate this trained DeepP agent under every '
                        'value instead of training new agents (repeatable), e.g. the shipped '
                        'uav_goal_comm/data/deepp_default.pt')
    parser.add_argument('--no-progress', action='store_true')
    parser.add_argument('--no-plot', action='store_true',
                        help='write no PNG of the training curves of each agent trained (its '
                        'CSV and TensorBoard logs are written)')
    add_dqn_arguments(parser)
    add_sweep_arguments(parser)
    add_scenario_arguments(parser)


def run(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    base = scenario_from_args(args)
    config = dqn_config_from_args(args)
    if args.train_seed == base.seed:
        raise ValueError(f'--train-seed {args.train_seed} equals the evaluation seed')
    print(f'sensitivity of the d_th = {args.d_th:g} m ratios to {args.key}; {args.episodes} '
          f'episodes, preset {args.preset}, features {config.features}')
    # every value is parsed and validated before any agent is trained
    scenarios = []
    for text in args.values:
        try:
            value = parse_yaml(text)
        except Exception as exc:  # noqa: BLE001 -- any parse failure is a bad --values item
            raise ScenarioError(f'--values item {text!r} is not valid YAML: {exc}') from None
        try:
            scenarios.append((text, value, base.with_overrides(
                {args.key: value, 'task.distance_threshold_m': args.d_th})))
        except ScenarioError as exc:
            raise ScenarioError(f'--values item {text!r} of {args.key}: {exc}') from None
    if args.checkpoint:
        rows = _fixed_agents(args, base, scenarios)
    else:
        rows = _trained_agents(args, base, config, scenarios)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    out = args.out_dir / 'sensitivity.json'
    out.write_text(json.dumps({'key': args.key, 'd_th_m': args.d_th, 'episodes': args.episodes,
                               'agents': ([str(c) for c in args.checkpoint] if args.checkpoint
                                          else 'trained per value'),
                               'train_seed': args.train_seed, 'evaluation_seed': base.seed,
                               'dqn_preset': args.preset, 'dqn_config': config.to_dict(),
                               'rows': rows, 'command': command_line(),
                               'wall_s': round(time.perf_counter() - start, 1)}, indent=2)
                   + '\n')
    print(f'wrote {out}')
    return 0


def _fixed_agents(args, base, scenarios) -> list[dict]:
    """Rows of a ``--checkpoint`` sweep: the given agents and the baselines, no training."""
    from uav_goal_comm.rl.loading import policy_for_scenario
    names = []
    for path in args.checkpoint:  # every checkpoint must load before anything is evaluated
        policy_for_scenario(base, path)
        names.append(path.stem if path.stem not in names else str(path))
    rows = []
    for text, value, scenario in scenarios:
        policies = {'p_controller_kmax1': PController(scenario, k_max=1),
                    'p_controller_kmax_limit': PController(scenario, k_max=scenario.k_cap),
                    'velocity_oracle': VelocityOracle(scenario)}
        policies |= {name: policy_for_scenario(scenario, path)
                     for name, path in zip(names, args.checkpoint)}
        results = {name: evaluate_policy(policy, scenario, args.episodes, [args.d_th])
                   for name, policy in policies.items()}
        p1 = float(results['p_controller_kmax1'].success_mean[0])
        row = {'value': value}
        for name, r in results.items():
            row[f'{name}_success'] = float(r.success_mean[0])
            row[f'{name}_ci95'] = float(r.success_ci95[0])
            row[f'{name}_transmissions_per_tti'] = r.transmissions_per_tti
        row |= {f'ratio_{name}': ratio(row[f'{name}_success'], p1) for name in names}
        rows.append(row)
        agents = '  '.join(f'{n} {row[f"{n}_success"]:.3f} ({row[f"ratio_{n}"]:.2f}x, '
                           f'{row[f"{n}_transmissions_per_tti"]:.2f} tx/TTI)' for n in names)
        print(f'{args.key}={text}: P1 {p1:.3f}  P{scenario.k_cap} '
              f'{row["p_controller_kmax_limit_success"]:.3f}  oracle '
              f'{row["velocity_oracle_success"]:.3f}  {agents}', flush=True)
    return rows


def _trained_agents(args, base, config, scenarios) -> list[dict]:
    """Rows of the default sweep: both DeepP variants trained per value (cached)."""
    rows = []
    # every training and evaluation of every value is one task of one sweep
    jobs = [CurveJob(scenario, config, (args.d_th,), 'shared', args.train_seed, args.episodes,
                     args.out_dir / args.key / str(text).replace('/', '_'), args.retrain,
                     prefix=f'{args.key}={text}: ')
            for text, _, scenario in scenarios]
    results = compute_curves_many(jobs, not args.no_progress, workers=args.workers,
                                  ray_address=args.ray_address, plot_logs=not args.no_plot)
    for (text, value, _), (curves, _) in zip(scenarios, results):
        p1 = curves['p_controller_kmax1']['success_mean'][0]
        row = {'value': value, **{f'{n}_success': c['success_mean'][0]
                                  for n, c in curves.items()},
               **{f'{n}_ci95': c['success_ci95'][0] for n, c in curves.items()},
               'ratio_deepp_kmax1': ratio(curves['deepp_kmax1']['success_mean'][0], p1),
               'ratio_deepp_learned': ratio(curves['deepp_learned']['success_mean'][0], p1),
               'ratio_p_controller_kmax_limit': ratio(
                   curves['p_controller_kmax_limit']['success_mean'][0], p1),
               'deepp_learned_transmissions_per_tti':
                   curves['deepp_learned']['transmissions_per_tti'][0]}
        rows.append(row)
        print(f'{args.key}={text}: P1 {p1:.3f}  P{base.k_cap} '
              f'{row["p_controller_kmax_limit_success"]:.3f}  DeepP1 '
              f'{row["deepp_kmax1_success"]:.3f}  DeepP {row["deepp_learned_success"]:.3f}  '
              f'ratios {row["ratio_deepp_kmax1"]:.2f}x / {row["ratio_deepp_learned"]:.2f}x '
              f'(paper 1.54x / 2.06x), DeepP tx/TTI '
              f'{row["deepp_learned_transmissions_per_tti"]:.3f}', flush=True)
    return rows
