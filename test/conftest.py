"""Fixtures of the ROS 2 tests: every test gets its own DDS domain, discovery stays local."""

import contextlib
import itertools
import os

import pytest
from ros_domains import leased_domain

# Several pytest runs may share this machine: keep discovery on this host, and give every test
# its own domain id, leased so that concurrent runs never share one (ros_domains.py).
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_LOCALHOST_ONLY', None)

_counter = itertools.count()


@pytest.fixture
def ros_domain_id():
    """A DDS domain id for this test alone (see ros_domains.leased_domain)."""
    with leased_domain(os.getpid() * 37 + next(_counter)) as domain_id:
        yield domain_id


@pytest.fixture
def another_ros_domain_id(ros_domain_id):
    """A second one, for a test that runs two graphs apart."""
    with leased_domain(ros_domain_id + 99) as domain_id:
        yield domain_id


@pytest.fixture(scope='module')
def lease_domain():
    """For module-scoped graphs: call it for a domain id, held until the module ends."""
    with contextlib.ExitStack() as stack:
        yield lambda: stack.enter_context(leased_domain())
