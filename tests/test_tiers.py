"""Every test is in a tier (pytest.ini ``markers``: unit, node, process, realtime)."""

import pytest

pytestmark = pytest.mark.unit


def test_every_collected_test_has_a_tier(untiered_tests):
    """Checked over everything this run collected, also what ``-m``/``-k`` deselect."""
    assert not untiered_tests, (
        f'{len(untiered_tests)} test(s) without a tier marker (add pytestmark = '
        f'pytest.mark.unit / node / process / realtime): {untiered_tests[:20]}')


def test_the_tiers_are_declared(pytestconfig, tier_names):
    declared = {line.split(':', 1)[0].strip() for line in pytestconfig.getini('markers')}
    assert set(tier_names) <= declared, declared
    assert pytestconfig.getoption('strict_markers'), 'pytest.ini: --strict-markers'
