"""MPC weights and torque bounds that scale with the body (ROS-free).

The weights of config/mpc.yaml were fitted for one body, the *reference body*
(``MpcSettings.reference_body``, default body_50th_male.yaml). :func:`settings_for_body` carries
them to another body (``MpcSettings.body_scaling: similar``, the default) so that its closed
loop keeps the reference's damping ratio and its natural frequency relative to the body's own
gravitational pendulum frequency. ``body_scaling: none`` uses the settings as given; the
reference body itself always gets its settings unchanged (the same object).

The rule (docs/science.md, "Bodies: a controller that scales with the body"):

1. **Similarity.** Linearized upright with the trunk at rest, the joint dynamics are
   M qdd = G q + tau (M the mass matrix, G = -dh/dq the gravitational stiffness, N m/rad,
   both without passive elements). The body's pendulum frequency omega_0 (rad/s) is the square
   root of the smallest positive eigenvalue of M^-1 G of the two pitch joints (the slowest
   falling mode of the head-neck in the sagittal plane). With the time scale
   c = omega_0,ref / omega_0 and the torque scale s_j of joint j (s_j = G_jj / G_jj,ref on the
   pitch and roll joints, M_jj / (c^2 M_jj,ref) on the yaw joints, which carry no gravity),
   a body whose M and G are those of the reference times s (and c^2 for M) obeys the
   reference's equations in the time t / c and the torque tau / s. The LSQ cost is then the
   reference's for angle weights unchanged, rate weights times c^2 and torque weights divided
   by s_j^2; the torque bounds scale by s_j. For a geometrically scaled body (masses km,
   lengths kl) s_j = km kl (the m g l of every joint) and c^2 = kl.
2. **Horizon correction.** The horizon is fixed in seconds (N dt), not in units of 1/omega_0,
   and the slowest mode of the weights fitted without timing depends on it steeply (measured:
   one step of the 25 moves that mode's omega_n / omega_0 by 11-21 % on the p05 and p95
   bodies). Two common
   factors, alpha on every torque weight and beta on every rate weight (stage and terminal),
   are solved for so that the
   slowest closed-loop pole of the pitch joints of the body's own prediction model, divided by
   omega_0, equals the reference's pole divided by omega_0,ref (damping ratio and relative
   natural frequency both). The loop is the unconstrained finite-horizon LQ problem of the
   MPC (its dt, horizon, weights and gravity torque reference) on the joint model linearized
   upright, discretized by the MPC's RK4 scheme; passive stiffness and damping of the body
   enter here, through the model, and nothing else does (no delays, no muscle states: the
   rule depends on the body's mass, geometry and passive elements only).

Units: weights as in :class:`~headneck_mpc.settings.MpcSettings`; torques N m; frequencies
rad/s; joint order ``JOINT_NAMES``.
"""

from dataclasses import dataclass, replace
import math
from pathlib import Path
from typing import Callable, Optional, Sequence, Tuple

import casadi as ca
import numpy as np

from headneck_common.conventions import N_Q
from headneck_plant.dynamics import Dynamics, resting_base_input
from headneck_plant.model import BodyModel, load_body, Passive
from headneck_mpc.settings import MpcConfigError, MpcSettings, PITCH_JOINTS

YAW_JOINTS: Tuple[int, ...] = (2, 5)
"""Indices of the yaw joints (lower, upper) in JOINT_NAMES order (no gravitational stiffness
upright)."""
MATCH_TOL = 1e-9
"""Converged when the matched pole differs from the reference's by less than this (both
divided by their omega_0, dimensionless; ours: far below any test tolerance)."""
SEARCH_LOG_RANGE = 4.0
"""The correction factors alpha, beta are searched within exp(+-this) (ours: 4 = a factor of
55 either way; the shipped bodies need 0.45-2.4)."""


class BodyScalingError(MpcConfigError):
    """No stable scaling of the weights to the body (the message names both bodies)."""


@dataclass(frozen=True)
class UprightModel:
    """A body's joint dynamics linearized upright, trunk at rest (pitch-plane quantities).

    Attributes:
        mass: (6, 6) mass matrix M, kg m^2.
        gravity_stiffness: (6, 6) G = -dh/dq without passive elements, N m/rad (positive:
            gravity pulls away from upright).
        omega0: pendulum frequency, rad/s (module docstring).
    """

    mass: np.ndarray
    gravity_stiffness: np.ndarray
    omega0: float


def upright_model(body: BodyModel) -> UprightModel:
    """:class:`UprightModel` of ``body`` (passive elements left out of G)."""
    dyn = Dynamics(replace(body, passive=Passive()))
    q = ca.SX.sym('q', N_Q)
    dh = ca.Function('dh_dq', [q], [ca.jacobian(
        dyn.bias(q, np.zeros(N_Q), resting_base_input(body)), q)])
    stiff = -np.asarray(dh(np.zeros(N_Q)))
    mass = np.asarray(dyn.mass_matrix(np.zeros(N_Q)))
    p = list(PITCH_JOINTS)
    lam = np.linalg.eigvals(np.linalg.solve(mass[np.ix_(p, p)], stiff[np.ix_(p, p)])).real
    if not np.any(lam > 0.0):
        raise BodyScalingError('body: no gravitational pendulum mode in pitch (is gravity 0?)')
    return UprightModel(mass, stiff, float(math.sqrt(lam[lam > 0.0].min())))


@dataclass(frozen=True)
class BodyScale:
    """How the settings of the reference body carry over to a body (module docstring).

    Attributes:
        time: c = omega_0,ref / omega_0 (> 1: a slower body).
        torque: s_j (6), JOINT_NAMES order: torque bounds times s_j, torque weights / s_j^2.
        torque_weight: alpha, the horizon correction of every torque weight.
        rate_weight: beta, the horizon correction of every rate weight.
        omega0: the body's pendulum frequency, rad/s.
        omega0_reference: the reference body's, rad/s.
    """

    time: float
    torque: Tuple[float, ...]
    torque_weight: float = 1.0
    rate_weight: float = 1.0
    omega0: float = 1.0
    omega0_reference: float = 1.0

    def apply(self, s: MpcSettings) -> MpcSettings:
        """``s`` with rate weights times c^2 beta, torque weights times alpha / s_j^2 and
        torque bounds times s_j; angle weights unchanged."""
        rate = self.time ** 2 * self.rate_weight
        tq = self.torque
        return replace(
            s, w_qd=tuple(w * rate for w in s.w_qd), wn_qd=tuple(w * rate for w in s.wn_qd),
            w_tau=tuple(w * self.torque_weight / (k * k) for w, k in zip(s.w_tau, tq)),
            tau_min=tuple(t * k for t, k in zip(s.tau_min, tq)),
            tau_max=tuple(t * k for t, k in zip(s.tau_max, tq)))


def similarity(body: UprightModel, reference: UprightModel) -> BodyScale:
    """Step 1 of the rule: time and torque scales of ``body`` against ``reference``."""
    c = reference.omega0 / body.omega0
    dm, dg = np.diag(body.mass), np.diag(body.gravity_stiffness)
    dm_r, dg_r = np.diag(reference.mass), np.diag(reference.gravity_stiffness)
    torque = tuple(float(dm[j] / (c * c * dm_r[j])) if j in YAW_JOINTS
                   else float(dg[j] / dg_r[j]) for j in range(N_Q))
    return BodyScale(float(c), torque, omega0=body.omega0, omega0_reference=reference.omega0)


# -- the pitch loop of the prediction model ------------------------------------------------------

def _pitch_step(body: BodyModel, upright: UprightModel, dt: float,
                substeps: int) -> Tuple[np.ndarray, np.ndarray]:
    """(Phi, Gamma) of the pitch joints' linear model [q_p, qd_p] over one MPC step: the MPC's
    RK4 (``substeps`` steps over ``dt``) applied to the linear ODE, torques held; passive
    stiffness and damping of ``body`` included."""
    p = list(PITCH_JOINTS)
    minv = np.linalg.inv(upright.mass[np.ix_(p, p)])
    k_p = np.diag([body.passive.stiffness[j] for j in p])
    c_p = np.diag([body.passive.damping[j] for j in p])
    n = len(p)
    a = np.block([[np.zeros((n, n)), np.eye(n)],
                  [minv @ (upright.gravity_stiffness[np.ix_(p, p)] - k_p), -minv @ c_p]])
    b = np.vstack([np.zeros((n, n)), minv])
    ha = a * (dt / substeps)
    eye = np.eye(2 * n)
    phi1 = eye + ha @ (eye + ha @ (eye / 2 + ha @ (eye / 6 + ha / 24)))
    gam1 = (dt / substeps) * (eye + ha @ (eye / 2 + ha @ (eye / 6 + ha / 24))) @ b
    phi, gam = eye, np.zeros_like(b)
    for _ in range(substeps):
        phi, gam = phi1 @ phi, phi1 @ gam + gam1
    return phi, gam


def pitch_poles(step: Tuple[np.ndarray, np.ndarray], s: MpcSettings) -> np.ndarray:
    """Continuous-time poles (1/s, log(z) / dt) of the pitch joints' closed loop under the
    unconstrained MPC of ``s`` (finite-horizon LQ over ``s.horizon`` steps, first gain)."""
    phi, gam = step
    p = list(PITCH_JOINTS)
    c = np.zeros(phi.shape[0])
    c[:len(p)] = 1.0          # head pitch in the world, upright: the sum of the joint pitches
    q = np.diag([*(s.w_q[j] for j in p), *(s.w_qd[j] for j in p)]) + \
        s.w_head_pitch_world * np.outer(c, c)
    qn = np.diag([*(s.wn_q[j] for j in p), *(s.wn_qd[j] for j in p)]) + \
        s.wn_head_pitch_world * np.outer(c, c)
    r = np.diag([s.w_tau[j] for j in p])
    pm = qn
    for _ in range(s.horizon):
        k = np.linalg.solve(r + gam.T @ pm @ gam, gam.T @ pm @ phi)
        pm = q + phi.T @ pm @ (phi - gam @ k)
        pm = 0.5 * (pm + pm.T)
    z = np.linalg.eigvals(phi - gam @ k).astype(complex)
    return np.log(z) / s.dt


def dominant_pole(poles: np.ndarray) -> complex:
    """The slowest pole (smallest modulus; of a complex pair the one with Im >= 0)."""
    order = sorted(poles, key=lambda v: (round(abs(v), 12), -v.imag))
    return complex(order[0])


# -- the rule ------------------------------------------------------------------------------------

def body_scale(s: MpcSettings, body: BodyModel, reference: BodyModel) -> BodyScale:
    """Steps 1 and 2 of the rule for the settings ``s`` (given for ``reference``) on ``body``.

    Raises:
        BodyScalingError: no correction within exp(+-SEARCH_LOG_RANGE) gives a stable loop with
            the reference's slowest pole.
    """
    up, up_r = upright_model(body), upright_model(reference)
    base = similarity(up, up_r)
    target = dominant_pole(pitch_poles(_pitch_step(reference, up_r, s.dt, s.substeps), s)) \
        / up_r.omega0
    step = _pitch_step(body, up, s.dt, s.substeps)

    def scaled(x: Sequence[float]) -> BodyScale:
        return replace(base, torque_weight=math.exp(x[0]), rate_weight=math.exp(x[1]))

    def residual(x: Sequence[float]) -> np.ndarray:
        poles = pitch_poles(step, scaled(x).apply(s)) / up.omega0
        near = poles[np.argmin(np.abs(poles - target))]
        return np.array([near.real - target.real, near.imag - target.imag])

    x = _newton(residual, np.zeros(2))
    if x is None:
        grid = np.arange(-SEARCH_LOG_RANGE, SEARCH_LOG_RANGE + 1e-9, 0.5)
        starts = sorted(((float(np.linalg.norm(residual((a, b)))), a, b)
                        for a in grid for b in grid))
        for _, a, b in starts[:8]:
            x = _newton(residual, np.array([a, b]))
            if x is not None:
                break
    result = scaled(x) if x is not None else None
    if result is None or not _matches(step, result.apply(s), target, up.omega0):
        raise BodyScalingError(
            f'mpc.body_scaling: no stable scaling of the weights from the reference body to '
            f'this body (subject {body.subject.stature} m, {body.subject.body_mass} kg): set '
            'mpc.body_scaling: none with weights for this body, or reference_body to a body '
            'the weights were set for')
    return result


def _matches(step: Tuple[np.ndarray, np.ndarray], s: MpcSettings, target: complex,
             omega0: float) -> bool:
    """The loop is stable and its slowest pole is the matched one."""
    poles = pitch_poles(step, s)
    return bool(np.all(poles.real < 0.0)
                and abs(dominant_pole(poles) / omega0 - target) < 1e3 * MATCH_TOL)


def _newton(residual: Callable[[Sequence[float]], np.ndarray],
            x: np.ndarray) -> Optional[np.ndarray]:
    """Damped Gauss-Newton on the 2 log factors; the root or None (not converged, or left
    the search range)."""
    f = residual(x)
    for _ in range(50):
        if np.linalg.norm(f) < MATCH_TOL:
            return x
        h = 1e-6
        jac = np.column_stack([(residual(x + h * e) - f) / h for e in np.eye(2)])
        dx = np.linalg.lstsq(jac, -f, rcond=None)[0]
        lam = 1.0
        while lam > 1e-4:
            x_new = x + lam * dx
            f_new = residual(x_new)
            if np.linalg.norm(f_new) < np.linalg.norm(f):
                break
            lam *= 0.5
        else:
            return None
        x, f = x_new, f_new
        if np.any(np.abs(x) > SEARCH_LOG_RANGE):
            return None
    return x if np.linalg.norm(f) < MATCH_TOL else None


def load_reference_body(s: MpcSettings) -> BodyModel:
    """The body ``s.reference_body`` names (found like ``body_file``: a relative name in the
    config directory, an absolute path as is)."""
    from headneck_common.resources import config_path
    path = Path(s.reference_body)
    return load_body(path if path.is_absolute() else config_path(s.reference_body))


def settings_for_body(s: MpcSettings, body: BodyModel,
                      reference: Optional[BodyModel] = None) -> MpcSettings:
    """The settings ``s`` for an MPC predicting with ``body``: ``s`` itself (the same object)
    for ``body_scaling: none`` or the reference body, else scaled by the rule.

    ``reference``: the reference body (default: loaded from ``s.reference_body``).

    Raises:
        BodyScalingError: see :func:`body_scale`.
        BodyConfigError: the reference body file is bad.
    """
    if s.body_scaling == 'none':
        return s
    reference = load_reference_body(s) if reference is None else reference
    if body == reference:
        return s
    return body_scale(s, body, reference).apply(s)
