"""Print a metrics ``summary.json`` as a table: ``python -m uav_goal_comm.nodes.summary FILE``."""

from __future__ import annotations

import json
from pathlib import Path
import sys


def format_summary(summary: dict) -> str:
    lines = [f'ROS 2 run {summary.get("policy", "")}: {summary["episodes"]} episodes, '
             f'{summary["ttis"]} TTIs, seed {summary["seed"]}, environment '
             f'{summary["scenario"]["channel"]["environment"]}',
             f'{"d_th [m]":>9}  {"P(success)":>10}  {"95% CI":>8}']
    for t, m, ci in zip(summary['thresholds_m'], summary['success_mean'],
                        summary['success_ci95']):
        lines.append(f'{t:9.2f}  {m:10.4f}  +-{ci:6.4f}')
    lines.append(f'transmissions per TTI {summary["transmissions_per_tti"]:.3f}, decoded TTIs '
                 f'{summary["decode_rate"]:.4f}, mean reward {summary["mean_reward"]:.4f}, '
                 f'rejected messages {summary["rejected_messages"]}, lost inside the emulation '
                 f'{summary.get("messages_lost", "?")}')
    if summary.get('failed') or not summary.get('complete', True):
        lines.append('INCOMPLETE, FAILED: ' + '; '.join(summary.get('failure') or ['?']))
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print('usage: python -m uav_goal_comm.nodes.summary SUMMARY_JSON', file=sys.stderr)
        return 2
    try:
        summary = json.loads(Path(argv[0]).read_text(encoding='utf-8'))
        print(format_summary(summary))
    except (OSError, ValueError, KeyError) as exc:
        print(f'cannot read summary {argv[0]}: {exc}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
