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
    'scenario': ('uav_goal_comm.experiments.commands.scenario',
                 'print the resolved scenario YAML (default + --scenario + --set)'),
    'evaluate': ('uav_goal_comm.experiments.commands.evaluate',
                 'evaluate a policy: tracking success per d_th with 95% CIs'),
    'bench-env': ('uav_goal_comm.experiments.benchmarks.bench_env',
                  'benchmark the batch env (env-TTIs/s), print and write JSON'),
    'classical': ('uav_goal_comm.experiments.studies.classical',
                  'best classical controller (P or predictive) per fixed K_max, gains chosen '
                  'on a validation seed'),
    'deepp-plus': ('uav_goal_comm.experiments.studies.deepp_plus',
                   'DeepP+ vs the best classical controller: paired differences across seeds'),
    'pareto': ('uav_goal_comm.experiments.studies.pareto',
               'success at d_th against transmissions per TTI: classical vs learned fronts'),
    'adaptive-k': ('uav_goal_comm.experiments.studies.adaptive_k',
                   'DeepP+ vs a classical rule that picks K_max by the commanded speed'),
    'bench-fleet': ('uav_goal_comm.experiments.benchmarks.bench_fleet',
                    'benchmark the fleet env (UAV-TTIs/s at B x M = 4096 x 8), print and '
                    'write JSON'),
    'bench-ros-fleet': ('uav_goal_comm.experiments.benchmarks.bench_ros_fleet',
                        'benchmark the fleet ROS graph (TTIs/s for M = 1, 4, 8 against the '
                        'single graph), print and write JSON'),
    'bench-study': ('uav_goal_comm.experiments.benchmarks.bench_study',
                    'wall times of the DeepP+ study and pareto (per agent, whole runs)'),
    'train': ('uav_goal_comm.experiments.commands.train',
              'train a DeepP (DQN) agent on the batch env; save checkpoint + CSV log'),
    'reproduce': ('uav_goal_comm.experiments.studies.reproduce',
                  "reproduce the paper's Fig. 2: train/evaluate DeepP vs the P-controller"),
    'sensitivity': ('uav_goal_comm.experiments.studies.sensitivity',
                    'how the d_th = 2 m ratios move when one scenario assumption moves'),
    'plot': ('uav_goal_comm.experiments.commands.plot',
             'PNGs of a run (ttis.jsonl): XY paths, distance vs time with d_th, per-TTI link'),
    'fleet': ('uav_goal_comm.experiments.studies.fleet',
              'UAVs one BS serves at success >= 0.9 per slot scheduler (fleet of M UAVs, '
              '1-4 BSs), gains chosen on a validation seed'),
    'train-scheduler': ('uav_goal_comm.experiments.commands.train_scheduler',
                        'train the learned fleet slot scheduler (ES on fleet-mean success); '
                        'write weights, sidecar and curve'),
    'learned-scheduler': ('uav_goal_comm.experiments.studies.learned_scheduler',
                          'learned slot scheduler vs goal-aware and round robin over training '
                          'seeds, paired on the test episodes'),
    'reference': ('uav_goal_comm.experiments.commands.reference',
                  'the reference pages of docs/reference (config keys, CLI, topics, node '
                  'parameters), generated from the code'),
    'bench-train': ('uav_goal_comm.experiments.benchmarks.bench_train',
                    'benchmark DQN training (env steps/s, updates/s) and reproduce wall time'),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole command line; with ``only`` (a sub-command's name), every sub-command is
    listed with its help line but only that one's module is imported and given its
    arguments: a run of one sub-command does not import the others (torch, matplotlib,
    Ray: ~3 CPU s that `uav-goal-comm plot`, run after every run_all.sh, used to pay)."""
    parser = argparse.ArgumentParser(prog='uav-goal-comm',
                                     description=__doc__.splitlines()[0].replace('``', ''))
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        # argparse %-formats help strings (not descriptions): a literal '%' must be doubled
        p = sub.add_parser(name, help=help_text.replace('%', '%%'), description=help_text)
        if only is not None and name != only:
            continue
        module = importlib.import_module(module_name)
        module.add_arguments(p)
        # cli_parser: for a sub-command that documents the others (reference)
        p.set_defaults(_run=module.run, cli_parser=parser)
    return parser


#: sub-commands that read the whole command line (the others' options), not only their own
NEEDS_EVERY_SUBCOMMAND = ('reference',)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # the sub-command is the first argument (the top level has no options but -h): build
    # only its parser; anything else (no command, -h, a typo) gets the whole one, whose
    # usage, listing and error messages are the same
    only = argv[0] if argv and argv[0] in SUBCOMMANDS else None
    if only in NEEDS_EVERY_SUBCOMMAND:
        only = None
    args = build_parser(only).parse_args(argv)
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
