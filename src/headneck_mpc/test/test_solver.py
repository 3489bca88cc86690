"""Controller tests: the compiled RTI NMPC in closed loop with the plant (no ROS)."""

from dataclasses import replace

import numpy as np
import pytest

from headneck_plant.integrator import PlantIntegrator
from perturbation_player.signals import load_profile
from headneck_mpc.ocp import MpcConfigError, MpcSettings, paper_settings, prediction_dynamics
from headneck_mpc.simulate import run_closed_loop
from headneck_mpc.controller_stats import ControllerStats
from headneck_mpc.converged import ConvergedController
from headneck_mpc.qp_codegen import (
    HPIPM_ARG_MARKER, HPIPM_ITER_MARKER, patch_hpipm_source, SolverBuildError)
from headneck_mpc.solver import RtiController

pytestmark = pytest.mark.unit

DT = 0.005
SETTINGS = paper_settings(feedback_budget_ms=1e9)
"""The paper's weights (the assertions below describe their responses; the default weights
are run in test_default_weights.py) and no time budget in these functional tests: a loaded
test machine must not change results (the budget path is tested on its own with an injected
overrun)."""


@pytest.fixture(scope='module')
def dyn():
    return prediction_dynamics(SETTINGS)


@pytest.fixture(scope='module')
def rti(dyn):
    return RtiController(SETTINGS, dyn)


@pytest.fixture(scope='module')
def rti_hpipm(dyn):
    """The same OCP with ``qp_backend: hpipm``: every QP solved by HPIPM."""
    return RtiController(replace(SETTINGS, qp_backend='hpipm'), dyn)


def _fresh(controller):
    controller.reset()
    controller.stats = ControllerStats()   # counters per test (compiled controllers are shared)
    controller.set_weights(**{k: getattr(SETTINGS, k) for k in ('w_q', 'w_qd', 'w_tau')})
    controller.set_torque_reference(SETTINGS.torque_reference)
    return controller


@pytest.fixture()
def ctrl(rti):
    return _fresh(rti)


@pytest.fixture()
def ctrl_hpipm(rti_hpipm):
    return _fresh(rti_hpipm)


def _within_bounds(res, s: MpcSettings):
    tau_lo, tau_hi = s.torque_bounds()
    assert np.all(res.u >= tau_lo - 1e-9) and np.all(res.u <= tau_hi + 1e-9)
    lo, hi = s.state_bounds()
    xj = res.x[:, :12]
    assert np.all(xj >= lo) and np.all(xj <= hi), 'state bound violated'


@pytest.mark.parametrize('x_init', [
    [0.1, 0, 0, -0.1, 0, 0],          # sagittal flexion/extension (rad)
    [0.05, 0.1, 0.2, 0.05, -0.1, -0.2],  # 3D posture with roll and yaw
    [-0.2, 0.05, 0.0, 0.2, 0.0, 0.1],
])
def test_stabilizes_from_perturbed_initial_states(ctrl, dyn, x_init):
    x0 = np.zeros(24)
    x0[:6] = x_init
    x0[6:12] = 0.3 * np.sign(x0[:6])   # moving away from upright at 0.3 rad/s
    res = run_closed_loop(ctrl, dyn, x0, np.zeros((400, 6)))   # 2 s, trunk at rest
    _within_bounds(res, SETTINGS)
    q = res.x[:, :6]
    qd = res.x[:, 6:12]
    # The paper's weights make the lower joint slow (rate weight 1e4 > angle weight 7.4e3,
    # measured time constant ~5 s) and the upper joint fast: after 2 s the upper angles are
    # back within 0.02 rad, all rates below 0.05 rad/s, and the lower angles keep shrinking.
    assert np.all(np.abs(q[-1, 3:]) < 0.02), q[-1]
    assert np.all(np.abs(qd[-1]) < 0.05), qd[-1]
    lower = np.linalg.norm(q[:, :3], axis=1)
    assert lower[-1] < lower[200] < lower[0]
    assert ctrl.stats.fallbacks == 0 and ctrl.stats.status == 'ok'


@pytest.mark.parametrize('backend', ['riccati', 'hpipm'])
@pytest.mark.parametrize('profile', ['ap_0p3_1p2', 'ap_0p3_2p0', 'ap_0p3_4p0', 'ap_0p3_8p0'])
def test_stable_under_the_four_bandwidth_multisines(request, dyn, profile, backend):
    ctrl = request.getfixturevalue('ctrl' if backend == 'riccati' else 'ctrl_hpipm')
    d = load_profile(profile).samples(DT)
    d = d[400:1000]          # 3 s after the 2 s fade-in, full amplitude
    assert np.std(d[:, 0]) > 0.3   # the profile really perturbs (0.5 m/s^2 RMS)
    res = run_closed_loop(ctrl, dyn, np.zeros(24), d)
    _within_bounds(res, SETTINGS)
    assert np.all(np.isfinite(res.x))
    # stabilized: head pitch stays small (the run-stopping limit is 1.2 rad; responses of the
    # experiments are a few degrees); roll/yaw never excited by an AP perturbation
    assert np.max(np.abs(res.head_pitch)) < 0.2
    assert np.max(np.abs(res.x[:, [1, 2, 4, 5]])) < 1e-9
    assert np.std(res.head_pitch) > 1e-4    # and the perturbation does move the head
    assert ctrl.stats.fallbacks == 0 and ctrl.stats.qp_failures == 0
    if backend == 'riccati':
        # no bound binds in the paper's multisines: every tick is the Riccati solution
        assert ctrl.stats.qp_ticks == 0 and ctrl.stats.bound_active_ticks == 0
        return
    # every QP converged (HPIPM status 0) in few interior-point iterations (measured 2-3 with
    # mu0 = 1e4; 8 would mean the tuned barrier start does not fit the problem)
    its = np.array(ctrl.stats.qp_iter_history)[-len(d):]
    assert ctrl.stats.qp_ticks == len(d) + ctrl.stats.calls - len(d)
    assert ctrl.stats.qp_status == 0 and 1 <= its.max() <= 8


@pytest.mark.parametrize('rpy', [(0.0, 0.0, 0.0), (0.0, 0.2, 0.0), (0.1, -0.15, 0.3)])
def test_head_stays_upright_at_rest_with_the_gravity_torque_reference(ctrl, dyn, rpy):
    # Trunk at rest (upright or tilted by rpy, rad), head starting at q = 0: with the gravity
    # torque reference q = 0 is the MPC's equilibrium, so the head stays there. 10 s (2000
    # ticks); tolerance 1e-8 rad (round-off of the QP at tol 1e-6 keeps it ~1e-10).
    assert SETTINGS.torque_reference == 'gravity'
    x0 = np.zeros(24)
    x0[18:21] = rpy
    res = run_closed_loop(ctrl, dyn, x0, np.zeros((2000, 6)))
    assert np.max(np.abs(res.x[:, :12])) < 1e-8, np.max(np.abs(res.x[:, :12]), axis=0)
    u_g = ctrl.torque_reference(np.array(rpy))
    np.testing.assert_allclose(res.u[-1], u_g, atol=1e-6)
    assert ctrl.stats.fallbacks == 0


def test_zero_torque_reference_lets_the_head_sag(ctrl, dyn):
    # The paper's literal r = 0 with our anterior head CoM: q = 0 is not an equilibrium, the
    # head drifts (slow mode; measured 7.6e-3 rad of head pitch after 2 s) to an offset.
    ctrl.set_torque_reference('zero')
    res = run_closed_loop(ctrl, dyn, np.zeros(24), np.zeros((400, 6)))
    assert abs(res.head_pitch[-1]) > 1e-3, res.head_pitch[-1]
    assert abs(res.head_pitch[-1]) > abs(res.head_pitch[200]) > 1e-4   # still drifting
    with pytest.raises(MpcConfigError, match='torque_reference'):
        ctrl.set_torque_reference('upright')


def test_fallback_on_injected_failures_and_recovery(ctrl, dyn):
    plant = PlantIntegrator(dyn)
    x = np.zeros(24)
    x[0] = 0.1
    d = np.zeros(6)
    start = ctrl.stats.fallback_shifted
    plans = []
    for k in range(60):
        if k == 20:
            ctrl.inject_fault('qp_failure', 2)
            ctrl.inject_fault('nonfinite')
            ctrl.inject_fault('budget')
            plans.append(ctrl.last_solution[1].copy())   # plan of tick 19
        u = ctrl.make_step(x, d)
        assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 20.0)
        if 20 <= k < 24:
            assert ctrl.stats.status in ('qp_failed', 'nonfinite', 'budget')
            # the shifted previous plan: tick 19's plan advanced by k - 19
            np.testing.assert_array_equal(u, plans[0][k - 19])
        if k >= 25:
            assert ctrl.stats.status == 'ok'
        ctrl.prepare()
        x = plant.step(x, u, d)
    assert ctrl.stats.fallback_shifted - start == 4
    assert ctrl.stats.relaxed_ticks > 0     # state bounds were dropped after the QP failure
    assert abs(x[0]) < 0.1 and abs(x[6]) < 0.05   # loop survived and still stabilizes


def test_planned_torque_follows_the_plan_and_its_age(ctrl):
    x = np.zeros(24)
    x[0] = 0.05
    assert ctrl.planned_torque(1) is None            # no plan before the first step
    u = ctrl.make_step(x, np.zeros(6))
    us = ctrl.last_solution[1]
    np.testing.assert_array_equal(ctrl.planned_torque(0), u)
    for k in (1, 5, len(us) - 1):
        np.testing.assert_array_equal(ctrl.planned_torque(k), np.clip(us[k], -20.0, 20.0))
    assert ctrl.planned_torque(len(us)) is None and ctrl.planned_torque(-1) is None
    ctrl.prepare()
    ctrl.inject_fault('qp_failure')                  # answered from the plan, now 1 tick old
    u1 = ctrl.make_step(x, np.zeros(6))
    np.testing.assert_array_equal(u1, us[1])
    np.testing.assert_array_equal(ctrl.planned_torque(1), us[2])
    assert ctrl.planned_torque(len(us) - 1) is None


def test_zero_torque_when_no_plan_left(ctrl):
    x = np.zeros(24)
    ctrl.inject_fault('qp_failure')   # first call: no previous plan
    u = ctrl.make_step(x, np.zeros(6))
    np.testing.assert_array_equal(u, np.zeros(6))
    assert ctrl.stats.status == 'qp_failed' and ctrl.stats.fallback_zero >= 1
    u = ctrl.make_step(x, np.zeros(6))
    assert ctrl.stats.status == 'ok'


def test_weights_are_runtime_parameters(ctrl):
    fn_before = (ctrl._prepare_fn, ctrl._feedback_fn)
    x = np.zeros(24)
    x[3] = 0.1
    u1 = ctrl.make_step(x, np.zeros(6))
    ctrl.reset()
    ctrl.set_weights(w_tau=[3.0e3, 3.0e3, 3.0e3, 9.8e2, 9.8e2, 9.8e2])   # 10x torque weight
    u2 = ctrl.make_step(x, np.zeros(6))
    assert (ctrl._prepare_fn, ctrl._feedback_fn) == fn_before   # same compiled code
    assert abs(u2[3]) < abs(u1[3]) * 0.9     # costlier torque -> smaller corrective torque
    with pytest.raises(ValueError, match='w_foo'):
        ctrl.set_weights(w_foo=[1.0] * 6)


def test_bad_inputs_are_rejected_with_names(ctrl):
    with pytest.raises(ValueError, match='x: expected 24'):
        ctrl.make_step(np.zeros(12), np.zeros(6))
    with pytest.raises(ValueError, match='non-finite'):
        ctrl.make_step(np.full(24, np.nan), np.zeros(6))
    with pytest.raises(ValueError, match='d_preview'):
        ctrl.make_step(np.zeros(24), np.zeros(6), np.zeros((3, 6)))


def test_preview_equal_to_held_perturbation_gives_the_same_torque(ctrl_hpipm):
    # Same QP, same solver (a preview always goes to HPIPM): equal to round-off.
    ctrl = ctrl_hpipm
    x = np.zeros(24)
    x[0] = 0.05
    d = np.array([0.5, 0, 0, 0, 0, 0])
    u_held = ctrl.make_step(x, d)
    ctrl.reset()
    u_prev = ctrl.make_step(x, d, np.tile(d, (SETTINGS.horizon, 1)))
    np.testing.assert_allclose(u_prev, u_held, rtol=0, atol=1e-12)
    ctrl.reset()
    ramp = np.tile(d, (SETTINGS.horizon, 1)) * np.linspace(1, 3, SETTINGS.horizon)[:, None]
    assert np.max(np.abs(ctrl.make_step(x, d, ramp) - u_held)) > 1e-3   # preview is used


def test_rti_agrees_with_converged_closed_loop(rti, dyn):
    """RTI (one GN-SQP step per tick) vs the OCP solved to convergence at every tick.

    Tolerance 1 % of the RMS of head pitch and head x over 1 s of the 0.3-8 Hz multisine:
    RTI tracks the converged solution with an error of order of the change of the problem per
    tick (measured about 0.2 %; a prototype of this OCP measured 0.1 % in RMS pitch)."""
    conv = ConvergedController(SETTINGS, dyn, rti=None)
    d = load_profile('ap_0p3_8p0').samples(DT)[400:600]
    rti.reset()
    x0 = np.zeros(24)
    x0[0] = 0.02
    a = run_closed_loop(rti, dyn, x0, d)
    b = run_closed_loop(conv, dyn, x0, d)

    def rms(v):
        return float(np.sqrt(np.mean(v ** 2)))

    for name in ('head_pitch', 'head_x'):
        ra, rb = getattr(a, name), getattr(b, name)
        assert rms(ra - rb) <= 0.01 * rms(rb), name
    assert np.max(np.abs(a.u - b.u)) < 0.05 * np.max(np.abs(b.u))


def test_sqp_converged_matches_ipopt(dyn):
    """Two independent solvers of the same NLP agree to their tolerances (1e-6 N m)."""
    x = np.zeros(24)
    x[:6] = [0.1, 0.05, -0.05, -0.1, 0.02, 0.03]
    x[6:12] = [0.5, -0.2, 0.1, -0.4, 0.1, 0.0]
    d = np.array([1.0, 0.0, 0.5, 0.0, 0.2, 0.0])
    sqp = ConvergedController(SETTINGS, dyn)
    ipopt = ConvergedController(SETTINGS, dyn, method='ipopt')
    u_sqp = sqp.make_step(x, d)
    u_ipopt = ipopt.make_step(x, d)
    assert ipopt.stats.status == 'ok'
    np.testing.assert_allclose(u_sqp, u_ipopt, rtol=0, atol=1e-6)


def test_hpipm_source_patch_is_checked():
    with pytest.raises(SolverBuildError, match='unexpected layout'):
        patch_hpipm_source('int main(void) { return 0; }')
    src = (HPIPM_ARG_MARKER + HPIPM_ITER_MARKER)
    out = patch_hpipm_source(src)
    assert 'dual_gap_max' in out and 't0_init' in out and 'headneck_hpipm_iter =' in out


def test_head_in_space_output_term_keeps_the_head_upright_in_the_world(ctrl, dyn):
    """Trunk pitched forward 0.1 rad at rest: without the optional output term the MPC holds
    the joints near 0 (head pitched 0.1 rad in the world); with a head-in-space weight it
    extends the neck so that the head pitch in the world shrinks (runtime weight, no
    recompilation)."""
    x0 = np.zeros(24)
    x0[19] = 0.1        # trunk rpy pitch, rad
    d = np.zeros((300, 6))

    def world_pitch(res):
        rel = res.head_pitch[-1]
        return rel + 0.1   # trunk pitch + head pitch relative to trunk (sagittal plane)

    ctrl.reset()
    off = run_closed_loop(ctrl, dyn, x0, d)
    ctrl.reset()
    ctrl.set_weights(w_head_pitch_world=1e6, wn_head_pitch_world=1e6)
    on = run_closed_loop(ctrl, dyn, x0, d)
    ctrl.set_weights(w_head_pitch_world=0.0, wn_head_pitch_world=0.0)
    assert abs(world_pitch(on)) < 0.5 * abs(world_pitch(off))
    assert ctrl.stats.fallbacks == 0


def test_generated_code_matches_the_interpreted_functions(ctrl, dyn):
    """The compiled preparation/feedback (generated C, patched HPIPM options) and the same
    CasADi functions evaluated by CasADi itself agree to round-off (1e-12 N m) over 5 ticks."""
    interp = RtiController(SETTINGS, dyn, compiled=False)
    x = np.zeros(24)
    x[:6] = [0.1, 0.02, -0.03, -0.05, 0.01, 0.02]
    d = np.array([0.5, 0.1, 0.0, 0.0, 0.0, 0.2])
    plant = PlantIntegrator(dyn)
    for _ in range(5):
        u_c = ctrl.make_step(x, d)
        u_i = interp.make_step(x, d)
        np.testing.assert_allclose(u_c, u_i, rtol=0, atol=1e-12)
        ctrl.prepare()
        interp.prepare()
        x = plant.step(x, u_c, d)


def _pulse(amplitude: float, ticks: int, n: int = 400) -> np.ndarray:
    """Trunk acceleration pulse (m/s^2, forward) of ``ticks`` ticks starting at tick 50."""
    d = np.zeros((n, 6))
    d[50:50 + ticks, 0] = amplitude
    return d


@pytest.mark.parametrize('case', ['bounds_never_bind', 'torque_bounds_bind'])
def test_riccati_and_hpipm_backends_give_the_same_torques(ctrl, ctrl_hpipm, dyn, case):
    """The two feedback phases solve the same QP: the torques of whole closed loops agree to
    1e-6 N m on every tick. Bound-free ticks: the Riccati solution is exact and HPIPM's is
    interior-point accurate (measured 3e-9 N m); ticks where a bound would be violated are
    HPIPM's in both. The pulse (25 m/s^2 for 0.1 s, measured: torque at +-20 N m on 20
    ticks, head pitch 0.2 rad at most, recovering) makes the torque bounds bind."""
    if case == 'bounds_never_bind':
        d = load_profile('ap_0p3_4p0').samples(DT)[400:1200]
    else:
        d = _pulse(25.0, 20)
    a = run_closed_loop(ctrl, dyn, np.zeros(24), d)
    b = run_closed_loop(ctrl_hpipm, dyn, np.zeros(24), d)
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-6)
    at_bound = int(np.sum(np.abs(a.u) >= 20.0 - 1e-9))
    assert ctrl.stats.fallbacks == 0 and ctrl_hpipm.stats.fallbacks == 0
    assert ctrl_hpipm.stats.qp_ticks == len(d)
    if case == 'bounds_never_bind':
        assert at_bound == 0 and ctrl.stats.qp_ticks == 0
    else:
        assert at_bound >= 10, at_bound
        # the Riccati backend fell back to the QP exactly on the ticks a bound would bind
        assert ctrl.stats.bound_active_ticks == ctrl.stats.qp_ticks >= at_bound
        assert abs(a.head_pitch[-1]) < abs(a.head_pitch).max()      # recovering


def test_policy_is_the_plan_with_the_riccati_gains(ctrl, dyn):
    """policy(): u[0] is the torque answered, x[0] the measured joint state, and K_0 the exact
    sensitivity of that torque to the measured state (the bound-free QP is linear in it)."""
    assert ctrl.policy() is None
    x = np.zeros(24)
    x[0], x[6] = 0.05, 0.1
    d = np.array([0.5, 0, 0, 0, 0, 0])
    ctrl.make_step(x, d)
    ctrl.prepare()
    saved = (ctrl._w.copy(), ctrl._b.copy())       # the prepared linearization point
    u = ctrl.make_step(x, d)
    pol = ctrl.policy()
    assert pol is not None and pol.age == 0
    assert pol.u.shape == (SETTINGS.horizon, 6) and pol.K.shape == (SETTINGS.horizon, 6, 12)
    assert pol.x.shape == (SETTINGS.horizon + 1, 12)
    np.testing.assert_array_equal(pol.u[0], u)
    np.testing.assert_allclose(pol.x[0], x[:12], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(pol.torque(0, x[:12]), u)
    assert pol.torque(SETTINGS.horizon, x[:12]) is None and pol.torque(-1, x[:12]) is None
    rng = np.random.default_rng(1)
    dx = 1e-3 * rng.standard_normal(12)
    ctrl._w[:], ctrl._b[:] = saved                 # same QP data, another measured state
    ctrl._prepared = True
    x2 = x.copy()
    x2[:12] += dx
    u2 = ctrl.make_step(x2, d)
    assert ctrl.stats.qp_ticks == 0                # both answered by the Riccati path
    np.testing.assert_allclose(u2 - u, pol.K[0] @ dx, rtol=0, atol=1e-10)
    # the gains stabilize: the upper-pitch torque opposes an upper-pitch deviation
    assert pol.K[0][3, 3] < 0
    # a fallback ages the policy
    ctrl.prepare()
    ctrl.inject_fault('qp_failure')
    ctrl.make_step(x2, d)
    assert ctrl.policy().age == 1


def test_make_step_without_prepare_linearizes_again(ctrl):
    """A feedback phase never reuses the QP data of a linearization another step used up."""
    x = np.zeros(24)
    x[3] = 0.05
    d = np.zeros(6)
    ctrl.make_step(x, d)
    ctrl.prepare()
    ctrl.make_step(x, d)
    assert not ctrl._prepared
    calls = []
    original = ctrl._run_prepare
    ctrl._run_prepare = lambda: (calls.append(1), original())[1]
    try:
        ctrl.make_step(x, d)                # no prepare() in between
    finally:
        del ctrl._run_prepare
    assert calls == [1]


def test_qp_backend_setting_is_validated():
    from headneck_mpc.ocp import settings_from_dict
    assert settings_from_dict({'qp_backend': 'hpipm'}).qp_backend == 'hpipm'
    with pytest.raises(MpcConfigError, match='mpc.qp_backend'):
        settings_from_dict({'qp_backend': 'osqp'})


def test_a_non_finite_riccati_solution_goes_to_the_qp(ctrl):
    """NaN in the Riccati gains (a broken preparation) must not pass the bound check (fmax
    skips NaN): the tick is solved by HPIPM instead, with a finite result."""
    x = np.zeros(24)
    x[3] = 0.05
    d = np.zeros(6)
    ctrl.make_step(x, d)
    ctrl.prepare()
    ctrl._prep.res[5][7] = np.nan                  # one gain entry of the preparation
    ctrl._prepared = True
    u = ctrl.make_step(x, d)
    assert ctrl.stats.bound_active_ticks == 1 and ctrl.stats.qp_ticks == 1
    assert ctrl.stats.status == 'ok' and np.all(np.isfinite(u))


def test_loading_the_compiled_controller_keeps_ieee_denormals(rti):
    """The preparation's math flags must not switch the process to flush-to-zero (what
    -ffast-math's crtfastmath.o does on load): the plant in the same process relies on IEEE
    arithmetic."""
    assert rti is not None
    assert np.float64(1e-310) * 0.5 != 0.0


def test_policy_base_input_gains_are_the_perturbation_sensitivity(ctrl):
    """Kb_0 is the exact sensitivity of the answered torque to the measured base input: the
    same prepared QP answered for another perturbation d changes u by Kb_0 (b2 - b)."""
    x = np.zeros(24)
    x[3], x[9] = 0.03, -0.1
    d = np.array([0.5, 0, 0, 0, 0, 0])
    ctrl.make_step(x, d)
    ctrl.prepare()
    saved = (ctrl._w.copy(), ctrl._b.copy())
    u = ctrl.make_step(x, d)
    pol = ctrl.policy()
    assert pol.Kb.shape == (SETTINGS.horizon, 6, 9)
    b = ctrl.base_inputs(x, d)[0].copy()
    np.testing.assert_array_equal(pol.b_plan, b)
    d2 = np.array([0.8, 0.0, -0.2, 0.0, 0.3, 0.0])
    b2 = ctrl.base_inputs(x, d2)[0].copy()
    ctrl._w[:], ctrl._b[:] = saved
    ctrl._prepared = True
    u2 = ctrl.make_step(x, d2)
    assert ctrl.stats.qp_ticks == 0
    np.testing.assert_allclose(u2 - u, pol.Kb[0] @ (b2 - b), rtol=0, atol=1e-10)
    np.testing.assert_allclose(pol.torque(0, x[:12], b2), u2, rtol=0, atol=1e-10)
    assert np.max(np.abs(pol.Kb[0])) > 1e-3           # the perturbation does move the torque
