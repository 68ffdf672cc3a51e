"""A node process loads numpy with one OpenBLAS thread (uav_goal_comm/nodes/__init__.py):
the pool of one thread per core that OpenBLAS starts as it loads cost every node process
CPU at start-up for nothing. The environment is restored (a node's children do not inherit
the setting) and a user's own OPENBLAS_NUM_THREADS wins."""

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.unit

#: import only the nodes package (no rclpy: its threads would be counted) and numpy (as a
#: node's modules do next), then report the process's threads and what its environment says
PROBE = '''
import os
import uav_goal_comm.nodes
import numpy
print(len(os.listdir('/proc/self/task')), os.environ.get('OPENBLAS_NUM_THREADS', 'unset'))
'''


def _probe(**env):
    base = {k: v for k, v in os.environ.items() if k != 'OPENBLAS_NUM_THREADS'}
    out = subprocess.run([sys.executable, '-c', PROBE], env=dict(base, **env),
                         capture_output=True, text=True, timeout=120, check=True).stdout
    threads, setting = out.split()
    return int(threads), setting


def test_a_node_process_loads_numpy_with_one_openblas_thread_and_restores_the_env():
    assert _probe() == (1, 'unset')


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason='OpenBLAS starts one thread per core')
def test_a_users_openblas_num_threads_is_left_alone():
    assert _probe(OPENBLAS_NUM_THREADS='2') == (2, '2')
