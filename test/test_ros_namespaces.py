"""Namespaces isolate a graph, its clock included (issue 19 item 5): two graphs started by
hand in one domain, six `ros2 run uav_goal_comm <node> --ros-args -r __ns:=/a` and six with
/b, both run to the end, each with the records of a lone run (the core env's), on their
own <ns>/clock and <ns>/tf."""

import json
import os
from pathlib import Path
import subprocess
import sys

import procs
import pytest

from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.policies import PController
from uav_goal_comm.graph.reference import first_difference
from uav_goal_comm.graph.reference import reference_records

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
ROS2 = VENV / 'bin' / 'ros2'
NODES = ('sim_clock', 'bs_agent', 'channel', 'uav', 'target', 'metrics')
EPISODES = 2
OVERRIDES = ['timing.episode_ttis=20', 'seed=8']

pytestmark = [pytest.mark.cli, pytest.mark.skipif(
    not ROS2.exists(), reason='the ROS 2 CLI is not installed in this venv: run '
    'ROS2CLI_SRC=../shared/vendor/ros2cli-jazzy-src.tar.gz launch_scripts/setup.sh '
    '--with-ros2cli (CI does)')]


def _graph(out: Path, namespace: str, env: dict) -> dict:
    """Six `ros2 run` with the shipped params, a short-run params file and -r __ns only."""
    out.mkdir()
    run_params = out / 'run_params.yaml'  # a second file: it overrides the node sections
    run_params.write_text(
        f'/**:\n  ros__parameters:\n    scenario_overrides: {json.dumps(OVERRIDES)}\n'
        f'/**/sim_clock:\n  ros__parameters:\n    episodes: {EPISODES}\n'
        f"/**/metrics:\n  ros__parameters:\n    output_dir: '{out}'\n")
    return {node: procs.start(
        [str(ROS2), 'run', 'uav_goal_comm', node, '--ros-args', '--params-file',
         str(ROOT / 'config' / 'ros_params.yaml'), '--params-file', str(run_params),
         '-r', f'__ns:={namespace}'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=out)
        for node in NODES}


def test_two_namespaced_graphs_in_one_domain_run_to_the_end(tmp_path, ros_domain_id):
    env = dict(os.environ, AMENT_PREFIX_PATH=str(VENV), ROS_DOMAIN_ID=str(ros_domain_id),
               PATH=f'{VENV / "bin"}{os.pathsep}{os.environ["PATH"]}',
               PYTHONUNBUFFERED='1')
    graphs = {}
    try:
        # started interleaved, a then b node by node: each graph's nodes see the other's
        for name in ('a', 'b'):
            graphs[name] = _graph(tmp_path / name, f'/{name}', env)
        logs = {}
        for name, nodes in graphs.items():
            for node, proc in nodes.items():
                text, _ = procs.finish(proc, 240, f'/{name}/{node}')
                logs[(name, node)] = text
                assert proc.returncode == 0, (name, node, text[-3000:])
    finally:
        procs.cleanup(*(p for nodes in graphs.values() for p in nodes.values()))
    scenario = load_scenario(None, OVERRIDES)
    reference = reference_records(scenario, PController(scenario), EPISODES)
    for name in graphs:
        out = tmp_path / name
        summary = json.loads((out / 'summary.json').read_text())
        assert summary['complete'] is True and summary['rejected_messages'] == 0, summary
        records = [json.loads(line) for line in (out / 'ttis.jsonl').read_text().splitlines()]
        assert first_difference(records, reference) is None, name
        # each clock started its own graph: its participants under its namespace
        assert f'[{name}.sim_clock]: all participants matched' in logs[(name, 'sim_clock')]
