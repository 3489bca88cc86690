"""The paper's Eq. 1 bounds (``pitch_bounds: data``): parsing, validation, and a closed loop in
which they bind while the MPC stays feasible (no ROS)."""

from dataclasses import replace
import math

import numpy as np
import pytest

from headneck_mpc.ocp import (
    MpcConfigError, MpcSettings, PITCH_JOINTS, prediction_dynamics, settings_from_dict)
from headneck_mpc.settings import untimed_settings
from headneck_mpc.simulate import run_closed_loop
from headneck_mpc.solver import RtiController
from perturbation_player.signals import load_profile

pytestmark = pytest.mark.unit

DT = 0.005
BASE = replace(untimed_settings(), feedback_budget_ms=math.inf)
"""No time budget: a loaded test machine must not change the results."""


def test_pitch_joints_are_the_lower_and_upper_pitch():
    assert PITCH_JOINTS == (0, 3)


def test_data_bounds_replace_the_pitch_bounds_of_both_joints_only():
    s = settings_from_dict({'pitch_bounds': 'data', 'data_pitch': [-0.1, 0.2],
                            'data_pitch_rate': ['-1.5', 2.5]})
    lo, hi = s.state_bounds()
    cfg_lo, cfg_hi = MpcSettings().state_bounds()
    for j in PITCH_JOINTS:
        assert (lo[j], hi[j]) == (-0.1, 0.2)
        assert (lo[6 + j], hi[6 + j]) == (-1.5, 2.5)
    others = [i for i in range(12) if i % 6 not in PITCH_JOINTS]
    np.testing.assert_array_equal(lo[others], cfg_lo[others])
    np.testing.assert_array_equal(hi[others], cfg_hi[others])
    # the switch off: the configured bounds, whatever the data ranges say
    off = replace(s, pitch_bounds='config')
    np.testing.assert_array_equal(off.state_bounds()[0], cfg_lo)


@pytest.mark.parametrize('tree, needle', [
    ({'pitch_bounds': 'experiment'}, "mpc.pitch_bounds: expected one of ('config', 'data')"),
    ({'pitch_bounds': 'data'}, 'mpc: mpc.data_pitch: pitch_bounds is data, so the range must '
                               'be finite'),
    ({'pitch_bounds': 'data', 'data_pitch': [-0.1, 0.1]}, 'mpc.data_pitch_rate: pitch_bounds '
                                                          'is data'),
    ({'data_pitch': [0.1, -0.1]}, 'mpc.data_pitch: expected [min, max] with min < max'),
    ({'data_pitch': [0.1]}, 'mpc.data_pitch: expected [min, max], got [0.1]'),
    ({'data_pitch_rate': [-1, 'x']}, "mpc.data_pitch_rate[1]: expected a number, got 'x'"),
])
def test_bad_data_bounds_are_named(tree, needle):
    with pytest.raises(MpcConfigError) as err:
        settings_from_dict(tree)
    assert needle in str(err.value)


@pytest.fixture(scope='module')
def dyn():
    return prediction_dynamics(BASE)


def _run(settings, dyn, d):
    ctrl = RtiController(settings, dyn)
    return run_closed_loop(ctrl, dyn, np.zeros(24), d), ctrl.stats


def test_data_bounds_bind_and_the_mpc_stays_feasible(dyn):
    d = load_profile('ap_0p3_4p0').samples(DT)[400:1000]   # 3 s at full amplitude
    free, free_stats = _run(BASE, dyn, d)
    peak = np.max(np.abs(free.x[:, list(PITCH_JOINTS)]))
    peak_rate = np.max(np.abs(free.x[:, [6 + j for j in PITCH_JOINTS]]))
    assert free_stats.bound_active_ticks == 0 and peak > 1e-4   # nothing binds unbounded
    # "experimental" ranges narrower than the free response: half of its peak angle
    bound = 0.5 * peak
    data = replace(BASE, pitch_bounds='data', data_pitch=(-bound, bound),
                   data_pitch_rate=(-2.0 * peak_rate, 2.0 * peak_rate))
    res, stats = _run(data, dyn, d)
    assert stats.bound_active_ticks > 50, stats.summary()   # the bounds bind ...
    assert stats.qp_failures == 0 and stats.fallbacks == 0, stats.summary()   # ... feasibly
    assert stats.relaxed_ticks == 0, stats.summary()
    q = res.x[:, list(PITCH_JOINTS)]
    assert np.all(np.isfinite(res.x))
    # the plant (2 RK4 substeps) follows the MPC's prediction (1 substep) closely: the joint
    # pitch stays within the bound up to 2 % of it
    assert np.max(np.abs(q)) <= 1.02 * bound, (np.max(np.abs(q)), bound)
    assert np.max(np.abs(q)) > 0.9 * bound   # and the response reaches it
    assert np.all(np.abs(res.u) <= 20.0 + 1e-9)
