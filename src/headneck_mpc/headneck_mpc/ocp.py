"""The paper's optimal control problem (section 2.2): settings, prediction model, LSQ, bounds.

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

Longer than ~400 lines because it is one thing: the paper's OCP (settings file, prediction
model and its sensitivities, LSQ residuals, bounds, layout), which both controllers and the
tests build from.
"""

from dataclasses import dataclass, field, fields, replace
import math
from pathlib import Path
from typing import Any, Dict, List, Mapping, Tuple, Union

import casadi as ca
import numpy as np

from headneck_common.conventions import JOINT_NAMES, N_BASE_INPUT, N_JOINT_STATE, N_Q, TICK_DT
from headneck_common.resources import config_path
from headneck_plant.dynamics import angles_of, Dynamics, gimbal, rpy_matrix
from headneck_plant.model import load_body
from headneck_common.user_input import load_yaml, UserInputError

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


WEIGHT_FIELDS = ('w_q', 'w_qd', 'w_tau', 'w_head_pitch_world', 'wn_q', 'wn_qd',
                 'wn_head_pitch_world')
"""MpcSettings fields that are run-time parameters of the compiled controller."""


class MpcConfigError(UserInputError):
    """An MPC settings file has a missing or bad field; the message names the field."""


def _six(*values: float) -> Tuple[float, ...]:
    return tuple(float(v) for v in values)


@dataclass(frozen=True)
class MpcSettings:
    """Settings of the head-neck NMPC (config/mpc.yaml). Vectors of 6 are in JOINT_NAMES order
    (lower_pitch, lower_roll, lower_yaw, upper_pitch, upper_roll, upper_yaw).

    Attributes:
        body_file: the MPC's own body model file, resolved with
            ``headneck_common.resources.config_path`` (may differ from the plant's on purpose).
        dt: control step and shooting interval, s (paper: 0.005).
        horizon: number of shooting intervals N (paper: 25, 0.125 s).
        substeps: RK4 steps per interval of the prediction model. Ours: 1; the fastest
            mode of the default body linearized upright has |lambda| = 13.5 1/s, so
            h |lambda| = 0.07, far inside RK4's stability limit of 2.8; each substep doubles
            the preparation time. The plant integrates with its own setting (2).
        w_q: stage weights of the joint angles, 1/rad^2. Default: the weights fitted to the
            published FRFs (config/mpc.yaml gives the fit; README "The paper's model and the
            magnitude humans show"); the paper's own fit (lower pitch 7.4e3, upper pitch 9.5e4, and
            the rates and torques below) is config/mpc_paper.yaml, :data:`PAPER_WEIGHTS`.
            Roll and yaw ours: equal to the pitch weight of the same joint.
        w_qd: stage weights of the joint rates, s^2/rad^2 (paper: 1.0e4, 4.6e3).
        w_tau: stage weights of the torques, 1/(N m)^2 (paper: 3.0e2, 9.8e1).
        w_head_pitch_world: stage weight of the head pitch in the world frame, 1/rad^2
            (0 = off, the default; our optional output term).
        wn_q, wn_qd: terminal weights of angles and rates (not published by the paper;
            fitted with the stage weights in the default, equal to the stage weights in
            config/mpc_paper.yaml).
        wn_head_pitch_world: terminal weight of the head pitch in world (ours: as the stage).
        q_min, q_max: joint angle bounds on x_1..x_N, rad (inf = unbounded). Ours: pitch
            +-0.5 rad, far beyond the few degrees of the experimental responses
            [docs/references.md, Forbes 2013 protocol] and inside the plant's run-stopping
            limits; roll/yaw free.
        qd_min, qd_max: joint rate bounds on x_1..x_N, rad/s. Ours: pitch +-5 rad/s, roll/yaw
            free.
        tau_min, tau_max: torque bounds, N m (paper: -20..20 on every joint).
        pitch_bounds: where the pitch angle and rate bounds of both joints come from:
            'config' (default: q_min/q_max, qd_min/qd_max above) or 'data' (the paper's Eq. 1:
            the experiment's minimum and maximum head pitch rel. trunk, ``data_pitch``, and
            pitch rate, ``data_pitch_rate``, bound the pitch angle and rate of both joints;
            written by ``fit --bounds-from-data``). Roll and yaw keep q_min/q_max, qd_min/
            qd_max. An infeasible QP is handled by ``relax_ticks``.
        data_pitch: (min, max) experimental head pitch rel. trunk, rad (used with 'data').
        data_pitch_rate: (min, max) experimental head pitch rate, rad/s (used with 'data').
        qp_iter_max: HPIPM iteration limit per QP (ours).
        qp_tol: HPIPM tolerance on the stationarity, equality, inequality and complementarity
            residuals (absolute; ours: 1e-6, the torques then agree with 1e-8 to 1e-9 N m).
        qp_mu0: HPIPM initial barrier parameter (ours: 1e4, matched to the cost scale of the
            paper weights 1e2..1e5; measured 3 IPM iterations per RTI QP instead of 7 with the
            HPIPM default of 10).
        feedback_budget_ms: a feedback phase longer than this is counted as a blown budget and
            its result replaced by the fallback (ours: 4 ms of the 5 ms tick; .inf = no
            budget, what the node uses in lockstep, where there is no deadline).
        relax_ticks: after an infeasible QP, solve this many ticks with the state bounds
            dropped (torque bounds only: always feasible), then restore them (ours: N).
        prepare_openmp: compute the N stage sensitivities of the preparation phase in an
            OpenMP parallel loop (threads: OpenMP's default, OMP_NUM_THREADS or all cores).
            Identical results (stages are independent). Ours: false. In-process on an idle
            2-core machine it cuts the preparation from 1.2 to 0.7 ms, but libgomp's
            spinning worker then takes the second core from the plant and player processes:
            measured in the real-time stack test, the MPC fell 50 ms behind and the plant
            fell over (PASSIVE waiting loses the gain).
        converged_tol: step-norm tolerance of the converged (SQP) mode.
        converged_iter_max: iteration limit of the converged (SQP) mode.
        torque_reference: LSQ torque reference, 'gravity' (default: the static torque holding
            q = 0 in the current trunk orientation, see the module docstring) or 'zero' (the
            paper's literal r = 0). A run-time input of the compiled code.
        qp_backend: how the feedback phase solves the RTI QP. 'riccati' (default): the
            preparation also solves the QP without its bounds by a Riccati recursion,
            parametric in the measured state and perturbation (headneck_mpc.riccati); the
            feedback forms that solution (one matrix-vector product) and, only when it would
            violate a bound (or with a perturbation preview), solves the full QP with HPIPM.
            'hpipm': always the full QP with HPIPM (the previous feedback phase). Both solve the
            same QP (equal torques to the QP tolerance: test_solver).
    """

    body_file: str = 'body_50th_male.yaml'
    dt: float = TICK_DT
    horizon: int = 25
    substeps: int = 1
    w_q: Tuple[float, ...] = _six(3.641e5, 3.641e5, 3.641e5, 9.5e4, 9.5e4, 9.5e4)
    w_qd: Tuple[float, ...] = _six(922.4, 922.4, 922.4, 0.46, 0.46, 0.46)
    w_tau: Tuple[float, ...] = _six(946.5, 946.5, 946.5, 12.63, 12.63, 12.63)
    w_head_pitch_world: float = 0.0
    wn_q: Tuple[float, ...] = _six(7.0, 7.0, 7.0, 9.712, 9.712, 9.712)
    wn_qd: Tuple[float, ...] = _six(1.329, 1.329, 1.329, 0.46, 0.46, 0.46)
    wn_head_pitch_world: float = 0.0
    q_min: Tuple[float, ...] = _six(-0.5, -math.inf, -math.inf, -0.5, -math.inf, -math.inf)
    q_max: Tuple[float, ...] = _six(0.5, math.inf, math.inf, 0.5, math.inf, math.inf)
    qd_min: Tuple[float, ...] = _six(-5.0, -math.inf, -math.inf, -5.0, -math.inf, -math.inf)
    qd_max: Tuple[float, ...] = _six(5.0, math.inf, math.inf, 5.0, math.inf, math.inf)
    tau_min: Tuple[float, ...] = _six(*([-20.0] * 6))
    tau_max: Tuple[float, ...] = _six(*([20.0] * 6))
    pitch_bounds: str = 'config'
    data_pitch: Tuple[float, float] = (-math.inf, math.inf)
    data_pitch_rate: Tuple[float, float] = (-math.inf, math.inf)
    qp_iter_max: int = 30
    qp_tol: float = 1e-6
    qp_mu0: float = 1e4
    feedback_budget_ms: float = 4.0
    relax_ticks: int = 25
    prepare_openmp: bool = False
    converged_tol: float = 1e-9
    converged_iter_max: int = 50
    torque_reference: str = 'gravity'
    qp_backend: str = 'riccati'

    def __post_init__(self) -> None:
        _validate(self)

    # -- derived vectors -----------------------------------------------------------------------

    def stage_weights(self) -> np.ndarray:
        """Diagonal of W (19): [w_q, w_qd, w_tau, w_head_pitch_world]."""
        return np.array([*self.w_q, *self.w_qd, *self.w_tau, self.w_head_pitch_world])

    def terminal_weights(self) -> np.ndarray:
        """Diagonal of W_N (13): [wn_q, wn_qd, wn_head_pitch_world]."""
        return np.array([*self.wn_q, *self.wn_qd, self.wn_head_pitch_world])

    def state_bounds(self) -> Tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bounds of x = [q, qd] (12), rad and rad/s."""
        lo = np.array([*self.q_min, *self.qd_min])
        hi = np.array([*self.q_max, *self.qd_max])
        if self.pitch_bounds == 'data':   # the paper's Eq. 1 on both pitch joints
            for j in PITCH_JOINTS:
                lo[j], hi[j] = self.data_pitch
                lo[N_Q + j], hi[N_Q + j] = self.data_pitch_rate
        return lo, hi

    def torque_bounds(self) -> Tuple[np.ndarray, np.ndarray]:
        """(lower, upper) torque bounds (6), N m."""
        return np.array(self.tau_min), np.array(self.tau_max)

    def torque_reference_gain(self) -> float:
        """1.0 for the 'gravity' torque reference, 0.0 for 'zero' (the compiled input)."""
        return 1.0 if self.torque_reference == 'gravity' else 0.0


_VECTOR_FIELDS = ('w_q', 'w_qd', 'w_tau', 'wn_q', 'wn_qd', 'q_min', 'q_max', 'qd_min', 'qd_max',
                  'tau_min', 'tau_max')
_INT_FIELDS = ('horizon', 'substeps', 'qp_iter_max', 'relax_ticks', 'converged_iter_max')
_BOOL_FIELDS = ('prepare_openmp',)
TORQUE_REFERENCES = ('gravity', 'zero')
"""Allowed values of MpcSettings.torque_reference."""
QP_BACKENDS = ('riccati', 'hpipm')
"""Allowed values of MpcSettings.qp_backend."""
PAPER_WEIGHTS: Dict[str, float] = {
    'q_lower_pitch': 7.4e3, 'q_upper_pitch': 9.5e4,
    'qd_lower_pitch': 1.0e4, 'qd_upper_pitch': 4.6e3,
    'tau_lower_pitch': 3.0e2, 'tau_upper_pitch': 9.8e1,
}
"""The six fitted weights of the paper (docs/references.md, 'Fitted weights'): 1/rad^2,
s^2/rad^2, 1/(N m)^2; config/mpc_paper.yaml uses them (terminal = stage, roll/yaw = pitch)."""
PITCH_BOUNDS = ('config', 'data')
"""Allowed values of MpcSettings.pitch_bounds."""
_RANGE_FIELDS = ('data_pitch', 'data_pitch_rate')
PITCH_JOINTS: Tuple[int, ...] = tuple(i for i, n in enumerate(JOINT_NAMES) if n.endswith('_pitch'))
"""Indices of the pitch joints (lower, upper) in JOINT_NAMES order."""


def _validate(s: MpcSettings) -> None:
    def positive(name: str) -> None:
        if not (getattr(s, name) > 0 and math.isfinite(getattr(s, name))):
            raise MpcConfigError(f'mpc.{name}: must be finite and > 0, got {getattr(s, name)}')

    for name in ('dt', 'qp_tol', 'qp_mu0', 'converged_tol'):
        positive(name)
    if not s.feedback_budget_ms > 0:   # inf allowed: no budget
        raise MpcConfigError(f'mpc.feedback_budget_ms: must be > 0 (or .inf), got '
                             f'{s.feedback_budget_ms}')
    for name in _INT_FIELDS:
        v = getattr(s, name)
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise MpcConfigError(f'mpc.{name}: must be an integer >= 1, got {v!r}')
    for name in _VECTOR_FIELDS:
        v = getattr(s, name)
        if len(v) != N_Q:
            raise MpcConfigError(f'mpc.{name}: expected {N_Q} values, got {len(v)}')
        if any(math.isnan(c) for c in v):
            raise MpcConfigError(f'mpc.{name}: NaN in {list(v)}')
    for name in ('w_q', 'w_qd', 'w_tau', 'wn_q', 'wn_qd'):
        if any(c < 0 or math.isinf(c) for c in getattr(s, name)):
            raise MpcConfigError(f'mpc.{name}: weights must be finite and >= 0')
    if any(c <= 0 for c in s.w_tau):
        raise MpcConfigError('mpc.w_tau: torque weights must be > 0 (keeps the QP Hessian '
                             'positive definite)')
    for name in ('w_head_pitch_world', 'wn_head_pitch_world'):
        v = getattr(s, name)
        if not (v >= 0 and math.isfinite(v)):
            raise MpcConfigError(f'mpc.{name}: must be finite and >= 0, got {v}')
    for lo, hi in (('q_min', 'q_max'), ('qd_min', 'qd_max'), ('tau_min', 'tau_max')):
        for i, (a, b) in enumerate(zip(getattr(s, lo), getattr(s, hi))):
            if not a < b:
                raise MpcConfigError(f'mpc.{lo}[{i}] = {a} must be < mpc.{hi}[{i}] = {b}')
    if any(math.isinf(c) for c in (*s.tau_min, *s.tau_max)):
        raise MpcConfigError('mpc.tau_min/tau_max: torque bounds must be finite')
    if s.torque_reference not in TORQUE_REFERENCES:
        raise MpcConfigError(f'mpc.torque_reference: expected one of {TORQUE_REFERENCES}, got '
                             f'{s.torque_reference!r}')
    if s.qp_backend not in QP_BACKENDS:
        raise MpcConfigError(f'mpc.qp_backend: expected one of {QP_BACKENDS}, got '
                             f'{s.qp_backend!r}')
    if s.pitch_bounds not in PITCH_BOUNDS:
        raise MpcConfigError(f'mpc.pitch_bounds: expected one of {PITCH_BOUNDS}, got '
                             f'{s.pitch_bounds!r}')
    for name in _RANGE_FIELDS:
        v = getattr(s, name)
        if len(v) != 2 or any(math.isnan(c) for c in v) or not v[0] < v[1]:
            raise MpcConfigError(f'mpc.{name}: expected [min, max] with min < max, got '
                                 f'{list(v)}')
        if s.pitch_bounds == 'data' and not (math.isfinite(v[0]) and math.isfinite(v[1])):
            raise MpcConfigError(f'mpc.{name}: pitch_bounds is data, so the range must be '
                                 f'finite (fit --bounds-from-data writes it), got {list(v)}')


def paper_settings(**changes: Any) -> MpcSettings:
    """MpcSettings with the paper's weights (:data:`PAPER_WEIGHTS`; roll/yaw = pitch of the
    same joint, terminal = stage, ours) instead of the default's, plus ``changes``: what
    config/mpc_paper.yaml holds over config/mpc.yaml."""
    p = PAPER_WEIGHTS
    q = _six(*[p['q_lower_pitch']] * 3, *[p['q_upper_pitch']] * 3)
    qd = _six(*[p['qd_lower_pitch']] * 3, *[p['qd_upper_pitch']] * 3)
    tau = _six(*[p['tau_lower_pitch']] * 3, *[p['tau_upper_pitch']] * 3)
    return replace(MpcSettings(), **{'w_q': q, 'w_qd': qd, 'w_tau': tau, 'wn_q': q,
                                     'wn_qd': qd, **changes})


def _parse_number(v: Any, where: str) -> float:
    if isinstance(v, str):
        # YAML 1.1 (PyYAML) reads 7.4e3 (no dot/sign in the exponent) and 'inf' as strings.
        text = v.strip().lower().replace('.inf', 'inf')
        try:
            return float(text)
        except ValueError:
            raise MpcConfigError(f'{where}: expected a number, got {v!r}') from None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise MpcConfigError(f'{where}: expected a number, got {v!r}')
    return float(v)


def settings_from_dict(tree: Mapping[str, Any], where: str = 'mpc') -> MpcSettings:
    """Build :class:`MpcSettings` from a mapping (the ``mpc:`` section of a YAML file).

    Unknown keys are errors (a typo must not silently fall back to a default).
    """
    if not isinstance(tree, Mapping):
        raise MpcConfigError(f'{where}: expected a mapping, got {type(tree).__name__}')
    known = {f.name: f for f in fields(MpcSettings)}
    kwargs = {}
    for key, value in tree.items():
        if key not in known:
            raise MpcConfigError(f'{where}.{key}: unknown field (known: {sorted(known)})')
        path = f'{where}.{key}'
        if key == 'body_file':
            if not isinstance(value, str) or not value:
                raise MpcConfigError(f'{path}: expected a file name, got {value!r}')
            kwargs[key] = value
        elif key in _VECTOR_FIELDS:
            if not isinstance(value, (list, tuple)):
                raise MpcConfigError(f'{path}: expected a list of {N_Q} numbers, got {value!r}')
            kwargs[key] = tuple(_parse_number(v, f'{path}[{i}]') for i, v in enumerate(value))
        elif key in _RANGE_FIELDS:
            if not isinstance(value, (list, tuple)) or len(value) != 2:
                raise MpcConfigError(f'{path}: expected [min, max], got {value!r}')
            kwargs[key] = tuple(_parse_number(v, f'{path}[{i}]') for i, v in enumerate(value))
        elif key in ('torque_reference', 'qp_backend', 'pitch_bounds'):
            allowed = {'torque_reference': TORQUE_REFERENCES, 'qp_backend': QP_BACKENDS,
                       'pitch_bounds': PITCH_BOUNDS}[key]
            if value not in allowed:
                raise MpcConfigError(f'{path}: expected one of {allowed}, got {value!r}')
            kwargs[key] = value
        elif key in _BOOL_FIELDS:
            if not isinstance(value, bool):
                raise MpcConfigError(f'{path}: expected true or false, got {value!r}')
            kwargs[key] = value
        elif key in _INT_FIELDS:
            if isinstance(value, bool) or not isinstance(value, int):
                raise MpcConfigError(f'{path}: expected an integer, got {value!r}')
            kwargs[key] = value
        else:
            kwargs[key] = _parse_number(value, path)
    try:
        return MpcSettings(**kwargs)
    except MpcConfigError as exc:
        raise MpcConfigError(f'{where}: {exc}') from exc


def load_mpc_settings(path: Union[str, Path]) -> MpcSettings:
    """Load the ``mpc:`` section of a YAML file (e.g. config/mpc.yaml).

    Raises:
        MpcConfigError: the file cannot be read or is not YAML, missing section, unknown field
            or bad value (named with the file).
    """
    path = Path(path)
    tree = load_yaml(path, MpcConfigError)
    if not isinstance(tree, Mapping) or 'mpc' not in tree:
        raise MpcConfigError(f'{path}: missing top-level section "mpc"')
    return settings_from_dict(tree['mpc'], where=f'{path}: mpc')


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


def lsq_functions() -> Tuple[ca.Function, ca.Function]:
    """Stage and terminal LSQ residuals with their Jacobians.

    ``stage_lsq(x, u, rpy, u_ref) -> (y (19), Jy (19 x 18))`` with the torque residual
    u - u_ref (u_ref: the torque reference, N m) and
    ``terminal_lsq(x, rpy) -> (yN (13), JyN (13 x 12))``; rpy = trunk orientation held over the
    horizon (for the head-in-space output).
    """
    x = ca.SX.sym('x', NX)
    u = ca.SX.sym('u', NU)
    rpy = ca.SX.sym('rpy', 3)
    u_ref = ca.SX.sym('u_ref', NU)
    pitch = head_pitch_world(x[:N_Q], rpy)
    y = ca.vertcat(x, u - u_ref, pitch)
    yn = ca.vertcat(x, pitch)
    stage = ca.Function('stage_lsq', [x, u, rpy, u_ref],
                        [y, ca.jacobian(y, ca.vertcat(x, u))],
                        ['x', 'u', 'rpy', 'u_ref'], ['y', 'Jy'])
    term = ca.Function('terminal_lsq', [x, rpy], [yn, ca.jacobian(yn, x)], ['x', 'rpy'],
                       ['yN', 'JyN'])
    return stage, term


def lsq_qp_blocks(stage_lsq: ca.Function, terminal_lsq: ca.Function
                  ) -> Tuple[ca.Function, ca.Function]:
    """Gauss-Newton QP blocks of the LSQ costs, as SX functions (straight-line C, zeros skipped).

    ``stage_qp(x, u, rpy, u_ref, wy) -> (H (18 x 18), g (18))`` with H = Jy' diag(wy) Jy and
    g = Jy' (wy * y) over [x, u]; ``terminal_qp(x, rpy, wyn) -> (H (12 x 12), g (12))``.
    """
    x = ca.SX.sym('x', NX)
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
        n_w: number of variables, N (12 + 6) + 12.
        x_index: (N+1, 12) indices of x_k in w.
        u_index: (N, 6) indices of u_k in w.
    """

    horizon: int
    n_w: int = 0
    x_index: np.ndarray = field(default_factory=lambda: np.zeros((0, NX), int))
    u_index: np.ndarray = field(default_factory=lambda: np.zeros((0, NU), int))

    def __post_init__(self) -> None:
        n = self.horizon
        self.n_w = n * (NX + NU) + NX
        self.x_index = np.array([[k * (NX + NU) + i for i in range(NX)] for k in range(n + 1)])
        self.u_index = np.array([[k * (NX + NU) + NX + i for i in range(NU)] for k in range(n)])

    def split(self, w: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """(X (N+1, 12), U (N, 6)) from a variable vector w."""
        return w[self.x_index], w[self.u_index]

    def join(self, xs: np.ndarray, us: np.ndarray) -> np.ndarray:
        """Variable vector w from X (N+1, 12) and U (N, 6)."""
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
