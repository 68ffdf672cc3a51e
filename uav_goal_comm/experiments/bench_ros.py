"""Benchmark of the ROS 2 graph: simulated TTIs per second through all six nodes.

  .venv/bin/python -m uav_goal_comm.experiments.bench_ros [--episodes 10] [--repeats 3]

In-process: the six nodes in one process on one executor (each executor tried). Across
processes: launch_scripts/run_all.sh (one process per node, each on the executor tried).
The rate is TTIs / wall time between sim_clock opening TTI 0 and closing the last TTI
(start-up and discovery excluded). Medians over the repeats are printed and written to
results/bench_ros.json with the machine's load average, since other jobs on a shared
machine slow every figure down. T = 1 ms, so real time needs 1000 TTIs/s.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[2]
EXECUTORS = ('events', 'single_threaded')
FINISHED = re.compile(r'finished (\d+) TTIs in ([0-9.]+) s wall time')


def bench_in_process(executor: str, episodes: int, domain_id: int, policy: str) -> float:
    from uav_goal_comm.nodes.inprocess import run_in_process
    run = run_in_process({'executor': executor},
                         {'sim_clock': {'episodes': episodes}, 'bs_agent': {'policy': policy}},
                         domain_id=domain_id, executor=executor, timeout_s=600.0)
    if set(run.exit_codes.values()) != {0}:
        raise RuntimeError(f'in-process run failed: {run.exit_codes}')
    return len(run.records) / run.wall_s


def bench_processes(executor: str, episodes: int, domain_id: int, policy: str) -> float:
    with tempfile.TemporaryDirectory(prefix='bench_ros_') as out:
        proc = subprocess.run(['bash', str(ROOT / 'launch_scripts' / 'run_all.sh'),
                               '--executor', executor, '--episodes', str(episodes),
                               '--policy', policy, '--domain-id', str(domain_id),
                               '--output-dir', out, '--timeout', '600'],
                              capture_output=True, text=True, timeout=660, cwd=ROOT)
        if proc.returncode != 0:
            raise RuntimeError(f'run_all.sh failed ({proc.returncode}): {proc.stderr[-2000:]}')
        match = FINISHED.search(Path(out, 'sim_clock.log').read_text())
        if not match:
            raise RuntimeError('sim_clock.log has no "finished" line')
        return int(match.group(1)) / float(match.group(2))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--episodes', type=int, default=10,
                        help='episodes per run (of timing.episode_ttis TTIs each)')
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--policy', default='p_controller')
    parser.add_argument('--executors', nargs='+', default=list(EXECUTORS), choices=EXECUTORS)
    parser.add_argument('--modes', nargs='+', default=['in_process', 'multi_process'],
                        choices=['in_process', 'multi_process'])
    parser.add_argument('--domain-id', type=int, default=150 + os.getpid() % 50)
    parser.add_argument('--json', type=Path, default=ROOT / 'results' / 'bench_ros.json')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    runners = {'in_process': bench_in_process, 'multi_process': bench_processes}
    load_before = os.getloadavg()
    results = []
    for mode in args.modes:
        for executor in args.executors:
            rates = []
            for _ in range(args.repeats):
                rates.append(runners[mode](executor, args.episodes, args.domain_id,
                                           args.policy))
            median = statistics.median(rates)
            results.append({'mode': mode, 'executor': executor, 'policy': args.policy,
                            'ttis_per_run': None, 'rates_tti_per_s': rates,
                            'median_tti_per_s': median, 'real_time_factor': median / 1000.0})
            print(f'{mode:>13} {executor:>15}: median {median:7.1f} TTIs/s '
                  f'(runs: {", ".join(f"{r:.1f}" for r in rates)}); real-time factor '
                  f'{median / 1000.0:.2f}', flush=True)
    payload = {
        'benchmark': 'ros_graph_ttis_per_second', 'episodes': args.episodes,
        'repeats': args.repeats, 'results': results, 'cpu_count': os.cpu_count(),
        'load_average_before': load_before, 'load_average_after': os.getloadavg(),
        'python': platform.python_version(), 'time_utc': time.strftime(
            '%Y-%m-%dT%H:%M:%SZ', time.gmtime()),
        'note': 'T = 1 ms: real time is 1000 TTIs/s. The machine is shared; see load average.',
    }
    from uav_goal_comm.core.config import load_scenario
    ttis = args.episodes * load_scenario().timing.episode_ttis
    for r in results:
        r['ttis_per_run'] = ttis
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(payload, indent=2) + '\n')
    print(f'load average before {load_before[0]:.2f}, after {os.getloadavg()[0]:.2f} '
          f'({os.cpu_count()} CPUs); wrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
