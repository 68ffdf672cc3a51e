"""Fixtures of the ROS 2 tests: every test gets its own DDS domain, discovery stays local."""

import itertools
import os

import pytest

# Tests of several engineers (and several pytest runs) share this machine: keep discovery on
# this host and give every test its own domain id, derived from the pid so that concurrent
# pytest processes are unlikely to meet.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_LOCALHOST_ONLY', None)

#: Fast DDS maps a domain id to UDP ports; ids above ~230 overflow the port range
_DOMAIN_IDS = 200
_counter = itertools.count()


@pytest.fixture
def ros_domain_id() -> int:
    return 1 + (os.getpid() * 37 + next(_counter)) % _DOMAIN_IDS
