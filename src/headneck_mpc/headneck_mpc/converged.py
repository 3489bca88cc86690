"""The OCP solved to convergence each tick (ROS-free): Gauss-Newton SQP on the RTI
controller's compiled functions, or IPOPT with the exact Hessian; for validation and the
benchmark's reference, not real time. Same API as :class:`headneck_mpc.solver.RtiController`.
"""

from dataclasses import replace
import time
from typing import Optional, Tuple

import casadi as ca
import numpy as np

from headneck_common.conventions import STATE_RPY_BASE
from headneck_plant.dynamics import Dynamics
from headneck_plant.integrator import rk4
from headneck_plant.neuromuscular import refuse_timing
from headneck_mpc.controller_stats import ControllerStats, Policy
from headneck_mpc.ocp import (
    gravity_torque, lsq_functions, MpcConfigError, MpcSettings, NB, NU, NX, OcpLayout)
from headneck_mpc.solver import RtiController


class ConvergedController:
    """The same OCP solved to convergence at every call (validation reference).

    Args:
        settings, dynamics: as :class:`RtiController`.
        method: 'sqp' (Gauss-Newton SQP with full steps on the compiled RTI functions, until
            the step infinity-norm < converged_tol or converged_iter_max) or 'ipopt'
            (CasADi nlpsol, exact Hessian, warm-started from the previous solution).
        rti: an existing RtiController to reuse its compiled functions (method 'sqp').
    """

    def __init__(self, settings: MpcSettings, dynamics: Dynamics, method: str = 'sqp',
                 rti: Optional[RtiController] = None) -> None:
        if method not in ('sqp', 'ipopt'):
            raise ValueError(f'method: expected "sqp" or "ipopt", got {method!r}')
        refuse_timing(settings.timing, 'converged controller', 'it has no neuromuscular '
                      'timing (use mode rti)', MpcConfigError)
        self.settings = settings
        self.dynamics = dynamics
        self.method = method
        self.stats = ControllerStats()
        self.layout = OcpLayout(settings.horizon)
        if method == 'sqp':
            # The inner iterations have no time budget (validation, not real time).
            self._rti = rti if rti is not None else RtiController(
                replace(settings, feedback_budget_ms=1e9), dynamics)
            self._rti.reset()
        else:
            self._rti = None
            self._build_ipopt()
        self.reset()

    def reset(self) -> None:
        """Forget the warm start."""
        self._w: Optional[np.ndarray] = None
        self._lam_g: Optional[np.ndarray] = None
        if self._rti is not None:
            self._rti.reset()
        self.last_solution: Optional[Tuple[np.ndarray, np.ndarray]] = None

    def prepare(self) -> None:
        """No preparation phase (everything happens in make_step); kept for the common API."""

    def planned_torque(self, ticks: int) -> Optional[np.ndarray]:
        """As :meth:`RtiController.planned_torque`, from the last converged solution."""
        if self.last_solution is None or not 0 <= ticks < self.settings.horizon:
            return None
        return np.clip(self.last_solution[1][ticks], self.settings.tau_min,
                       self.settings.tau_max)

    def policy(self) -> Optional[Policy]:
        """As :meth:`RtiController.policy`: method 'sqp' the gains of its last iteration;
        'ipopt' the converged plan with zero gains (an open-loop plan)."""
        if self._rti is not None:
            return self._rti.policy()
        if self.last_solution is None:
            return None
        xs, us = self.last_solution
        n = self.settings.horizon
        return Policy(u=us.copy(), x=xs.copy(), K=np.zeros((n, NU, NX)), age=0,
                      Kb=np.zeros((n, NU, NB)), b_plan=np.zeros(NB))

    def set_weights(self, **weights: object) -> None:
        """As :meth:`RtiController.set_weights`."""
        if self._rti is not None:
            self._rti.set_weights(**weights)
            self.settings = self._rti.settings
        else:
            tmp = replace(self.settings, **{k: (float(v) if k.endswith('world') else tuple(v))
                                            for k, v in weights.items()})
            self.settings = tmp
            self._build_ipopt()

    def make_step(self, x: np.ndarray, d: np.ndarray,
                  d_preview: Optional[np.ndarray] = None) -> np.ndarray:
        """Converged torques (6, N m) for plant state x (24) and perturbation d (6)."""
        t0 = time.perf_counter()
        self.stats.calls += 1
        if self.method == 'sqp':
            tau = self._sqp(x, d, d_preview)
        else:
            tau = self._ipopt(x, d, d_preview)
        self.stats.feedback_ms.append(1e3 * (time.perf_counter() - t0))
        return tau

    def _sqp(self, x: np.ndarray, d: np.ndarray, d_preview: Optional[np.ndarray]
             ) -> np.ndarray:
        rti = self._rti
        x, d = rti._check_inputs(x, d)
        if rti._have_traj:
            rti._shift()
        tau = np.zeros(NU)
        status = 'ok'
        for it in range(self.settings.converged_iter_max):
            prev = rti._w.copy() if rti._have_traj else None
            rti._prepared = False      # re-linearize at the current iterate
            tau = rti.make_step(x, d, d_preview)
            if rti.stats.status != 'ok':
                status = rti.stats.status
                break
            if prev is not None and it > 0 and np.max(np.abs(rti._w - prev)) < \
                    self.settings.converged_tol:
                break
        self.stats.sqp_iterations = it + 1
        self.stats.status = status
        self.last_solution = rti.last_solution
        return tau

    # -- IPOPT ------------------------------------------------------------------------------

    def _build_ipopt(self) -> None:
        s, lay, n = self.settings, self.layout, self.settings.horizon
        step = rk4(self.dynamics.ode_joint, s.dt, s.substeps, 'mpc_step')
        stage_lsq, terminal_lsq = lsq_functions()
        w = ca.MX.sym('w', lay.n_w)
        p_b = ca.MX.sym('b', NB, n)
        p_rpy = ca.MX.sym('rpy', 3)
        xs = [w[lay.x_index[k].tolist()] for k in range(n + 1)]
        us = [w[lay.u_index[k].tolist()] for k in range(n)]
        wy, wyn = s.stage_weights(), s.terminal_weights()
        u_ref = s.torque_reference_gain() * gravity_torque(self.dynamics)(p_rpy)
        cost = 0
        gaps = []
        for k in range(n):
            y = stage_lsq(xs[k], us[k], p_rpy, u_ref)[0]
            cost += 0.5 * ca.sum1(wy * y ** 2)
            gaps.append(step(xs[k], us[k], p_b[:, k]) - xs[k + 1])
        yn = terminal_lsq(xs[n], p_rpy)[0]
        cost += 0.5 * ca.sum1(wyn * yn ** 2)
        nlp = {'x': w, 'p': ca.vertcat(ca.vec(p_b), p_rpy), 'f': cost, 'g': ca.vertcat(*gaps)}
        opts = {'expand': True, 'print_time': False,
                'ipopt': {'print_level': 0, 'tol': 1e-10, 'max_iter': 200,
                          'warm_start_init_point': 'yes', 'sb': 'yes'}}
        self._nlp = ca.nlpsol('mpc_ipopt', 'ipopt', nlp, opts)
        tmp = RtiController.__new__(RtiController)
        tmp.layout, tmp.settings = lay, s
        RtiController._set_bounds(tmp, s)
        self._lbw, self._ubw = tmp._lbw, tmp._ubw

    def _ipopt(self, x: np.ndarray, d: np.ndarray, d_preview: Optional[np.ndarray]
               ) -> np.ndarray:
        lay, n = self.layout, self.settings.horizon
        x = np.asarray(x, dtype=float).ravel()
        d = np.asarray(d, dtype=float).ravel()
        if d_preview is None:
            b = np.tile(np.asarray(self.dynamics.base_input(x, d)).ravel(), (n, 1))
        else:
            b = np.asarray(self.dynamics.base_input.map(n)(
                np.tile(x, (n, 1)).T, np.asarray(d_preview).T)).T
        lbw, ubw = self._lbw.copy(), self._ubw.copy()
        lbw[lay.x_index[0]] = x[:NX]
        ubw[lay.x_index[0]] = x[:NX]
        if self._w is None:
            w0 = lay.join(np.tile(x[:NX], (n + 1, 1)), np.zeros((n, NU)))
            lam = np.zeros(NX * n)
        else:
            xs, us = lay.split(self._w)
            w0 = lay.join(np.vstack([xs[1:], xs[-1:]]), np.vstack([us[1:], us[-1:]]))
            w0[lay.x_index[0]] = x[:NX]
            lam = self._lam_g
        sol = self._nlp(x0=w0, lbx=lbw, ubx=ubw, lbg=0, ubg=0, lam_g0=lam,
                        p=np.concatenate([b.T.ravel(order='F'), x[STATE_RPY_BASE]]))
        st = self._nlp.stats()
        self.stats.status = 'ok' if st.get('success', False) else str(st.get('return_status'))
        self.stats.sqp_iterations = int(st.get('iter_count', 0))
        w = np.asarray(sol['x']).ravel()
        self._w = w
        self._lam_g = np.asarray(sol['lam_g']).ravel()
        xs, us = lay.split(w)
        self.last_solution = (xs, us)
        return np.clip(us[0], self.settings.tau_min, self.settings.tau_max)
