"""The paper's optimal control problem (section 2.2): prediction model, sensitivities, LSQ, layout.

ROS-free. Units SI (rad, rad/s, N m, s); joint order ``JOINT_NAMES``; frames and signs as in
:mod:`headneck_common.conventions`.

Prediction model: the plant's own joint model ``Dynamics(body).ode_joint(xj, tau, b)`` with
xj = [q, qd] (12 states), tau (6 controls, N m) and b (9 base inputs,
``Dynamics.base_input(x, d)``), discretized by ``headneck_plant.integrator.rk4`` over ``dt``
with ``substeps`` RK4 steps. The base (trunk) translation and orientation states x[12:24] are
left out of the OCP: they do not enter the joint dynamics except through b, and they are not
controllable by the neck torques (docs/references.md, "Model structure"). Over the horizon the
trunk orientation and angular velocity are held at the measured values and the perturbation d
is held at the latest sample (or taken from an optional preview), so b_k is known at every
stage.

Cost (ACADO LSQ form, diagonal weights, state reference 0):

    0.5 * sum_{k<N} || y_k ||^2_W + 0.5 * || y_N ||^2_WN
    y_k = [q_k (6), qd_k (6), tau_k - u_ref (6), (head pitch in world)_k]   (stage, 19)
    y_N = [q_N (6), qd_N (6), (head pitch in world)_N]                      (terminal, 13)

Torque reference u_ref (setting ``torque_reference``):

- ``gravity`` (default): the static torque that holds q = 0 against gravity in the current
  trunk orientation with the trunk not accelerating, u_ref = Dynamics.bias(0, 0, b_g) with
  b_g = [R(rpy)^T (0, 0, g), 0, 0] (:func:`gravity_torque`). It is computed inside the
  compiled preparation from the measured trunk rpy (a run-time input: no recompilation per
  orientation). Why: the head CoM lies anterior of both joints (Mortensen 2014 skull CoM
  16.4 mm forward of C0/C1, docs/references.md), so upright needs about -0.62 N m on both pitch
  joints in our body. With a zero torque reference the optimum trades that torque against the
  angle error: the head sags slowly (closed-loop poles near -0.1 1/s) and in a 0.5 m/s^2
  trial the drift (0.02-0.03 rad) dwarfs the perturbation response (1e-3 rad).
- ``zero``: the paper's literal reference r = 0 (its Fig. 1 geometry is unpublished; with a
  CoM above the joints zero and gravity coincide).

The head-in-space pitch output (pitch of the head in the world frame, rad) is off by default
(weight 0). Constraints: state bounds on q and qd (per DoF; the paper bounds the two pitch
angles and rates) on x_1..x_N only (x_0 is the measurement and may lie outside), and torque
bounds on every u_k.

The ACADO state vector of the paper has 16 entries (6 angles, a cart displacement and their
rates, plus cart axes); ours has the 12 joint states: the cart/trunk states are inputs here.

The settings (config/mpc.yaml: weights, bounds, solver options) are
:mod:`headneck_mpc.settings`; their names are re-exported here.
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Tuple

import casadi as ca
import numpy as np

from headneck_common.conventions import N_BASE_INPUT, N_JOINT_STATE, N_Q
from headneck_common.resources import config_path
from headneck_plant.dynamics import angles_of, Dynamics, gimbal, rpy_matrix
from headneck_plant.model import load_body
from headneck_mpc.settings import (  # noqa: F401 (the settings' names, re-exported)
    load_mpc_settings, MpcConfigError, MpcSettings, paper_settings, PAPER_WEIGHTS, PITCH_BOUNDS,
    PITCH_JOINTS, QP_BACKENDS, settings_from_dict, TORQUE_REFERENCES, WEIGHT_FIELDS)

NX = N_JOINT_STATE
"""OCP states per stage: [q (6), qd (6)]."""
NU = N_Q
"""OCP controls per stage: joint torques (6), N m."""
NB = N_BASE_INPUT
"""Base inputs per stage (9): trunk proper acceleration, angular velocity, angular accel."""
NY = NX + NU + 1
"""Stage LSQ residual size: states, controls, head pitch in world."""
NYN = NX + 1
"""Terminal LSQ residual size: states, head pitch in world."""


# -- symbolic OCP pieces ----------------------------------------------------------------------

def cholesky_solve(mass: ca.SX, rhs: ca.SX) -> ca.SX:
    """Solve mass @ X = rhs for a small symmetric positive definite matrix (explicit Cholesky
    in SX: a few hundred flops for 6 x 6, no symbolic QR). Used for the mass matrix and for
    the Riccati recursion's input Hessian (headneck_mpc.riccati)."""
    n = mass.shape[0]
    low = [[None] * n for _ in range(n)]
    for j in range(n):
        s = mass[j, j]
        for k in range(j):
            s -= low[j][k] * low[j][k]
        low[j][j] = ca.sqrt(s)
        for i in range(j + 1, n):
            s = mass[i, j]
            for k in range(j):
                s -= low[i][k] * low[j][k]
            low[i][j] = s / low[j][j]
    cols = []
    for c in range(rhs.shape[1]):
        y: List[ca.SX] = []
        for i in range(n):
            s = rhs[i, c]
            for k in range(i):
                s -= low[i][k] * y[k]
            y.append(s / low[i][i])
        x: List[ca.SX] = [None] * n
        for i in reversed(range(n)):
            s = y[i]
            for k in range(i + 1, n):
                s -= low[k][i] * x[k]
            x[i] = s / low[i][i]
        cols.append(ca.vertcat(*x))
    return ca.horzcat(*cols)


def ode_jacobian(dynamics: Dynamics) -> ca.Function:
    """``ode_jac(x, u, b) -> (x_dot, J)`` with J = d x_dot / d[x, u, b] (12 x 27).

    The joint accelerations solve M(q) qdd = tau - h(q, qd, b); their derivative is
    M^-1 (d(tau - h)/dz - dM/dz qdd), evaluated with one Cholesky factor of M.
    """
    q = ca.SX.sym('q', N_Q)
    qd = ca.SX.sym('qd', N_Q)
    tau = ca.SX.sym('tau', NU)
    b = ca.SX.sym('b', NB)
    acc = ca.SX.sym('acc', N_Q)
    mass = dynamics.mass_matrix(q)
    h = dynamics.bias(q, qd, b)
    z = ca.vertcat(q, qd, tau, b)
    # inverse dynamics (recursive Newton-Euler): its derivative costs ~4x fewer operations
    # than differentiating M(q) acc + h of the TMT form (same equations, round-off apart)
    residual = tau - dynamics.inverse(q, qd, acc, b)
    g = ca.jacobian(residual, z)
    qdd = cholesky_solve(mass, tau - h)
    g = ca.substitute(g, acc, qdd)
    dqdd = cholesky_solve(mass, g)
    x = ca.vertcat(q, qd)
    xdot = ca.vertcat(qd, qdd)
    jac = ca.vertcat(ca.horzcat(ca.SX.zeros(N_Q, N_Q), ca.SX.eye(N_Q),
                                ca.SX.zeros(N_Q, NU + NB)), dqdd)
    return ca.Function('ode_jac', [x, tau, b], [xdot, jac], ['x', 'u', 'b'], ['x_dot', 'jac'])


def rk4_sensitivities(dynamics: Dynamics, dt: float, substeps: int) -> ca.Function:
    """``step_sens(x, u, b) -> (x_next, A, B, E)``: the RK4 step of
    ``headneck_plant.integrator.rk4(dynamics.ode_joint, dt, substeps)`` and its Jacobians
    A = dx_next/dx (12x12), B = dx_next/du (12x6), E = dx_next/db (12x9).

    Sensitivities are propagated by the chain rule through the RK4 stages over the ODE Jacobian:
    the same numbers as automatic differentiation straight through the step (to 1e-12) with
    about 3x fewer operations (measured on a prototype of this OCP: AD through the step cost
    ~190k instructions per stage for the Jacobian). Built in MX so the generated C calls one
    compiled ODE Jacobian per RK4 stage.
    """
    ode_jac = ode_jacobian(dynamics)
    x = ca.MX.sym('x', NX)
    u = ca.MX.sym('u', NU)
    b = ca.MX.sym('b', NB)
    nz = NX + NU + NB
    h = dt / substeps
    xk = x
    sk = ca.horzcat(ca.MX(ca.DM.eye(NX)), ca.MX(NX, NU + NB))
    zero_x = ca.MX(NX, NX)

    def stage(xs: ca.MX, ss: ca.MX) -> Tuple[ca.MX, ca.MX]:
        # d f(xs(z), u, b)/dz = J_x dxs/dz + [0, J_u, J_b]
        f, jac = ode_jac(xs, u, b)
        return f, jac[:, :NX] @ ss + ca.horzcat(zero_x, jac[:, NX:])

    for _ in range(substeps):
        k1, d1 = stage(xk, sk)
        k2, d2 = stage(xk + 0.5 * h * k1, sk + 0.5 * h * d1)
        k3, d3 = stage(xk + 0.5 * h * k2, sk + 0.5 * h * d2)
        k4, d4 = stage(xk + h * k3, sk + h * d3)
        xk = xk + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        sk = sk + (h / 6.0) * (d1 + 2 * d2 + 2 * d3 + d4)
    assert sk.shape == (NX, nz)
    return ca.Function('step_sens', [x, u, b],
                       [xk, sk[:, :NX], sk[:, NX:NX + NU], sk[:, NX + NU:]],
                       ['x', 'u', 'b'], ['x_next', 'A', 'B', 'E'])


def head_pitch_world(body_q: ca.SX, rpy_trunk: ca.SX) -> ca.SX:
    """Pitch (rad, gimbal convention, positive = flexion) of the head (link 2) in the world
    frame: angles_of(R_trunk(rpy) @ R_link2(q))[0]."""
    rot = rpy_matrix(rpy_trunk) @ gimbal(body_q[0], body_q[1], body_q[2]) @ gimbal(
        body_q[3], body_q[4], body_q[5])
    return angles_of(rot)[0]


def gravity_torque(dynamics: Dynamics) -> ca.Function:
    """``gravity_torque(rpy) -> tau (6)``: the static joint torques (N m) that hold q = 0,
    qd = 0 against gravity with the trunk at orientation rpy (rad, trunk-to-world
    ``rpy_matrix``) and not accelerating: Dynamics.bias(0, 0, b_g), b_g = [R^T (0, 0, g), 0,
    0] (the base input of a resting trunk, gravity g of the body model, m/s^2)."""
    rpy = ca.SX.sym('rpy', 3)
    g = dynamics.body.gravity
    s = rpy_matrix(rpy).T @ ca.vertcat(0.0, 0.0, g)
    b = ca.vertcat(s, ca.SX.zeros(NB - 3))
    tau = dynamics.bias(ca.SX.zeros(N_Q), ca.SX.zeros(N_Q), b)
    return ca.Function('gravity_torque', [rpy], [tau], ['rpy'], ['tau'])


def activation_sensitivities(step_sens: ca.Function) -> ca.Function:
    """The stage model with first-order muscle activation: ``step_sens(z, v, b, alpha) ->
    (z_next, A, B, E)`` over z = [q, qd, a] (18; a: the joint torque of the previous tick,
    N m) and the neural command v (6, N m) that reaches the muscles this tick
    (headneck_plant.neuromuscular):

        a' = a + alpha (v - a),   [q, qd]' = step(x, a', b),   z_next = [[q, qd]', a']

    with alpha = 1 - exp(-dt / tau_act) (0 < alpha < 1; an input, so one compiled OCP serves
    every activation time constant), built on the 12-state ``step_sens`` (A, B, E by the chain
    rule: the torque of the tick is a' = (1 - alpha) a + alpha v).
    """
    z = ca.SX.sym('z', NX + NU)
    v = ca.SX.sym('v', NU)
    b = ca.SX.sym('b', NB)
    alpha = ca.SX.sym('alpha')
    a_next = (1.0 - alpha) * z[NX:] + alpha * v
    x_next, a_x, b_x, e_x = step_sens(z[:NX], a_next, b)
    eye = ca.SX.eye(NU)     # sparse: the activation blocks keep their structural zeros,
    a_z = ca.vertcat(ca.horzcat(a_x, (1.0 - alpha) * b_x),     # which the Riccati recursion
                     ca.horzcat(ca.SX(NU, NX), (1.0 - alpha) * eye))   # then skips
    b_z = ca.vertcat(alpha * b_x, alpha * eye)
    e_z = ca.vertcat(e_x, ca.SX(NU, NB))
    return ca.Function('step_sens', [z, v, b, alpha],
                       [ca.vertcat(x_next, a_next), a_z, b_z, e_z],
                       ['x', 'u', 'b', 'alpha'], ['x_next', 'A', 'B', 'E'])


def lsq_functions(nx: int = NX) -> Tuple[ca.Function, ca.Function]:
    """Stage and terminal LSQ residuals with their Jacobians.

    ``stage_lsq(x, u, rpy, u_ref) -> (y (19), Jy (19 x (nx + 6)))`` with the torque residual
    u - u_ref (u_ref: the torque reference, N m) and
    ``terminal_lsq(x, rpy) -> (yN (13), JyN (13 x nx))``; rpy = trunk orientation held over the
    horizon (for the head-in-space output). States beyond the 12 joint states (the activation
    of :func:`activation_sensitivities`) carry no cost; u is the command.
    """
    x = ca.SX.sym('x', nx)
    u = ca.SX.sym('u', NU)
    rpy = ca.SX.sym('rpy', 3)
    u_ref = ca.SX.sym('u_ref', NU)
    pitch = head_pitch_world(x[:N_Q], rpy)
    y = ca.vertcat(x[:NX], u - u_ref, pitch)
    yn = ca.vertcat(x[:NX], pitch)
    stage = ca.Function('stage_lsq', [x, u, rpy, u_ref],
                        [y, ca.jacobian(y, ca.vertcat(x, u))],
                        ['x', 'u', 'rpy', 'u_ref'], ['y', 'Jy'])
    term = ca.Function('terminal_lsq', [x, rpy], [yn, ca.jacobian(yn, x)], ['x', 'rpy'],
                       ['yN', 'JyN'])
    return stage, term


def lsq_qp_blocks(stage_lsq: ca.Function, terminal_lsq: ca.Function, nx: int = NX
                  ) -> Tuple[ca.Function, ca.Function]:
    """Gauss-Newton QP blocks of the LSQ costs, as SX functions (straight-line C, zeros skipped).

    ``stage_qp(x, u, rpy, u_ref, wy) -> (H (n x n), g (n))``, n = nx + 6, with
    H = Jy' diag(wy) Jy and g = Jy' (wy * y) over [x, u];
    ``terminal_qp(x, rpy, wyn) -> (H (nx x nx), g (nx))``.
    """
    x = ca.SX.sym('x', nx)
    u = ca.SX.sym('u', NU)
    rpy = ca.SX.sym('rpy', 3)
    u_ref = ca.SX.sym('u_ref', NU)
    wy = ca.SX.sym('wy', NY)
    wyn = ca.SX.sym('wyn', NYN)
    y, jy = stage_lsq(x, u, rpy, u_ref)
    yn, jyn = terminal_lsq(x, rpy)
    stage = ca.Function('stage_qp', [x, u, rpy, u_ref, wy],
                        [ca.densify(jy.T @ ca.diag(wy) @ jy), ca.densify(jy.T @ (wy * y))],
                        ['x', 'u', 'rpy', 'u_ref', 'wy'], ['H', 'g'])
    term = ca.Function('terminal_qp', [x, rpy, wyn],
                       [ca.densify(jyn.T @ ca.diag(wyn) @ jyn), ca.densify(jyn.T @ (wyn * yn))],
                       ['x', 'rpy', 'wyn'], ['H', 'g'])
    return stage, term


@dataclass
class OcpLayout:
    """Index layout of the OCP variables w = [x0, u0, x1, u1, ..., x_{N-1}, u_{N-1}, x_N].

    Attributes:
        horizon: N.
        nx: states per stage (12; 18 with activation states).
        n_w: number of variables, N (nx + 6) + nx.
        x_index: (N+1, nx) indices of x_k in w.
        u_index: (N, 6) indices of u_k in w.
    """

    horizon: int
    nx: int = NX
    n_w: int = 0
    x_index: np.ndarray = field(default_factory=lambda: np.zeros((0, NX), int))
    u_index: np.ndarray = field(default_factory=lambda: np.zeros((0, NU), int))

    def __post_init__(self) -> None:
        n, nx = self.horizon, self.nx
        self.n_w = n * (nx + NU) + nx
        self.x_index = np.array([[k * (nx + NU) + i for i in range(nx)] for k in range(n + 1)])
        self.u_index = np.array([[k * (nx + NU) + nx + i for i in range(NU)] for k in range(n)])

    def split(self, w: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """(X (N+1, nx), U (N, 6)) from a variable vector w."""
        return w[self.x_index], w[self.u_index]

    def join(self, xs: np.ndarray, us: np.ndarray) -> np.ndarray:
        """Variable vector w from X (N+1, nx) and U (N, 6)."""
        w = np.empty(self.n_w)
        w[self.x_index] = xs
        w[self.u_index] = us
        return w


def prediction_dynamics(settings: MpcSettings) -> Dynamics:
    """The MPC's prediction model: Dynamics of ``settings.body_file`` (found with
    ``headneck_common.resources.config_path``; an absolute path is used as is)."""
    path = Path(settings.body_file)
    if not path.is_absolute():
        path = config_path(settings.body_file)
    return Dynamics(load_body(path))
