"""The linear loop with neuromuscular timing against an independent tick-by-tick recursion."""

from collections import deque
import copy
from dataclasses import replace

import numpy as np
import pytest

from headneck_analysis.linear_loop import closed_loop
from headneck_analysis.linearized import default_weights, LinearModel, lq_gain
from headneck_analysis.timed_loop import lq_gain_activation, timed_closed_loop
from headneck_common.conventions import N_JOINT_STATE
from headneck_mpc.settings import DEFAULT_TIMING, MpcSettings, untimed_settings
from headneck_plant.dynamics import Dynamics
from headneck_plant.model import default_body_path, load_body
from headneck_plant.neuromuscular import MotorPath, NeuromuscularTiming

pytestmark = pytest.mark.unit

FREQS = np.array([0.31, 0.78, 2.48, 7.95])


@pytest.fixture(scope='module')
def model():
    return LinearModel(Dynamics(load_body(default_body_path())))


def _reference(model, weights, timing, d):
    """Head signals and torques (n, 10) of the timed loop, one tick at a time: the plant's
    MotorPath, the controller's own MotorPath as its efference copy, deques of the sensed
    samples (deviations from upright rest, gravity torque reference)."""
    n_s, n_m = timing.ticks(model.dt)
    n_v = round((timing.vestibular_delay or timing.sensory_delay) / model.dt)   # 0: n_s
    alpha = timing.alphas(model.dt)[0]
    act = alpha < 1.0
    ug = model.u_gravity
    if act:
        g = lq_gain_activation(model, weights, 25, alpha, ug)
    else:
        k, kb, k1 = lq_gain(model, weights, 25, ug)
    plant = MotorPath(timing, np.zeros(6), model.dt)
    copy_path = MotorPath(timing, np.zeros(6), model.dt)
    x = np.zeros(24)
    sensed = deque()
    applied = []                 # the efference copy's a_j, j = 0, 1, ...
    out = []
    for kk in range(d.shape[0]):
        sensed.append((x.copy(), d[kk].copy()))
        if len(sensed) > max(n_s, n_v) + 1:
            sensed.popleft()

        def at(j):                              # the sample of tick kk - j (rest before 0)
            return sensed[-1 - j] if len(sensed) > j else (np.zeros(24), np.zeros(6))

        xv, ds = at(n_v)
        xs = np.concatenate([at(n_s)[0][:N_JOINT_STATE], xv[N_JOINT_STATE:]])
        db = model.cbx @ xs + model.cbd @ ds
        xj = xs[:N_JOINT_STATE].copy()
        j0 = kk - n_s
        future = copy.deepcopy(copy_path)
        ahead = [future.step(np.zeros(6)) for _ in range(n_m)]      # a_k .. a_{k+n_m-1}
        torques = [applied[j] if j >= 0 else np.zeros(6) for j in range(j0, kk)] + ahead
        for a_j in torques:
            xj = model.a @ xj + model.b @ a_j + model.e @ db
        if act:
            a_last = torques[-1] if torques else (applied[-1] if applied else np.zeros(6))
            c = -g @ np.concatenate([xj, a_last, db, [1.0]])
        else:
            c = -(k @ xj + kb @ db + k1)
        applied.append(copy_path.step(c))
        a_k = plant.step(c)
        out.append(np.concatenate([model.ch @ x, a_k]))
        x = model.ap @ x + model.bp @ a_k + model.ep @ d[kk]
    return np.array(out)


@pytest.mark.parametrize('timing', [
    NeuromuscularTiming(sensory_delay=0.01),
    NeuromuscularTiming(motor_delay=0.015),
    NeuromuscularTiming(sensory_delay=0.01, motor_delay=0.005, activation=0.015),
    NeuromuscularTiming(activation=0.02),
    NeuromuscularTiming(sensory_delay=0.01, motor_delay=0.005, activation=0.015,
                        vestibular_delay=0.02),
    NeuromuscularTiming(sensory_delay=0.015, vestibular_delay=0.005),
    NeuromuscularTiming(vestibular_delay=0.01),
])
def test_matches_tick_by_tick_reference(model, timing):
    rng = np.random.default_rng(3)
    d = np.zeros((300, 6))
    d[:, 0] = rng.normal(0.0, 1.0, 300)
    d[:, 1] = rng.normal(0.0, 0.5, 300)
    ref = _reference(model, default_weights(), timing, d)
    got = timed_closed_loop(model, default_weights(), 25, timing).simulate(d)
    scale = np.abs(ref).max(axis=0) + 1e-12
    assert np.abs(got - ref).max(axis=0).max() / scale.min() < 1e-8
    assert np.max(np.abs(got - ref) / scale) < 1e-9


def test_zero_timing_is_the_delay_free_loop(model):
    w = default_weights()
    a = timed_closed_loop(model, w, 25, NeuromuscularTiming())
    b = closed_loop(model, w, 25, order=1)
    assert np.array_equal(a.a, b.a) and np.array_equal(a.b, b.b)
    assert np.array_equal(a.frf(FREQS), b.frf(FREQS))


def test_instant_activation_gain_reduces_to_the_torque_gain(model):
    w = default_weights()
    k, kb, k1 = lq_gain(model, w, 25, model.u_gravity)
    g = lq_gain_activation(model, w, 25, 1.0, model.u_gravity)
    np.testing.assert_allclose(g[:, :12], k, rtol=1e-9, atol=1e-9 * np.abs(k).max())
    np.testing.assert_allclose(g[:, 12:18], 0.0, atol=1e-12)
    np.testing.assert_allclose(g[:, 18:27], kb, rtol=1e-9, atol=1e-9 * np.abs(kb).max())


def test_only_the_total_delay_shapes_the_response(model):
    # The command acting at tick j is planned from what was sensed at j - (n_s + n_m): with a
    # perfect efference copy the split between sensing and acting is invisible in the FRF.
    w = default_weights()
    a = timed_closed_loop(model, w, 25, NeuromuscularTiming(0.015, 0.005)).frf(FREQS)
    b = timed_closed_loop(model, w, 25, NeuromuscularTiming(0.005, 0.015)).frf(FREQS)
    c = timed_closed_loop(model, w, 25, NeuromuscularTiming(0.01, 0.0)).frf(FREQS)
    np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-12)
    assert np.max(np.abs(a[:, 2] - c[:, 2]) / np.abs(c[:, 2])) > 1e-2
    # a vestibular delay of its own is not part of that total: it changes the response
    v = timed_closed_loop(model, w, 25, NeuromuscularTiming(0.015, 0.005, vestibular_delay=0.03)
                          ).frf(FREQS)
    assert np.max(np.abs(v[:, 2] - a[:, 2]) / np.abs(a[:, 2])) > 1e-2


@pytest.mark.parametrize('base, timing', [
    (untimed_settings(), NeuromuscularTiming(sensory_delay=0.01, motor_delay=0.005,
                                             activation=0.015)),
    (untimed_settings(), NeuromuscularTiming(sensory_delay=0.005, motor_delay=0.005,
                                             activation=0.015, vestibular_delay=0.015)),
    (MpcSettings(), DEFAULT_TIMING),
], ids=['one_sensory_delay', 'vestibular_delay', 'default'])
def test_nonlinear_timed_mpc_matches_the_linear_timed_loop(base, timing):
    # The nonlinear RTI MPC with timing (headneck_mpc.timed: delayed senses, efference-copy
    # prediction through the joint model, activation states in the OCP) on the nonlinear
    # plant with its motor path, against this linear loop, at a small perturbation (bounds
    # inactive): the weights fitted without timing with two timings, and the default model.
    # Measured at 0.02 m/s^2 rms: 1.7 % (angles, X_RH) and 0.7 % (rates) relative
    # rms; the difference grows with the amplitude (5 % / 1.2 % at 0.1 m/s^2) as the untimed
    # loop's does (test_linearized), second-order terms and the start (the nonlinear loop
    # starts its muscles at the first command, this one at the gravity torque). Tolerance 3 %.
    from headneck_analysis.simulator import simulate
    from headneck_analysis.synthetic import Multisine
    from headneck_common.conventions import HEAD_SIGNALS
    from headneck_analysis.mpc_adapter import weights_from_settings
    from headneck_mpc.timed import TimedController
    settings = replace(base, feedback_budget_ms=float('inf'), timing=timing)
    dyn = Dynamics(load_body(default_body_path()))
    ctrl = TimedController(settings, dyn, compiled=False)
    d = Multisine(2.0, periods=1, rms=0.02).samples(0.005)[:800]
    res = simulate(ctrl, dyn, d)
    assert res.completed
    lin = LinearModel(dyn, settings.dt, settings.substeps)
    y = timed_closed_loop(lin, weights_from_settings(settings), settings.horizon,
                          timing).simulate(d)
    for i, k in enumerate(HEAD_SIGNALS):
        a, b = res.signals[k], y[:, i]
        rel = float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))
        assert rel < 0.03, (k, rel)
