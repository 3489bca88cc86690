"""Linearized fast path: unconstrained linear MPC about upright and its linear closed loop.

ROS-free. With the torque bounds inactive, the real-time-iteration MPC about upright reduces to
an unconstrained linear-quadratic MPC, i.e. the finite-horizon LQR over the MPC's own horizon:

    x_{i+1} = A x_i + B u_i + E (b - b0),   i = 0 .. N-1    (b held over the horizon)
    J = sum_{i<N} x_i' Q x_i + u_i' R u_i + x_N' Q_N x_N   (LSQ costs, reference 0)

with (A, B, E) the Jacobians at xj = 0, tau = u_g, b = b0 (trunk at rest) of the very RK4
step (:func:`headneck_plant.integrator.rk4`, same dt and substeps) the MPC predicts with, and
u_g = h(0, 0, b0) the static torque that holds upright (the head CoM lies forward of both
joints, [M14] CoM x = 16.4 mm, so u_g = -0.62 N m on both pitch joints). The torque reference
u_ref is u_g (``torque_reference='gravity'``, default, as headneck_mpc's default LSQ torque
reference) or 0 ('zero', the paper's literal r = 0). The nonlinear MPC evaluates u_g in the
current trunk orientation; here it is taken at upright (exact while the trunk does not rotate,
as under the paper's anterior-posterior perturbations). With v = u - u_ref the prediction is
affine,
x+ = A x + B v + E (b - b0) + B (u_ref - u_g), and the optimal first control is

    u_0 = u_ref - K xj - K_b (b - b0) - k_1

(K: 6 x 12 on the joint state [q, qd], K_b: 6 x 9 on the base inputs, trunk frame, k_1 the
constant from the gravity offset; zero for 'gravity'). With a zero reference upright is not
an equilibrium: the loop settles slowly at a small offset (the constant input ``1`` of the
closed loop below), as the nonlinear MPC with ``torque_reference: zero`` does. Closing the
feedback around the linearized plant step (24 states, same integrator as the plant) gives a
linear time-invariant closed loop whose frequency response at the excited multisine lines and
whose response to a whole trial cost micro- to milliseconds instead of a nonlinear
simulation.

The closed loop built from these gains (:class:`LinearClosedLoop`, :func:`closed_loop`) and the
linear MPC as a controller of the nonlinear plant (:class:`LinearMpcController`) are in
:mod:`headneck_analysis.linear_loop`.

Units: x as in :mod:`headneck_common.conventions` (rad, rad/s, m, m/s), u in N m, d in m/s^2
and rad/s^2 (world), head outputs X_RH (m), x velocity (m/s), pitch (rad), pitch rate (rad/s).
"""

from dataclasses import dataclass, field
from typing import Callable, Dict, Mapping, Optional, Sequence, Tuple

import casadi as ca
import numpy as np
from scipy import linalg, sparse
from scipy.sparse import linalg as sparse_linalg

from headneck_common.conventions import (
    HEAD_SIGNALS, JOINT_NAMES, N_BASE_INPUT, N_JOINT_STATE, N_PERTURBATION, N_Q, N_STATE,
    STATE_P_BASE, STATE_V_BASE)
from headneck_plant.dynamics import Dynamics, resting_base_input
from headneck_mpc.ocp import PAPER_WEIGHTS  # noqa: F401 (re-exported)
from headneck_mpc.settings import UNTIMED_WEIGHTS
from headneck_plant.integrator import rk4

WEIGHT_VECTORS: Tuple[Tuple[str, str], ...] = (
    ('w_q', 'q'), ('w_qd', 'qd'), ('w_tau', 'tau'), ('wn_q', 'terminal_q'),
    ('wn_qd', 'terminal_qd'))
"""The one weights vocabulary: each MpcSettings weight field (a vector of 6 in JOINT_NAMES
order: mpc.yaml, the fit's output, sweep grids, ``set_weights``) and the prefix of the names
of its elements (``<prefix>_<joint>``: fit.yaml's parameters, :data:`PAPER_WEIGHTS`), in the
order of ``MpcWeights.state + control + terminal``."""


def weight_names() -> Tuple[str, ...]:
    """Names of all 30 diagonal weights, ``<prefix>_<joint>`` of :data:`WEIGHT_VECTORS`:
    ``q_<joint>``, ``qd_<joint>``, ``tau_<joint>``, ``terminal_q_<joint>``,
    ``terminal_qd_<joint>``."""
    return tuple(f'{prefix}_{j}' for _, prefix in WEIGHT_VECTORS for j in JOINT_NAMES)


@dataclass(frozen=True)
class MpcWeights:
    """Diagonal LSQ weights of the MPC (reference 0).

    Attributes:
        state: stage weights of [q(6) (1/rad^2), qd(6) (s^2/rad^2)], JOINT_NAMES order.
        control: stage weights of the torques (1/(N m)^2), JOINT_NAMES order.
        terminal: terminal weights of [q(6), qd(6)].
    """

    state: Tuple[float, ...]
    control: Tuple[float, ...]
    terminal: Tuple[float, ...]

    def __post_init__(self) -> None:
        for name, n in (('state', N_JOINT_STATE), ('control', N_Q),
                        ('terminal', N_JOINT_STATE)):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v < 0.0):
                raise ValueError(f'MpcWeights.{name}: need {n} finite weights >= 0, got {v}')
            object.__setattr__(self, name, tuple(float(a) for a in v))
        if min(self.control) <= 0.0:
            raise ValueError(f'MpcWeights.control: torque weights must be > 0, got '
                             f'{self.control}')

    def as_dict(self) -> Dict[str, float]:
        """All 30 weights by name (see :func:`weight_names`)."""
        return dict(zip(weight_names(), self.state + self.control + self.terminal))

    @classmethod
    def from_dict(cls, values: Mapping[str, float], base: Optional['MpcWeights'] = None,
                  terminal_follows: bool = True) -> 'MpcWeights':
        """Weights from ``values`` by name over ``base`` (default :func:`paper_weights`).

        With ``terminal_follows`` a stage state weight also sets its terminal weight (the
        paper reports one weight per variable; our choice). Unknown names raise ValueError.
        """
        names = weight_names()
        current = (base or paper_weights()).as_dict()
        for key, value in values.items():
            if key not in current:
                raise ValueError(f'unknown MPC weight {key!r}; known: {", ".join(names)}')
            current[key] = float(value)
            if terminal_follows and not key.startswith(('tau_', 'terminal_')):
                current[f'terminal_{key}'] = float(value)
        v = [current[n] for n in names]
        return cls(tuple(v[0:12]), tuple(v[12:18]), tuple(v[18:30]))


def paper_weights() -> MpcWeights:
    """The paper's six pitch weights (:data:`PAPER_WEIGHTS`, config/mpc_paper.yaml); roll and
    yaw take the pitch weights of the same joint, terminal weights equal the stage weights
    (both our choices: the paper gives neither). The base the fit's weights are named
    against (``MpcWeights.from_dict``)."""
    p = PAPER_WEIGHTS
    q = [p['q_lower_pitch']] * 3 + [p['q_upper_pitch']] * 3
    qd = [p['qd_lower_pitch']] * 3 + [p['qd_upper_pitch']] * 3
    r = [p['tau_lower_pitch']] * 3 + [p['tau_upper_pitch']] * 3
    return MpcWeights(tuple(q + qd), tuple(r), tuple(q + qd))


def default_weights() -> MpcWeights:
    """The default weights of the delay-free MPC: ``headneck_mpc.settings.UNTIMED_WEIGHTS``
    (config/mpc_b8ec_untimed_fit.yaml, fitted to the published FRFs for the model without
    neuromuscular timing); the linear MPC here has no timing, so the default MPC's own
    weights, fitted with its timing, are not its default."""
    w = UNTIMED_WEIGHTS
    return MpcWeights(tuple(w['w_q']) + tuple(w['w_qd']), tuple(w['w_tau']),
                      tuple(w['wn_q']) + tuple(w['wn_qd']))


@dataclass(frozen=True)
class LinearMpcSpec:
    """What the linear MPC shares with the nonlinear one.

    Attributes:
        dt: control step, s (paper: 0.005).
        horizon: prediction steps N (paper: 25).
        substeps: RK4 substeps of the MPC's prediction model per step (default 1, as
            headneck_mpc's MpcSettings.substeps).
        plant_substeps: RK4 substeps of the plant integrator per tick.
        weights: LSQ weights.
        torque_reference: 'gravity' (default: the static torque holding upright, as the
            MPC's default) or 'zero' (the paper's literal r = 0).
        order: expansion order of the MPC policy about upright rest: 2 (default; adds the
            nonlinear MPC's second derivatives, :func:`policy_hessian`; gravity reference
            only, 'zero' falls back to 1) or 1 (the unconstrained linear MPC).
    """

    dt: float = 0.005
    horizon: int = 25
    substeps: int = 1
    plant_substeps: int = 2
    weights: MpcWeights = field(default_factory=default_weights)
    torque_reference: str = 'gravity'
    order: int = 2

    def __post_init__(self) -> None:
        if self.torque_reference not in ('gravity', 'zero'):
            raise ValueError(f"LinearMpcSpec.torque_reference must be 'gravity' or 'zero', got "
                             f'{self.torque_reference!r}')
        if self.order not in (1, 2):
            raise ValueError(f'LinearMpcSpec.order must be 1 or 2, got {self.order!r}')


class LinearModel:
    """Jacobians at upright rest of the MPC prediction step and of the plant step.

    Built once per (dynamics, dt, substeps); the gains for new weights then cost a Riccati
    recursion only. Attributes (numpy): ``a, b, e`` (joint model, 12x12, 12x6, 12x9),
    ``ap, bp, ep`` (plant, 24x24, 24x6, 24x6), all at tau = ``u_gravity``; ``cbx, cbd``
    (base input b = b0 + cbx x + cbd d, 9x24, 9x6), ``ch`` (head signals
    :data:`HEAD_SIGNALS`, 4x24).
    """

    def __init__(self, dynamics: Dynamics, dt: float = 0.005, substeps: int = 1,
                 plant_substeps: int = 2) -> None:
        # numpy only (no CasADi objects kept): the model pickles into worker processes.
        self.dt = dt
        self.substeps = substeps
        self.plant_substeps = plant_substeps
        b0 = resting_base_input(dynamics.body)
        self.b0 = b0
        # Static torque holding upright with the trunk at rest: M qdd = tau - h, qdd = 0.
        self.u_gravity = np.asarray(dynamics.bias(np.zeros(N_Q), np.zeros(N_Q), b0)).ravel()
        xj = ca.SX.sym('xj', N_JOINT_STATE)
        tau = ca.SX.sym('tau', N_Q)
        bb = ca.SX.sym('b', N_BASE_INPUT)
        step = rk4(dynamics.ode_joint, dt, substeps, 'mpc_step')(xj, tau, bb)
        jac = ca.Function('jac_joint', [xj, tau, bb],
                          [ca.jacobian(step, xj), ca.jacobian(step, tau), ca.jacobian(step, bb)])
        u0 = self.u_gravity
        self.a, self.b, self.e = (np.asarray(m) for m in jac(np.zeros(12), u0, b0))

        x = ca.SX.sym('x', N_STATE)
        d = ca.SX.sym('d', N_PERTURBATION)
        xn = rk4(dynamics.ode_plant, dt, plant_substeps, 'plant_step')(x, tau, d)
        bx = dynamics.base_input(x, d)
        out = dynamics.head(x)
        names = dynamics.head.name_out()
        head = ca.vertcat(out[names.index('displacement')][0], out[names.index('vel')][0],
                          out[names.index('angles')][0], out[names.index('angle_rates')][0])
        jp = ca.Function('jac_plant', [x, tau, d],
                         [ca.jacobian(xn, x), ca.jacobian(xn, tau), ca.jacobian(xn, d),
                          ca.jacobian(bx, x), ca.jacobian(bx, d), ca.jacobian(head, x)])
        mats = [np.asarray(m) for m in jp(np.zeros(N_STATE), u0, np.zeros(6))]
        self.ap, self.bp, self.ep, self.cbx, self.cbd, self.ch = mats
        # Second derivatives at the same point (the second-order fast path): central
        # differences of the exact CasADi Jacobians (symbolic Hessians of the plant step cost
        # ~50 s to build; step FD_STEP: truncation ~1e-10, round-off ~1e-11 relative).
        self.hj = _fd_hessian(lambda z: np.hstack([np.asarray(m) for m in jac(
            z[:N_JOINT_STATE], z[N_JOINT_STATE:N_JOINT_STATE + N_Q],
            z[N_JOINT_STATE + N_Q:])]), np.concatenate([np.zeros(N_JOINT_STATE), u0, b0]))

        def plant_jacobians(z: np.ndarray) -> np.ndarray:
            m = [np.asarray(a) for a in jp(z[:N_STATE], z[N_STATE:N_STATE + N_Q],
                                           z[N_STATE + N_Q:])]
            return np.vstack([np.hstack(m[:3]),
                              np.hstack([m[3], np.zeros((N_BASE_INPUT, N_Q)), m[4]]),
                              np.hstack([m[5], np.zeros((len(HEAD_SIGNALS), N_Q + 6))])])

        hess = _fd_hessian(plant_jacobians, np.concatenate([np.zeros(N_STATE), u0,
                                                            np.zeros(6)]))
        xd = np.r_[0:N_STATE, N_STATE + N_Q:N_STATE + N_Q + N_PERTURBATION]
        self.hp = hess[:N_STATE]                                   # (24, 36, 36): x, tau, d
        self.hb = hess[N_STATE:N_STATE + N_BASE_INPUT][:, xd][:, :, xd]   # (9, 30, 30): x, d
        self.hh = hess[N_STATE + N_BASE_INPUT:, :N_STATE, :N_STATE]       # (4, 24, 24)
        # The trunk position and velocity only integrate d: they feed nothing back and no head
        # signal depends on them, so the closed loop drops them (removes poles at z = 1).
        drop = list(range(STATE_P_BASE.start, STATE_P_BASE.stop)) + list(
            range(STATE_V_BASE.start, STATE_V_BASE.stop))
        self.keep = np.array([i for i in range(N_STATE) if i not in drop])
        others = np.setdiff1d(np.arange(N_STATE), drop)
        coupling = (np.abs(self.ap[np.ix_(others, drop)]).max()
                    + np.abs(self.cbx[:, drop]).max() + np.abs(self.ch[:, drop]).max())
        if coupling > 1e-12:
            raise RuntimeError(f'trunk position/velocity unexpectedly couple ({coupling:g})')


FD_STEP = 1e-5
"""Central-difference step of :func:`_fd_hessian` (absolute, in the SI units of each variable;
ours: truncation error ~1e-10 and round-off ~1e-11 relative to the second derivatives)."""


def _fd_hessian(jac_of: Callable[[np.ndarray], np.ndarray], z0: np.ndarray,
                step: float = FD_STEP) -> np.ndarray:
    """T[i, j, k] = d^2 f_i / dz_j dz_k at z0 from central differences of the exact Jacobian
    ``jac_of(z)`` (n x nz), symmetrised in (j, k)."""
    cols = []
    for k in range(z0.size):
        e = np.zeros(z0.size)
        e[k] = step
        cols.append((jac_of(z0 + e) - jac_of(z0 - e)) / (2.0 * step))
    t = np.stack(cols, axis=2)
    return 0.5 * (t + t.transpose(0, 2, 1))


def lq_gain(model: LinearModel, weights: MpcWeights, horizon: int,
            u_ref: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First-step gains (K (6x12), K_b (6x9), k_1 (6)) of the unconstrained LQ MPC.

    Riccati recursion on the state augmented with the held base-input deviation and a
    constant, z = [xj, b - b0, 1], z+ = [[A, E, c], [0, I, 0], [0, 0, 1]] z + [B; 0; 0] v with
    c = B (u_ref - u_g) and v = u - u_ref; terminal weight diag(Q_N, 0, 0).
    u_0 = u_ref - K xj - K_b (b - b0) - k_1. ``u_ref`` default 0 (the paper's literal
    reference; pass ``model.u_gravity`` for the MPC's default gravity reference).
    """
    if horizon < 1:
        raise ValueError(f'horizon must be >= 1, got {horizon}')
    n, m, nb = N_JOINT_STATE, N_Q, N_BASE_INPUT
    u_ref = np.zeros(m) if u_ref is None else np.asarray(u_ref, dtype=float)
    c = model.b @ (u_ref - model.u_gravity)
    nz = n + nb + 1
    az = np.zeros((nz, nz))
    az[:n, :n], az[:n, n:n + nb], az[:n, -1] = model.a, model.e, c
    az[n:, n:] = np.eye(nb + 1)
    bz = np.vstack([model.b, np.zeros((nb + 1, m))])
    gain = riccati_first_gain(az, bz, weights, horizon)
    return gain[:, :n], gain[:, n:n + nb], gain[:, -1]


def riccati_first_gain(az: np.ndarray, bz: np.ndarray, weights: MpcWeights,
                       horizon: int) -> np.ndarray:
    """First-step gain G (controls x states) of the finite-horizon LQ problem z+ = az z + bz v
    with stage cost z' Q z + v' R v and terminal z' P_N z, where Q and P_N are the stage and
    terminal weights on the first 12 entries of z (the joint states; zero on the rest) and R
    the torque weights: v_0 = -G z_0."""
    n, nz = N_JOINT_STATE, az.shape[0]
    q = np.zeros((nz, nz))
    q[:n, :n] = np.diag(weights.state)
    r = np.diag(weights.control)
    p = np.zeros_like(q)
    p[:n, :n] = np.diag(weights.terminal)
    gain = np.zeros((bz.shape[1], nz))
    for _ in range(horizon):
        pb = p @ bz
        gain = linalg.solve(r + bz.T @ pb, pb.T @ az, assume_a='pos')
        p = q + az.T @ p @ (az - bz @ gain)
        p = 0.5 * (p + p.T)
    return gain


def _kkt_pattern(model: LinearModel, horizon: int) -> sparse.csc_matrix:
    """A copy of the LQ KKT matrix [[H, G'], [G, 0]] of ``horizon`` stages with H's diagonal to
    be filled in: variables [x_0..x_N, u_0..u_{N-1}], constraint rows [x_0 = p, then
    A x_k + B u_k - x_{k+1} = -E db]. The weight-free pattern is cached on the model;
    ``diag_slots`` are the positions of H's diagonal in ``data``."""
    cache = model.__dict__.setdefault('_kkt_cache', {})
    if horizon not in cache:
        n, m = N_JOINT_STATE, N_Q
        nw = (horizon + 1) * n + horizon * m
        rows = [sparse.hstack([sparse.eye(n), sparse.csr_matrix((n, nw - n))])]
        for k in range(horizon):
            row = sparse.lil_matrix((n, nw))
            row[:, k * n:(k + 1) * n] = model.a
            u0 = (horizon + 1) * n + k * m
            row[:, u0:u0 + m] = model.b
            row[:, (k + 1) * n:(k + 2) * n] = -np.eye(n)
            rows.append(row.tocsr())
        gmat = sparse.vstack(rows).tocsc()
        # a diagonal of 2s marks H's slots (no constraint entry is exactly 2 by chance: the
        # slots are found by position, the 2 only keeps them structurally nonzero)
        kkt = sparse.bmat([[sparse.diags(np.full(nw, 2.0)), gmat.T], [gmat, None]]).tocsc()
        kkt.sort_indices()
        slots = np.empty(nw, dtype=int)
        for j in range(nw):
            col = slice(kkt.indptr[j], kkt.indptr[j + 1])
            slots[j] = kkt.indptr[j] + int(np.nonzero(kkt.indices[col] == j)[0][0])
        cache[horizon] = (kkt, slots)
    kkt, slots = cache[horizon]
    out = kkt.copy()
    out.diag_slots = slots
    return out


N_POLICY_INPUT = N_JOINT_STATE + N_BASE_INPUT
"""Inputs of the MPC policy u(p): p = [xj (12), b - b0 (9)]."""


def policy_hessian(model: LinearModel, weights: MpcWeights, horizon: int,
                   active: Optional[Sequence[int]] = None) -> Tuple[np.ndarray, np.ndarray]:
    """First and second derivatives of the converged nonlinear MPC's first control at rest.

    The MPC policy u(p), p = [xj, b - b0] (:data:`N_POLICY_INPUT`; b held over the horizon,
    torque reference u_g, bounds inactive), expanded about upright rest, where the OCP's
    solution is x = 0, u = u_g with zero multipliers:
    u = u_g + G p + 0.5 P[p, p] + O(|p|^3). Perturbation of the KKT conditions (our
    derivation): the first-order solution (w1, mu1) of a direction is the LQ solution (the
    Riccati gains of :func:`lq_gain`); the mixed second-order solution of directions a, b solves
    the same LQ problem (same KKT matrix) with the dynamics offset c_k = F''[z1a_k, z1b_k] and
    the linear cost term g_k = (mu1a_{k+1} . F'') z1b_k + (mu1b_{k+1} . F'') z1a_k, F'' the
    Hessian (:attr:`LinearModel.hj`) of the prediction step over z = [xj, tau, b] and mu the
    multipliers of its dynamics rows. Exact to second order for the converged MPC (the RTI
    tracks it; measured 99.98 % VAF, test_linearized.py).

    Args:
        active: indices into p whose second derivatives are wanted (default all 21; others
            stay zero). Under anterior-posterior input only the pitch states and b[0]
            matter.

    Returns:
        (G (6 x 21), P (6 x 21 x 21), symmetric in its last two indices); G = -[K, K_b].
    """
    if horizon < 1:
        raise ValueError(f'horizon must be >= 1, got {horizon}')
    n, m, nb, big = N_JOINT_STATE, N_Q, N_BASE_INPUT, horizon
    nw = (big + 1) * n + big * m
    nc = (big + 1) * n
    xi = np.arange((big + 1) * n).reshape(big + 1, n)
    ui = (big + 1) * n + np.arange(big * m).reshape(big, m)
    diag = np.concatenate([np.tile(weights.state, big), weights.terminal,
                           np.tile(weights.control, big)])
    kkt = _kkt_pattern(model, big)
    kkt.data[kkt.diag_slots] = diag          # type: ignore[attr-defined]
    lu = sparse_linalg.splu(kkt)
    npar = N_POLICY_INPUT
    # first order, one direction per column of p
    rhs = np.zeros((nw + nc, npar))
    rhs[nw:nw + n, :n] = np.eye(n)
    for k in range(big):
        rhs[nw + n + k * n:nw + n + (k + 1) * n, n:] = -model.e
    sol = lu.solve(rhs)
    w1, mu1 = sol[:nw], sol[nw + n:]                        # mu1: dynamics rows
    gain = w1[ui[0]]
    act = np.arange(npar) if active is None else np.asarray(sorted(set(active)), dtype=int)
    # z1 (directions, stages, 27) and multipliers (directions, stages, 12)
    z1 = np.concatenate([w1[xi[:big]].transpose(2, 0, 1)[act],
                         w1[ui].transpose(2, 0, 1)[act],
                         np.broadcast_to(np.eye(npar)[act][:, None, n:],
                                         (act.size, big, nb))], axis=2)
    mu = mu1.reshape(big, n, npar).transpose(2, 0, 1)[act]
    tz = np.einsum('ijl,bkl->bkij', model.hj, z1)           # (dir, stage, 12, 27)
    c = np.einsum('akj,bkij->abki', z1, tz)                 # F''[z1a, z1b]
    g = np.einsum('aki,bkij->abkj', mu, tz)
    g = g + g.transpose(1, 0, 2, 3)
    na = act.size
    rhs2 = np.zeros((nw + nc, na * na))
    flat_g = g.reshape(na * na, big, n + m + nb)
    rhs2[xi[:big].ravel()] = -flat_g[:, :, :n].reshape(na * na, -1).T
    rhs2[ui.ravel()] = -flat_g[:, :, n:n + m].reshape(na * na, -1).T
    rhs2[nw + n:] = -c.reshape(na * na, -1).T
    u2 = lu.solve(rhs2)[ui[0]].reshape(m, na, na)
    hess = np.zeros((m, npar, npar))
    hess[np.ix_(range(m), act, act)] = 0.5 * (u2 + u2.transpose(0, 2, 1))
    return gain, hess
