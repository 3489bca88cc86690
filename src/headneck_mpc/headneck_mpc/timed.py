"""The RTI MPC with neuromuscular timing: delayed senses, efference copy, activation (ROS-free).

:class:`TimedController` has the ``make_step`` API of :class:`headneck_mpc.solver.
RtiController` and wraps one whose OCP models the muscles (``settings.timing``,
:mod:`headneck_plant.neuromuscular`; n_s, n_m the sensory and motor delays in ticks, alpha the
activation factor per tick: in the efference copy alpha_act on a joint whose command exceeds
its torque in magnitude, alpha_deact otherwise, as the plant's motor path). At tick k, given
the plant state x_k and perturbation d_k:

1. **Senses**: it uses the joint state of x_{k-n_s} and the trunk's motion (the trunk state of
   x_{k-n_v} and d_{k-n_v}; n_v = n_s unless ``timing.vestibular_delay`` is set) (before the
   start: x_0, d_0, a body at rest).
2. **Efference copy**: it predicts the joint state forward over the n_s + n_m ticks until its
   new command can act, with the commands it has sent (c_{k-n_s-n_m} .. c_{k-1}, which reach
   the muscles at ticks k-n_s .. k+n_m-1) through its own activation model
   a_j = a_{j-1} + alpha (c_{j-n_m} - a_{j-1}) and the OCP's RK4 step, the trunk motion held
   at the sensed sample (it does not know the trunk's motion after it).
3. **OCP**: it solves the RTI step from the predicted z_{k+n_m} = [q, qd, a_{k+n_m-1}] (the
   activation states of :func:`headneck_mpc.ocp.activation_sensitivities` when tau_act > 0);
   the first control is the command c_k, which the plant's motor path applies from tick
   k + n_m on.

A call may come ``ticks`` > 1 ticks after the previous one (a real-time MPC node that dropped
states answers the newest, ``states_dropped``): the senses of the ticks between are the
linear interpolation of the two states and perturbations it has, and the efference copy holds
the previous command over them, the torque the plant's motor path applies for a tick that
got no command under its hold and its ``receding`` policy law (zero gains: the first planned
command, which is the command sent; under ``policy_law: plan`` the plant applies planned rows
instead and the efference copy differs from it over the gap). The plan
(:attr:`last_solution`) starts at tick k + n_m (:attr:`plan_offset_ticks`); the MPC node
stamps its prediction message with it.

The efference copy starts full of the first command and the activation model at it, as the
plant's motor path does (:class:`headneck_plant.neuromuscular.MotorPath` with ``initial``
None): both describe a person already holding the first command's torque. The first tick
solves from the activation u_ref (the gravity torque reference) without prediction. A slower
deactivation (``timing.deactivation``) is in the efference copy (the torque the plant applies
is predicted with it); the OCP plans with tau_act for rising and falling torque alike: with
each joint's branch in the RTI QP (the branch depends on the command the QP chooses) the
loop diverged (docs/science.md, "Neuromuscular timing").

Its :meth:`policy` has zero gains: the plan's feedback acts on the controller's own predicted
state, which the plant does not have; a plant that misses a command applies the plan's
commands (feedforward; under the plant's ``receding`` law, its first row: the previous
command held).
"""

from dataclasses import replace
import math
from typing import Optional, Tuple

import casadi as ca
import numpy as np

from headneck_common.conventions import N_JOINT_STATE, N_PERTURBATION, N_Q, N_STATE
from headneck_common.conventions import STATE_RPY_BASE
from headneck_plant.codegen import compile_functions, DEFAULT_CFLAGS, load_compiled
from headneck_plant.dynamics import Dynamics
from headneck_plant.integrator import rk4
from headneck_plant.neuromuscular import activation_step
from headneck_mpc.controller_stats import ControllerStats, Policy
from headneck_mpc.ocp import MpcConfigError, MpcSettings
from headneck_mpc.qp_codegen import Buffered
from headneck_mpc.solver import RtiController


class TimedController:
    """RTI MPC with sensory and motor delays and muscle activation (module docstring).

    Args:
        settings: OCP and solver settings; ``settings.timing`` must not be zero.
        dynamics: the MPC's prediction model.
        compiled: generated C for the OCP and the prediction step (False: interpreted).

    Raises:
        MpcConfigError: zero timing (use :class:`RtiController`).
    """

    def __init__(self, settings: MpcSettings, dynamics: Dynamics, compiled: bool = True
                 ) -> None:
        if settings.timing.is_zero:
            raise MpcConfigError('timing: all zero; the RtiController is the model without '
                                 'timing')
        self.inner = RtiController(settings, dynamics, compiled)
        self.dynamics = dynamics
        self.n_s, self.n_m = settings.timing.ticks(settings.dt)
        self.n_v = settings.timing.vestibular_ticks(settings.dt)
        self.alphas = settings.timing.alphas(settings.dt)
        """(alpha_act, alpha_deact): the activation factors per tick, as the plant's."""
        slowest = min(self.alphas)
        self._settle = 1 if slowest >= 1.0 else int(math.ceil(
            math.log(1e-12) / math.log(1.0 - slowest)))
        """Ticks after which the activation model is within 1e-12 of a held command (its
        error falls by 1 - alpha per tick): the longest hold a gap needs."""
        n = self.n_s + self.n_m
        self._predict: Optional[Buffered] = None
        self._sent_flat = np.zeros(N_Q * n)
        self._sent = self._sent_flat.reshape(n, N_Q)
        """The efference copy c_{k-n} .. c_{k-1} (N m), oldest first."""
        if n:
            predict = prediction_function(dynamics, settings.dt, settings.substeps, n)
            if compiled:
                predict = load_compiled(compile_functions('headneck_mpc_predict', [predict],
                                                          DEFAULT_CFLAGS), predict.name())
            self._predict = Buffered(predict, {3: self._sent_flat})
            self._predict.args[4][:] = self.alphas
        self._n_act = self.inner.problem.n_act
        self._x_in = np.zeros(N_STATE + self._n_act)
        self._ring = max(self.n_s, self.n_v) + 1
        self._xs_ring = np.zeros((self._ring, N_STATE))
        self._ds_ring = np.zeros((self._ring, N_PERTURBATION))
        self._xs = np.zeros(N_STATE)
        """The sensed state: joint part of tick k - n_s, trunk part of tick k - n_v."""
        self._zero_gains: Optional[Tuple[np.ndarray, np.ndarray]] = None
        self.reset()

    # -- the RtiController API --------------------------------------------------------------

    @property
    def settings(self) -> MpcSettings:
        """The inner controller's settings (weights may change at run time)."""
        return self.inner.settings

    @property
    def stats(self) -> ControllerStats:
        """The inner controller's statistics."""
        return self.inner.stats

    @stats.setter
    def stats(self, value: ControllerStats) -> None:
        self.inner.stats = value

    @property
    def last_solution(self) -> Optional[Tuple[np.ndarray, np.ndarray]]:
        """(X (N+1, nx), U (N, 6)) of the last good step, from the predicted state."""
        return self.inner.last_solution

    @last_solution.setter
    def last_solution(self, value: None) -> None:
        self.inner.last_solution = value

    @property
    def plan_offset_ticks(self) -> int:
        """n_m: the plan's first state is predicted for tick k + n_m, when c_k acts."""
        return self.n_m

    @property
    def activation_estimate(self) -> Optional[np.ndarray]:
        """The activation model's torque (6, N m) of tick k - n_s after the step of tick k:
        what the plant's motor path applied then if every command reached it or was covered
        as :meth:`make_step` assumes (a copy; None before the first step)."""
        return None if self._activation is None else self._activation.copy()

    def set_weights(self, **weights: object) -> None:
        """As :meth:`RtiController.set_weights`."""
        self.inner.set_weights(**weights)

    def reset(self) -> None:
        """Forget the plan, the senses and the efference copy (the next step is a first)."""
        self.inner.reset()
        self._ring_pos = -1                 # -1: nothing sensed yet
        self._activation: Optional[np.ndarray] = None
        """The activation model's a_{k-n_s-1} (N m): the torque of the tick before the
        sensed one; None before the first command."""
        self._last_sent = np.zeros(N_Q)
        """The last command sent (N m)."""

    def prepare(self) -> None:
        """The inner controller's preparation phase."""
        self.inner.prepare()

    def make_step(self, x: np.ndarray, d: np.ndarray,
                  d_preview: Optional[np.ndarray] = None, ticks: int = 1) -> np.ndarray:
        """The command c_k (6, N m) for the plant state x_k (24) and perturbation d_k (6),
        ``ticks`` ticks after the previous call (1: the next tick; ignored on the first);
        see the module docstring. A perturbation preview is refused: a delayed sense of the
        trunk and a preview of its future contradict each other.
        """
        if isinstance(ticks, bool) or not isinstance(ticks, (int, np.integer)) or ticks < 1:
            raise ValueError(f'ticks: expected an integer >= 1, got {ticks!r}')
        if d_preview is not None:
            raise ValueError('d_preview: not with neuromuscular timing (the controller '
                             'senses the trunk motion late)')
        if not (type(x) is np.ndarray and type(d) is np.ndarray and x.shape == (N_STATE,)
                and d.shape == (N_PERTURBATION,)):
            x = np.asarray(x, dtype=float).ravel()
            d = np.asarray(d, dtype=float).ravel()
            if x.shape != (N_STATE,) or d.shape != (N_PERTURBATION,):
                raise ValueError(f'x, d: expected {N_STATE} and {N_PERTURBATION} values, got '
                                 f'{x.size} and {d.size}')
        if not math.isfinite(float(np.add.reduce(x)) + float(np.add.reduce(d))):
            raise ValueError('x/d: non-finite value')     # never into the senses
        ring = self._ring
        if self._ring_pos < 0:                 # before the start: at rest as at tick 0
            self._xs_ring[:] = x
            self._ds_ring[:] = d
            self._ring_pos = 0
        else:
            if ticks > 1:
                self._fill_gap(x, d, int(ticks))
            self._xs_ring[self._ring_pos] = x
            self._ds_ring[self._ring_pos] = d
            self._ring_pos = (self._ring_pos + 1) % ring
        i_s = (self._ring_pos - 1 - self.n_s) % ring        # tick k - n_s
        i_v = (self._ring_pos - 1 - self.n_v) % ring        # tick k - n_v
        xs, ds = self._xs, self._ds_ring[i_v]
        xs[:N_JOINT_STATE] = self._xs_ring[i_s, :N_JOINT_STATE]
        xs[N_JOINT_STATE:] = self._xs_ring[i_v, N_JOINT_STATE:]
        x_in = self._x_in
        x_in[:N_STATE] = xs
        if self._activation is None:
            a = self.inner.torque_reference(xs[STATE_RPY_BASE])
        elif self._predict is None:
            a = self._activation
        else:
            pred = self._predict
            pred.args[0][:] = xs
            pred.args[1][:] = ds
            pred.args[2][:] = self._activation
            pred()
            x_in[:N_JOINT_STATE] = pred.res[0]
            a = pred.res[1]
        if self._n_act:
            x_in[N_STATE:] = a
        command = self.inner.make_step(x_in, ds)
        self._remember(command)
        return command

    def _fill_gap(self, x: np.ndarray, d: np.ndarray, ticks: int) -> None:
        """The ticks - 1 ticks without a call (module docstring): interpolated senses, the
        previous command held in the efference copy and the activation model."""
        ring = self._ring
        newest = (self._ring_pos - 1) % ring
        x0, d0 = self._xs_ring[newest].copy(), self._ds_ring[newest].copy()
        dx, dd = x - x0, d - d0
        rpy = dx[STATE_RPY_BASE]         # the trunk's angles the short way round
        dx[STATE_RPY_BASE] = (rpy + math.pi) % (2.0 * math.pi) - math.pi
        for j in range(max(1, ticks - ring + 1), ticks):   # older ones leave the ring unread
            w = j / ticks
            self._xs_ring[self._ring_pos] = x0 + w * dx
            self._ds_ring[self._ring_pos] = d0 + w * dd
            self._ring_pos = (self._ring_pos + 1) % ring
        if self._activation is None:
            return
        previous = self._last_sent
        for _ in range(min(ticks - 1, len(self._sent) + self._settle)):
            self._remember(previous)

    def _remember(self, command: np.ndarray) -> None:
        """The efference copy of c_k; the activation model advances one tick."""
        sent = self._sent
        self._last_sent = command.copy()
        if self._activation is None:
            self._activation = command.copy()
            sent[:] = command
            return
        if not len(sent):
            oldest = command
        else:
            oldest = sent[0].copy()
            sent[:-1] = sent[1:]
            sent[-1] = command
        self._activation = activation_step(self._activation, oldest, *self.alphas)

    def planned_torque(self, ticks: int) -> Optional[np.ndarray]:
        """The plan's command ``ticks`` ticks after the last step's (see RtiController)."""
        return self.inner.planned_torque(ticks)

    def policy(self) -> Optional[Policy]:
        """The plan's commands as a policy with zero gains (module docstring), or None."""
        p = self.inner.policy()
        if p is None:
            return None
        n = len(p.u)
        if self._zero_gains is None or len(self._zero_gains[0]) != n:
            zeros = (np.zeros((n, N_Q, N_JOINT_STATE)), np.zeros_like(p.Kb))
            for z in zeros:
                z.setflags(write=False)     # shared by every policy sent
            self._zero_gains = zeros
        return replace(p, x=p.x[:, :N_JOINT_STATE].copy(), K=self._zero_gains[0],
                       Kb=self._zero_gains[1])


def prediction_function(dynamics: Dynamics, dt: float, substeps: int, ticks: int
                        ) -> ca.Function:
    """``mpc_predict(x, d, a, c, alpha) -> (xj, a_end)``: the efference-copy prediction of
    the module docstring in one function. From the sensed plant state x (24) and perturbation d
    (6; their base input held), the activation a (6, N m, the torque of the tick before) and
    the ``ticks`` commands c (6 x ticks, N m, oldest first) that reach the muscles on the
    ticks from the sensed one on: a_j = a_{j-1} + alpha_j (c_j - a_{j-1}) (alpha (2) =
    [alpha_act, alpha_deact], alpha_act where |c_j| > |a_{j-1}|) and the joint state
    (12) stepped with a_j by the OCP's RK4 (``dt`` s, ``substeps``); returns the joint state
    ``ticks`` ticks later and the last activation."""
    step = rk4(dynamics.ode_joint, dt, substeps, 'mpc_step')
    x = ca.SX.sym('x', N_STATE)
    d = ca.SX.sym('d', N_PERTURBATION)
    a0 = ca.SX.sym('a', N_Q)
    c = ca.SX.sym('c', N_Q, ticks)
    alpha = ca.SX.sym('alpha', 2)
    b = dynamics.base_input(x, d)
    xj, a = x[:N_JOINT_STATE], a0
    for j in range(ticks):
        cj = c[:, j]
        a = a + ca.if_else(ca.fabs(cj) > ca.fabs(a), alpha[0], alpha[1]) * (cj - a)
        xj = step(xj, a, b)
    return ca.Function('mpc_predict', [x, d, a0, c, alpha], [xj, a],
                       ['x', 'd', 'a', 'c', 'alpha'], ['xj', 'a_end'])


def make_rti(settings: MpcSettings, dynamics: Dynamics, compiled: bool = True):
    """The real-time controller of ``settings``: :class:`TimedController` with timing, else
    :class:`RtiController`."""
    if settings.timing.is_zero:
        return RtiController(settings, dynamics, compiled)
    return TimedController(settings, dynamics, compiled)
