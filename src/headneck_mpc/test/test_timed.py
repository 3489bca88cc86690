"""The MPC with neuromuscular timing (headneck_mpc.timed): settings, efference copy, policy."""

import math

import numpy as np
import pytest

from headneck_mpc.ocp import MpcConfigError, MpcSettings, prediction_dynamics
from headneck_mpc.settings import load_mpc_settings
from headneck_mpc.simulate import run_closed_loop
from headneck_mpc.solver import RtiController
from headneck_mpc.timed import make_rti, TimedController
from headneck_plant.neuromuscular import NeuromuscularTiming

pytestmark = pytest.mark.unit

TIMING = NeuromuscularTiming(sensory_delay=0.01, motor_delay=0.005, activation=0.015)


@pytest.fixture(scope='module')
def dynamics():
    return prediction_dynamics(MpcSettings())


def _settings(timing=TIMING):
    return MpcSettings(feedback_budget_ms=math.inf, timing=timing)


def test_zero_timing_is_the_rti_controller(dynamics):
    assert type(make_rti(_settings(NeuromuscularTiming()), dynamics, compiled=False)) is \
        RtiController
    with pytest.raises(MpcConfigError, match='all zero'):
        TimedController(_settings(NeuromuscularTiming()), dynamics, compiled=False)


def test_activation_adds_six_ocp_states_and_delays_alone_do_not(dynamics):
    assert make_rti(_settings(), dynamics, compiled=False).inner.nx == 18
    only_delays = make_rti(_settings(NeuromuscularTiming(0.01, 0.005)), dynamics,
                           compiled=False)
    assert only_delays.inner.nx == 12


def test_efference_copy_tracks_the_plant_motor_path(dynamics):
    # The plant applies the commands through its own motor path (run_closed_loop with the
    # timing); the controller's activation model of tick k - n_s must be that torque exactly
    # (same recursion, same numbers: every command reached the plant).
    ctrl = make_rti(_settings(), dynamics, compiled=False)
    n_s, _ = TIMING.ticks()
    d = np.zeros((40, 6))
    d[:, 0] = 0.4 * np.sin(np.arange(40) * 0.3)
    estimates = []

    class Recording:
        def make_step(self, x, dk, preview=None):
            u = ctrl.make_step(x, dk, preview)
            estimates.append(ctrl.activation_estimate)
            return u

        def prepare(self):
            ctrl.prepare()

    res = run_closed_loop(Recording(), dynamics, np.zeros(24), d, timing=TIMING)
    assert res.stopped_at is None
    for k in range(n_s + 1, 40):
        np.testing.assert_array_equal(estimates[k], res.applied[k - n_s])
    # the motor path is not the identity: the applied torque lags the commands
    assert float(np.max(np.abs(res.applied - res.u))) > 1e-3


def test_policy_is_the_plan_without_feedback(dynamics):
    ctrl = make_rti(_settings(), dynamics, compiled=False)
    x = np.zeros(24)
    d = np.array([0.5, 0, 0, 0, 0, 0.0])
    for _ in range(3):
        u = ctrl.make_step(x, d)
        ctrl.prepare()
    p = ctrl.policy()
    assert p.K.shape == (25, 6, 12) and not p.K.any() and not p.Kb.any()
    assert p.x.shape == (26, 12)
    np.testing.assert_allclose(p.torque(0, np.ones(12)), u)


def test_preview_and_bad_sizes_are_refused(dynamics):
    ctrl = make_rti(_settings(), dynamics, compiled=False)
    with pytest.raises(ValueError, match='d_preview'):
        ctrl.make_step(np.zeros(24), np.zeros(6), np.zeros((25, 6)))
    with pytest.raises(ValueError, match='expected 24'):
        ctrl.make_step(np.zeros(12), np.zeros(6))


def test_settings_file_timing_section(tmp_path):
    f = tmp_path / 'timed.yaml'
    f.write_text('mpc: {horizon: 25}\ntiming: {sensory_delay: 0.01, activation: 0.02}\n')
    s = load_mpc_settings(f)
    assert s.timing == NeuromuscularTiming(sensory_delay=0.01, activation=0.02)
    f.write_text('mpc: {horizon: 25}\ntiming: {sensory_delay: 0.012}\n')
    with pytest.raises(MpcConfigError, match=r'timed.yaml: timing.sensory_delay: 0.012 s is '
                       'not a whole number of ticks'):
        load_mpc_settings(f)
    f.write_text('mpc: {horizon: 25}\ntiming: {delay: 0.01}\n')
    with pytest.raises(MpcConfigError, match=r'timing.delay: unknown'):
        load_mpc_settings(f)
    f.write_text('mpc: {timing: {sensory_delay: 0.01}}\n')
    with pytest.raises(MpcConfigError, match='top-level section'):
        load_mpc_settings(f)
    f.write_text('mpc: {horizon: 25}\n')
    assert load_mpc_settings(f).timing.is_zero       # no section: the model without timing
