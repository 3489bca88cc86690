"""ROS-free plant loop: state, tick counter, input validation, zero-order hold, limit stop.

:class:`PlantLoop` holds the plant state x_k (24, layout in :mod:`headneck_common.conventions`)
and the tick index k, with the stamp t_k = t0 + k * dt (integer nanoseconds). Inputs are
offered with their stamps, validated and stored; :meth:`PlantLoop.advance` integrates
x_k -> x_{k+1} over [t_k, t_{k+1}) with the held torque and perturbation (zero-order hold),
as in the tick protocol of docs/interfaces.md:

- lockstep: the caller advances only when :meth:`PlantLoop.ready` (u_k and d_k with stamp t_k
  are held);
- real time: the caller advances on its own clock; if u_k is missing, a deadline miss is
  counted and the newest MPC policy (:mod:`headneck_plant.policy`, offered with
  :meth:`PlantLoop.offer_policy`) is evaluated at x_k for j = (t_k - t_s) / dt while
  0 <= j < S (``policy_ticks``); beyond its steps, or without one, the last accepted command
  is applied (``held_ticks``); the perturbation is the latest accepted one stamped <= t_k (with
  ``perturbation_lookahead``, samples sent early wait for their tick). Lockstep never uses a
  policy (u_k is always there: bit-identical to the offline loop).

After each step the new state is checked against ``BodyModel.limits`` and for finiteness; a
violation raises :class:`PlantLimitError` and the loop stops (the state stays x_k).

Stamp rules for an offered input (checked in this order, first failing rule is the reason):

- ``malformed``: wrong length; ``non_finite``: NaN or inf; ``out_of_range``: a torque
  component beyond ``max_torque`` or ``|a|`` / ``|alpha|`` (Euclidean norms) beyond
  ``max_linear_accel`` / ``max_angular_accel``;
- ``out_of_order``: older than the last accepted input of the same kind;
- ``stale``: older than the current tick t_k (for the real-time perturbation: older than
  t_k - ``perturbation_max_age``, since the player ticks on its own timer; for a real-time
  command: older than t_k - ``command_max_age``: a late command is still the newest one the
  controller sent, so it is held and applied from the next tick on, the tick it missed being
  counted as a deadline miss);
- ``future``: newer than t_k (a command answers a published state, so it cannot be newer).
  Perturbations may be up to ``perturbation_lookahead`` ticks newer (lockstep: the player
  publishes d_{k+1} as soon as it sees /clock t_k, off the critical path; real time: the
  player sends d_k ``lead_ticks`` early so that the MPC holds d_k when x_k arrives); they are
  kept, in stamp order, until their tick comes, so the step x_k -> x_{k+1} uses d_k.

An input with the same stamp as the held one replaces it (last writer wins).

With a motor delay of n_m ticks (settings' ``timing``) the torque of tick k comes from the
command stamped t_{k-n_m} (:class:`headneck_plant.neuromuscular.DelayedCommands`): in real
time a command is in time until n_m ticks after its own tick and is ``stale`` only
``command_max_age`` after that; a deadline miss is a slot whose command has not come.

Real-time start gate (:class:`headneck_plant.schedule.StartGate`, used by the node): until the
first command arrives the loop holds x_0 and is re-based (:meth:`PlantLoop.rebase`) onto the
current wall-clock tick each period; the first valid command answering one of those x_0 copies
starts the clock (:meth:`PlantLoop.start`).

Longer than ~400 lines because it is one class, :class:`PlantLoop`, the plant's tick with its
input validation and hold; its settings, input kinds and errors are in
:mod:`headneck_plant.loop_settings`, the policy law in :mod:`headneck_plant.policy`, the motor
delay and activation (settings' ``timing``) in :mod:`headneck_plant.neuromuscular`.
"""

from dataclasses import dataclass, replace
import math
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from headneck_common.conventions import (
    JOINT_NAMES, N_JOINT_STATE, N_PERTURBATION, N_Q, N_STATE, NS_PER_S, STATE_Q, STATE_QD)
from headneck_plant.codegen import (
    BufferedCall, compile_functions, DEFAULT_CFLAGS, load_compiled)
from headneck_plant.dynamics import Dynamics
from headneck_plant.imu import IMU_OUTPUTS, VirtualImu
from headneck_plant.integrator import rk4
from headneck_plant.markers import marker_shapes, MarkerShape
from headneck_plant.model import BodyModel
from headneck_plant.neuromuscular import DelayedCommands, MotorPath
from headneck_plant.policy import FRESH, HELD, POLICY, Policy, PolicyFollower
from headneck_plant.loop_settings import (
    COMMAND, INPUT_KINDS, PERTURBATION, PlantLimitError, PlantSettings, POLICY_INPUT,
    REJECT_REASONS)

_STATE_NAMES: Tuple[str, ...] = (
    *(f'{n} position' for n in JOINT_NAMES), *(f'{n} velocity' for n in JOINT_NAMES),
    'trunk p_x', 'trunk p_y', 'trunk p_z', 'trunk v_x', 'trunk v_y', 'trunk v_z',
    'trunk roll', 'trunk pitch', 'trunk yaw', 'trunk w_x', 'trunk w_y', 'trunk w_z')


COMPILED_CFLAGS: Tuple[str, ...] = (*DEFAULT_CFLAGS, '-ffp-contract=off')
"""No fused multiply-add contraction: the C step then reproduces the SX virtual machine bit for
bit (measured 0.0 difference over 400 closed-loop ticks; with FMA ~1e-16 per tick)."""


@dataclass(frozen=True)
class HeadSignals:
    """Head kinematics relative to the trunk, all in the trunk frame.

    Attributes:
        position: link-2 CoM (the head CoM; the upper rod is massless in the default body)
            from joint 1, m.
        orientation: head (link 2) orientation relative to the trunk, quaternion [x, y, z, w].
        velocity: CoM velocity relative to the trunk, m/s.
        angular_velocity: head angular velocity relative to the trunk, rad/s.
    """

    position: np.ndarray
    orientation: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray


class PlantLoop:
    """The plant's tick loop: x_k, k, held inputs, counters; see the module docstring.

    Args:
        body: the body model (its ``limits`` stop the run).
        settings: see :class:`PlantSettings`.
        x0: initial state (24); default zeros (upright, trunk at the world origin at rest).
        dynamics: an existing :class:`Dynamics` of ``body`` (built if omitted).

    Raises:
        ValueError: x0 has the wrong size, is non-finite or violates the limits.
    """

    def __init__(self, body: BodyModel, settings: PlantSettings = PlantSettings(),
                 x0: Optional[np.ndarray] = None, dynamics: Optional[Dynamics] = None) -> None:
        self.body = body
        self.settings = settings
        self.dynamics = dynamics if dynamics is not None else Dynamics(body)
        step = rk4(self.dynamics.ode_plant, settings.integrator.dt, settings.integrator.substeps,
                   'plant_step')
        functions = [step, self.dynamics.head, self.dynamics.points]
        if settings.backend == 'compiled':
            lib = compile_functions('headneck_plant_loop', functions, COMPILED_CFLAGS)
            functions = [load_compiled(lib, f.name()) for f in functions]
        self._step, self._head, self._points = (BufferedCall(f) for f in functions)
        self._imu: Optional[BufferedCall] = None
        if settings.imu:
            imu = VirtualImu(self.dynamics).function
            if settings.backend == 'compiled':
                imu = load_compiled(compile_functions('headneck_plant_imu', [imu],
                                                      COMPILED_CFLAGS), imu.name())
            self._imu = BufferedCall(imu)
        self._x_last_step: Optional[np.ndarray] = None
        """x_k of the last step x_k -> x_{k+1} (None before the first)."""
        self._q_min = np.asarray(body.limits.q_min, dtype=float)
        self._q_max = np.asarray(body.limits.q_max, dtype=float)
        self._qd_max = np.asarray(body.limits.qd_max, dtype=float)
        x = np.zeros(N_STATE) if x0 is None else np.array(x0, dtype=float).ravel()
        if x.shape != (N_STATE,):
            raise ValueError(f'x0: expected {N_STATE} values, got {x.size}')
        self._check(x, -1)
        self._x = x
        self._k = 0
        self._tau_held: Optional[Tuple[int, np.ndarray]] = None
        self._d_held: Optional[Tuple[int, np.ndarray]] = None
        self._d_ahead: Dict[int, np.ndarray] = {}  # lockstep: stamp -> d, stamps > t_k
        self._tau_applied = np.zeros(N_Q)
        self._d_applied = np.zeros(N_PERTURBATION)
        timing = settings.timing
        n_m = timing.ticks(settings.integrator.dt)[1]
        self.delayed = DelayedCommands(n_m, settings.dt_ns) if n_m else None
        """Motor delay: the command applied at tick k is the one stamped t_{k-n_m}."""
        self.motor = None if timing.is_zero else MotorPath(
            replace(timing, motor_delay=0.0), None, settings.integrator.dt)
        """The activation (None without timing): command -> applied torque a_k."""
        self.rejections: Dict[str, Dict[str, int]] = {
            kind: {r: 0 for r in REJECT_REASONS} for kind in INPUT_KINDS}
        """Rejected inputs by kind and reason."""
        self.deadline_misses = 0
        """Advances without u_k (the last accepted command was applied instead)."""
        self.perturbation_misses = 0
        """Advances whose perturbation was missing or older than allowed (see advance)."""
        self.failure: Optional[PlantLimitError] = None
        """Set when a step left the limits; the loop no longer advances."""
        self.follower = PolicyFollower(settings.dt_ns, settings.max_torque,
                                       settings.policy_law)
        self._base_input = BufferedCall(self.dynamics.base_input)
        """b(x, d) for the policy's base-input feedforward (policy ticks only)."""
        """The newest MPC policy (real time: applied to ticks without u_k)."""
        self.policy_ticks = 0
        """Real time: deadline misses whose torque came from the policy."""
        self.held_ticks = 0
        """Deadline misses whose torque was the last accepted command (no policy step)."""
        self.last_source: Optional[str] = None
        """Where the torque of the last step came from: FRESH, POLICY or HELD
        (:data:`headneck_plant.policy.TICK_SOURCES`); None before the first step."""
        self.last_policy_step: Optional[int] = None
        """j of the last POLICY step (None otherwise)."""

    # -- state ---------------------------------------------------------------------------------

    @property
    def k(self) -> int:
        """Index of the current tick (x_k is the current state)."""
        return self._k

    @property
    def x(self) -> np.ndarray:
        """Current state x_k (24), a copy."""
        return self._x.copy()

    def stamp_ns(self, k: Optional[int] = None) -> int:
        """t_k in ns (default: the current tick)."""
        return self.settings.t0_ns + (self._k if k is None else k) * self.settings.dt_ns

    @property
    def time(self) -> float:
        """Elapsed time k * dt since tick 0, s."""
        return self._k * self.settings.integrator.dt

    @property
    def applied_torque(self) -> np.ndarray:
        """Torque held over the tick that just ended [t_{k-1}, t_k), N m (zeros at k = 0)."""
        return self._tau_applied.copy()

    @property
    def applied_perturbation(self) -> np.ndarray:
        """Perturbation held over the tick that just ended (zeros at k = 0)."""
        return self._d_applied.copy()

    # -- inputs --------------------------------------------------------------------------------

    def reject(self, kind: str, reason: str) -> str:
        """Count a rejection found by the caller (e.g. a malformed message); returns reason."""
        self.rejections[kind][reason] += 1
        return reason

    def _validate_stamp(self, kind: str, stamp_ns: int,
                        held: Optional[Tuple[int, np.ndarray]]) -> Optional[str]:
        tick = self.stamp_ns()
        if held is not None and stamp_ns < held[0]:
            return 'out_of_order'
        realtime_d = kind == PERTURBATION and not self.settings.lockstep
        lag = 0     # a delayed command is still in time n_m ticks after its own
        if self.settings.lockstep:
            max_age = 0.0
        elif kind == PERTURBATION:
            max_age = self.settings.perturbation_max_age
        else:
            max_age = self.settings.command_max_age
            lag = self.delayed.n_m * self.settings.dt_ns if self.delayed else 0
        oldest = tick - int(round(max_age * NS_PER_S)) - lag
        if stamp_ns < oldest:
            return 'stale'
        if stamp_ns > tick and not realtime_d:
            return 'future'
        return None

    def check_command(self, tau: Sequence[float]) -> Tuple[Optional[str], np.ndarray]:
        """Value checks of a command (no stamp rule, nothing counted): (reason or None,
        the torques as a float array)."""
        arr = np.asarray(tau, dtype=float).ravel()
        if arr.shape != (N_Q,):
            return 'malformed', arr
        if not np.all(np.isfinite(arr)):
            return 'non_finite', arr
        if np.any(np.abs(arr) > self.settings.max_torque):
            return 'out_of_range', arr
        return None, arr

    def offer_command(self, stamp_ns: int, tau: Sequence[float]) -> Optional[str]:
        """Validate and store joint torques (N m, JOINT_NAMES order) stamped ``stamp_ns``.

        Returns None if accepted, else the rejection reason (also counted).
        """
        reason, arr = self.check_command(tau)
        if reason is not None:
            return self.reject(COMMAND, reason)
        reason = self._validate_stamp(COMMAND, int(stamp_ns), self._tau_held)
        if reason is not None:
            return self.reject(COMMAND, reason)
        self._tau_held = (int(stamp_ns), arr.copy())
        if self.delayed is not None:
            self.delayed.put(int(stamp_ns), arr)
        return None

    def offer_perturbation(self, stamp_ns: int, d: Sequence[float]) -> Optional[str]:
        """Validate and store a trunk perturbation [a (m/s^2), alpha (rad/s^2)], world frame.

        Returns None if accepted, else the rejection reason (also counted).
        """
        arr = np.asarray(d, dtype=float).ravel()
        if arr.shape != (N_PERTURBATION,):
            return self.reject(PERTURBATION, 'malformed')
        if not np.all(np.isfinite(arr)):
            return self.reject(PERTURBATION, 'non_finite')
        if (np.linalg.norm(arr[0:3]) > self.settings.max_linear_accel
                or np.linalg.norm(arr[3:6]) > self.settings.max_angular_accel):
            return self.reject(PERTURBATION, 'out_of_range')
        stamp_ns = int(stamp_ns)
        tick = self.stamp_ns()
        ahead = self.settings.perturbation_lookahead * self.settings.dt_ns
        if ahead and stamp_ns > tick:
            newest = max(self._d_ahead) if self._d_ahead else None
            if newest is not None and stamp_ns < newest:
                return self.reject(PERTURBATION, 'out_of_order')
            if stamp_ns > tick + ahead:
                return self.reject(PERTURBATION, 'future')
            self._d_ahead[stamp_ns] = arr.copy()
            return None
        if self._d_ahead and stamp_ns <= tick:
            return self.reject(PERTURBATION, 'out_of_order')  # older than a kept later one
        reason = self._validate_stamp(PERTURBATION, stamp_ns, self._d_held)
        if reason is not None:
            return self.reject(PERTURBATION, reason)
        self._d_held = (stamp_ns, arr.copy())
        return None

    def offer_policy(self, policy: Policy) -> Optional[str]:
        """Keep the MPC's ``policy`` if it is newer than the held one and solved for a state of
        this run (t_0 <= t_s <= t_k). Returns None if kept, else the reason (counted):
        'malformed' (another dt), 'out_of_order', 'future', 'stale'."""
        reason = self.follower.offer(policy, self.stamp_ns(), self.settings.t0_ns)
        if reason is not None:
            return self.reject(POLICY_INPUT, reason)
        return None

    def rebase(self, t0_ns: int) -> None:
        """Move tick 0 to stamp ``t0_ns`` (ns); only before the first step (the real-time
        start gate re-stamps the held x_0 onto the wall clock each period).

        Raises:
            RuntimeError: the loop has already advanced.
        """
        if self._k != 0:
            raise RuntimeError(f'rebase: the loop already advanced to tick {self._k}')
        self.settings = replace(self.settings, t0_ns=int(t0_ns))

    def start(self, t0_ns: int, tau: Sequence[float], stamp_ns: Optional[int] = None) -> None:
        """Start the clock at tick 0 = ``t0_ns`` with ``tau`` (the start command stamped
        ``stamp_ns`` < t0, already checked with :meth:`check_command`) as the last accepted
        command: it is applied if u_0 misses its deadline (counted), instead of zeros."""
        self.rebase(t0_ns)
        self.follower.policy = None   # a policy for an x_0 copy does not know t0
        held = int(t0_ns) - self.settings.dt_ns
        if stamp_ns is not None:
            held = min(held, int(stamp_ns))
        self._tau_held = (held, np.asarray(tau, dtype=float).copy())
        if self.delayed is not None:   # the muscles held it before t0
            self.delayed.prefill(int(t0_ns), self._tau_held[1], held)

    def _needs_perturbation(self) -> bool:
        return self.settings.lockstep and self.settings.require_perturbation

    def ready(self, k: Optional[int] = None) -> bool:
        """Lockstep: u_k (and d_k if required) with stamp t_k are held and the loop runs."""
        if self.failure is not None:
            return False
        tick = self.stamp_ns(k)
        if self._tau_held is None or self._tau_held[0] != tick:
            return False
        if self._needs_perturbation():
            return self._d_held is not None and self._d_held[0] == tick
        return True

    # -- tick ----------------------------------------------------------------------------------

    def advance(self) -> np.ndarray:
        """Integrate x_k -> x_{k+1} with the held inputs, check limits, k += 1; return x_{k+1}.

        Torque: u_k if held (stamp t_k; with a motor delay the command stamped t_{k-n_m}),
        ``last_source`` FRESH; else ``deadline_misses`` += 1
        and, in real time, the held policy at x_k and b(x_k, d_k) if it covers t_k
        (``policy_ticks`` += 1,
        POLICY), otherwise the last accepted command, zeros before the first
        (``held_ticks`` += 1, HELD). Perturbation: lockstep with ``require_perturbation``:
        d_k, else the latest (``perturbation_misses`` += 1); otherwise the latest accepted
        (zeros before the first; in real time a miss is counted if it is older than
        ``perturbation_max_age`` or absent).

        The counters count steps made: a step refused at the limits adds to none of them, so
        k = (steps with a fresh command) + ``deadline_misses`` and ``deadline_misses`` =
        ``policy_ticks`` + ``held_ticks`` always hold.

        Raises:
            PlantLimitError: the new state leaves the limits or is non-finite (the loop keeps
                x_k and refuses to advance again).
        """
        if self.failure is not None:
            raise self.failure
        tick = self.stamp_ns()
        step = None
        d = self._d_held[1] if self._d_held is not None else np.zeros(N_PERTURBATION)
        if self.delayed is not None:      # the command whose muscles act now
            slot, tau = self.delayed.due(tick)
        else:
            slot = tick
            fresh = self._tau_held is not None and self._tau_held[0] == tick
            tau = self._tau_held[1] if fresh else None
        if tau is not None:
            source = FRESH
        else:
            planned = None
            if not self.settings.lockstep and self.follower.policy is not None:
                b = self._base_input(self._x, d)[0]
                planned = self.follower.torque(slot, self._x[:N_JOINT_STATE], b)
            if planned is not None:
                (step, tau), source = planned, POLICY
            elif self.delayed is not None:
                tau, source = self.delayed.held(slot), HELD
            else:
                tau = self._tau_held[1] if self._tau_held is not None else np.zeros(N_Q)
                source = HELD
        if self._needs_perturbation():
            d_missed = self._d_held is None or self._d_held[0] != tick
        elif not self.settings.lockstep and self.settings.require_perturbation:
            max_age = int(round(self.settings.perturbation_max_age * NS_PER_S))
            d_missed = self._d_held is None or self._d_held[0] < tick - max_age
        else:
            d_missed = False
        if self.motor is not None:
            tau = self.motor.step(tau)
        x_next = self._step(self._x, tau, d)[0].copy()
        try:
            self._check(x_next, self._k)
        except PlantLimitError as exc:
            self.failure = exc   # the refused step counts nowhere: k = fresh + misses stays
            raise
        if source != FRESH:
            self.deadline_misses += 1
            if source == POLICY:
                self.policy_ticks += 1
            else:
                self.held_ticks += 1
        self.perturbation_misses += int(d_missed)
        self._x_last_step = self._x    # not a copy: self._x is rebound, never mutated
        self._x = x_next
        self._tau_applied = tau.copy()
        self._d_applied = d.copy()
        self._k += 1
        self.last_source, self.last_policy_step = source, step
        if self._d_ahead:
            nxt = self.stamp_ns()
            for stamp in sorted(s for s in self._d_ahead if s <= nxt):
                self._d_held = (stamp, self._d_ahead.pop(stamp))
        return x_next.copy()

    def _violation(self, x: np.ndarray) -> Optional[Tuple[str, str, float, float]]:
        """First (name, quantity, value, limit) that x violates, or None."""
        q, qd = x[STATE_Q], x[STATE_QD]
        if (np.isfinite(x).all() and (q >= self._q_min).all() and (q <= self._q_max).all()
                and (np.abs(qd) <= self._qd_max).all()):
            return None  # the per-tick fast path; the search below runs once, at the stop
        bad = np.flatnonzero(~np.isfinite(x))
        if bad.size:
            i = int(bad[0])
            return _STATE_NAMES[i], 'state', float(x[i]), math.nan
        for i, name in enumerate(JOINT_NAMES):
            if q[i] < self._q_min[i]:
                return name, 'position', float(q[i]), float(self._q_min[i])
            if q[i] > self._q_max[i]:
                return name, 'position', float(q[i]), float(self._q_max[i])
            if abs(qd[i]) > self._qd_max[i]:
                return name, 'velocity', float(qd[i]), math.copysign(self._qd_max[i], qd[i])
        return None

    def _check(self, x: np.ndarray, k: int) -> None:
        """Raise PlantLimitError (k >= 0) or ValueError (x0, k < 0) if x violates a limit."""
        found = self._violation(x)
        if found is None:
            return
        if k < 0:
            name, quantity, value, limit = found
            if quantity == 'state':
                raise ValueError(f'x0: {name} is non-finite ({value})')
            raise ValueError(f'x0: joint {name} {quantity} {value:.6g} beyond its limit '
                             f'{limit:.6g}')
        raise PlantLimitError(*found, k, x)

    # -- outputs -------------------------------------------------------------------------------

    def joint_state(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q rad, qd rad/s, effort N m) at t_k; effort = torque held over [t_{k-1}, t_k)."""
        return self._x[STATE_Q].copy(), self._x[STATE_QD].copy(), self._tau_applied.copy()

    def head(self) -> HeadSignals:
        """Head pose and twist relative to the trunk at t_k (from Dynamics.head)."""
        out = self._head(self._x)
        names = self.dynamics.head.name_out()
        res = dict(zip(names, out))
        return HeadSignals(res['pos'].copy(), res['quat'].copy(), res['vel'].copy(),
                           res['omega_rel'].copy())

    def imu(self) -> Optional[Dict[str, np.ndarray]]:
        """Virtual IMU readings of the last step x_{k-1} -> x_k, i.e. at t_{k-1} (stamp
        ``stamp_ns(k - 1)``): :class:`headneck_plant.imu.VirtualImu` of x_{k-1}, the torque and
        the perturbation that step applied (the joint accelerations the integrator started
        from: no finite differences). Keys :data:`headneck_plant.imu.IMU_OUTPUTS`
        (views into a buffer overwritten by the next call: copy to keep). None before the
        first step or without ``settings.imu``."""
        if self._imu is None or self._x_last_step is None:
            return None
        out = self._imu(self._x_last_step, self._tau_applied, self._d_applied)
        return dict(zip(IMU_OUTPUTS, out))

    def markers(self) -> List[MarkerShape]:
        """Rods (cylinders) and head spheroid in the trunk frame at t_k."""
        joint2 = self._points(self._x[STATE_Q])[0].copy()
        quat2 = self._head(self._x)[self.dynamics.head.name_out().index('quat')].copy()
        return marker_shapes(self.body, joint2, quat2)
