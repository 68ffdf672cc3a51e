"""The ROS 2 nodes (rclpy): one process each (``ros2 run uav_goal_comm <node>``).

A node process does small numpy work per TTI. numpy's OpenBLAS starts a thread pool of one
thread per core as it loads, which costs each node process ~0.08 CPU s at start-up (a third
of a graph start's numpy import, measured on the 2-core machine) and gives nothing back.
So the first import of this package loads numpy with ``OPENBLAS_NUM_THREADS=1`` (read once,
as the library loads) and then restores the environment: the processes a node starts do not
inherit it, and a user's own ``OPENBLAS_NUM_THREADS`` (or numpy imported before, as in a
test or a notebook) is left alone.
"""

import os
import sys

if 'numpy' not in sys.modules and 'OPENBLAS_NUM_THREADS' not in os.environ:
    os.environ['OPENBLAS_NUM_THREADS'] = '1'
    try:
        import numpy  # noqa: F401
    finally:
        del os.environ['OPENBLAS_NUM_THREADS']
