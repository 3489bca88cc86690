"""Fixtures for every test: the tier markers of the collected tests (pytest.ini ``markers``,
checked by tests/test_tiers.py) and a DDS domain of the test's own for in-process rclpy."""

from typing import Dict, List

import pytest

from headneck_common.testing import ros_test_env

TIERS = ('unit', 'node', 'process', 'realtime')
"""The four tiers of pytest.ini; every test carries at least one."""

_UNTIERED = pytest.StashKey[List[str]]()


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
