"""The process-test helpers' DDS domains (headneck_common.testing): inside ROS 2's safe range."""

import pytest

from headneck_common.testing import DOMAIN_IDS, DomainCycle, HELD_DOMAINS, ros_test_env

pytestmark = pytest.mark.unit


def test_domains_stay_in_the_safe_range_and_skip_the_runs_own():
    cycle = DomainCycle(seed=7, own='42', lock_dir=None)
    got = [cycle.take() for _ in range(3 * len(DOMAIN_IDS))]
    assert min(got) >= 1 and max(got) <= 101
    assert 42 not in got
    first = got[:len(DOMAIN_IDS) - 1]              # every id but the run's own, once each
    assert sorted(first) == [d for d in DOMAIN_IDS if d != 42]
    assert got[len(first):2 * len(first)] == first  # then the same order again


def test_the_environment_carries_a_domain_of_the_range():
    env = ros_test_env({'EXTRA': '1'})
    assert int(env['ROS_DOMAIN_ID']) in DOMAIN_IDS
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST' and env['EXTRA'] == '1'
    assert ros_test_env()['ROS_DOMAIN_ID'] != env['ROS_DOMAIN_ID']


def test_concurrent_processes_skip_each_others_domains(tmp_path):
    # two cycles stand for two test processes: flock excludes another open file, also in one
    # process; the same seed makes both want the same ids in the same order
    first = DomainCycle(seed=3, lock_dir=tmp_path)
    second = DomainCycle(seed=3, lock_dir=tmp_path)
    a = [first.take() for _ in range(HELD_DOMAINS)]
    b = [second.take() for _ in range(HELD_DOMAINS)]
    assert not set(a) & set(b) and len(set(a)) == len(a) == HELD_DOMAINS
    assert all(d in DOMAIN_IDS for d in a + b)
    first.take()                         # the oldest reservation of `first` is released now
    assert DomainCycle(seed=3, lock_dir=tmp_path).take() == a[0]


def test_a_workers_own_domain_stays_reserved_and_is_never_handed_out(tmp_path):
    # two pytest-xdist workers: each keeps its own domain for good, however many it hands out
    worker = DomainCycle(seed=5, lock_dir=tmp_path)
    own = worker.take_own()
    assert worker.own == str(own)
    handed = [worker.take() for _ in range(3 * len(DOMAIN_IDS))]
    assert own not in handed
    other = DomainCycle(seed=5, lock_dir=tmp_path)
    assert own not in [other.take() for _ in range(len(DOMAIN_IDS) - HELD_DOMAINS - 1)]
