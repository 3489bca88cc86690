"""Physics checks of the plant dynamics and its integrator (no ROS, no other engine).

- Energy of the free, undamped system with a fixed trunk is conserved by PlantIntegrator.
- Small-angle planar (pitch-only) case against a hand-derived double-pendulum linearization.
- Roll/yaw decouple from pitch at q = 0 (sagittal symmetry of the body).
- RK4 with the configured substeps is stable on the stiffest (damped) mode, and the check
  catches an unstable choice.
"""

from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from headneck_common.conventions import STATE_Q, STATE_QD, STATE_RPY_BASE
from headneck_plant.dynamics import Dynamics, resting_base_input
from headneck_plant.integrator import IntegratorSettings, PlantIntegrator
from headneck_plant.model import BodyModel, load_body, Passive

pytestmark = pytest.mark.unit

CONFIG = Path(__file__).resolve().parents[3] / 'config' / 'body_50th_male.yaml'
PITCH = [0, 3]              # lower_pitch, upper_pitch (conventions.JOINT_NAMES)
ROLL_YAW = [1, 2, 4, 5]


def _body() -> BodyModel:
    return load_body(CONFIG)


def _linearization(dyn: Dynamics, b: np.ndarray):
    """Equilibrium torque tau0 at q = qd = 0 (qdd = 0: the head CoM lies forward of the joints,
    so q = 0 needs a holding torque) and the Jacobians d qdd/dq, d qdd/dqd there."""
    q, qd, tau = ca.SX.sym('q', 6), ca.SX.sym('qd', 6), ca.SX.sym('tau', 6)
    qdd = dyn.forward(q, qd, tau, b)
    jac = ca.Function('qdd_jacobian', [q, qd, tau], [ca.jacobian(qdd, q), ca.jacobian(qdd, qd)])
    zero = np.zeros(6)
    tau0 = np.asarray(dyn.bias(zero, zero, b)).ravel()
    assert np.max(np.abs(dyn.forward_dynamics(zero, zero, tau0, b))) < 1e-12
    jq, jqd = (np.asarray(v) for v in jac(zero, zero, tau0))
    return tau0, jq, jqd


# ---------------------------------------------------------------------------------------------
# Energy


HANGING_Q0 = np.array([0.5, 0.2, 0.0, -0.4, 0.15, 0.0])
"""rad, released at rest; measured to stay within the default limits over 10 s (max |q| =
0.50, 0.33, 0.17, 1.00, 0.67, 1.04 rad against 1.2 / 0.9 / 1.4)."""
ENERGY_BOUND = 1e-6
"""Max |E(t) - E(0)| over 10 s relative to the swing energy E(0) - V_min (stricter than the
acceptance bound of 1e-4 of |E(0)|). Measured 1.1e-8 with substeps 2 (RK4 error ~ h^4); our
bound keeps a 100x margin for other platforms' round-off yet fails for a 1st-order or wrong
scheme."""


def test_energy_conserved_hanging_pendulum_fixed_trunk():
    """The upright pendulum falls over its limits when free, so the test turns the fixed trunk
    upside down (rpy = (pi, 0, 0), d = 0): in the trunk frame the proper acceleration is then
    s = (0, 0, -g), i.e. gravity flipped, and the links hang and swing boundedly. Potential
    energy in the trunk frame: V = sum_i m_i s . r_i = -m_i g z_i (= -``energy().potential``)."""
    body = _body()
    dyn = Dynamics(body)
    settings = IntegratorSettings()
    integrator = PlantIntegrator(dyn, settings)
    x = np.zeros(24)
    x[STATE_RPY_BASE] = [np.pi, 0.0, 0.0]
    x[STATE_Q] = HANGING_Q0
    assert np.allclose(dyn.base_input(x, np.zeros(6)).full().ravel()[:3],
                       [0.0, 0.0, -body.gravity], atol=1e-12)

    def total(xk: np.ndarray) -> float:
        kinetic, potential = dyn.energy(xk[STATE_Q], xk[STATE_QD])
        return float(kinetic) - float(potential)

    n_steps = round(10.0 / settings.dt)
    e0 = total(x)
    v_min = -float(dyn.energy(np.zeros(6), np.zeros(6))[1])   # hanging straight down
    drift, q_abs = 0.0, np.zeros(6)
    for _ in range(n_steps):
        x = integrator.step(x, np.zeros(6), np.zeros(6))
        drift = max(drift, abs(total(x) - e0))
        q_abs = np.maximum(q_abs, np.abs(x[STATE_Q]))
    swing = e0 - v_min
    print(f'energy drift over 10 s: {drift / swing:.3e} of the swing energy ({swing:.4f} J), '
          f'{drift / abs(e0):.3e} of |E0| ({e0:.4f} J); max |q| {np.round(q_abs, 3)}')
    assert swing > 0.5                 # J: a real swing, not a system at rest
    assert np.all(q_abs < np.asarray(body.limits.q_max))
    assert drift / swing < ENERGY_BOUND
    assert drift / abs(e0) < 1e-4      # the acceptance bound


# ---------------------------------------------------------------------------------------------
# Small-angle planar case


def _planar_hand_model(body: BodyModel):
    """M0, K0 (2x2, pitch angles theta1 (joint 1), theta2 (joint 2, relative)) and the holding
    torque of the planar double pendulum linearized about upright, derived by hand from the
    parts (rod 1 on link 1; rod 2 and head on link 2), each a mass m with CoM (cx, cz) in its
    link's x-z plane and pitch inertia Iyy about its CoM.

    Link 1 part: r = Ry(t1) c -> V = g m (-cx sin t1 + cz cos t1).
    Link 2 part: r = Ry(t1) (0, L1) + Ry(t1 + t2) c, so at 0 (phi = t1 + t2):
      V'' : d2V/dt1^2 = -g m (L1 + cz), d2V/dt1dt2 = d2V/dt2^2 = -g m cz,
      v = (L1 t1' + cz phi', -cx phi'), T = m |v|^2 / 2 + Iyy phi'^2 / 2.
    K0 = -d2V/dq2 (destabilizing stiffness), M0 qdd = K0 dq about the held equilibrium;
    holding torque = dV/dq = -g m cx (per part, on every joint below it).
    """
    g, l1 = body.gravity, body.link1.length
    parts1 = [(body.link1.mass, 0.0, 0.5 * body.link1.length,
               body.link1.mass * (3 * body.link1.radius ** 2 + body.link1.length ** 2) / 12)]
    parts2 = [(body.rod2.mass, 0.0, 0.5 * body.rod2.length,
               body.rod2.mass * (3 * body.rod2.radius ** 2 + body.rod2.length ** 2) / 12),
              (body.head.mass, body.head.com[0], body.head.com[2], body.head.inertia[1])]
    assert body.head.com[1] == 0.0, 'planar derivation needs the head CoM in the x-z plane'
    m0, k0, hold = np.zeros((2, 2)), np.zeros((2, 2)), np.zeros(2)
    for m, cx, cz, iyy in parts1:
        m0[0, 0] += m * (cx * cx + cz * cz) + iyy
        k0[0, 0] += g * m * cz
        hold[0] += -g * m * cx
    for m, cx, cz, iyy in parts2:
        r2 = cx * cx + cz * cz
        m0 += m * np.array([[l1 * l1 + 2 * l1 * cz + r2, l1 * cz + r2], [l1 * cz + r2, r2]])
        m0 += iyy * np.ones((2, 2))
        k0 += g * m * np.array([[l1 + cz, cz], [cz, cz]])
        hold += -g * m * cx
    return m0, k0, hold


def test_planar_small_angle_matches_hand_linearization():
    body = _body()
    dyn = Dynamics(body)
    b = resting_base_input(body)
    tau0, jq, jqd = _linearization(dyn, b)
    m0, k0, hold = _planar_hand_model(body)
    # tolerance 1e-10 relative: both sides are a few dozen floating-point operations
    np.testing.assert_allclose(tau0[PITCH], hold, rtol=1e-10)
    np.testing.assert_allclose(np.asarray(dyn.mass_matrix(np.zeros(6)))[np.ix_(PITCH, PITCH)],
                               m0, rtol=1e-10)
    ours = jq[np.ix_(PITCH, PITCH)]
    hand = np.linalg.solve(m0, k0)
    np.testing.assert_allclose(ours, hand, rtol=1e-10, atol=1e-10 * np.max(np.abs(hand)))
    ev_ours = np.sort(np.linalg.eigvals(ours).real)
    ev_hand = np.sort(np.linalg.eigvals(hand).real)
    print(f'eig(M0^-1 K0) hand {ev_hand} 1/s^2, ours (pitch block of d qdd/dq) {ev_ours}; '
          f'rel diff {np.max(np.abs(ev_ours - ev_hand) / np.abs(ev_hand)):.1e}')
    np.testing.assert_allclose(ev_ours, ev_hand, rtol=1e-10)
    assert np.all(ev_hand > 0.0)       # inverted pendulum: both pitch modes unstable
    assert np.max(np.abs(jqd)) < 1e-12  # no velocity terms at rest without damping


def test_roll_yaw_decouple_from_pitch_at_upright():
    """Mirror symmetry about the sagittal (x-z) plane: at q = 0 pitch (even) and roll/yaw (odd)
    neither share inertia nor stiffness, and the holding torque has no roll/yaw part."""
    body = _body()
    dyn = Dynamics(body)
    tau0, jq, _ = _linearization(dyn, resting_base_input(body))
    mass = np.asarray(dyn.mass_matrix(np.zeros(6)))
    scale_j, scale_m = np.max(np.abs(jq)), np.max(np.abs(mass))
    assert np.max(np.abs(tau0[ROLL_YAW])) < 1e-14
    assert np.max(np.abs(mass[np.ix_(PITCH, ROLL_YAW)])) < 1e-14 * scale_m
    assert np.max(np.abs(jq[np.ix_(PITCH, ROLL_YAW)])) < 1e-12 * scale_j
    assert np.max(np.abs(jq[np.ix_(ROLL_YAW, PITCH)])) < 1e-12 * scale_j
    # and the coupling is real away from q = 0 (the check can fail)
    q = np.array([0.3, 0.2, 0.1, 0.2, 0.1, 0.1])
    assert np.max(np.abs(np.asarray(dyn.mass_matrix(q))[np.ix_(PITCH, ROLL_YAW)])) > 1e-4


# ---------------------------------------------------------------------------------------------
# Integrator stability on the stiffest mode


DAMPING = 0.5
"""N m s/rad on every joint (an example value, ours); the default body has none."""


def _rk4_amplification(z: np.ndarray) -> np.ndarray:
    """RK4 stability function R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 (one substep)."""
    return 1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24


def _joint_system(body: BodyModel):
    """Linearized joint dynamics A (12x12) about the held upright equilibrium, its eigenvalues
    (1/s), the holding torque and the PlantIntegrator's discrete joint Jacobian (12x12)."""
    dyn = Dynamics(body)
    b = resting_base_input(body)
    tau0, jq, jqd = _linearization(dyn, b)
    a = np.block([[np.zeros((6, 6)), np.eye(6)], [jq, jqd]])
    return dyn, a, np.linalg.eigvals(a), tau0


def _step_jacobian(integrator: PlantIntegrator, tau0: np.ndarray) -> np.ndarray:
    x = ca.SX.sym('x', 24)
    jac = ca.Function('step_jac', [x], [ca.jacobian(integrator.function(x, tau0, 0), x)])
    return np.asarray(jac(np.zeros(24)))[:12, :12]


def _check_stable(lam: np.ndarray, settings: IntegratorSettings) -> float:
    """Max |R(h lambda)|^substeps over the physically stable modes (Re lambda < 0); the
    integrator is stable on them iff this is < 1."""
    h = settings.dt / settings.substeps
    stable = lam[lam.real < 0]
    return float(np.max(np.abs(_rk4_amplification(h * stable))) ** settings.substeps)


def _max_stable_step(lam: complex) -> float:
    """Largest RK4 step h (s) with |R(h lambda)| <= 1 for one mode (bisection)."""
    lo, hi = 0.0, 10.0 / abs(lam)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if abs(_rk4_amplification(mid * lam)) <= 1.0 else (lo, mid)
    return lo


@pytest.mark.parametrize('rod_radius', [None, 0.01])
def test_rk4_stable_on_stiffest_mode(rod_radius):
    """Default body with joint damping: the stiffest (yaw) mode is stable with the configured
    substeps. A thin lower rod (radius 0.01 m: tiny axial inertia, eigenvalue ~ -6.6e3 /s, a
    known pitfall: a fast, damped yaw mode that RK4 at 5 ms cannot follow) must be flagged as
    unstable at 5 ms / 2 substeps, and the flag must be real: the integrator's own Jacobian then
    amplifies by far more than any physical mode."""
    body = replace(_body(), passive=Passive(damping=(DAMPING,) * 6))
    if rod_radius is not None:
        body = replace(body, link1=replace(body.link1, radius=rod_radius))
    settings = IntegratorSettings()
    dyn, a, lam, tau0 = _joint_system(body)
    stiff = lam[np.argmax(np.abs(lam))]
    h = settings.dt / settings.substeps
    amp = _check_stable(lam, settings)
    h_max = _max_stable_step(stiff)
    print(f'rod radius {rod_radius}: stiffest eigenvalue {stiff:.1f} 1/s, h {h * 1e3:.2f} ms, '
          f'max stable h {h_max * 1e3:.3f} ms, max |R|^n over stable modes {amp:.4f}')

    # the theory describes the code: the discrete joint Jacobian of PlantIntegrator at the
    # equilibrium is exactly R(hA)^substeps (RK4 on x' = f(x), f(x0) = 0); 1e-9: round-off
    jac = _step_jacobian(PlantIntegrator(dyn, settings), tau0)
    ha = h * a
    r_ha = np.eye(12) + ha + ha @ ha / 2 + ha @ ha @ ha / 6 + ha @ ha @ ha @ ha / 24
    expected = np.linalg.matrix_power(r_ha, settings.substeps)
    np.testing.assert_allclose(jac, expected, atol=1e-9 * np.max(np.abs(expected)))
    growth = np.max(np.abs(np.linalg.eigvals(jac)))          # per tick, numerical
    physical = np.exp(settings.dt * np.max(lam.real))        # per tick, true
    if rod_radius is None:
        assert amp < 1.0
        assert h < h_max
        assert growth == pytest.approx(physical, rel=1e-4)   # only the physical instability
    else:
        assert amp > 1.0
        assert h > h_max
        assert growth > 10.0 * physical


# ---------------------------------------------------------------------------------------------
# Compiled plant step


def test_compiled_step_identical_to_sx():
    """PlantIntegrator(compiled=True) (C via Function.buffer()) against the SX step on random
    states, torques and perturbations: the acceptance bound is 1e-14 relative (measured 0.0, the
    C step is compiled without FMA contraction)."""
    body = _body()
    dyn = Dynamics(body)
    sx, c = PlantIntegrator(dyn), PlantIntegrator(dyn, compiled=True)
    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(200):
        x = np.zeros(24)
        x[0:6] = rng.uniform(-1.0, 1.0, 6) * np.array([1.2, 0.9, 1.4] * 2)
        x[6:24] = rng.uniform(-2.0, 2.0, 18)
        tau, d = rng.uniform(-20.0, 20.0, 6), rng.uniform(-5.0, 5.0, 6)
        ref = sx.step(x, tau, d)
        out = c.step(x, tau, d)
        assert out is not c.step(x, tau, d)      # a new array each call
        worst = max(worst, float(np.max(np.abs(out - ref) / np.maximum(np.abs(ref), 1.0))))
    assert worst <= 1e-14
    with pytest.raises(ValueError, match='tau: expected 6'):
        c.step(np.zeros(24), np.zeros(5), np.zeros(6))


def test_newton_euler_bias_and_inverse_equal_the_tmt_terms():
    """The recursive Newton-Euler evaluation (used by forward and the MPC's Jacobians) equals
    the TMT bias T^T M (convective + base) terms, and inverse(forward(tau)) = tau, to
    round-off over random 3D states on a rotating, accelerating trunk, with passive terms."""
    body = replace(_body(), passive=Passive(stiffness=(2.0,) * 6, damping=(0.3,) * 6,
                                            neutral=(0.05,) * 6))
    dyn = Dynamics(body)
    rng = np.random.default_rng(7)
    worst_bias = worst_inv = 0.0
    for _ in range(300):
        q = rng.uniform([-1.2, -0.9, -1.4] * 2, [1.2, 0.9, 1.4] * 2)
        qd = rng.uniform(-5.0, 5.0, 6)
        tau = rng.uniform(-20.0, 20.0, 6)
        b = np.concatenate([rng.uniform(-20.0, 20.0, 3), rng.uniform(-3.0, 3.0, 3),
                            rng.uniform(-50.0, 50.0, 3)])
        h = np.asarray(dyn.bias(q, qd, b)).ravel()
        h_tmt = np.asarray(dyn.bias_tmt(q, qd, b)).ravel()
        worst_bias = max(worst_bias, np.max(np.abs(h - h_tmt)) / np.max(np.abs(h_tmt)))
        qdd = dyn.forward_dynamics(q, qd, tau, b)
        tau_back = np.asarray(dyn.inverse(q, qd, qdd, b)).ravel()
        worst_inv = max(worst_inv, np.max(np.abs(tau_back - tau)) / np.max(np.abs(tau)))
    assert worst_bias < 1e-12, worst_bias
    assert worst_inv < 1e-10, worst_inv
