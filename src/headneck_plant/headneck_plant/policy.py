"""The MPC's policy (plan plus feedback gains) and the plant's policy follower (ROS-free).

After each solve the MPC publishes its last solution as a time-varying affine feedback law
(``/headneck/mpc_policy``, see docs/interfaces.md "Policy"): for the j-th tick after the state
the plan was solved for (stamp t_s; j = 0 is that state's own tick),

    u_j(x, b) = clip(u_plan[j] + K[j] @ (x - x_plan[j]) + Kb[j] @ (b - b_plan),
                     tau_min, tau_max),   0 <= j < S,

with x = [q (6, rad), qd (6, rad/s)] the joint state at t_s + j dt, b the base input of the
plant state and perturbation of that tick (``Dynamics.base_input``: trunk proper acceleration
m/s^2, angular velocity rad/s, angular acceleration rad/s^2, trunk frame; 9), b_plan the base
input the plan was solved with, u in N m (JOINT_NAMES order), S the number of steps sent. K and
Kb are the Riccati gains of the MPC's QP without its bounds (headneck_mpc.riccati): with the
perturbation held from tick j on, u_j is that QP's exact solution for the remaining horizon,
so the law follows a changing perturbation as a new solve would (up to the shorter horizon and
the linearization). :class:`Policy` holds it, :func:`encode_policy` /
:func:`decode_policy` map it to and from the flat float64 layout of a
``std_msgs/Float64MultiArray`` (the ROS message is built in :mod:`headneck_plant.policy_msg`).

Layout (all float64; ``data_offset`` = :data:`HEADER_SIZE`):

- ``data[0:25]``, the header: ``stamp_sec``, ``stamp_nanosec`` (t_s as the two integer halves
  of builtin_interfaces/Time, both exact in float64), ``dt_ns``, ``steps`` (S, the ticks the
  law covers; at least the R rows sent), ``tau_min``
  (6, N m), ``tau_max`` (6, N m): the MPC's torque bounds (config/mpc.yaml), the one source the
  plant clips to; ``b_plan`` (9);
- ``data[25:]``: an R x :data:`FIELDS` row-major array, ``layout.dim`` =
  ``[('steps', R, R * FIELDS), ('fields', FIELDS, FIELDS)]`` (the MultiArrayLayout meaning;
  R = S, or R = 1 for the compact policy the MPC sends by default: the receding law's row);
  row j = ``u_plan[j]`` (6), ``x_plan[j]`` (12), ``K[j]`` (6 x 12, row-major, N m per unit of
  x), ``Kb[j]`` (6 x 9, row-major, N m per unit of b).

:class:`PolicyFollower` is what the real-time plant applies when u_k has not arrived by its
deadline: the newest policy evaluated at the plant's own x_k and b_k, for j = (t_k - t_s) / dt
while 0 <= j < S; beyond (or without a policy) it returns None and the plant holds its last
torque. Two laws (:data:`POLICY_LAWS`, the plant's ``policy_law``):

- ``receding`` (default): the first row's law at every j,
  u = u_plan[0] + K[0] @ (x_k - x_plan[0]) + Kb[0] @ (b_k - b_plan). The MPC is a receding
  horizon controller: a new solve at t_s + j dt again looks a whole horizon (25 ticks) ahead,
  and about the near-upright operating point its answer is almost time-invariant, so the
  first row's affine law is what it would answer. Measured offline over ``ap_0p3_4p0``
  (test_policy_law.py, this module's laws against fresh solves at the same states and
  perturbations): at most 4e-4 N m apart for j <= 24, against torques of 0.25-0.5 N m rms.
- ``plan``: row j of the plan, u = u_plan[j] + K[j] @ (x_k - x_plan[j]) + Kb[j] @ (b_k - b_plan)
  (OCS2's MRT reading): the solution of the same QP over the *remaining* 25 - j ticks, whose
  shrinking horizon answers differently from a fresh solve: up to 0.3 N m apart at j = 10 and
  0.6 N m at j = 20 in the same measurement. Offline, 1 % of the ticks in bursts of 20 on this
  law drove head pitch to a VAF of -770 % against the loop without them (the receding law:
  99.9998 %). Kept for comparison.
"""

from dataclasses import dataclass
import math
from typing import List, Optional, Sequence, Tuple

import numpy as np

from headneck_common.conventions import (
    N_BASE_INPUT, N_JOINT_STATE, N_Q, NS_PER_S, TICK_FRESH, TICK_HELD, TICK_POLICY)

N_BASE = N_BASE_INPUT
HEADER_SIZE = 16 + N_BASE
"""float64 values before the step rows: stamp (2), dt_ns, steps, tau_min (6), tau_max (6),
b_plan (9)."""
FIELDS = N_Q + N_JOINT_STATE + N_Q * N_JOINT_STATE + N_Q * N_BASE
"""float64 values per step row: u (6), x (12), K (72), Kb (54)."""
DIM_STEPS = 'steps'
DIM_FIELDS = 'fields'
MIN_STEPS = 1
"""A policy has at least one step (the MPC publishes ``policy_steps`` >= 10)."""

Dims = List[Tuple[str, int, int]]
"""layout.dim as (label, size, stride) triples."""


class PolicyError(ValueError):
    """A policy (or its message) is malformed; the text names the field."""


@dataclass(frozen=True)
class Policy:
    """A feedback law from one solve (see the module docstring).

    Attributes:
        stamp_ns: t_s, stamp of the state the plan was solved for, ns (>= 0).
        dt_ns: tick length of the plan, ns.
        u: (S, 6) planned torques, N m, not clipped.
        x: (S, 12) planned joint states [q rad, qd rad/s] at t_s + j dt.
        K: (S, 6, 12) feedback gains, N m per rad (per rad/s).
        tau_min, tau_max: (6,) torque bounds, N m, applied after the feedback.
        Kb: (S, 6, 9) base-input gains, N m per unit of b; None = zeros (no feedforward).
        b_plan: (9,) base input the plan was solved with; None = zeros.
        covers: S, the ticks from t_s the law covers; None = the rows sent. More than the
            rows: a compact policy (the first rows only; the receding law needs row 0), whose
            rows are then (R, ...) with R < S.
    """

    stamp_ns: int
    dt_ns: int
    u: np.ndarray
    x: np.ndarray
    K: np.ndarray
    tau_min: np.ndarray
    tau_max: np.ndarray
    Kb: Optional[np.ndarray] = None
    b_plan: Optional[np.ndarray] = None
    covers: Optional[int] = None

    def __post_init__(self) -> None:
        if self.stamp_ns < 0:
            raise PolicyError(f'stamp: must be >= 0 ns, got {self.stamp_ns}')
        if self.dt_ns <= 0:
            raise PolicyError(f'dt_ns: must be > 0, got {self.dt_ns}')
        s = self.u.shape[0] if self.u.ndim == 2 else -1
        if self.Kb is None and s >= MIN_STEPS:
            object.__setattr__(self, 'Kb', np.zeros((s, N_Q, N_BASE)))
        if self.b_plan is None:
            object.__setattr__(self, 'b_plan', np.zeros(N_BASE))
        if s < MIN_STEPS:
            raise PolicyError(f'u: expected (steps >= {MIN_STEPS}, {N_Q}), got {self.u.shape}')
        for name, arr, shape in (('u', self.u, (s, N_Q)), ('x', self.x, (s, N_JOINT_STATE)),
                                 ('K', self.K, (s, N_Q, N_JOINT_STATE)),
                                 ('Kb', self.Kb, (s, N_Q, N_BASE)),
                                 ('b_plan', self.b_plan, (N_BASE,)),
                                 ('tau_min', self.tau_min, (N_Q,)),
                                 ('tau_max', self.tau_max, (N_Q,))):
            if arr.shape != shape:
                raise PolicyError(f'{name}: expected shape {shape}, got {arr.shape}')
            if not np.all(np.isfinite(arr)):
                raise PolicyError(f'{name}: non-finite value')
        if np.any(self.tau_min > self.tau_max):
            raise PolicyError(f'tau_min > tau_max: {self.tau_min.tolist()} '
                              f'{self.tau_max.tolist()}')
        if self.covers is not None and self.covers < s:
            raise PolicyError(f'steps: covers {self.covers} < the {s} rows sent')

    @property
    def rows(self) -> int:
        """R, the rows of the plan sent (R = S, or fewer in a compact policy)."""
        return int(self.u.shape[0])

    @property
    def steps(self) -> int:
        """S, the number of steps (ticks from t_s) the law covers."""
        return self.rows if self.covers is None else int(self.covers)

    def step_index(self, stamp_ns: int) -> Optional[int]:
        """j = (stamp - t_s) / dt for a tick stamp, None if not on the plan's grid or outside
        0 <= j < S."""
        offset = int(stamp_ns) - self.stamp_ns
        if offset < 0 or offset % self.dt_ns:
            return None
        j = offset // self.dt_ns
        return j if j < self.steps else None

    def torque(self, j: int, xj: np.ndarray, b: Optional[np.ndarray] = None) -> np.ndarray:
        """u_j(xj, b) (6, N m) clipped to [tau_min, tau_max]; xj = [q, qd] (12), b the base
        input of this tick (9; None: b_plan, no feedforward)."""
        tau = self.u[j] + self.K[j] @ (np.asarray(xj, dtype=float) - self.x[j])
        if b is not None:
            tau = tau + self.Kb[j] @ (np.asarray(b, dtype=float) - self.b_plan)
        return np.clip(tau, self.tau_min, self.tau_max)


def make_policy(stamp_ns: int, dt_ns: int, u: np.ndarray, x: np.ndarray, K: np.ndarray,
                tau_min: Sequence[float], tau_max: Sequence[float],
                steps: Optional[int] = None, Kb: Optional[np.ndarray] = None,
                b_plan: Optional[np.ndarray] = None, rows: Optional[int] = None) -> Policy:
    """A :class:`Policy` from a solver's plan covering ``steps`` ticks (all N if None) with
    the first ``rows`` rows (default ``steps``; 1: the compact policy of the receding law) of
    u (N, 6), x (N or N + 1, 12), K (N, 6, 12) and Kb (N, 6, 9; None: zeros) (x_N, past the
    last control, is not part of the law), b_plan (9; None: zeros). Copies the arrays.

    Raises:
        PolicyError: bad shapes, non-finite values, steps outside 1..N, rows outside
            1..steps.
    """
    u = np.asarray(u, dtype=float)
    n = u.shape[0] if u.ndim == 2 else 0
    s = n if steps is None else int(steps)
    if not MIN_STEPS <= s <= n:
        raise PolicyError(f'steps: {s} outside {MIN_STEPS}..{n} (the plan length)')
    r = s if rows is None else int(rows)
    if not MIN_STEPS <= r <= s:
        raise PolicyError(f'rows: {r} outside {MIN_STEPS}..{s} (the steps)')
    return Policy(int(stamp_ns), int(dt_ns), u[:r].copy(),
                  np.array(np.asarray(x, dtype=float)[:r]),
                  np.array(np.asarray(K, dtype=float)[:r]),
                  np.array(tau_min, dtype=float), np.array(tau_max, dtype=float),
                  None if Kb is None else np.array(np.asarray(Kb, dtype=float)[:r]),
                  None if b_plan is None else np.array(b_plan, dtype=float),
                  None if r == s else s)


def encode_policy(policy: Policy) -> Tuple[Dims, int, np.ndarray]:
    """(layout.dim as (label, size, stride), data_offset, data) of ``policy``."""
    s = policy.rows
    data = np.empty(HEADER_SIZE + s * FIELDS)
    sec, nanosec = divmod(policy.stamp_ns, NS_PER_S)
    data[0:4] = (sec, nanosec, policy.dt_ns, policy.steps)
    data[4:10] = policy.tau_min
    data[10:16] = policy.tau_max
    data[16:HEADER_SIZE] = policy.b_plan
    rows = data[HEADER_SIZE:].reshape(s, FIELDS)
    rows[:, :N_Q] = policy.u
    rows[:, N_Q:N_Q + N_JOINT_STATE] = policy.x
    k0 = N_Q + N_JOINT_STATE
    k1 = k0 + N_Q * N_JOINT_STATE
    rows[:, k0:k1] = policy.K.reshape(s, N_Q * N_JOINT_STATE)
    rows[:, k1:] = policy.Kb.reshape(s, N_Q * N_BASE)
    dims = [(DIM_STEPS, s, s * FIELDS), (DIM_FIELDS, FIELDS, FIELDS)]
    return dims, HEADER_SIZE, data


def _integer(value: float, field: str) -> int:
    if not (math.isfinite(value) and value >= 0 and value == int(value)):
        raise PolicyError(f'{field}: expected a non-negative integer, got {value}')
    return int(value)


def decode_policy(dims: Sequence[Tuple[str, int, int]], data_offset: int,
                  data: Sequence[float]) -> Policy:
    """Inverse of :func:`encode_policy`.

    Raises:
        PolicyError: layout or data inconsistent (the text names the field).
    """
    labels = [d[0] for d in dims]
    if labels != [DIM_STEPS, DIM_FIELDS]:
        raise PolicyError(f'layout.dim: labels {labels}, expected {[DIM_STEPS, DIM_FIELDS]}')
    (_, s, stride0), (_, f, stride1) = dims
    if f != FIELDS or stride1 != FIELDS or stride0 != s * FIELDS or s < MIN_STEPS:
        raise PolicyError(f'layout.dim: {list(dims)}, expected steps >= {MIN_STEPS} and '
                          f'{FIELDS} fields')
    if data_offset != HEADER_SIZE:
        raise PolicyError(f'layout.data_offset: {data_offset}, expected {HEADER_SIZE}')
    arr = np.asarray(data, dtype=float)
    if arr.shape != (HEADER_SIZE + s * FIELDS,):
        raise PolicyError(f'data: {arr.size} values, expected {HEADER_SIZE + s * FIELDS}')
    sec = _integer(arr[0], 'data[0] stamp_sec')
    nanosec = _integer(arr[1], 'data[1] stamp_nanosec')
    if nanosec >= NS_PER_S:
        raise PolicyError(f'data[1] stamp_nanosec: {nanosec} >= 1e9')
    dt_ns = _integer(arr[2], 'data[2] dt_ns')
    covers = _integer(arr[3], 'data[3] steps')
    if covers < s:
        raise PolicyError(f'data[3] steps: {arr[3]}, fewer than the {s} rows of layout.dim')
    rows = arr[HEADER_SIZE:].reshape(s, FIELDS)
    k0 = N_Q + N_JOINT_STATE
    k1 = k0 + N_Q * N_JOINT_STATE
    return Policy(sec * NS_PER_S + nanosec, dt_ns, rows[:, :N_Q].copy(),
                  rows[:, N_Q:k0].copy(), rows[:, k0:k1].reshape(s, N_Q, N_JOINT_STATE).copy(),
                  arr[4:10].copy(), arr[10:16].copy(),
                  rows[:, k1:].reshape(s, N_Q, N_BASE).copy(), arr[16:HEADER_SIZE].copy(),
                  None if covers == s else covers)


FRESH = TICK_FRESH
"""Tick source: u_k arrived by its deadline."""
POLICY = TICK_POLICY
"""Tick source: u_k late, the newest policy evaluated at x_k."""
HELD = TICK_HELD
"""Tick source: u_k late and no policy covering t_k: the last torque held."""
TICK_SOURCES = (FRESH, POLICY, HELD)

RECEDING = 'receding'
"""Policy law: the first row's affine law at every step (module docstring)."""
PLAN = 'plan'
"""Policy law: row j of the plan for the j-th tick (module docstring)."""
POLICY_LAWS = (RECEDING, PLAN)


class PolicyFollower:
    """Holds the newest policy and evaluates it for a tick (ROS-free, integer-ns stamps).

    Args:
        dt_ns: the plant's tick length, ns (a policy with another dt is refused).
        max_torque: N m, the plant's own per-joint bound, applied on top of the policy's.
        law: :data:`RECEDING` or :data:`PLAN` (module docstring).
    """

    def __init__(self, dt_ns: int, max_torque: float, law: str = RECEDING) -> None:
        if law not in POLICY_LAWS:
            raise ValueError(f'policy law: expected one of {POLICY_LAWS}, got {law!r}')
        self.dt_ns = int(dt_ns)
        self.max_torque = float(max_torque)
        self.law = law
        self.policy: Optional[Policy] = None
        """The newest accepted policy (None before the first)."""

    def offer(self, policy: Policy, tick_ns: int, t0_ns: int) -> Optional[str]:
        """Keep ``policy`` if it is newer than the held one; returns None (kept) or the reason
        it is refused: 'malformed' (another dt, or a compact policy under the plan law, which
        needs every row), 'out_of_order' (older than or as old as the held one), 'future'
        (solved for a state after the current tick t_k = ``tick_ns``), 'stale' (solved for a
        state before tick 0, ``t0_ns``: the start gate's x_0 copies)."""
        if policy.dt_ns != self.dt_ns or (self.law == PLAN and policy.rows < policy.steps):
            return 'malformed'    # another dt, or a compact policy for the row-j law
        if self.policy is not None and policy.stamp_ns <= self.policy.stamp_ns:
            return 'out_of_order'
        if policy.stamp_ns > tick_ns:
            return 'future'
        if policy.stamp_ns < t0_ns:
            return 'stale'
        self.policy = policy
        return None

    def torque(self, tick_ns: int, xj: np.ndarray, b: Optional[np.ndarray] = None
               ) -> Optional[Tuple[int, np.ndarray]]:
        """(j, torque N m) of the held policy for the tick stamped ``tick_ns`` at joint state
        ``xj`` = [q, qd] (12) and base input ``b`` (9, None: no feedforward), by the follower's
        law (row 0 or row j), clipped to the policy's bounds and to +-max_torque; None without
        a policy or when t_k is outside its steps."""
        if self.policy is None:
            return None
        j = self.policy.step_index(tick_ns)
        if j is None:
            return None
        row = 0 if self.law == RECEDING else j
        if row >= self.policy.rows:
            return None    # a compact policy has no row j for the plan law
        tau = self.policy.torque(row, xj, b)
        return j, np.clip(tau, -self.max_torque, self.max_torque)
