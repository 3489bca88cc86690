"""The MPC with neuromuscular timing (headneck_mpc.timed): settings, efference copy, policy."""

import math

import numpy as np
import pytest

from headneck_mpc.ocp import MpcConfigError, MpcSettings, prediction_dynamics
from headneck_mpc.settings import load_mpc_settings
from headneck_mpc.simulate import run_closed_loop
from headneck_mpc.solver import RtiController
from headneck_mpc.timed import make_rti, prediction_function, TimedController
from headneck_plant.neuromuscular import activation_step, MotorPath, NeuromuscularTiming

pytestmark = pytest.mark.unit

TIMING = NeuromuscularTiming(sensory_delay=0.01, motor_delay=0.005, activation=0.015)
SLOW_RELEASE = NeuromuscularTiming(sensory_delay=0.01, motor_delay=0.005, activation=0.015,
                                   deactivation=0.06)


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


@pytest.mark.parametrize('timing', [TIMING, SLOW_RELEASE], ids=['activation', 'deactivation'])
def test_efference_copy_tracks_the_plant_motor_path(dynamics, timing):
    # The plant applies the commands through its own motor path (run_closed_loop with the
    # timing); the controller's activation model of tick k - n_s must be that torque exactly
    # (same recursion, same numbers: every command reached the plant).
    ctrl = make_rti(_settings(timing), dynamics, compiled=False)
    n_s, _ = timing.ticks()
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

    res = run_closed_loop(Recording(), dynamics, np.zeros(24), d, timing=timing)
    assert res.stopped_at is None
    for k in range(n_s + 1, 40):
        np.testing.assert_array_equal(estimates[k], res.applied[k - n_s])
    # the motor path is not the identity: the applied torque lags the commands
    assert float(np.max(np.abs(res.applied - res.u))) > 1e-3


def test_the_prediction_releases_slower_as_the_plant(dynamics):
    # The efference copy's prediction: per joint alpha_act where |command| > |torque|,
    # alpha_deact else (the plant motor path's rule), tick after tick.
    alphas = SLOW_RELEASE.alphas()
    predict = prediction_function(dynamics, 0.005, 1, 3)
    a = np.array([1.0, -1.0, 0.5, 2.0, -2.0, 0.0])
    c = np.array([[2.0, -0.5, -1.0, 1.0, -3.0, 0.1],
                  [0.0, -2.0, 1.0, 3.0, 0.0, -0.2],
                  [2.0, 0.0, 0.2, -1.0, 1.0, 0.0]])
    expected = a
    for cj in c:
        expected = activation_step(expected, cj, *alphas)
    got = predict(np.zeros(24), np.zeros(6), a, c.T, np.array(alphas))[1]
    np.testing.assert_allclose(np.asarray(got).ravel(), expected, rtol=1e-14, atol=1e-15)
    assert alphas[0] > alphas[1]                    # the release is slower


def test_a_gap_is_covered_as_the_plant_covers_it(dynamics):
    # Ticks without a call (a real-time node that dropped states): the efference copy holds
    # the previous command over them, as the plant's motor path applies it (hold / receding
    # policy with zero gains), and the senses of those ticks are interpolated.
    ctrl = make_rti(_settings(), dynamics, compiled=False)
    n_s, _ = TIMING.ticks()
    sensed = []
    inner_step = ctrl.inner.make_step

    def recording(x_in, ds, preview=None):
        sensed.append(float(x_in[12]))
        return inner_step(x_in, ds, preview)

    ctrl.inner.make_step = recording
    motor = MotorPath(TIMING)
    missed = {10, 11, 12, 20, *range(25, 34)}   # gaps of 4, 2 and 10 ticks (ring: 3)
    applied, estimates, previous, u = [], {}, None, None
    for k in range(40):
        if k not in missed:
            x = np.zeros(24)
            x[12] = 1e-3 * k                       # trunk x position marks the tick
            d = np.array([0.4 * np.sin(0.3 * k), 0, 0, 0, 0, 0])
            ticks = 1 if previous is None else k - previous
            u = ctrl.make_step(x, d, ticks=ticks)
            ctrl.prepare()
            estimates[k], previous = ctrl.activation_estimate, k
        applied.append(motor.step(u))            # a missed tick: the previous command
    for k in sorted(estimates):
        if k >= n_s:
            np.testing.assert_array_equal(estimates[k], applied[k - n_s])
    calls = sorted(estimates)
    assert sensed[calls.index(13)] == pytest.approx(1e-3 * 11, abs=1e-15)   # interpolated
    assert sensed[calls.index(14)] == pytest.approx(1e-3 * 12, abs=1e-15)
    assert sensed[calls.index(22)] == pytest.approx(1e-3 * 20, abs=1e-15)
    assert sensed[calls.index(34)] == pytest.approx(1e-3 * 32, abs=1e-15)
    assert sensed[calls.index(35)] == pytest.approx(1e-3 * 33, abs=1e-15)
    with pytest.raises(ValueError, match='ticks'):
        ctrl.make_step(np.zeros(24), np.zeros(6), ticks=0)


def test_the_trunk_motion_is_sensed_with_its_own_delay(dynamics):
    timing = NeuromuscularTiming(sensory_delay=0.005, motor_delay=0.005, activation=0.015,
                                 vestibular_delay=0.02)
    ctrl = make_rti(_settings(timing), dynamics, compiled=False)
    assert (ctrl.n_s, ctrl.n_v) == (1, 4)
    seen = []
    inner_step = ctrl.inner.make_step

    def recording(x_in, ds, preview=None):
        seen.append((float(x_in[12]), float(ds[0])))
        return inner_step(x_in, ds, preview)

    ctrl.inner.make_step = recording
    for k in range(12):
        x = np.zeros(24)
        x[12] = 1e-3 * k                       # trunk x position marks the tick
        ctrl.make_step(x, np.array([0.01 * k, 0, 0, 0, 0, 0]))
        ctrl.prepare()
    for k in range(12):
        j = max(k - 4, 0)                      # tick k - n_v (the start's rest before 0)
        assert seen[k] == pytest.approx((1e-3 * j, 0.01 * j), abs=1e-15)


def test_only_the_trunk_motion_late(dynamics):
    # vestibular delay alone: no prediction, the joint state as sensed now, the trunk's
    # motion 3 ticks late
    ctrl = make_rti(_settings(NeuromuscularTiming(vestibular_delay=0.015)), dynamics,
                    compiled=False)
    assert (ctrl.n_s, ctrl.n_m, ctrl.n_v) == (0, 0, 3)
    seen = []
    inner_step = ctrl.inner.make_step

    def recording(x_in, ds, preview=None):
        seen.append((float(x_in[0]), float(x_in[12]), float(ds[0])))
        return inner_step(x_in, ds, preview)

    ctrl.inner.make_step = recording
    for k in range(8):
        x = np.zeros(24)
        x[0], x[12] = 1e-4 * k, 1e-3 * k       # lower pitch and trunk x mark the tick
        ctrl.make_step(x, np.array([0.01 * k, 0, 0, 0, 0, 0]))
        ctrl.prepare()
    for k in range(8):
        j = max(k - 3, 0)
        assert seen[k] == pytest.approx((1e-4 * k, 1e-3 * j, 0.01 * j), abs=1e-15)


def test_policy_is_the_plan_without_feedback(dynamics):
    ctrl = make_rti(_settings(), dynamics, compiled=False)
    x = np.zeros(24)
    d = np.array([0.5, 0, 0, 0, 0, 0.0])
    for _ in range(3):
        u = ctrl.make_step(x, d)
        ctrl.prepare()
    p = ctrl.policy()
    assert p.K.shape == (25, 6, 12) and not p.K.any() and not p.Kb.any()
    assert ctrl.plan_offset_ticks == TIMING.ticks()[1]     # the plan starts when c_k acts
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
