"""Linear fast path vs nonlinear closed loops (tolerances stated per check)."""

import numpy as np
import pytest

from headneck_analysis.linearized import default_weights, LinearModel, lq_gain, MpcWeights
from headneck_analysis.linear_loop import closed_loop, LinearMpcController
from headneck_analysis.simulator import simulate
from headneck_analysis.synthetic import Multisine
from headneck_common.conventions import HEAD_SIGNALS
from headneck_plant.dynamics import Dynamics
from headneck_plant.model import default_body_path, load_body

pytestmark = pytest.mark.unit


@pytest.fixture(scope='module')
def dyn():
    return Dynamics(load_body(default_body_path()))


@pytest.fixture(scope='module')
def model(dyn):
    return LinearModel(dyn)


def _rel_rms(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))


def test_gain_matches_batch_qp(model):
    # The Riccati gain must equal the first block of the condensed (batch) LQ solution.
    w = default_weights()
    k, kb, k1 = lq_gain(model, w, 5)
    n, m, nb = 12, 6, 9
    a, b, e = model.a, model.b, model.e
    c = b @ (0.0 - model.u_gravity)
    su = np.zeros((5 * n, 5 * m))
    sx = np.zeros((5 * n, n))
    sb = np.zeros((5 * n, nb + 1))
    for i in range(5):
        sx[i * n:(i + 1) * n] = np.linalg.matrix_power(a, i + 1)
        for j in range(i + 1):
            ap = np.linalg.matrix_power(a, i - j)
            su[i * n:(i + 1) * n, j * m:(j + 1) * m] = ap @ b
            sb[i * n:(i + 1) * n] += ap @ np.hstack([e, c[:, None]])
    qbar = np.diag(np.concatenate([np.tile(w.state, 4), w.terminal]))
    rbar = np.diag(np.tile(w.control, 5))
    h = su.T @ qbar @ su + rbar
    g = np.linalg.solve(h, su.T @ qbar @ np.hstack([sx, sb]))[:m]
    scale = np.abs(g).max()
    assert np.abs(g[:, :n] - k).max() < 1e-8 * scale   # round-off of two exact methods
    assert np.abs(g[:, n:n + nb] - kb).max() < 1e-8 * scale
    assert np.abs(g[:, -1] - k1).max() < 1e-8 * scale


def test_fast_simulation_equals_recursion(model):
    cl = closed_loop(model, default_weights(), 25)
    d = Multisine(4.0, periods=2, rms=1.0).samples(0.005)
    y_ref = cl.simulate(d)
    y = cl.simulate_fast(d)
    for i in range(4):  # lfilter vs state recursion: 1e-6 relative (ss2tf conditioning)
        assert _rel_rms(y[:, i], y_ref[:, i]) < 1e-6


def test_frf_matches_periodic_response(model):
    cl = closed_loop(model, default_weights(), 25, torque_reference='gravity')
    ms = Multisine(2.0, periods=1)
    d = ms.samples(0.005)
    y = cl.periodic_response(d)
    h = cl.frf(ms.excited_frequencies)
    spec_d = np.fft.rfft(d[:, 0])
    idx = np.round(ms.excited_frequencies * ms.period).astype(int)
    spec_y = np.fft.rfft(y[:, 2])
    assert np.allclose(spec_y[idx] / spec_d[idx], h[:, 2], rtol=1e-8)


def test_linear_vs_nonlinear_plant_small_perturbation(dyn, model):
    # Linear controller on the nonlinear plant vs the fully linear loop: 0.2 m/s^2 RMS keeps
    # pitch below ~1 deg, so the nonlinearity is second order: < 3 % relative RMS.
    ctrl = LinearMpcController(dyn, model=model)
    d = Multisine(2.0, periods=1, rms=0.2).samples(0.005)[:1200]
    res = simulate(ctrl, dyn, d)
    y = closed_loop(model, default_weights(), 25).simulate_fast(d)
    for i, k in enumerate(HEAD_SIGNALS):
        assert _rel_rms(res.signals[k], y[:, i]) < 0.03, k


def test_linear_vs_rti_closed_loop(dyn, model):
    # The nonlinear RTI MPC (headneck_mpc, gravity torque reference) against the linear fast
    # path (same reference, same prediction substeps), small perturbation: bounds inactive,
    # so they differ by second-order terms only. Measured: the relative difference grows
    # linearly with the amplitude (0.4-0.5 % at 0.05 m/s^2, 0.6-2.0 % at 0.2 m/s^2, the
    # converged SQP alike, so it is not the RTI lag): the nonlinear MPC re-linearizes under
    # the trunk acceleration (the anterior head CoM makes the gravity stiffness depend on
    # a_x: d^2 tau / dq da_x = -m r_x), while the linear controller on the nonlinear plant
    # matches the linear loop to 0.2 %. At 0.1 m/s^2: tolerance 2 % (ours), measured <= 1 %.
    solver = pytest.importorskip('headneck_mpc.solver')
    from headneck_mpc.settings import untimed_settings
    settings = untimed_settings(feedback_budget_ms=float('inf'))
    assert settings.torque_reference == 'gravity'
    ctrl = solver.RtiController(settings, dyn)
    lin = LinearModel(dyn, settings.dt, settings.substeps)
    d = Multisine(2.0, periods=1, rms=0.1).samples(0.005)[:800]
    res = simulate(ctrl, dyn, d)
    assert res.completed
    y = closed_loop(lin, default_weights(), settings.horizon).simulate_fast(d)
    for i, k in enumerate(HEAD_SIGNALS):
        assert _rel_rms(res.signals[k], y[:, i]) < 0.02, k


def test_weights_validation():
    with pytest.raises(ValueError, match='control'):
        MpcWeights((1.0,) * 12, (0.0,) * 6, (1.0,) * 12)
    with pytest.raises(ValueError, match='unknown MPC weight'):
        MpcWeights.from_dict({'q_neck': 1.0})


def test_gravity_reference_keeps_upright_at_rest(model):
    # With u_ref = u_g upright rest is the equilibrium of the linear loop: zero response to
    # d = 0 (exactly, no constant forcing); with u_ref = 0 the constant input drives a sag.
    d = np.zeros((2000, 6))
    y_g = closed_loop(model, default_weights(), 25, 'gravity').simulate(d)
    y_0 = closed_loop(model, default_weights(), 25, 'zero').simulate(d)
    assert np.max(np.abs(y_g)) < 1e-12
    assert abs(y_0[-1, 2]) > 1e-3     # pitch offset after 10 s, rad


SOFT_SUBJECT = {'q_lower_pitch': 3.0e3, 'qd_lower_pitch': 2.5e4, 'qd_upper_pitch': 1.5e4,
                'tau_lower_pitch': 1.0e3, 'tau_upper_pitch': 3.0e1}
"""A soft subject (q_upper_pitch at the paper's 9.5e4): first-order fast path 36 % pitch VAF
against the RTI loop at 0.7 m/s^2."""

BOX_CORNERS = ((-1, -1, -1, -1, -1), (1, -1, -1, -1, 1), (-1, 1, 1, 1, 1), (1, 1, 1, 1, 1),
               (-1, 1, 1, -1, 1))
"""Corners of the fit's search box (log10 paper +- span, config/fit.yaml; signs per fitted
weight in DEFAULT_PARAMETERS order) whose loops are stable; 13 of the 32 corners are not
(spectral radius up to 1.036: the head falls in both loops)."""


def test_policy_hessian_matches_converged_mpc(dyn, model):
    # The KKT perturbation's second derivative d^2 u / d a_x^2 against central differences
    # of the converged SQP MPC (same OCP, cold start each call). Measured: equal to 1e-6
    # relative; tolerance 1e-3 relative (FD truncation at a_x = 0.1 m/s^2 is ~1e-4).
    converged = pytest.importorskip('headneck_mpc.converged')
    from dataclasses import replace
    from headneck_analysis.linearized import policy_hessian
    from headneck_analysis.mpc_adapter import default_settings, weight_fields
    w = MpcWeights.from_dict(SOFT_SUBJECT)
    s = replace(default_settings(timed=False), feedback_budget_ms=float('inf'),
                converged_tol=1e-12,
                **{a: tuple(v) for a, v in weight_fields(w).items()})
    conv = converged.ConvergedController(s, dyn)

    def u(ax):
        conv.reset()
        return conv.make_step(np.zeros(24), np.array([ax, 0, 0, 0, 0, 0]))

    h = 0.1
    fd2 = (u(h) + u(-h) - 2 * u(0.0)) / h ** 2
    gain, hess = policy_hessian(model, w, 25, active=[0, 3, 6, 9, 12])
    for j in (0, 3):   # the two pitch joints
        assert abs(hess[j, 12, 12] - fd2[j]) < 1e-3 * abs(fd2[j]), (j, hess[j, 12, 12], fd2[j])
    assert abs(fd2[0]) > 1e-4   # the term is there (N m s^4/m^2)


@pytest.mark.timeout(120)
def test_second_order_fast_path_matches_rti_over_the_search_box(dyn, model):
    # Over weight sets spanning the fit's search box, the fast path (second order)
    # and the nonlinear RTI closed loop agree to >= 99 % VAF on X_RH and head pitch, at the
    # fit's amplitude (0.7 m/s^2 RMS, 0.3-3 Hz, 5 s). Measured >= 99.97 % everywhere; the
    # first-order (LTI) path reaches only 57 % pitch at SOFT_SUBJECT here.
    pytest.importorskip('headneck_mpc.solver')
    from headneck_analysis.fitting import DEFAULT_PARAMETERS
    from headneck_analysis.linearized import PAPER_WEIGHTS
    from headneck_analysis.metrics import vaf
    from headneck_analysis.mpc_adapter import rti_controller, weight_fields
    from headneck_plant.neuromuscular import NeuromuscularTiming
    ctrl = rti_controller(dyn, timing=NeuromuscularTiming())     # the fast path has none
    d = Multisine(3.0, f_min=0.3, period=10.0, periods=1, rms=0.7, lines=12).samples(0.005)
    d = d[:1000]
    sets = [SOFT_SUBJECT] + [{p: PAPER_WEIGHTS[p] * 10 ** (1.5 * s)
                              for p, s in zip(DEFAULT_PARAMETERS, sg)} for sg in BOX_CORNERS]
    skip = 200   # leave out the first second (start-up from rest)
    for i, values in enumerate(sets):
        w = MpcWeights.from_dict(values)
        ctrl.set_weights(**{k: tuple(v) for k, v in weight_fields(w).items()})
        res = simulate(ctrl, dyn, d)
        assert res.completed and ctrl.stats.fallbacks == 0, values
        y = closed_loop(model, w, 25, channels=(0,)).simulate_fast(d, outputs=range(4))
        for j, k in enumerate(HEAD_SIGNALS):
            if k in ('x_rh', 'pitch'):
                v = vaf(res.signals[k][skip:], y[skip:, j])
                assert v >= 99.0, (values, k, v)
        if i == 0:   # the root cause: the first-order loop misses the MPC's curvature
            y1 = closed_loop(model, w, 25, order=1).simulate_fast(d, outputs=range(4))
            assert vaf(res.signals['pitch'][skip:], y1[skip:, 2]) < 90.0


def test_second_order_loop_rejects_uncovered_channels(model):
    cl = closed_loop(model, default_weights(), 25, channels=(0,))
    d = np.zeros((10, 6))
    d[:, 1] = 0.1
    with pytest.raises(ValueError, match='channels'):
        cl.simulate_fast(d)
    with pytest.raises(ValueError, match='channels'):
        cl.simulate(d)
