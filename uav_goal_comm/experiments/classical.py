"""``uav-goal-comm classical``: the best classical controller per fixed K_max.

For every fixed K_max, the P-controller and the predictive controller are evaluated over a
gain grid on the VALIDATION seed (never the test seed, the scenario's seed 0); the candidate
with the highest validation success at d_th is "best classical" for that K_max and is then
evaluated on the test seed. "Best classical overall" is the best validation success over all
K_max. Every candidate is a sweep task (plain data in, plain data out), so the table is the
same for any number of workers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from uav_goal_comm.cli import add_scenario_arguments
from uav_goal_comm.cli import scenario_from_args
from uav_goal_comm.core.config import scenario_from_dict
from uav_goal_comm.core.evaluation import evaluate_policy
from uav_goal_comm.core.policies import PController
from uav_goal_comm.core.policies import PredictiveController
from uav_goal_comm.experiments.sweep import add_sweep_arguments
from uav_goal_comm.experiments.sweep import run_tasks
from uav_goal_comm.experiments.sweep import sweep_session
from uav_goal_comm.experiments.sweep import Task

#: Seed of every selection (classical gains, DeepP+ snapshots); the test seed is the
#: scenario's (0). Training seeds of the studies are 1..20, so this one is never trained on.
VALIDATION_SEED = 1000
#: Episodes simulated at once in every evaluation of the studies: the draws depend on the
#: batch size, so paired comparisons need the same one.
EVAL_BATCH = 1000
#: Gain grids (Kp closes Kp of the measured gap per TTI).
P_GAINS = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0)
PREDICTIVE_GAINS = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0)


def make_classical(scenario, spec: dict):
    """A classical policy from its spec ``{'controller': 'p' | 'predictive', 'kp', 'k_max'}``."""
    if spec['controller'] == 'p':
        return PController(scenario, kp=spec['kp'], k_max=spec['k_max'])
    if spec['controller'] == 'predictive':
        return PredictiveController(scenario, kp=spec['kp'], k_max=spec['k_max'],
                                    persistence=spec.get('persistence'))
    raise ValueError(f'unknown classical controller {spec["controller"]!r} (p, predictive)')


def candidates(k_max: int) -> list[dict]:
    return ([{'controller': 'p', 'kp': kp, 'k_max': k_max} for kp in P_GAINS]
            + [{'controller': 'predictive', 'kp': kp, 'k_max': k_max}
               for kp in PREDICTIVE_GAINS])


def spec_key(spec: dict) -> str:
    return f'{spec["controller"]}_kmax{spec["k_max"]}_kp{spec["kp"]:g}'


def evaluate_spec_task(scenario: dict, spec: dict, seed: int, episodes: int,
                       d_th: float) -> dict:
    """Sweep task: success and airtime of one classical spec on ``seed``."""
    scn = scenario_from_dict(scenario)
    result = evaluate_policy(make_classical(scn, spec), scn, episodes, [d_th],
                             batch_size=EVAL_BATCH, seed=seed)
    return {'spec': dict(spec), 'seed': seed, 'episodes': episodes, 'd_th': d_th,
            'success': float(result.success_mean[0]),
            'ci95': float(result.success_ci95[0]),
            'transmissions_per_tti': result.transmissions_per_tti}


def select_best_classical(scenario, k_max_values=None, d_th: float | None = None,
                          validation_seed: int = VALIDATION_SEED, episodes: int = 1000,
                          workers: int = 1, ray_address: str | None = None,
                          progress: bool = False) -> dict:
    """``{'per_k_max': {k: {'spec', 'validation'}}, 'overall': {...}, 'candidates': [...]}``.

    Chosen by validation success at ``d_th`` (default: the scenario's); ties go to the
    earlier candidate (P before predictive, lower gain first).
    """
    if validation_seed == scenario.seed:
        raise ValueError(f'the validation seed must differ from the test seed {scenario.seed}')
    d_th = float(scenario.task.distance_threshold_m if d_th is None else d_th)
    ks = [int(k) for k in (k_max_values if k_max_values is not None
                           else scenario.actions.k_max)]
    data = scenario.to_dict()
    tasks = [Task(spec_key(s), evaluate_spec_task,
                  {'scenario': data, 'spec': s, 'seed': validation_seed,
                   'episodes': episodes, 'd_th': d_th})
             for k in ks for s in candidates(k)]
    results = run_tasks(tasks, workers=workers, ray_address=ray_address, progress=progress,
                        desc='classical')
    per_k = {}
    for k in ks:
        rows = [results[spec_key(s)] for s in candidates(k)]
        best = max(rows, key=lambda r: r['success'])  # max keeps the first of equal values
        per_k[k] = {'spec': best['spec'], 'validation': best}
    overall = max((per_k[k] for k in ks), key=lambda r: r['validation']['success'])
    return {'validation_seed': validation_seed, 'episodes': episodes, 'd_th': d_th,
            'per_k_max': per_k, 'overall': overall, 'candidates': list(results.values())}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--k-max', type=int, nargs='+', default=None, metavar='K',
                        help='fixed K_max values (default: every K_max of the action set)')
    parser.add_argument('--d-th', type=float, default=None, help="d_th in m (default the "
                        "scenario's)")
    parser.add_argument('--validation-seed', type=int, default=VALIDATION_SEED)
    parser.add_argument('--validation-episodes', type=int, default=1000)
    parser.add_argument('--episodes', type=int, default=5000,
                        help='test episodes (the scenario seed) of each chosen controller')
    parser.add_argument('--json', type=Path, default=Path('results/classical/best.json'))
    parser.add_argument('--no-progress', action='store_true')
    add_sweep_arguments(parser)
    add_scenario_arguments(parser, seed_help="test seed (default: the scenario's, 0)")


def best_classical_table(scenario, k_max_values=None, d_th=None,
                         validation_seed: int = VALIDATION_SEED, validation_episodes: int = 1000,
                         episodes: int = 5000, workers: int = 1, ray_address=None,
                         progress: bool = False) -> dict:
    """Select on the validation seed, then evaluate each chosen controller on the test seed."""
    selection = select_best_classical(scenario, k_max_values, d_th, validation_seed,
                                      validation_episodes, workers, ray_address, progress)
    data = scenario.to_dict()
    tasks = [Task(f'test_kmax{k}', evaluate_spec_task,
                  {'scenario': data, 'spec': row['spec'], 'seed': scenario.seed,
                   'episodes': episodes, 'd_th': selection['d_th']})
             for k, row in selection['per_k_max'].items()]
    tests = run_tasks(tasks, workers=workers, ray_address=ray_address, progress=progress,
                      desc='classical test')
    for k, row in selection['per_k_max'].items():
        row['test'] = tests[f'test_kmax{k}']
    selection['test_seed'] = scenario.seed
    selection['test_episodes'] = episodes
    return selection


def run(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    for name in ('validation_episodes', 'episodes'):
        if getattr(args, name) < 1:
            raise ValueError(f'--{name.replace("_", "-")} must be >= 1')
    with sweep_session(args.workers, args.ray_address):  # one engine for both rounds
        table = best_classical_table(scenario, args.k_max, args.d_th, args.validation_seed,
                                     args.validation_episodes, args.episodes, args.workers,
                                     args.ray_address, not args.no_progress)
    print(f'best classical per fixed K_max at d_th = {table["d_th"]:g} m: gains chosen on '
          f'validation seed {table["validation_seed"]} ({table["episodes"]} episodes), tested '
          f'on seed {table["test_seed"]} ({table["test_episodes"]} episodes)')
    print(f'{"K_max":>5}  {"controller":>10}  {"Kp":>5}  {"val":>6}  {"test":>6}  '
          f'{"95% CI":>8}  {"tx/TTI":>6}')
    for k, row in table['per_k_max'].items():
        t = row['test']
        print(f'{k:5d}  {row["spec"]["controller"]:>10}  {row["spec"]["kp"]:5.2f}  '
              f'{row["validation"]["success"]:6.4f}  {t["success"]:6.4f}  +-{t["ci95"]:6.4f}  '
              f'{t["transmissions_per_tti"]:6.3f}')
    o = table['overall']['spec']
    print(f'best overall (validation): {o["controller"]} Kp = {o["kp"]:g}, K_max = {o["k_max"]}')
    args.json.parent.mkdir(parents=True, exist_ok=True)
    table['scenario'] = scenario.to_dict()
    args.json.write_text(json.dumps(table, indent=2) + '\n')
    print(f'wrote {args.json}')
    return 0
