"""common.TeardownWatchdog: a node whose teardown hangs (seen rarely in CI: a finished node
stuck in rclpy / Fast DDS teardown) says where and exits with its own code, and even a hang
that holds the GIL ends (faulthandler's C thread, code 1)."""

import subprocess
import sys
import time

import procs

from uav_goal_comm.nodes import supervisor

HANG = {
    # the GIL released (a wait in DDS, a sleep): the Python timer ends it with the node's code
    'sleep': 'import time; time.sleep(60)',
    # the GIL held for good (a C call that never returns to the interpreter): a regex with
    # catastrophic backtracking stands in for it
    'gil': "import re; re.match(r'(a+)+$', 'a' * 64 + 'b')",
}


def _hang_in_teardown(hang, exit_code):
    script = ('from uav_goal_comm.nodes.common import TeardownWatchdog\n'
              f'with TeardownWatchdog("uav", {exit_code}, timeout_s=1.0):\n'
              f'    {HANG[hang]}\n')
    started = time.monotonic()
    proc = procs.start([sys.executable, '-c', script], stdout=subprocess.PIPE,
                       stderr=subprocess.PIPE, text=True)
    _, stderr = procs.finish(proc, 60, 'the hanging teardown')
    return proc.returncode, stderr, time.monotonic() - started


def test_a_hung_teardown_exits_with_the_nodes_code_and_says_where():
    code, stderr, wall_s = _hang_in_teardown('sleep', 0)
    assert code == 0, stderr
    assert '[uav] teardown did not end within 1 s' in stderr and 'exiting with code 0' in stderr
    assert not supervisor.TEARDOWN_BACKSTOP.search(stderr)
    assert 'File "<string>", line 3' in stderr, stderr  # the traceback names the hang
    assert wall_s < 30


def test_a_teardown_hung_with_the_gil_held_still_ends():
    code, stderr, wall_s = _hang_in_teardown('gil', 0)
    assert code == 1, stderr  # faulthandler's exit: the run sees a failed node, not a hang
    assert 'Timeout (0:00:06)!' in stderr and 'File "<string>", line 3' in stderr, stderr
    assert wall_s < 30
    # how run_all.sh's supervisor tells it from a failure once the run has finished
    assert supervisor.TEARDOWN_BACKSTOP.search(stderr)


def test_a_quick_teardown_is_left_alone():
    script = ('import time\nfrom uav_goal_comm.nodes.common import TeardownWatchdog\n'
              'with TeardownWatchdog("uav", 3, timeout_s=0.5):\n    pass\n'
              'time.sleep(7)\nprint("still here")\n')
    proc = procs.start([sys.executable, '-c', script], stdout=subprocess.PIPE,
                       stderr=subprocess.PIPE, text=True)
    stdout, stderr = procs.finish(proc, 60)
    assert proc.returncode == 0 and stdout == 'still here\n' and stderr == '', stderr
