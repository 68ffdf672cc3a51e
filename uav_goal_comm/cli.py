"""``uav-goal-comm``: the command line of the ROS-free side (evaluation, benchmarks, ...).

Each sub-command lives in its own module and registers itself in ``SUBCOMMANDS``:
a module with ``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from uav_goal_comm.core.config import ScenarioError

#: name -> (module, one-line help)
SUBCOMMANDS = {
    'scenario': ('uav_goal_comm.experiments.scenario_cli',
                 'print the resolved scenario YAML (default + --scenario + --set)'),
    'evaluate': ('uav_goal_comm.experiments.evaluate_cli',
                 'evaluate a policy: tracking success per d_th with 95% CIs'),
    'bench-env': ('uav_goal_comm.experiments.bench_env',
                  'benchmark the batch env (env-TTIs/s), print and write JSON'),
    'classical': ('uav_goal_comm.experiments.classical',
                  'best classical controller (P or predictive) per fixed K_max, gains chosen '
                  'on a validation seed'),
    'deepp-plus': ('uav_goal_comm.experiments.plus_study',
                   'DeepP+ vs the best classical controller: paired differences across seeds'),
    'pareto': ('uav_goal_comm.experiments.pareto',
               'success at d_th against transmissions per TTI: classical vs learned fronts'),
    'adaptive-k': ('uav_goal_comm.experiments.adaptive_k',
                   'DeepP+ vs a classical rule that picks K_max by the commanded speed'),
    'bench-study': ('uav_goal_comm.experiments.bench_study',
                    'wall times of the DeepP+ study and pareto (per agent, whole runs)'),
    'train': ('uav_goal_comm.experiments.train_cli',
              'train a DeepP (DQN) agent on the batch env; save checkpoint + CSV log'),
    'reproduce': ('uav_goal_comm.experiments.reproduce',
                  "reproduce the paper's Fig. 2: train/evaluate DeepP vs the P-controller"),
    'sensitivity': ('uav_goal_comm.experiments.sensitivity',
                    'how the d_th = 2 m ratios move when one scenario assumption moves'),
    'plot': ('uav_goal_comm.experiments.plot_cli',
             'PNGs of a run (ttis.jsonl): XY paths, distance vs time with d_th, per-TTI link'),
    'bench-train': ('uav_goal_comm.experiments.bench_train',
                    'benchmark DQN training (env steps/s, updates/s) and reproduce wall time'),
}


def add_scenario_arguments(parser: argparse.ArgumentParser,
                           seed_help: str = "master seed (default: the scenario's)") -> None:
    """The options every sub-command that builds a scenario shares."""
    parser.add_argument('--scenario', metavar='YAML',
                        help='scenario file merged over the default config/scenario.yaml')
    parser.add_argument('--set', dest='overrides', metavar='KEY=VALUE', action='append',
                        default=[], help='override one scenario value, e.g. '
                        '--set channel.environment=urban (repeatable)')
    parser.add_argument('--seed', type=int, help=seed_help)


def scenario_from_args(args: argparse.Namespace):
    from uav_goal_comm.core.config import load_scenario
    overrides = list(args.overrides)
    if args.seed is not None:
        overrides.append(f'seed={args.seed}')
    return load_scenario(args.scenario, overrides)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='uav-goal-comm',
                                     description=__doc__.splitlines()[0].replace('``', ''))
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        module = importlib.import_module(module_name)
        # argparse %-formats help strings (not descriptions): a literal '%' must be doubled
        p = sub.add_parser(name, help=help_text.replace('%', '%%'), description=help_text)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except ScenarioError as exc:
        print(f'uav-goal-comm: scenario error: {exc}', file=sys.stderr)
        return 2
    except (ValueError, OSError) as exc:  # bad values, unreadable inputs, unwritable outputs
        print(f'uav-goal-comm {args.command}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
