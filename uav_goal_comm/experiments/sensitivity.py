"""``uav-goal-comm sensitivity``: how the d_th = 2 m ratios move when one assumption moves.

For each value of one scenario key (default: the environment preset), trains both DeepP
variants at d_th (shared agents, the reproduce quick-profile idea with the preset's full
budget) and evaluates them with both P-controllers on the same episodes. Prints a table and
writes ``sensitivity.json`` (git-ignored ``results/``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import time

from uav_goal_comm.cli import add_scenario_arguments
from uav_goal_comm.cli import scenario_from_args
from uav_goal_comm.core.config import parse_yaml
from uav_goal_comm.core.config import ScenarioError
from uav_goal_comm.experiments.deepp_common import add_dqn_arguments
from uav_goal_comm.experiments.deepp_common import command_line
from uav_goal_comm.experiments.deepp_common import DEFAULT_TRAIN_SEED
from uav_goal_comm.experiments.deepp_common import dqn_config_from_args
from uav_goal_comm.experiments.deepp_common import ratio
from uav_goal_comm.experiments.reproduce import compute_curves_many
from uav_goal_comm.experiments.reproduce import CurveJob
from uav_goal_comm.experiments.sweep import add_sweep_arguments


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
    parser.add_argument('--no-progress', action='store_true')
    add_dqn_arguments(parser)
    add_sweep_arguments(parser)
    add_scenario_arguments(parser)


def run(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    base = scenario_from_args(args)
    config = dqn_config_from_args(args)
    if args.train_seed == base.seed:
        raise ValueError(f'--train-seed {args.train_seed} equals the evaluation seed')
    rows = []
    print(f'sensitivity of the d_th = {args.d_th:g} m ratios to {args.key}; {args.episodes} '
          f'episodes, preset {args.preset}, features {config.features}')
    # every value is parsed and validated before any agent is trained
    scenarios = []
    for text in args.values:
        try:
            value = parse_yaml(text)
        except Exception as exc:  # noqa: BLE001 -- any parse failure is a bad --values item
            raise ScenarioError(f'--values item {text!r} is not valid YAML: {exc}') from None
        scenarios.append((text, value, base.with_overrides(
            {args.key: value, 'task.distance_threshold_m': args.d_th})))
    # every training and evaluation of every value is one task of one sweep
    jobs = [CurveJob(scenario, config, (args.d_th,), 'shared', args.train_seed, args.episodes,
                     args.out_dir / args.key / str(text).replace('/', '_'), args.retrain,
                     prefix=f'{args.key}={text}: ')
            for text, _, scenario in scenarios]
    results = compute_curves_many(jobs, not args.no_progress, workers=args.workers,
                                  ray_address=args.ray_address)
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
    args.out_dir.mkdir(parents=True, exist_ok=True)
    out = args.out_dir / 'sensitivity.json'
    out.write_text(json.dumps({'key': args.key, 'd_th_m': args.d_th, 'episodes': args.episodes,
                               'train_seed': args.train_seed, 'evaluation_seed': base.seed,
                               'dqn_preset': args.preset, 'dqn_config': config.to_dict(),
                               'rows': rows, 'command': command_line(),
                               'wall_s': round(time.perf_counter() - start, 1)}, indent=2)
                   + '\n')
    print(f'wrote {out}')
    return 0
