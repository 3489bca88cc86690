"""Fixtures for every test: the tier markers of the collected tests (pytest.ini ``markers``,
checked by tests/test_tiers.py) and a DDS domain of the test's own for in-process rclpy."""

import os
from typing import Dict, List

import pytest

from headneck_common.testing import own_test_domain, ros_test_env

TIERS = ('unit', 'node', 'process', 'realtime')
"""The four tiers of pytest.ini; every test carries at least one."""

_UNTIERED = pytest.StashKey[List[str]]()


def pytest_configure(config: pytest.Config) -> None:
    """A pytest-xdist worker (``--quick`` runs one per core) takes a DDS domain of its own
    for its in-process nodes: the run's ROS_DOMAIN_ID is shared by every worker."""
    if os.environ.get('PYTEST_XDIST_WORKER'):
        own_test_domain()


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: List[pytest.Item]) -> None:
    """Note the collected tests without a tier marker, before ``-m`` / ``-k`` deselect any."""
    config.stash[_UNTIERED] = [item.nodeid for item in items
                               if not any(item.get_closest_marker(t) for t in TIERS)]


@pytest.fixture
def untiered_tests(request: pytest.FixtureRequest) -> List[str]:
    """Node ids of the collected tests (this run, before deselection) with no tier."""
    return request.config.stash[_UNTIERED]


@pytest.fixture
def tier_names() -> tuple:
    """The tier marker names."""
    return TIERS


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> Dict[str, str]:
    """A fresh DDS domain on localhost for this test: ``ROS_DOMAIN_ID`` and
    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` set in this process's environment for the test (what a
    plain ``rclpy.init()`` uses); returns the environment for its child processes
    (:func:`headneck_common.testing.ros_test_env`)."""
    env = ros_test_env()
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE'):
        monkeypatch.setenv(key, env[key])
    return env
