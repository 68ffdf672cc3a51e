"""``uav-goal-comm adaptive-k``: DeepP+ against a classical state-dependent K_max rule.

The study's "best classical" uses one K_max in every TTI. This check asks whether the
learned-K_max agents' win over that front is something a hand rule also gets: the
``SpeedTieredController`` (the predictive velocity, K_max by the commanded speed level).
Every non-decreasing map from speed level to K_max in ``--k-values`` is evaluated on the
VALIDATION seed; the rules on the validation front (no cheaper rule has as much success)
are evaluated on the test seed, and each agent of a ``deepp-plus`` table is paired with the
cheapest front rule whose test airtime is at least the agent's (the study's comparator
rule). In-process, one evaluation after another: seconds.
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

from uav_goal_comm.cli import add_scenario_arguments
from uav_goal_comm.cli import scenario_from_args
from uav_goal_comm.core.evaluation import evaluate_policy
from uav_goal_comm.core.evaluation import paired_difference
from uav_goal_comm.core.policies import speed_levels_mps
from uav_goal_comm.core.policies import SpeedTieredController
from uav_goal_comm.experiments.classical import EVAL_BATCH
from uav_goal_comm.experiments.classical import VALIDATION_SEED
from uav_goal_comm.experiments.plus_study import seed_interval


def rule_grid(n_levels: int, k_values) -> list[tuple[int, ...]]:
    """Every non-decreasing K_max per speed level (a faster command never gets fewer)."""
    return list(itertools.combinations_with_replacement(sorted(set(int(k) for k in k_values)),
                                                        n_levels))


def _evaluate(scenario, ks, kp, episodes, seed=None):
    result = evaluate_policy(SpeedTieredController(scenario, ks, kp=kp), scenario, episodes,
                             [float(scenario.task.distance_threshold_m)],
                             batch_size=min(EVAL_BATCH, episodes), seed=seed)
    return result, {'k_by_speed': list(ks), 'success': float(result.success_mean[0]),
                    'transmissions_per_tti': result.transmissions_per_tti}


def validation_front(scenario, k_values, kp: float = 1.5, episodes: int = 1000,
                     validation_seed: int = VALIDATION_SEED) -> tuple[list[dict], list[dict]]:
    """(every rule's validation row, the rules on the validation front by airtime)."""
    if validation_seed == scenario.seed:
        raise ValueError(f'the validation seed must differ from the test seed {scenario.seed}')
    rows = [_evaluate(scenario, ks, kp, episodes, validation_seed)[1]
            for ks in rule_grid(len(speed_levels_mps(scenario)), k_values)]
    front = []
    for row in sorted(rows, key=lambda r: (r['transmissions_per_tti'], -r['success'])):
        if not front or row['success'] > front[-1]['success']:
            front.append(row)
    return rows, front


def compare(scenario, table: dict, k_values, kp: float = 1.5, validation_episodes: int = 1000,
            variant: str = 'learned') -> dict:
    """Pair every agent of a ``deepp-plus`` ``table`` (its ``checkpoint`` files) with its
    speed-tiered comparator on the table's test episodes."""
    from uav_goal_comm.rl.policy import policy_for_scenario
    if table['test_seed'] != scenario.seed:
        raise ValueError(f'the table was tested on seed {table["test_seed"]}, this scenario '
                         f'is seed {scenario.seed}')
    episodes = int(table['episodes'])
    d_th = [float(scenario.task.distance_threshold_m)]
    _, front = validation_front(scenario, k_values, kp, validation_episodes)
    tested = []
    for row in front:
        result, test_row = _evaluate(scenario, row['k_by_speed'], kp, episodes)
        tested.append((result, {'validation': row, 'test': test_row}))
    seeds = []
    for agent_row in table['variants'][variant]['seeds']:
        agent = evaluate_policy(policy_for_scenario(scenario, agent_row['checkpoint']),
                                scenario, episodes, d_th, batch_size=EVAL_BATCH)
        above = [t for t in tested if t[0].transmissions_per_tti >= agent.transmissions_per_tti]
        result, rule = (above[0] if above else tested[-1])
        seeds.append({'seed': agent_row['seed'], 'success': float(agent.success_mean[0]),
                      'transmissions_per_tti': agent.transmissions_per_tti,
                      'vs': {'k_by_speed': rule['test']['k_by_speed']}
                      | paired_difference(agent, result).as_dict()})
    diff = seed_interval([s['vs']['mean'] for s in seeds])
    cheaper = all(s['vs']['transmissions_a'] <= s['vs']['transmissions_b'] + 1e-12
                  for s in seeds)
    return {'test_seed': scenario.seed, 'episodes': episodes,
            'validation_seed': VALIDATION_SEED, 'kp': kp, 'k_values': sorted(k_values),
            'front': [t[1] for t in tested], 'variant': variant, 'seeds': seeds,
            'paired_difference': diff, 'no_more_airtime': cheaper,
            'beats': bool(diff['lower95'] > 0 and cheaper)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--table', type=Path, default=Path('results/deepp_plus/table.json'),
                        help='a deepp-plus table.json whose checkpoints exist')
    parser.add_argument('--variant', default='learned')
    parser.add_argument('--k-values', type=int, nargs='+', default=[1, 2, 3, 4],
                        metavar='K', help='K_max values a rule may send')
    parser.add_argument('--kp', type=float, default=1.5,
                        help='gain of the predictive velocity (the best classical one)')
    parser.add_argument('--validation-episodes', type=int, default=1000)
    parser.add_argument('--json', type=Path, default=Path('results/adaptive_k.json'))
    add_scenario_arguments(parser, seed_help="test seed (default: the scenario's, 0)")


def run(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    if not args.table.is_file():
        raise ValueError(f'--table {args.table}: no such file (run uav-goal-comm deepp-plus)')
    table = json.loads(args.table.read_text())
    if args.variant not in table.get('variants', {}):
        raise ValueError(f'--variant {args.variant!r} is not in {args.table} '
                         f'({sorted(table.get("variants", {}))})')
    out = compare(scenario, table, args.k_values, args.kp, args.validation_episodes,
                  args.variant)
    print(f'speed-tiered K_max rules (predictive Kp = {args.kp:g}, K_max per commanded speed '
          f'level {speed_levels_mps(scenario).tolist()} m/s), validation front tested on '
          f'seed {out["test_seed"]} ({out["episodes"]} episodes):')
    for r in out['front']:
        print(f'  {"-".join(map(str, r["test"]["k_by_speed"])):>10}  validation '
              f'{r["validation"]["success"]:.4f} at {r["validation"]["transmissions_per_tti"]:.3f}'
              f'  test {r["test"]["success"]:.4f} at {r["test"]["transmissions_per_tti"]:.3f}')
    print(f'DeepP+ {args.variant} against the cheapest front rule with at least its airtime:')
    for s in out['seeds']:
        v = s['vs']
        print(f'  seed {s["seed"]}: {s["success"]:.4f} at {s["transmissions_per_tti"]:.3f} vs '
              f'{"-".join(map(str, v["k_by_speed"]))} {v["success_b"]:.4f} at '
              f'{v["transmissions_b"]:.3f}: {v["mean"]:+.4f} [{v["lower95"]:+.4f}, '
              f'{v["upper95"]:+.4f}]')
    d = out['paired_difference']
    print(f'over {len(out["seeds"])} seeds: {d["mean"]:+.4f} +- {d["ci95"]:.4f} (95% t-CI); '
          f'no more airtime: {out["no_more_airtime"]}; BEATS: {out["beats"]}')
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2) + '\n')
    print(f'wrote {args.json}')
    return 0
