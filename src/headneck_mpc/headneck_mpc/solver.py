"""Warm-started real-time NMPC of the head-neck: ``make_step(x, d) -> tau``.

ROS-free. Two controllers with the same API:

- :class:`RtiController`: real-time iteration (one Gauss-Newton SQP step per tick, Diehl's
  RTI). The preparation phase (``prepare()``, called after the command is sent) shifts the
  previous solution, computes the 25 stage sensitivities (chain rule through the RK4 stages),
  the gaps and the LSQ gradient and Gauss-Newton Hessian. The feedback phase
  (``make_step``) only fixes the measured initial state, corrects the gaps for the newly
  measured perturbation (x_{k+1} gap += E_k (b_new - b_prep)) and solves the structured QP
  with HPIPM (mode ``speed_abs``). Both phases are one generated-C function each, compiled
  once with the system compiler (``headneck_plant.codegen``) and cached.
- :class:`ConvergedController`: the same OCP solved to convergence, by Gauss-Newton SQP on the
  same compiled functions (``method='sqp'``) or by IPOPT with exact Hessian
  (``method='ipopt'``); for validation and for the benchmark's reference.

QP variables are deltas dw about the linearization point w_bar, ordered
[dx0, du0, dx1, ..., dx_N] so HPIPM sees the OCP structure; gap rows read
A_k dx_k + B_k du_k - dx_{k+1} = -(F(x_k, u_k, b_k) - x_{k+1}) - E_k db_k; dx0 is fixed by equal
bounds.

State bounds may make an RTI QP infeasible (the measured state can lie where no torque within
+-20 N m keeps x_1 inside). Our choice: state bounds apply to x_1..x_N only, and after a failed
QP the controller drops them for ``relax_ticks`` ticks (torque bounds only: always feasible).
Failure handling: a failed QP, a non-finite result or a blown feedback budget never emits its
result; the controller emits the shifted previous plan (while it lasts), else zero torque,
counts it, and recovers on the next tick.

The generated C and the OCP functions are in :mod:`headneck_mpc.qp_codegen`, the statistics
and the policy in :mod:`headneck_mpc.controller_stats`, the converged controller in
:mod:`headneck_mpc.converged`; this module is the RTI controller (longer than 400 lines as one
thing: both phases share its trajectory, buffers and fallback state).

Longer than ~400 lines because it is one class, :class:`RtiController`, whose preparation and
feedback phases share the solver's buffers and warm start; the OCP it solves is in
:mod:`headneck_mpc.ocp`, the QP code generation in :mod:`headneck_mpc.qp_codegen`.
"""

from collections import deque
from dataclasses import replace
import ctypes
import math
import time
from typing import Deque, Optional, Tuple

import numpy as np

from headneck_common.conventions import N_PERTURBATION, N_STATE, STATE_RPY_BASE
from headneck_plant.dynamics import Dynamics
from headneck_mpc.controller_stats import ControllerStats, Policy
from headneck_mpc.ocp import MpcConfigError, MpcSettings, NB, NU, NX, WEIGHT_FIELDS
from headneck_mpc.qp_codegen import (
    Buffered, build_compiled, HPIPM_STATS_GLOBALS, Problem, SolverBuildError)
from headneck_mpc.riccati import NZ_C

_FAULT_KINDS = ('qp_failure', 'nonfinite', 'budget')


class RtiController:
    """Real-time iteration NMPC (see module docstring).

    Args:
        settings: OCP and solver settings.
        dynamics: the MPC's prediction model (its own body, may differ from the plant's).
        compiled: use generated C (default); False evaluates the same CasADi functions
            interpreted (slow; for debugging and tests of the formulation).

    The trajectory is held as one vector w = [x0, u0, ..., x_N] (the QP layout).
    """

    def __init__(self, settings: MpcSettings, dynamics: Dynamics, compiled: bool = True
                 ) -> None:
        self.settings = settings
        self.dynamics = dynamics
        self.problem = Problem(settings, dynamics)
        self.layout = self.problem.layout
        self.nx = self.problem.nx
        """OCP states per stage: 12, or 18 with activation states (then x of make_step has
        30 entries: the plant state, then the activation, N m)."""
        self._n_in = N_STATE + self.problem.n_act
        self._qp_iter: Optional[ctypes.c_int] = None
        if compiled:
            self._prepare_fn, self._rollout_fn, self._feedback_fn, lib_f = build_compiled(
                self.problem)
            self._qp_lib = ctypes.CDLL(str(lib_f))
            self._qp_iter = ctypes.c_int.in_dll(self._qp_lib, HPIPM_STATS_GLOBALS[0])
            self._qp_status = ctypes.c_int.in_dll(self._qp_lib, HPIPM_STATS_GLOBALS[1])
        else:
            self._prepare_fn, self._feedback_fn = self.problem.prepare, self.problem.feedback
            self._rollout_fn = self.problem.rollout
        n, n_w = settings.horizon, self.layout.n_w
        self._w = np.zeros(n_w)
        self._b = np.zeros((n, NB))          # C order = the 9 x N column-major argument
        self._prep = Buffered(self._prepare_fn, {0: self._w, 1: self._b})
        self._rpy, self._wy, self._wyn, self._tref = self._prep.args[2:6]
        self._tref[:] = settings.torque_reference_gain()
        if self.problem.n_act:       # the activation factor per tick, an input of the C code
            self._prep.args[6][:] = settings.timing.alphas(settings.dt)[0]
        self._db = np.zeros((n, NB))
        self._lbw_buf = np.zeros(n_w)
        self._ubw_buf = np.zeros(n_w)
        shared = {i: self._prep.res[i] for i in range(5)}     # H, g, A, gaps, E
        shared.update({5: self._db, 6: self._lbw_buf, 7: self._ubw_buf})
        # Riccati outputs (column-major nonzeros of dense matrices): K (6 x 12N), k (6 x 10N)
        self._gains = self._prep.res[5].reshape(n * self.nx, NU).T
        res = self._prep.res
        self._roll = Buffered(self._rollout_fn, {0: res[2], 1: res[3], 2: res[4], 3: res[5],
                                                 4: res[6], 7: self._w})
        self._roll_x, self._roll_d, self._roll_b = (self._roll.args[i] for i in (5, 6, 8))
        self._roll_lbw, self._roll_ubw = self._roll.args[9], self._roll.args[10]
        self._w_new, self._violation, self._finite_check, self._b_roll = self._roll.res
        self._roll_relaxed: Optional[bool] = None     # which bounds _roll_lbw/_ubw hold
        self._use_riccati = settings.qp_backend == 'riccati'
        self._plan_gains = np.zeros((NU, n * self.nx))
        self._ffs = self._prep.res[6].reshape(n * NZ_C, NU).T       # k (6 x 10N)
        self._plan_ffs = np.zeros((NU, n * NZ_C))
        self._plan_b = np.zeros(NB)
        self._fb = Buffered(self._feedback_fn, shared)
        self._dw = self._fb.res[0]
        self._base = Buffered(dynamics.base_input)
        self._x0_idx = self.layout.x_index[0]
        self._wy[:] = settings.stage_weights()
        self._wyn[:] = settings.terminal_weights()
        self._set_bounds(settings)
        self._faults: Deque[str] = deque()
        self.stats = ControllerStats()
        self.reset()

    # -- configuration ----------------------------------------------------------------------

    def _set_bounds(self, s: MpcSettings) -> None:
        lay, n = self.layout, s.horizon
        xlo, xhi = s.state_bounds()
        ulo, uhi = s.torque_bounds()
        self._lbw = np.full(lay.n_w, -np.inf)
        self._ubw = np.full(lay.n_w, np.inf)
        # joint states only: activation states stay within the torque bounds by construction
        self._lbw[lay.x_index[1:, :NX]] = np.tile(xlo, (n, 1))
        self._ubw[lay.x_index[1:, :NX]] = np.tile(xhi, (n, 1))
        self._lbw[lay.u_index] = np.tile(ulo, (n, 1))
        self._ubw[lay.u_index] = np.tile(uhi, (n, 1))
        self._lbw_relaxed = self._lbw.copy()
        self._ubw_relaxed = self._ubw.copy()
        self._lbw_relaxed[lay.x_index[1:]] = -np.inf
        self._ubw_relaxed[lay.x_index[1:]] = np.inf
        self._tau_lo, self._tau_hi = ulo, uhi

    def set_weights(self, **weights: object) -> None:
        """Change cost weights at run time (no recompilation; they are inputs of the compiled
        preparation). Keyword names are the MpcSettings weight fields: w_q, w_qd, w_tau,
        w_head_pitch_world, wn_q, wn_qd, wn_head_pitch_world. Takes effect at the next
        prepare() (or make_step after reset()).

        Raises:
            MpcConfigError: unknown name or bad value (named).
        """
        bad = [k for k in weights if k not in WEIGHT_FIELDS]
        if bad:
            raise MpcConfigError(f'set_weights: unknown weight(s) {bad} (allowed: '
                                 f'{WEIGHT_FIELDS})')
        conv = {k: (float(v) if k.endswith('world') else tuple(float(c) for c in v))
                for k, v in weights.items()}
        self.settings = replace(self.settings, **conv)
        self._wy[:] = self.settings.stage_weights()
        self._wyn[:] = self.settings.terminal_weights()
        self._prepared = False

    def set_torque_reference(self, kind: str) -> None:
        """Switch the LSQ torque reference ('gravity' or 'zero', see headneck_mpc.ocp) at run
        time (a compiled input, no recompilation); takes effect at the next preparation.

        Raises:
            MpcConfigError: unknown kind.
        """
        self.settings = replace(self.settings, torque_reference=kind)   # validates
        self._tref[:] = self.settings.torque_reference_gain()
        self._prepared = False

    def inject_fault(self, kind: str, ticks: int = 1) -> None:
        """Testing aid: make the next ``ticks`` feedback phases fail as ``kind``
        ('qp_failure', 'nonfinite' or 'budget'), exercising the fallback path."""
        if kind not in _FAULT_KINDS:
            raise ValueError(f'inject_fault: kind must be one of {_FAULT_KINDS}, got {kind!r}')
        self._faults.extend([kind] * int(ticks))

    def reset(self) -> None:
        """Forget the trajectory and plan (next make_step starts from a cold, zero-torque
        guess); counters are kept."""
        self._have_traj = False
        self._prepared = False
        self._plan: Optional[np.ndarray] = None          # w of the last good solution
        self._plan_age = 0
        self._relax_left = 0
        self._b_uniform = True       # self._b has the same row on every stage
        self._b_uniform_next = True
        self.last_solution: Optional[Tuple[np.ndarray, np.ndarray]] = None

    # -- the two phases ---------------------------------------------------------------------

    def base_inputs(self, x: np.ndarray, d: np.ndarray,
                    d_preview: Optional[np.ndarray] = None) -> np.ndarray:
        """Base inputs b_k (N, 9) over the horizon: trunk state held at x, perturbation held
        at d or taken row by row from d_preview (N, 6)."""
        n = self.settings.horizon
        if d_preview is None:
            return np.broadcast_to(self._base_row(x, d), (n, NB))
        dp = np.asarray(d_preview, dtype=float)
        if dp.shape != (n, N_PERTURBATION):
            raise ValueError(f'd_preview: expected shape ({n}, {N_PERTURBATION}), got '
                             f'{dp.shape}')
        if not np.all(np.isfinite(dp)):
            raise ValueError('d_preview: non-finite value')
        return np.asarray(self.problem.base_input_map(np.tile(x[:N_STATE], (n, 1)).T,
                                                      dp.T)).T

    def _base_row(self, x: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Base input b (9) of state x and perturbation d; a view of a reused buffer."""
        self._base.args[0][:] = x[:N_STATE]
        self._base.args[1][:] = d
        self._base()
        return self._base.res[0]

    def _check_inputs(self, x: np.ndarray, d: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        if (type(x) is np.ndarray and type(d) is np.ndarray and x.dtype == np.float64
                and d.dtype == np.float64 and x.shape == (self._n_in,)
                and d.shape == (N_PERTURBATION,)):
            # fast path (the tick's own arrays): one reduction; inf - inf and NaN give NaN
            if math.isfinite(float(np.add.reduce(x)) + float(np.add.reduce(d))):
                return x, d
        x = np.asarray(x, dtype=float).ravel()
        d = np.asarray(d, dtype=float).ravel()
        if x.shape != (self._n_in,):
            raise ValueError(f'x: expected {self._n_in} values, got {x.size}')
        if d.shape != (N_PERTURBATION,):
            raise ValueError(f'd: expected {N_PERTURBATION} values, got {d.size}')
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(d))):
            raise ValueError('x/d: non-finite value')
        return x, d

    def torque_reference(self, rpy: np.ndarray) -> np.ndarray:
        """The LSQ torque reference u_ref (6, N m) at trunk orientation rpy (rad)."""
        gain = self.settings.torque_reference_gain()
        return gain * np.asarray(self.problem.gravity_torque(rpy)).ravel()

    def _cold_start(self, xj: np.ndarray, b: np.ndarray, rpy: np.ndarray) -> None:
        """Initial guess: the measured state held over the horizon, controls = u_ref."""
        lay = self.layout
        self._w[:] = 0.0
        self._w[lay.x_index] = xj
        self._w[lay.u_index] = self.torque_reference(rpy)
        self._b[:] = b
        self._b_uniform = self._b_uniform_next
        self._have_traj = True

    def _run_prepare(self) -> None:
        if self._prep() != 0:
            raise SolverBuildError('mpc_prepare returned an error code')
        self._prepared = True

    def prepare(self) -> None:
        """Preparation phase: shift the last solution by one tick and linearize about it
        (sensitivities, gaps, LSQ gradient/Hessian). Call after the command has been sent."""
        if not self._have_traj:
            return
        t0 = time.perf_counter()
        self._shift()
        self._run_prepare()
        self.stats.prepare_ms.append(1e3 * (time.perf_counter() - t0))

    def _shift(self) -> None:
        """Shift w and b by one stage; the last control and state are repeated."""
        nxu = self.nx + NU
        w = self._w
        w[:-nxu] = w[nxu:].copy()     # x_N and u_{N-1} stay as they were (repeated)
        self._b[:-1] = self._b[1:].copy()

    def make_step(self, x: np.ndarray, d: np.ndarray,
                  d_preview: Optional[np.ndarray] = None) -> np.ndarray:
        """Feedback phase: torques (6, N m, JOINT_NAMES order) for plant state x (24) and
        perturbation d (6: trunk linear accel m/s^2, angular accel rad/s^2, world frame);
        d_preview (N, 6) optional perturbation preview, row k held over interval k.

        Never returns non-finite values or torques outside the bounds (see fallback).
        """
        t0 = time.perf_counter()
        riccati = self._use_riccati and d_preview is None and not self._faults
        tried = False
        if riccati and self._prepared and self._b_uniform and type(x) is np.ndarray and \
                type(d) is np.ndarray and x.shape == (self._n_in,) and \
                d.shape == (N_PERTURBATION,) and x.dtype == np.float64 and \
                d.dtype == np.float64:
            # The tick's own arrays: no conversion; finiteness of x and d is checked by the
            # compiled step (and by _check_inputs below when it fails).
            tried = True
            plan, age = self._plan, self._plan_age
            tau = self._riccati_step(x, d)
            if tau is not None:
                return self._finish(x, t0, tau, 'ok', None, plan, age)
        x, d = self._check_inputs(x, d)
        xj = np.concatenate((x[:NX], x[N_STATE:])) if self.problem.n_act else x[:NX]
        # (9,) row held over the horizon, or (N, 9) rows of a preview; both broadcast into _b
        b = self._base_row(x, d) if d_preview is None else self.base_inputs(x, d, d_preview)
        self._b_uniform_next = d_preview is None
        if not self._have_traj:
            self._cold_start(xj, b, x[STATE_RPY_BASE])
            self._prepared = False
        if not self._prepared:
            self._rpy[:] = x[STATE_RPY_BASE]
            self._run_prepare()
        plan, age = self._plan, self._plan_age
        if riccati and self._b_uniform and not tried:
            tried = True
            tau = self._riccati_step(x, d)
            if tau is not None:
                return self._finish(x, t0, tau, 'ok', None, plan, age)
        if tried:
            # the bound-free solution would violate a bound (or is not finite): the full QP
            self.stats.bound_active_ticks += 1
        fault = self._faults.popleft() if self._faults else None
        tau, status = self._feedback(xj, b, fault)
        return self._finish(x, t0, tau, status, fault, plan, age)

    def _finish(self, x: np.ndarray, t0: float, tau: np.ndarray, status: str,
                fault: Optional[str], plan: Optional[np.ndarray], age: int) -> np.ndarray:
        """Budget check, fallback, bookkeeping of a feedback phase; returns the torque."""
        self.stats.calls += 1
        if status == 'ok' and (fault == 'budget' or 1e3 * (time.perf_counter() - t0)
                               > self.settings.feedback_budget_ms):
            # The new solution is valid (kept as linearization point) but late: answer from
            # the previous plan if there is one, else the late one is the best we have.
            self.stats.budget_overruns += 1
            if plan is not None:
                status = 'budget'
        if status != 'ok':
            tau = self._fallback(status, plan, age)
        self._rpy[:] = x[STATE_RPY_BASE]   # trunk orientation for the next preparation
        # This linearization is used up: a make_step without prepare() before it linearizes
        # again (about the unshifted trajectory) instead of reusing QP data of an old point.
        self._prepared = False
        self.stats.status = status
        self.stats.feedback_ms.append(1e3 * (time.perf_counter() - t0))
        return tau

    def _riccati_step(self, x: np.ndarray, d: np.ndarray) -> Optional[np.ndarray]:
        """The feedback phase of backend 'riccati' for a prepared tick without preview or
        injected fault: the bound-free QP solution (one compiled call: base input, forward
        pass, bound check). Returns u_0, or None when the plan would violate a bound or is not
        finite (or an input is not finite): the caller then takes the general path."""
        relaxed = self._relax_left > 0
        if self._roll_relaxed is not relaxed:
            self._roll_lbw[:] = self._lbw_relaxed if relaxed else self._lbw
            self._roll_ubw[:] = self._ubw_relaxed if relaxed else self._ubw
            self._roll_relaxed = relaxed
        self._roll_x[:] = x
        self._roll_d[:] = d
        self._roll_b[:] = self._b[0]
        self._roll()
        if not (self._violation[0] <= 0.0 and math.isfinite(self._finite_check[0])):
            return None
        if relaxed:
            self._relax_left -= 1
            self.stats.relaxed_ticks += 1
        self._w[:] = self._w_new
        return self._accept(self._b_roll, clip=False)[0]

    def _feedback(self, xj: np.ndarray, b: np.ndarray, fault: Optional[str]
                  ) -> Tuple[np.ndarray, str]:
        """Solve this tick's QP with HPIPM."""
        w = self._w
        relaxed = self._relax_left > 0
        lbw = self._lbw_relaxed if relaxed else self._lbw
        ubw = self._ubw_relaxed if relaxed else self._ubw
        np.subtract(b, self._b, out=self._db)
        if relaxed:
            self._relax_left -= 1
            self.stats.relaxed_ticks += 1
        np.subtract(lbw, w, out=self._lbw_buf)
        np.subtract(ubw, w, out=self._ubw_buf)
        dx0 = xj - w[self._x0_idx]
        self._lbw_buf[self._x0_idx] = dx0
        self._ubw_buf[self._x0_idx] = dx0
        self.stats.qp_ticks += 1
        ret = 1 if fault == 'qp_failure' else self._fb()
        if self._qp_iter is not None and fault != 'qp_failure':
            self.stats.qp_iterations = self._qp_iter.value
            self.stats.qp_iter_history.append(self._qp_iter.value)
            self.stats.qp_status = self._qp_status.value
        if ret != 0:
            self.stats.qp_failures += 1
            self._relax_left = self.settings.relax_ticks
            return np.zeros(NU), 'qp_failed'
        dw = self._dw
        if fault == 'nonfinite' or not np.isfinite(dw).all():
            self.stats.nonfinite += 1
            return np.zeros(NU), 'nonfinite'
        w += dw
        return self._accept(b)

    def _accept(self, b: np.ndarray, clip: bool = True) -> Tuple[np.ndarray, str]:
        """The new iterate w is this tick's solution: keep it as the plan and its gains.
        clip=False: w is known to satisfy every bound (the Riccati path checked it)."""
        w = self._w
        self._b[:] = b
        self._b_uniform = self._b_uniform_next
        self._plan = w.copy()
        self._plan_age = 0
        np.copyto(self._plan_gains, self._gains)
        np.copyto(self._plan_ffs, self._ffs)
        self._plan_b[:] = self._b[0]
        u0 = w[self.nx:self.nx + NU]
        return (np.clip(u0, self._tau_lo, self._tau_hi) if clip else u0.copy()), 'ok'

    def _fallback(self, status: str, plan: Optional[np.ndarray], age: int) -> np.ndarray:
        """Torque when this tick's QP result is not used: the previous plan shifted by its
        age, else zero torque (and a cold start next tick)."""
        self._plan, self._plan_age = plan, age + 1
        if plan is not None and self._plan_age < self.settings.horizon:
            self.stats.fallback_shifted += 1
            return np.clip(plan[self.layout.u_index[self._plan_age]], self._tau_lo,
                           self._tau_hi)
        self.stats.fallback_zero += 1
        self._plan = None
        if status != 'budget':
            self._have_traj = False   # no usable plan or linearization: cold start next tick
        return np.zeros(NU)

    def planned_torque(self, ticks: int) -> Optional[np.ndarray]:
        """Torques (6, N m) the current plan gives ``ticks`` ticks after the state of the last
        :meth:`make_step` (0 = the torque it returned when that step was 'ok'), within the
        bounds; None without a plan or beyond the horizon. Reads only; the plan is the one the
        budget-overrun fallback answers from."""
        if self._plan is None or ticks < 0:
            return None
        i = self._plan_age + ticks
        if i >= self.settings.horizon:
            return None
        return np.clip(self._plan[self.layout.u_index[i]], self._tau_lo, self._tau_hi)

    def policy(self) -> Optional[Policy]:
        """The last good solution as an affine feedback policy (:class:`Policy`), or None
        before the first good step (and after a fallback to zero torque). Copies: safe to
        keep while the controller runs on."""
        if self._plan is None:
            return None
        xs, us = self.layout.split(self._plan)
        n = self.settings.horizon
        gains = self._plan_gains.reshape(NU, n, self.nx).transpose(1, 0, 2).copy()
        kb = self._plan_ffs.reshape(NU, n, NZ_C)[:, :, 1:].transpose(1, 0, 2).copy()
        return Policy(u=us, x=xs, K=gains, age=self._plan_age, Kb=kb,
                      b_plan=self._plan_b.copy())

    @property
    def last_solution(self) -> Optional[Tuple[np.ndarray, np.ndarray]]:
        """(X (N+1, 12), U (N, 6)) of the last successful QP step, or None."""
        return None if self._plan is None else self.layout.split(self._plan)

    @last_solution.setter
    def last_solution(self, value: None) -> None:
        if value is not None:
            raise ValueError('last_solution can only be cleared')
        self._plan = None
