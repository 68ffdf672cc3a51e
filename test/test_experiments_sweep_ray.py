"""The sweep engine on a real local Ray: same results as in-process, retries, named failures."""

import argparse
import json
import os
from pathlib import Path
import time

import pytest

from uav_goal_comm.experiments.sweep.engine import add_sweep_arguments
from uav_goal_comm.experiments.sweep.engine import run_tasks
from uav_goal_comm.experiments.sweep.engine import sweep_session
from uav_goal_comm.experiments.sweep.engine import Task
from uav_goal_comm.experiments.sweep.engine import TaskError

pytestmark = pytest.mark.slow

pytest.importorskip('ray')


def _slow_square(x, sleep_s):
    time.sleep(sleep_s)
    return x * x


def _torch_threads_and_pid():
    import torch
    return torch.get_num_threads(), os.getpid(), os.nice(0)


def _fails_first(marker):
    """Fails on the first attempt (of any process), succeeds on the next."""
    marker = Path(marker)
    if not marker.exists():
        marker.write_text('attempted')
        raise RuntimeError('first attempt fails')
    return 'second attempt'


def _crashes_first(marker):
    """Kills its worker process on the first attempt: Ray reports a crashed worker."""
    marker = Path(marker)
    if not marker.exists():
        marker.write_text('attempted')
        os._exit(1)
    return 'survived'


def _always_fails(x):
    raise ValueError(f'bad value {x}')


def test_workers_option_defaults_to_all_cores_and_rejects_nonsense(capsys):
    parser = argparse.ArgumentParser()
    add_sweep_arguments(parser)
    args = parser.parse_args([])
    assert args.workers is None and args.ray_address is None  # None: all cores, on Ray
    assert parser.parse_args(['--workers', '3']).workers == 3
    for bad in ('0', '-2', 'two'):
        with pytest.raises(SystemExit):
            parser.parse_args(['--workers', bad])
        assert f"must be a positive integer, got '{bad}'" in capsys.readouterr().err


# these two run before the module's shared session starts
def test_run_tasks_starts_and_stops_its_own_ray():
    import ray
    assert not ray.is_initialized()
    tasks = [Task(str(x), _slow_square, {'x': x, 'sleep_s': 0}) for x in range(3)]
    assert run_tasks(tasks, workers=2, progress=False) == {'0': 0, '1': 1, '2': 4}
    assert not ray.is_initialized()


def test_unreachable_cluster_is_a_clear_error():
    with pytest.raises(ValueError, match="cannot join the Ray cluster at --ray-address "
                       "'127.0.0.1:1'"):
        run_tasks([Task('a', _slow_square, {'x': 1, 'sleep_s': 0})],
                  ray_address='127.0.0.1:1', progress=False)


@pytest.fixture(scope='module')
def ray_session():
    with sweep_session(workers=2):
        yield


def test_results_equal_in_process_whatever_the_completion_order(ray_session, capsys):
    # the first tasks sleep longest, so they finish last
    tasks = [Task(f'x={x}', _slow_square, {'x': x, 'sleep_s': 0.4 - 0.1 * i})
             for i, x in enumerate((3, 1, 2, 5))]
    nodes = {}
    on_ray = run_tasks(tasks, workers=2, nodes=nodes, desc='probe')
    assert list(on_ray.items()) == list(run_tasks(tasks, progress=False).items())
    assert list(on_ray.items()) == [('x=3', 9), ('x=1', 1), ('x=2', 4), ('x=5', 25)]
    assert set(nodes) == set(on_ray)
    err = capsys.readouterr().err
    assert err.count('probe: ') == 4 and '4/4 done' in err and ', on ' in err


def test_one_torch_thread_per_task_in_several_workers(ray_session):
    tasks = [Task(f't{i}', _torch_threads_and_pid) for i in range(6)]
    results = run_tasks(tasks, workers=2, progress=False)
    assert {threads for threads, _, _ in results.values()} == {1}
    assert all(pid != os.getpid() for _, pid, _ in results.values())
    # the tasks run at this process's priority (Ray's default would be 15 steps lower)
    assert {nice for _, _, nice in results.values()} == {os.nice(0)}


def test_failed_task_retried_once(ray_session, tmp_path, capsys):
    tasks = [Task('flaky', _fails_first, {'marker': str(tmp_path / 'flaky')}),
             Task('crash', _crashes_first, {'marker': str(tmp_path / 'crash')})]
    assert run_tasks(tasks, workers=2) == {'flaky': 'second attempt', 'crash': 'survived'}
    err = capsys.readouterr().err
    assert "task 'flaky' failed (RuntimeError('first attempt fails')); retrying" in err
    assert "task 'crash' failed" in err


def test_failure_names_the_configuration(ray_session, tmp_path):
    with pytest.raises(TaskError, match=r"'lr=1e-3, seed=4' failed after 2 attempt\(s\): "
                       r"ValueError\('bad value 7'\)"):
        run_tasks([Task('ok', _slow_square, {'x': 2, 'sleep_s': 0}),
                   Task('lr=1e-3, seed=4', _always_fails, {'x': 7})], workers=2,
                  progress=False)
    with pytest.raises(TaskError, match="'once' failed after 1 attempt"):
        run_tasks([Task('once', _always_fails, {'x': 1})], workers=2, retries=0,
                  progress=False)


TINY = ['--dqn', 'total_updates=40', '--dqn', 'learning_starts=64', '--dqn', 'num_envs=16',
        '--dqn', 'hidden_sizes=[16, 16]', '--dqn', 'batch_size=16']


def test_reproduce_on_ray_equals_in_process(ray_session, tmp_path, capsys):
    """Per-threshold agents: 4 trainings and 7 evaluations as Ray tasks, same table."""
    from uav_goal_comm.cli import main
    common = ['reproduce', '--profile', 'quick', '--agents', 'per_threshold', '--episodes', '2',
              '--d-th', '1', '2', '--no-plot'] + TINY
    assert main(common + ['--workers', '1', '--out-dir', str(tmp_path / 'w1'),
                          '--no-progress']) == 0
    capsys.readouterr()
    assert main(common + ['--workers', '2', '--out-dir', str(tmp_path / 'w2')]) == 0
    err = capsys.readouterr().err
    assert 'train/evaluate: 7/7 done' in err and 'evaluate DeepP: 4/4 done' in err
    w1, w2 = (json.loads((tmp_path / w / 'table.json').read_text()) for w in ('w1', 'w2'))
    assert w1['curves'] == w2['curves']
    for name in ('deepp_learned_dth1.pt', 'deepp_kmax1_dth2.pt', 'deepp_kmax1_dth2.csv'):
        assert (tmp_path / 'w2' / 'checkpoints' / name).is_file()
    # --no-plot: no PNG at all, the training curves' neither
    assert list((tmp_path / 'w2').rglob('*.png')) == []
    # the cache works as before: nothing is trained again
    assert main(common + ['--workers', '2', '--out-dir', str(tmp_path / 'w2')]) == 0
    out, err = capsys.readouterr()
    assert out.count('reusing') == 4 and 'train/evaluate: 3/3 done' in err
    assert json.loads((tmp_path / 'w2' / 'table.json').read_text())['curves'] == w1['curves']
