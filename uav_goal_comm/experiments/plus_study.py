"""``uav-goal-comm deepp-plus``: DeepP+ against the best classical controller, across seeds.

For each variant (learned K_max; K_max = 1) and each training seed: train DeepP+ (or reuse
its cached checkpoint), evaluate it on the test seed (the scenario's, 0) and the best
classical comparator on the very same episodes, and report the paired difference with its
95% CI. The comparator of an agent is the validation-chosen best classical controller among
the fixed K_max whose test airtime is no more than the agent's (K_max = 1 for the K_max = 1
variant). Across seeds: the mean paired difference with a t-interval over seeds, and every
seed's value. "Beats" = that across-seed interval is above 0 and no seed spends more
transmissions per TTI than its comparator. The learned variant is also compared with the
best classical controller overall (the highest validation success at any K_max).

Tasks are plain data in, plain data out (``experiments/sweep.py``), deterministic given
their seeds: the table is the same for any number of workers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import time

import numpy as np

from uav_goal_comm.cli import add_scenario_arguments
from uav_goal_comm.cli import scenario_from_args
from uav_goal_comm.core.config import scenario_from_dict
from uav_goal_comm.core.evaluation import evaluate_policy
from uav_goal_comm.core.evaluation import paired_difference
from uav_goal_comm.experiments.classical import best_classical_table
from uav_goal_comm.experiments.classical import EVAL_BATCH
from uav_goal_comm.experiments.classical import make_classical
from uav_goal_comm.experiments.classical import VALIDATION_SEED
from uav_goal_comm.experiments.deepp_common import command_line
from uav_goal_comm.experiments.deepp_common import variant_scenario
from uav_goal_comm.experiments.sweep import add_sweep_arguments
from uav_goal_comm.experiments.sweep import run_tasks
from uav_goal_comm.experiments.sweep import sweep_session
from uav_goal_comm.experiments.sweep import Task

#: DeepP+ configuration of each variant (over ``DeepPPlusConfig`` defaults); see docs/deepp.md
VARIANT_CONFIGS = {
    # the goal-oriented repetition choice: predictive velocity, K_max learned at a price;
    # 40 snapshots (10,000 updates, one every 250) scored on the validation seed against the
    # classical front with 0.02 tx/TTI of airtime to spare (chosen on validation, 2026-12-14;
    # docs/deepp.md "Tried in the third round")
    'learned': {'residual_velocity': False, 'cost_per_transmission': 0.05,
                'total_updates': 10000, 'eval_interval': 250,
                'selection_airtime_slack': 0.02},
    # only the velocity can be learned: +-1 grid-step residual on the predictive command
    'kmax1': {'gamma': 0.5, 'epsilon_start': 0.3, 'learning_rate': 5e-4,
              'total_updates': 4000},
}
DEFAULT_SEEDS = (1, 2, 3, 4, 5)
#: two-sided 95% Student t quantiles by degrees of freedom (n - 1)
T_95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306,
        9: 2.262, 10: 2.228}


def checkpoint_path(ckpt_dir: Path, variant: str, overrides: dict, seed: int) -> Path:
    """One file per (variant, config, seed), so the study and ``pareto`` share agents."""
    tag = '_'.join(f'{k}{v}' for k, v in sorted(overrides.items())) or 'default'
    return ckpt_dir / f'{variant}_{tag}_seed{seed}.pt'


def seed_interval(values) -> dict:
    """Mean and 95% t-interval half-width over seeds, with every value."""
    v = np.asarray(values, dtype=float)
    half = (T_95.get(len(v) - 1, 1.96) * v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1
            else float('nan'))
    return {'mean': float(v.mean()), 'ci95': float(half), 'lower95': float(v.mean() - half),
            'values': v.tolist()}


def train_task(scenario: dict, variant: str, seed: int, overrides: dict, checkpoint: str,
               selection_front: list, validation_seed: int = VALIDATION_SEED) -> dict:
    """Train one DeepP+ agent (or reuse ``checkpoint`` if it was trained exactly so);
    ``selection_front`` is the classical front on the validation seed (snapshot choice)."""
    front = [[float(t), float(s)] for t, s in selection_front]
    from uav_goal_comm.rl.checkpoint import CheckpointError
    from uav_goal_comm.rl.checkpoint import load_checkpoint
    from uav_goal_comm.rl.deepp_plus import DeepPPlusConfig
    from uav_goal_comm.rl.deepp_plus import train_plus
    scn = variant_scenario(scenario_from_dict(scenario), variant)
    config = DeepPPlusConfig().with_overrides(overrides)
    path = Path(checkpoint)
    if path.is_file():
        try:
            _, payload = load_checkpoint(path, scenario=scn)
            t = payload['training']
            if (payload.get('kind') == 'deepp_plus' and payload['dqn_config'] == config.to_dict()
                    and payload['scenario'] == scn.to_dict() and t.get('seed') == seed
                    and t.get('validation_seed') == validation_seed
                    and t.get('selection_front') == front):
                return {'checkpoint': str(path), 'wall_s': t['wall_s'], 'cached': True,
                        'selected_updates': t['selected_updates']}
        except CheckpointError:
            pass
    result = train_plus(scn, config, seed, validation_seed, front)
    result.save(path, command_line())
    return {'checkpoint': str(path), 'wall_s': round(result.wall_s, 2), 'cached': False,
            'selected_updates': result.selected_updates}


def evaluate_task(scenario: dict, checkpoint: str, comparators: list, episodes: int) -> dict:
    """Agent vs each classical comparator spec on the same ``episodes`` of the test seed."""
    from uav_goal_comm.rl.policy import policy_for_scenario
    scn = scenario_from_dict(scenario)
    d_th = float(scn.task.distance_threshold_m)
    agent = evaluate_policy(policy_for_scenario(scn, checkpoint), scn, episodes, [d_th],
                            batch_size=EVAL_BATCH)
    out = {'success': float(agent.success_mean[0]), 'ci95': float(agent.success_ci95[0]),
           'transmissions_per_tti': agent.transmissions_per_tti, 'vs': []}
    for spec in comparators:
        other = evaluate_policy(make_classical(scn, spec), scn, episodes, [d_th],
                                batch_size=EVAL_BATCH)
        out['vs'].append({'spec': spec} | paired_difference(agent, other).as_dict())
    return out


def validation_front(classical: dict) -> list:
    """[(tx/TTI, success)] of the best classical per fixed K_max on the validation seed."""
    return [[row['validation']['transmissions_per_tti'], row['validation']['success']]
            for row in classical['per_k_max'].values()]


def comparator_for(classical: dict, variant: str, tx_per_tti: float) -> dict:
    """The classical point the agent must beat at no more airtime: the cheapest
    validation-chosen fixed-K_max controller whose test airtime is >= the agent's (the front
    rises with airtime, so it is the weakest one the agent could beat); the most expensive
    one if the agent spends more than all. K_max = 1 for the K_max = 1 variant."""
    per_k = classical['per_k_max']
    if variant == 'kmax1':
        return per_k[1]['spec']
    rows = sorted(per_k.values(), key=lambda r: r['test']['transmissions_per_tti'])
    above = [r for r in rows if r['test']['transmissions_per_tti'] >= tx_per_tti]
    return (above[0] if above else rows[-1])['spec']


def run_study(scenario, variants, seeds, out_dir: Path, episodes: int, workers: int = 1,
              ray_address=None, progress: bool = True, configs=None) -> dict:
    start = time.perf_counter()
    configs = configs or VARIANT_CONFIGS
    classical = best_classical_table(scenario, episodes=episodes, workers=workers,
                                     ray_address=ray_address)
    data = scenario.to_dict()
    ckpt_dir = out_dir / 'checkpoints'
    train_tasks = [Task(f'{v}_seed{s}', train_task,
                        {'scenario': data, 'variant': v, 'seed': s,
                         'overrides': dict(configs[v]),
                         'selection_front': validation_front(classical),
                         'checkpoint': str(checkpoint_path(ckpt_dir, v, configs[v], s))})
                   for v in variants for s in seeds]
    trained = run_tasks(train_tasks, workers=workers, ray_address=ray_address,
                        progress=progress, desc='deepp-plus train')
    # first pass: the agents' own airtime decides their comparator
    probe = run_tasks([Task(k, evaluate_task, {'scenario': data, 'checkpoint': r['checkpoint'],
                                               'comparators': [], 'episodes': episodes})
                       for k, r in trained.items()], workers=workers, ray_address=ray_address,
                      progress=progress, desc='deepp-plus evaluate')
    overall = classical['overall']['spec']
    eval_tasks = []
    for v in variants:
        for s in seeds:
            key = f'{v}_seed{s}'
            comp = comparator_for(classical, v, probe[key]['transmissions_per_tti'])
            specs = [comp] + ([overall] if v == 'learned' else [])
            eval_tasks.append(Task(key, evaluate_task,
                                   {'scenario': data, 'checkpoint': trained[key]['checkpoint'],
                                    'comparators': specs, 'episodes': episodes}))
    evaluated = run_tasks(eval_tasks, workers=workers, ray_address=ray_address,
                          progress=progress, desc='deepp-plus paired')
    table = {'test_seed': scenario.seed, 'episodes': episodes,
             'validation_seed': VALIDATION_SEED, 'd_th': classical['d_th'],
             'configs': {v: configs[v] for v in variants}, 'classical': classical,
             'variants': {}}
    for v in variants:
        rows = []
        for s in seeds:
            key = f'{v}_seed{s}'
            rows.append({'seed': s, **trained[key], **evaluated[key]})
        main = [r['vs'][0] for r in rows]
        diff = seed_interval([m['mean'] for m in main])
        no_more_airtime = all(m['transmissions_a'] <= m['transmissions_b'] + 1e-12
                              for m in main)
        table['variants'][v] = {
            'seeds': rows, 'success': seed_interval([r['success'] for r in rows]),
            'transmissions_per_tti': seed_interval([r['transmissions_per_tti'] for r in rows]),
            'paired_difference': diff,
            'seeds_beating': int(sum(m['lower95'] > 0 for m in main)),
            'no_more_airtime': no_more_airtime,
            'beats': bool(diff['lower95'] > 0 and no_more_airtime)}
        if v == 'learned':
            best = [r['vs'][1] for r in rows]
            d2 = seed_interval([m['mean'] for m in best])
            cheaper = all(m['transmissions_a'] <= m['transmissions_b'] + 1e-12 for m in best)
            table['variants'][v]['vs_best_overall'] = {
                'spec': overall, 'paired_difference': d2,
                'seeds_beating': int(sum(m['lower95'] > 0 for m in best)),
                'no_more_airtime': cheaper, 'beats': bool(d2['lower95'] > 0 and cheaper)}
    table['wall_s'] = round(time.perf_counter() - start, 1)
    table['train_wall_s'] = {k: r['wall_s'] for k, r in trained.items()}
    return table


DATA_DIR = Path(__file__).resolve().parents[1] / 'data'


def ship(table: dict, data_dir: Path = DATA_DIR) -> dict:
    """Copy each variant's agent with the best VALIDATION score (never the test score) to
    ``data_dir/deepp_plus_<variant>.pt`` with a JSON record beside it."""
    import shutil

    from uav_goal_comm.rl.checkpoint import load_checkpoint
    shipped = {}
    for v, row in table['variants'].items():
        scored = []
        for r in row['seeds']:
            _, payload = load_checkpoint(r['checkpoint'])
            t = payload['training']
            chosen = [h for h in t['history'] if h['updates'] == t['selected_updates']][0]
            scored.append((chosen['validation_score'], r['seed'], r, payload))
        score, seed, r, payload = max(scored, key=lambda x: (x[0], -x[1]))
        target = data_dir / f'deepp_plus_{v}.pt'
        shutil.copyfile(r['checkpoint'], target)
        record = {'checkpoint': target.name, 'kind': 'deepp_plus', 'variant': v,
                  'chosen_by': 'best validation score of the study seeds (seed '
                  f'{table["validation_seed"]}), not the test score',
                  'validation_score': score, 'study_command': table.get('command'),
                  'training': payload['training'], 'config': payload['dqn_config'],
                  'network': payload['network'], 'features': payload['features'],
                  'test': {'seed': table['test_seed'], 'episodes': table['episodes'],
                           'success': r['success'], 'ci95': r['ci95'],
                           'transmissions_per_tti': r['transmissions_per_tti'],
                           'paired_vs_classical': r['vs']}}
        target.with_suffix('.json').write_text(json.dumps(record, indent=2) + '\n')
        shipped[v] = {'seed': seed, 'path': str(target), 'validation_score': score}
        print(f'shipped {target} (seed {seed}, validation score {score:+.4f})')
    return shipped


def print_table(table: dict) -> None:
    print(f'DeepP+ vs best classical at d_th = {table["d_th"]:g} m: test seed '
          f'{table["test_seed"]}, {table["episodes"]} paired episodes; classical gains and '
          f'agent snapshots chosen on validation seed {table["validation_seed"]}')
    for v, row in table['variants'].items():
        print(f'\nvariant {v} (config {table["configs"][v]})')
        print(f'{"seed":>4}  {"DeepP+":>7}  {"tx/TTI":>6}  {"classical":>28}  {"succ":>6}  '
              f'{"tx/TTI":>6}  {"diff":>8}  {"95% CI":>19}')
        for r in row['seeds']:
            m = r['vs'][0]
            sp = m['spec']
            name = f'{sp["controller"]} Kp={sp["kp"]:g} K_max={sp["k_max"]}'
            print(f'{r["seed"]:4d}  {r["success"]:7.4f}  {r["transmissions_per_tti"]:6.3f}  '
                  f'{name:>28}  {m["success_b"]:6.4f}  {m["transmissions_b"]:6.3f}  '
                  f'{m["mean"]:+8.4f}  [{m["lower95"]:+.4f}, {m["upper95"]:+.4f}]')
        d, s, t = row['paired_difference'], row['success'], row['transmissions_per_tti']
        print(f'over {len(row["seeds"])} seeds: success {s["mean"]:.4f} +- {s["ci95"]:.4f}, '
              f'tx/TTI {t["mean"]:.3f}, paired difference {d["mean"]:+.4f} +- {d["ci95"]:.4f}'
              f' (95% t-CI over seeds); {row["seeds_beating"]}/{len(row["seeds"])} seeds '
              f'individually above 0; no more airtime: {row["no_more_airtime"]}; '
              f'BEATS: {row["beats"]}')
        if 'vs_best_overall' in row:
            b = row['vs_best_overall']
            sp = b['spec']
            per_seed = ', '.join(f'{r["vs"][1]["mean"]:+.4f}' for r in row['seeds'])
            print(f'vs the best classical overall ({sp["controller"]} Kp={sp["kp"]:g} '
                  f'K_max={sp["k_max"]}, {row["seeds"][0]["vs"][1]["success_b"]:.4f} at '
                  f'{row["seeds"][0]["vs"][1]["transmissions_b"]:.3f} tx/TTI): paired '
                  f'difference {b["paired_difference"]["mean"]:+.4f} +- '
                  f'{b["paired_difference"]["ci95"]:.4f} (seeds: {per_seed}); '
                  f'{b["seeds_beating"]} seeds individually above 0; BEATS: {b["beats"]}')


def add_plus_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--plus', dest='plus_overrides', metavar='KEY=VALUE', action='append',
                        default=[], help='override one DeepP+ hyperparameter of every agent, '
                        'e.g. --plus total_updates=300 (repeatable; see rl/deepp_plus.py)')


def plus_overrides(items: list[str]) -> dict:
    """``['total_updates=300']`` -> typed dict, checked against ``DeepPPlusConfig``."""
    from uav_goal_comm.core.config import parse_yaml
    from uav_goal_comm.rl.deepp_plus import DeepPPlusConfig
    out = {}
    for item in items:
        key, sep, text = item.partition('=')
        if not sep or not key.strip():
            raise ValueError(f'--plus {item!r} is not KEY=VALUE')
        default = getattr(DeepPPlusConfig(), key.strip(), None)
        if default is None:
            raise ValueError(f'--plus: unknown DeepP+ key {key.strip()!r}; known: '
                             f'{sorted(DeepPPlusConfig().to_dict())}')
        value = parse_yaml(text)
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(default, tuple) and isinstance(value, list):
            value = tuple(value)
        if type(value) is not type(default):
            raise ValueError(f'--plus {key}={text!r}: expected a {type(default).__name__}')
        out[key.strip()] = value
    DeepPPlusConfig().with_overrides(out)  # validates the values
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--variants', nargs='+', choices=sorted(VARIANT_CONFIGS),
                        default=['learned', 'kmax1'])
    parser.add_argument('--seeds', type=int, nargs='+', default=list(DEFAULT_SEEDS),
                        help='training seeds (>= 5 for a claim; never the test seed)')
    parser.add_argument('--episodes', type=int, default=5000,
                        help='paired test episodes per agent')
    parser.add_argument('--out-dir', type=Path, default=Path('results/deepp_plus'))
    add_plus_arguments(parser)
    parser.add_argument('--no-progress', action='store_true')
    parser.add_argument('--ship', action='store_true',
                        help='copy the best-on-validation agent of each variant to '
                        'uav_goal_comm/data/deepp_plus_<variant>.pt with its JSON record')
    add_sweep_arguments(parser)
    add_scenario_arguments(parser, seed_help="test seed (default: the scenario's, 0)")


def run(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    if scenario.seed in args.seeds or VALIDATION_SEED in args.seeds:
        raise ValueError(f'--seeds {args.seeds} must not contain the test seed '
                         f'{scenario.seed} or the validation seed {VALIDATION_SEED}')
    if args.episodes < 2:
        raise ValueError('--episodes must be >= 2')
    extra = plus_overrides(args.plus_overrides)
    configs = {v: c | extra for v, c in VARIANT_CONFIGS.items()}
    with sweep_session(args.workers, args.ray_address):  # one engine for every round
        table = run_study(scenario, args.variants, args.seeds, args.out_dir, args.episodes,
                          args.workers, args.ray_address, not args.no_progress, configs)
    print_table(table)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    path = args.out_dir / 'table.json'
    table['scenario'] = scenario.to_dict()
    table['command'] = command_line()
    if args.ship:
        table['shipped'] = ship(table)
    path.write_text(json.dumps(table, indent=2) + '\n')
    print(f'\nwrote {path} ({table["wall_s"]:.0f} s)')
    return 0
