"""The default weights and timing (config/mpc.yaml: fitted to the published FRFs), and the
weights fitted without timing (config/mpc_b8ec_untimed_fit.yaml), in closed loop with the plant
(its motor path the settings' timing) under the paper's four bandwidths and the manoeuvre
profiles (no ROS)."""

from dataclasses import replace
import math

import numpy as np
import pytest

from headneck_mpc.ocp import MpcSettings, prediction_dynamics
from headneck_mpc.settings import untimed_settings
from headneck_mpc.simulate import run_closed_loop
from headneck_mpc.timed import make_rti
from perturbation_player.signals import load_profile

pytestmark = pytest.mark.unit

DT = 0.005
SETTINGS = {'default': replace(MpcSettings(), feedback_budget_ms=math.inf),
            'untimed': replace(untimed_settings(), feedback_budget_ms=math.inf)}


@pytest.fixture(scope='module', params=sorted(SETTINGS))
def case(request):
    s = SETTINGS[request.param]
    return s, make_rti(s, prediction_dynamics(s))


@pytest.mark.parametrize('profile, lo, hi', [
    # head pitch rel. trunk peak, rad: people move several degrees at 0.5 m/s^2 RMS in the
    # low band (published gain ~24 deg/(m/s^2) at 0.3 Hz), less in the wide bands (measured
    # here 0.25 and 0.17 rad in the whole 4 and 8 Hz profiles)
    ('ap_0p3_1p2', 0.05, 0.6), ('ap_0p3_4p0', 0.05, 0.5), ('ap_0p3_8p0', 0.03, 0.5),
    ('braking', 0.1, 1.0), ('lane_change', 0.0, 0.3),
])
def test_default_weights_hold_the_head_with_human_sized_responses(case, profile, lo, hi):
    settings, ctrl = case
    ctrl.reset()
    d = load_profile(profile).samples(DT)[:4000]      # at most 20 s
    res = run_closed_loop(ctrl, prediction_dynamics(settings), np.zeros(24), d,
                          timing=settings.timing)
    assert np.all(np.isfinite(res.x))
    peak = np.max(np.abs(res.head_pitch))
    assert lo <= peak <= hi, peak
    lo_b, hi_b = settings.state_bounds()
    assert np.all(res.x[:, :12] >= lo_b) and np.all(res.x[:, :12] <= hi_b)
    assert np.all(np.abs(res.u) <= 20.0 + 1e-9)
    assert ctrl.stats.qp_failures == 0 and ctrl.stats.fallbacks == 0
