"""OCP formulation tests (no compilation, no ROS): settings, derivatives, layout."""

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from headneck_common.resources import config_path
from headneck_plant.dynamics import resting_base_input, rpy_matrix
from headneck_plant.integrator import rk4
from headneck_mpc.ocp import (
    gravity_torque, load_mpc_settings, lsq_functions, MpcConfigError, MpcSettings, NU, NX,
    ode_jacobian, OcpLayout, paper_settings, prediction_dynamics, rk4_sensitivities,
    settings_from_dict)
from headneck_mpc.settings import untimed_settings, UNTIMED_WEIGHTS

pytestmark = pytest.mark.unit


@pytest.fixture(scope='module')
def dyn():
    return prediction_dynamics(MpcSettings())


def _random_point(dyn, seed):
    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.uniform(-0.3, 0.3, 6), rng.uniform(-2.0, 2.0, 6)])
    u = rng.uniform(-10.0, 10.0, 6)
    b = resting_base_input(dyn.body) + rng.uniform(-2.0, 2.0, 9)
    return x, u, b


def test_defaults_are_the_published_fit_and_the_files_match():
    s = MpcSettings()
    # The default weights and timing: fitted together to the published FRFs (config/mpc.yaml),
    # pitch DoF = 0, 3.
    assert (s.w_q[0], s.w_q[3]) == (1.276e5, 9.5e4)
    assert (s.wn_q[0], s.wn_q[3]) == (6979.0, 9.712e-3)
    assert (s.timing.sensory_delay, s.timing.motor_delay, s.timing.activation,
            s.timing.vestibular_delay) == (0.015, 0.010, 0.040, 0.005)
    assert s.tau_min == (-20.0,) * 6 and s.tau_max == (20.0,) * 6
    assert (s.dt, s.horizon) == (0.005, 25)
    assert s.pitch_bounds == 'config'
    assert load_mpc_settings(config_path('mpc.yaml', 'headneck_mpc')) == s
    # The weights fitted without timing (config/mpc_b8ec_untimed_fit.yaml): the delay-free
    # default, also what a file without a timing: section starts from
    u = untimed_settings()
    assert u.timing.is_zero and (u.w_q[0], u.wn_q[0]) == (3.641e5, 7.0)
    assert load_mpc_settings(config_path('mpc_b8ec_untimed_fit.yaml', 'headneck_mpc')) == u
    # The paper's section 3 fitted weights (docs/references.md): config/mpc_paper.yaml
    p = paper_settings()
    assert (p.w_q[0], p.w_q[3]) == (7.4e3, 9.5e4)
    assert (p.w_qd[0], p.w_qd[3]) == (1.0e4, 4.6e3)
    assert (p.w_tau[0], p.w_tau[3]) == (3.0e2, 9.8e1)
    assert p.wn_q == p.w_q and p.wn_qd == p.w_qd
    assert load_mpc_settings(config_path('mpc_paper.yaml', 'headneck_mpc')) == p


def test_a_file_without_a_timing_section_is_the_untimed_model(tmp_path):
    f = tmp_path / 'short.yaml'
    f.write_text('mpc:\n  horizon: 30\n', encoding='utf-8')
    s = load_mpc_settings(f)
    assert s.horizon == 30 and s.timing.is_zero
    assert all(getattr(s, k) == v for k, v in UNTIMED_WEIGHTS.items())
    f.write_text('mpc:\n  horizon: 30\ntiming:\n  sensory_delay: 0.02\n', encoding='utf-8')
    s = load_mpc_settings(f)
    assert s.timing.sensory_delay == 0.02 and s.timing.motor_delay == 0.0
    assert s.w_q == MpcSettings().w_q and s.horizon == 30


@pytest.mark.parametrize('tree, field', [
    ({'horizon': 0}, 'horizon'),
    ({'w_q': [1.0] * 5}, 'w_q'),
    ({'w_tau': [0.0] * 6}, 'w_tau'),
    ({'q_min': [1.0] * 6, 'q_max': [0.0] * 6}, 'q_min[0]'),
    ({'dt': 'fast'}, 'dt'),
    ({'weights': 1}, 'weights'),
    ({'tau_max': ['.inf'] * 6}, 'tau_min/tau_max'),
    ({'prepare_openmp': 2}, 'prepare_openmp'),
    ({'torque_reference': 'upright'}, 'torque_reference'),
])
def test_bad_settings_name_the_field(tree, field):
    with pytest.raises(MpcConfigError, match=field.replace('[', r'\[').replace(']', r'\]')):
        settings_from_dict(tree)


def test_ocp_re_exports_the_settings():
    from headneck_mpc import ocp, settings
    for name in ('load_mpc_settings', 'MpcConfigError', 'MpcSettings', 'paper_settings',
                 'PAPER_WEIGHTS', 'PITCH_JOINTS', 'settings_from_dict', 'WEIGHT_FIELDS'):
        assert getattr(ocp, name) is getattr(settings, name)


def test_missing_section_names_the_file(tmp_path: Path):
    p = tmp_path / 'bad.yaml'
    p.write_text('controller: {}\n')
    with pytest.raises(MpcConfigError, match='bad.yaml.*"mpc"'):
        load_mpc_settings(p)


def test_inf_bounds_parse():
    s = settings_from_dict({'q_min': ['-.inf', -1, -1, -1, -1, -1]})
    assert math.isinf(s.q_min[0]) and s.q_min[0] < 0


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_ode_jacobian_matches_finite_differences(dyn, seed):
    x, u, b = _random_point(dyn, seed)
    f, jac = (np.asarray(v) for v in ode_jacobian(dyn)(x, u, b))
    np.testing.assert_allclose(f.ravel(), np.asarray(dyn.ode_joint(x, u, b)).ravel(),
                               rtol=1e-12, atol=1e-10)
    z0 = np.concatenate([x, u, b])
    eps = 1e-6
    fd = np.empty_like(jac)
    for i in range(z0.size):
        zp, zm = z0.copy(), z0.copy()
        zp[i] += eps
        zm[i] -= eps
        fp = np.asarray(dyn.ode_joint(zp[:12], zp[12:18], zp[18:])).ravel()
        fm = np.asarray(dyn.ode_joint(zm[:12], zm[12:18], zm[18:])).ravel()
        fd[:, i] = (fp - fm) / (2 * eps)
    # central differences: truncation ~eps^2 * f''' and round-off ~1e-16 |f| / eps
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize('substeps', [1, 2])
def test_step_sensitivities_match_rk4_and_finite_differences(dyn, substeps):
    dt = 0.005
    sens = rk4_sensitivities(dyn, dt, substeps)
    step = rk4(dyn.ode_joint, dt, substeps)
    x, u, b = _random_point(dyn, 10 + substeps)
    xn, a, bm, e = (np.asarray(v) for v in sens(x, u, b))
    np.testing.assert_allclose(xn.ravel(), np.asarray(step(x, u, b)).ravel(), rtol=0,
                               atol=1e-12)
    jac = np.hstack([a, bm, e])
    # exact AD through the RK4 step: the chain rule must agree to round-off
    xs, us, bs = ca.SX.sym('x', 12), ca.SX.sym('u', 6), ca.SX.sym('b', 9)
    ad = ca.Function('ad', [xs, us, bs], [ca.jacobian(step(xs, us, bs),
                                                      ca.vertcat(xs, us, bs))])
    np.testing.assert_allclose(jac, np.asarray(ad(x, u, b)), rtol=0, atol=1e-12)
    z0 = np.concatenate([x, u, b])
    eps = 1e-6
    for i in range(z0.size):
        zp, zm = z0.copy(), z0.copy()
        zp[i] += eps
        zm[i] -= eps
        col = (np.asarray(step(zp[:12], zp[12:18], zp[18:])).ravel()
               - np.asarray(step(zm[:12], zm[12:18], zm[18:])).ravel()) / (2 * eps)
        np.testing.assert_allclose(jac[:, i], col, rtol=1e-6, atol=1e-8,
                                   err_msg=f'column {i}')


def test_lsq_jacobians_match_finite_differences():
    stage, term = lsq_functions()
    rng = np.random.default_rng(3)
    x, u, rpy = rng.uniform(-0.4, 0.4, NX), rng.uniform(-5, 5, NU), rng.uniform(-0.3, 0.3, 3)
    u_ref = rng.uniform(-1, 1, NU)
    y, jy = (np.asarray(v) for v in stage(x, u, rpy, u_ref))
    np.testing.assert_array_equal(y.ravel()[:NX], x)
    np.testing.assert_allclose(y.ravel()[NX:NX + NU], u - u_ref, rtol=0, atol=1e-15)
    z0 = np.concatenate([x, u])
    eps = 1e-7
    for i in range(z0.size):
        zp, zm = z0.copy(), z0.copy()
        zp[i] += eps
        zm[i] -= eps
        col = (np.asarray(stage(zp[:NX], zp[NX:], rpy, u_ref)[0]).ravel()
               - np.asarray(stage(zm[:NX], zm[NX:], rpy, u_ref)[0]).ravel()) / (2 * eps)
        np.testing.assert_allclose(jy[:, i], col, rtol=1e-6, atol=1e-8)
    yn, jyn = (np.asarray(v) for v in term(x, rpy))
    np.testing.assert_allclose(yn.ravel()[-1], y.ravel()[-1])
    np.testing.assert_allclose(jyn, jy[[*range(NX), NX + NU], :NX])


def test_head_pitch_world_is_trunk_plus_joint_pitch_in_the_sagittal_plane():
    stage, _ = lsq_functions()
    x = np.zeros(NX)
    x[0], x[3] = 0.1, 0.2
    y = np.asarray(stage(x, np.zeros(NU), [0.0, -0.05, 0.0], np.zeros(NU))[0]).ravel()
    assert y[-1] == pytest.approx(0.25, abs=1e-12)


def test_layout_round_trip():
    lay = OcpLayout(25)
    assert lay.n_w == 25 * 18 + 12
    rng = np.random.default_rng(4)
    xs, us = rng.normal(size=(26, NX)), rng.normal(size=(25, NU))
    w = lay.join(xs, us)
    assert w[18] == xs[1, 0] and w[12] == us[0, 0]
    xs2, us2 = lay.split(w)
    np.testing.assert_array_equal(xs2, xs)
    np.testing.assert_array_equal(us2, us)


@pytest.mark.parametrize('rpy', [(0.0, 0.0, 0.0), (0.1, -0.2, 0.3), (0.0, 0.3, 0.0)])
def test_gravity_torque_holds_upright_in_any_trunk_orientation(dyn, rpy):
    # The torque reference: with it applied and the trunk at rest (tilted by rpy), q = 0 is an
    # equilibrium of the joint model (qdd = 0 to round-off, 1e-10 rad/s^2).
    tau = np.asarray(gravity_torque(dyn)(rpy)).ravel()
    s = rpy_matrix(np.array(rpy)).T @ np.array([0.0, 0.0, dyn.body.gravity])
    b = np.concatenate([np.asarray(s).ravel(), np.zeros(6)])
    xdot = np.asarray(dyn.ode_joint(np.zeros(NX), tau, b)).ravel()
    np.testing.assert_allclose(xdot, 0.0, atol=1e-10)
    if rpy == (0.0, 0.0, 0.0):
        # Anterior head CoM (Mortensen 2014): both pitch joints need an extension (negative)
        # torque of the same size; roll and yaw need none.
        assert tau[0] < -0.1 and tau[3] < -0.1
        np.testing.assert_allclose(tau[[1, 2, 4, 5]], 0.0, atol=1e-12)
