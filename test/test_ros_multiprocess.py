"""The nodes as separate processes through launch_scripts/run_all.sh (the README's main job)."""

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from held_runs import HELD_LINE
from held_runs import held_params
import procs
import pytest
from run_files import alive

from uav_goal_comm.core.actions import ActionSpace
from uav_goal_comm.core.config import load_scenario
from uav_goal_comm.core.policies import PController
from uav_goal_comm.graph.reference import first_difference
from uav_goal_comm.graph.reference import reference_records

pytestmark = pytest.mark.graph

ROOT = Path(__file__).resolve().parents[1]
RUN_ALL = ROOT / 'launch_scripts' / 'run_all.sh'
BIN = Path(sys.executable).parent
OVERRIDES = ['timing.episode_ttis=20']


def run_all(out, domain_id, *args, timeout=240, plot=False):
    cmd = ['bash', str(RUN_ALL), '--domain-id', str(domain_id), '--output-dir', str(out),
           '--timeout', str(timeout - 30)] + ([] if plot else ['--no-plot'])
    for o in OVERRIDES:
        cmd += ['--set', o]
    return subprocess.run(cmd + list(args), capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT)


def read_records(out):
    return [json.loads(line) for line in (out / 'ttis.jsonl').read_text().splitlines()]


def test_run_all_p_controller_equals_core_env(tmp_path, ros_domain_id):
    proc = run_all(tmp_path, ros_domain_id, '--episodes', '3', '--seed', '5')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'P(success)' in proc.stdout and '2.00' in proc.stdout
    scenario = load_scenario(None, OVERRIDES + ['seed=5'])
    reference = reference_records(scenario, PController(scenario), 3)
    assert first_difference(read_records(tmp_path), reference) is None
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['episodes'] == 3 and summary['rejected_messages'] == 0


def _random_checkpoint(path, scenario):
    """A seeded, untrained Q-network with the history features (which read every
    previous_* field of the observation) in the checkpoint format of uav_goal_comm.rl."""
    torch = pytest.importorskip('torch')
    from uav_goal_comm.rl.checkpoint import save_checkpoint
    from uav_goal_comm.rl.features import feature_spec
    from uav_goal_comm.rl.network import QNetwork
    torch.manual_seed(0)
    spec = feature_spec('history', scenario)
    network = QNetwork(spec['dim'], ActionSpace(scenario.actions).n, (32,))
    save_checkpoint(path, network, spec, scenario, {}, {})
    return path


def test_run_all_dqn_under_a_namespace_equals_core_env(tmp_path, ros_domain_id):
    from uav_goal_comm.rl.policy import DQNPolicy
    scenario = load_scenario(None, OVERRIDES)
    checkpoint = _random_checkpoint(tmp_path / 'random.pt', scenario)
    out = tmp_path / 'run'
    proc = run_all(out, ros_domain_id, 'policy:=dqn', f'checkpoint:={checkpoint}',
                   '--episodes', '2', '--namespace', 'sim_a')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    reference = reference_records(scenario, DQNPolicy.from_checkpoint(checkpoint, scenario), 2)
    records = read_records(out)
    assert first_difference(records, reference) is None
    assert len({r['k_max'] for r in records}) > 1  # the network varies K_max


def test_ctrl_c_stops_every_node(tmp_path, ros_domain_id):
    """Ctrl-C while the run is held before TTI 20 (held_runs.py): still going, not long."""
    cmd = ['bash', str(RUN_ALL), '--domain-id', str(ros_domain_id), '--output-dir',
           str(tmp_path), '--episodes', '1', '--params', str(held_params(tmp_path / 'run', 20))]
    proc = procs.start(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       text=True)
    try:
        deadline = time.monotonic() + 60
        log = tmp_path / 'sim_clock.log'
        while not (log.exists() and f'{HELD_LINE} 20 ' in log.read_text()):
            assert proc.poll() is None, procs.finish(proc, 60)
            assert time.monotonic() < deadline, 'the run was not held'
            time.sleep(0.2)
        pids = {line.split()[0]: int(line.split()[1])
                for line in (tmp_path / 'pids').read_text().splitlines()}
        assert set(pids) == {'sim_clock', 'channel', 'uav', 'target', 'metrics', 'bs_agent',
                             'recorder'} and all(alive(p) for p in pids.values())
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        procs.cleanup(proc)
    assert proc.returncode != 0
    assert 'interrupted' in err
    assert [name for name, pid in pids.items() if alive(pid)] == []
    assert (tmp_path / 'bag' / 'metadata.yaml').is_file()  # the interrupted run's bag is closed


def test_bad_checkpoint_stops_the_run_with_a_clear_message(tmp_path, ros_domain_id):
    bad = tmp_path / 'bad.pt'
    bad.write_bytes(b'not a checkpoint')
    proc = run_all(tmp_path / 'run', ros_domain_id, '--policy', 'dqn', '--checkpoint', str(bad),
                   timeout=120)
    assert proc.returncode != 0
    assert 'bs_agent exited with code 2' in proc.stderr
    assert 'cannot start' in proc.stderr and 'bad.pt' in proc.stderr


@pytest.mark.parametrize('args, message', [
    (['--params-file', '/nonexistent/params.yaml'], "Couldn't parse params file"),
    (['-p', 'episodes:=0'], 'episodes'),
    (['-p', "scenario_overrides:=['channel.carrier_hz=-1']"], 'channel.carrier_hz'),
    (['-p', 'executor:=fast'], 'executor'),
])
def test_bad_parameters_stop_a_node_at_start_up(args, message, ros_domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    proc = subprocess.run([str(BIN / 'sim_clock'), '--ros-args'] + args, capture_output=True,
                          text=True, timeout=60, env=env)
    assert proc.returncode == 2
    # through the node's logger (also to /rosout): [ERROR] [<time>] [sim_clock]: cannot start
    assert '[sim_clock]: cannot start' in proc.stderr and message in proc.stderr


def test_missing_node_is_reported_by_name(tmp_path, ros_domain_id):
    """Without a uav the clock never starts and says who is missing."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    # generous: five Python processes may take seconds to start on a loaded machine; the
    # participants give up on their own later or on the clock's 'aborted' status
    timeouts = {'sim_clock': 12.0, 'channel': 25.0, 'target': 25.0, 'metrics': 25.0,
                'bs_agent': 25.0}
    nodes = [procs.start([str(BIN / name), '--ros-args', '-p', f'start_timeout_s:={t}'],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
             for name, t in timeouts.items()]
    try:
        results = [procs.finish(p, 60) for p in nodes]
    finally:
        procs.cleanup(*nodes)
    assert [p.returncode for p in nodes] == [1] * 5
    assert "never heard from ['uav']" in results[0][1]
    assert 'uav/pose: 0/1 publishers' in results[0][1]


def test_run_all_with_the_shipped_dqn_equals_core_env(tmp_path, ros_domain_id):
    """The README's main job (the best shipped agent, default path), one short episode."""
    from uav_goal_comm.rl.loading import policy_for_scenario
    from uav_goal_comm.rl.policy import MAIN_CHECKPOINT
    assert MAIN_CHECKPOINT.is_file()
    proc = run_all(tmp_path, ros_domain_id, '--policy', 'dqn', '--episodes', '1')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    scenario = load_scenario(None, OVERRIDES)
    reference = reference_records(scenario, policy_for_scenario(scenario, None), 1)
    assert reference[0]['k_max'] >= 1 and policy_for_scenario(scenario).name == 'deepp_plus'
    assert first_difference(read_records(tmp_path), reference) is None


@pytest.mark.parametrize('variant', ['learned', 'kmax1'])
def test_run_all_with_a_shipped_deepp_plus_equals_core_env(tmp_path, ros_domain_id, variant):
    """DeepP+ (residual checkpoint kind) through run_all.sh --checkpoint, one short episode."""
    from uav_goal_comm.rl.loading import policy_for_scenario
    checkpoint = ROOT / 'uav_goal_comm' / 'data' / f'deepp_plus_{variant}.pt'
    proc = run_all(tmp_path, ros_domain_id, '--policy', 'dqn', '--checkpoint',
                   str(checkpoint), '--episodes', '1')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    scenario = load_scenario(None, OVERRIDES)
    reference = reference_records(scenario, policy_for_scenario(scenario, checkpoint), 1)
    records = read_records(tmp_path)
    assert first_difference(records, reference) is None
    if variant == 'kmax1':
        assert {r['k_max'] for r in records} == {1}


def test_a_users_use_sim_time_is_not_overridden(ros_domain_id):
    """Participants default to use_sim_time = true, but a -p from the user stands."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    proc = subprocess.run([str(BIN / 'uav'), '--ros-args', '-p', 'use_sim_time:=false',
                           '-p', 'start_timeout_s:=0.5'], capture_output=True, text=True,
                          timeout=60, env=env)
    assert 'use_sim_time is false as set' in proc.stderr, proc.stderr
    assert proc.returncode == 1 and 'gave up after start_timeout_s' in proc.stderr
