"""The DeepP sub-commands end to end, in-process, on tiny budgets."""

import json

import pytest

from uav_goal_comm.cli import main

pytestmark = pytest.mark.unit  # (tests marked slow too count as slow: conftest)

TINY = ['--dqn', 'total_updates=40', '--dqn', 'learning_starts=64', '--dqn', 'num_envs=16',
        '--dqn', 'hidden_sizes=[16, 16]', '--dqn', 'batch_size=16']


def test_train_then_evaluate_the_checkpoint(tmp_path, capsys):
    ckpt = tmp_path / 'agent.pt'
    assert main(['train', '--variant', 'kmax1', '--out', str(ckpt), '--eval-episodes', '10',
                 '--no-progress', '--dqn', 'eval_interval=20', '--dqn', 'eval_episodes=4']
                + TINY) == 0
    out = capsys.readouterr().out
    assert 'updates/s' in out and 'P-ctrl K=1' in out
    assert ckpt.is_file() and (tmp_path / 'agent.csv').is_file()
    assert main(['evaluate', '--policy', 'dqn', '--checkpoint', str(ckpt), '--episodes', '10',
                 '--d-th', '2']) == 0
    out = capsys.readouterr().out
    assert 'policy deepp_kmax1: 10 episodes' in out
    assert 'transmissions per TTI 1.000' in out  # a K_max = 1 agent never repeats


def test_train_refuses_training_on_the_evaluation_seed(tmp_path, capsys):
    assert main(['train', '--seed', '0', '--out', str(tmp_path / 'a.pt')] + TINY) == 2
    assert 'evaluation seed' in capsys.readouterr().err


def test_evaluate_names_a_corrupt_checkpoint(tmp_path, capsys):
    bad = tmp_path / 'bad.pt'
    bad.write_bytes(b'not a checkpoint')
    assert main(['evaluate', '--policy', 'dqn', '--checkpoint', str(bad), '--episodes',
                 '2']) == 2
    err = capsys.readouterr().err
    assert 'bad.pt' in err and 'not a readable' in err


@pytest.mark.slow  # trains every curve of Fig. 2 (quick profile)
def test_reproduce_quick_writes_table_and_figure_then_reuses_checkpoints(tmp_path, capsys):
    args = ['reproduce', '--profile', 'quick', '--episodes', '3', '--d-th', '1', '2',
            '--out-dir', str(tmp_path), '--no-progress', '--workers', '1'] + TINY
    assert main(args) == 0
    out = capsys.readouterr().out
    assert '(paper 1.54x)' in out and '(paper 2.06x)' in out
    table = json.loads((tmp_path / 'table.json').read_text())
    assert set(table['curves']) == {'p_controller_kmax1', 'p_controller_kmax_limit',
                                    'best_classical_kmax1', 'best_classical_kmax_limit',
                                    'deepp_kmax1', 'deepp_learned', 'velocity_oracle'}
    assert table['curves']['best_classical_kmax1']['specs'][0]['k_max'] == 1
    assert table['thresholds_m'] == [1.0, 2.0] and table['episodes'] == 3
    assert table['train_seed'] != table['evaluation_seed']
    assert (tmp_path / 'fig2.png').stat().st_size > 1000
    # and each trained agent's training curves beside its checkpoint and CSV log
    assert (tmp_path / 'checkpoints' / 'deepp_learned_dth2.png').stat().st_size > 1000
    rows = (tmp_path / 'table.csv').read_text().splitlines()
    assert rows[0].startswith('curve,d_th_m,success_mean,success_ci95') and len(rows) == 15
    assert main(args) == 0
    assert capsys.readouterr().out.count('reusing') == 2
    assert json.loads((tmp_path / 'table.json').read_text())['curves'] == table['curves']


def test_sensitivity_sweeps_one_key_and_writes_json(tmp_path, capsys):
    # --workers 1: in this process (the default starts a local Ray cluster; the Ray path's
    # equality with this one is test_experiments_sweep_ray.py's, in the slow tier)
    assert main(['sensitivity', '--values', 'urban', 'suburban', '--episodes', '6',
                 '--workers', '1', '--no-plot', '--out-dir', str(tmp_path)] + TINY) == 0
    out = capsys.readouterr().out
    assert 'channel.environment=urban' in out and 'channel.environment=suburban' in out
    data = json.loads((tmp_path / 'sensitivity.json').read_text())
    assert [r['value'] for r in data['rows']] == ['urban', 'suburban']
    assert all(r['ratio_deepp_learned'] > 0 for r in data['rows'])
    # each agent's checkpoint and CSV log, and with --no-plot no PNG of its curves
    agent = tmp_path / 'channel.environment' / 'urban' / 'deepp_learned_dth2.pt'
    assert agent.is_file() and agent.with_suffix('.csv').is_file()
    assert list(tmp_path.rglob('*.png')) == []


def test_bench_train_throughput_writes_json(tmp_path, capsys):
    out = tmp_path / 'bench.json'
    assert main(['bench-train', '--skip', 'convergence', 'reproduce-quick', 'reproduce-full',
                 '--throughput-updates', '30', '--out', str(out)] + TINY) == 0
    rows = json.loads(out.read_text())['throughput']
    assert [r['variant'] for r in rows] == ['learned', 'kmax1']
    assert all(r['updates'] == 30 and r['env_steps_per_s'] > 0 for r in rows)


def test_sensitivity_evaluates_a_fixed_checkpoint_under_each_bandwidth(tmp_path, capsys):
    ckpt = tmp_path / 'agent.pt'
    assert main(['train', '--out', str(ckpt), '--eval-episodes', '0', '--no-progress',
                 '--dqn', 'eval_interval=0'] + TINY) == 0
    capsys.readouterr()
    out_dir = tmp_path / 'sens'
    assert main(['sensitivity', '--key', 'channel.bandwidth_hz', '--values', '3e5', '1e6',
                 '--episodes', '40', '--checkpoint', str(ckpt), '--out-dir', str(out_dir)]) == 0
    out = capsys.readouterr().out
    assert 'channel.bandwidth_hz=3e5' in out and 'agent ' in out
    assert 'trained' not in out  # nothing is trained in this mode
    data = json.loads((out_dir / 'sensitivity.json').read_text())
    assert data['agents'] == [str(ckpt)] and [r['value'] for r in data['rows']] == [3e5, 1e6]
    slow, fast = data['rows']
    # at 0.3 MHz a repetition near the SNR threshold needs N/(B log2(1 + SNR)) = 1.2 ms > T:
    # fewer commands arrive, and the P-controllers on the very same episodes track worse
    assert slow['p_controller_kmax1_success'] < fast['p_controller_kmax1_success']
    assert 0 < slow['agent_transmissions_per_tti'] <= 10
    assert {'agent_success', 'agent_ci95', 'ratio_agent'} <= set(slow)


def test_sensitivity_names_a_value_that_makes_the_scenario_invalid(tmp_path, capsys):
    out_dir = tmp_path / 'sens'
    # 10 repetitions spaced 0.2 ms do not fit in a 1 ms TTI
    assert main(['sensitivity', '--key', 'timing.repetition_interval_s', '--values', '5e-5',
                 '2e-4', '--out-dir', str(out_dir)] + TINY) == 2
    err = capsys.readouterr().err
    assert "--values item '2e-4' of timing.repetition_interval_s" in err
    assert 'not within one TTI' in err
    assert not out_dir.exists()  # refused before anything ran
