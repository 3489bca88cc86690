"""The plant loop's vocabulary (ROS-free): input kinds, rejection reasons, settings, errors.

What the nodes, the offline loops and the tests share about :class:`headneck_plant.plant.PlantLoop`
without building one: the input kinds and every reason an input is rejected for, the loop's
typed settings (:class:`PlantSettings`, units in its docstring), the limit stop
(:class:`PlantLimitError`) and the joint reordering of incoming JointState-like pairs.
"""

from dataclasses import dataclass
import math
from typing import Sequence, Tuple

import numpy as np

from headneck_common.conventions import JOINT_NAMES, NS_PER_S
from headneck_plant.integrator import IntegratorSettings
from headneck_plant.neuromuscular import NeuromuscularTiming
from headneck_plant.policy import POLICY_LAWS, RECEDING


COMMAND = 'command'
"""Input kind: joint torques u (N m, 6, JOINT_NAMES order)."""
PERTURBATION = 'perturbation'
"""Input kind: trunk perturbation d = [a (m/s^2), alpha (rad/s^2)] (6, world frame)."""
POLICY_INPUT = 'policy'
"""Input kind: the MPC's policy (plan and gains, :class:`headneck_plant.policy.Policy`)."""
INPUT_KINDS: Tuple[str, ...] = (COMMAND, PERTURBATION, POLICY_INPUT)

REJECT_REASONS: Tuple[str, ...] = (
    'malformed', 'non_finite', 'out_of_range', 'out_of_order', 'stale', 'future')
"""Every reason an offered input can be rejected for (see the module docstring)."""

BACKENDS: Tuple[str, ...] = ('casadi', 'compiled')
"""casadi: the SX virtual machine (bit-identical to PlantIntegrator.step); compiled: the same
function generated to C and compiled (headneck_plant.codegen, COMPILED_CFLAGS), also
bit-identical and ~25x faster per step (measured 6 us vs 150 us median for the bare step)."""


class PlantLimitError(RuntimeError):
    """The state left the joint limits or became non-finite; the run must stop.

    Attributes:
        name: the joint (JOINT_NAMES) or state component that failed.
        quantity: 'position' (rad), 'velocity' (rad/s) or 'state' (non-finite).
        value: the offending value.
        limit: the violated limit (nan for non-finite).
        k: index of the tick whose step failed (x_k -> x_{k+1}).
        x_next: the rejected state (24).
    """

    def __init__(self, name: str, quantity: str, value: float, limit: float, k: int,
                 x_next: np.ndarray) -> None:
        if quantity == 'state':
            text = f'{name} is non-finite ({value}) after step {k} -> {k + 1}'
        else:
            unit = 'rad' if quantity == 'position' else 'rad/s'
            text = (f'joint {name} {quantity} {value:.6g} {unit} beyond its limit '
                    f'{limit:.6g} {unit} after step {k} -> {k + 1}')
        super().__init__(text)
        self.name = name
        self.quantity = quantity
        self.value = value
        self.limit = limit
        self.k = k
        self.x_next = x_next


@dataclass(frozen=True)
class PlantSettings:
    """Settings of :class:`PlantLoop`.

    Attributes:
        integrator: tick length dt (s) and RK4 substeps.
        lockstep: True: ``ready`` requires u_k (and d_k if ``require_perturbation``);
            False (real time): the caller ticks on its own clock, missing commands are deadline
            misses.
        require_perturbation: lockstep only: wait for d_k stamped t_k as well (False: use the
            latest accepted perturbation, zeros before the first; a run without a player).
        max_torque: N m, per component; our choice 100, far above the MPC's +-20 N m bounds
            (paper), so only a broken controller trips it.
        max_linear_accel: m/s^2, norm of a; our choice 50 (5 g), far above seated torso
            perturbations (references.md: Forbes et al. 2013 multisines).
        max_angular_accel: rad/s^2, norm of alpha; our choice 100.
        perturbation_max_age: s, real time only: a perturbation older than t_k minus this is
            stale; our choice 0.05 (10 ticks, the data QoS depth).
        backend: 'casadi' or 'compiled' (see BACKENDS).
        t0_ns: stamp of tick 0, ns (lockstep 0; real time the wall clock at start).
        command_max_age: s, real time only: a late command up to this much older than t_k
            is accepted as the held command (applied from the next tick on; the tick it
            missed is a deadline miss); older ones are ``stale``. 0 = strict: only u_k.
            Our choice: 0.010 s = 2 ticks (the newest command that arrived answers x_{k-1}
            or x_{k-2}, fresher than the last on-time one; measured on a loaded 2-core
            machine: with 0 every late answer is dropped and the head falls within ~1 s).
        imu: build the virtual head and trunk IMUs (:meth:`PlantLoop.imu`; compiled like
            the step, in a library of its own, ``headneck_plant_imu``).
        policy_law: real time: how a deadline miss evaluates the MPC's policy,
            ``receding`` (its first row at every step; measured to match fresh solves) or
            ``plan`` (row j): :mod:`headneck_plant.policy`.
        perturbation_lookahead: perturbations stamped up to this many ticks after t_k are
            kept for their tick instead of being rejected as ``future`` (lockstep) or held at
            once (real time: the step x_k -> x_{k+1} would use d_{k+1}); 0 = strict in
            lockstep, latest-held in real time. The node's default 10 = the data QoS depth,
            our choice; the real-time player sends d_k ``lead_ticks`` early.
        timing: the motor side of the neuromuscular timing (motor delay, activation,
            deactivation; :class:`headneck_plant.neuromuscular.MotorPath`): the command of
            tick k reaches the muscles n_m ticks later and the joint torque follows it through
            the activation; zero (default): the command is the torque of its tick.
    """

    integrator: IntegratorSettings = IntegratorSettings()
    lockstep: bool = True
    require_perturbation: bool = True
    max_torque: float = 100.0
    max_linear_accel: float = 50.0
    max_angular_accel: float = 100.0
    perturbation_max_age: float = 0.05
    backend: str = 'casadi'
    t0_ns: int = 0
    perturbation_lookahead: int = 0
    command_max_age: float = 0.010
    imu: bool = False
    policy_law: str = RECEDING
    timing: NeuromuscularTiming = NeuromuscularTiming()

    def __post_init__(self) -> None:
        if self.policy_law not in POLICY_LAWS:
            raise ValueError(f'policy_law: expected one of {POLICY_LAWS}, got '
                             f'{self.policy_law!r}')
        for name in ('max_torque', 'max_linear_accel', 'max_angular_accel',
                     'perturbation_max_age'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name}: must be finite and > 0, got {value}')
        if self.backend not in BACKENDS:
            raise ValueError(f'backend: expected one of {BACKENDS}, got {self.backend!r}')
        if self.t0_ns < 0:
            raise ValueError(f't0_ns: must be >= 0, got {self.t0_ns}')
        if not (math.isfinite(self.command_max_age) and self.command_max_age >= 0.0):
            raise ValueError(f'command_max_age: must be finite and >= 0, got '
                             f'{self.command_max_age}')
        if self.perturbation_lookahead < 0:
            raise ValueError(f'perturbation_lookahead: must be >= 0 ticks, got '
                             f'{self.perturbation_lookahead}')
        dt_ns = self.integrator.dt * NS_PER_S
        if not (dt_ns >= 1.0 and abs(dt_ns - round(dt_ns)) < 1e-3):
            raise ValueError(f'dt: {self.integrator.dt} s is not a whole number of ns')

    @property
    def dt_ns(self) -> int:
        """Tick length, ns."""
        return int(round(self.integrator.dt * NS_PER_S))


def reorder_joints(names: Sequence[str], values: Sequence[float]) -> np.ndarray:
    """Values in JOINT_NAMES order from a (names, values) pair, e.g. a JointState's effort.

    Raises:
        ValueError: the names are not a permutation of JOINT_NAMES, or the lengths differ.
    """
    names = list(names)
    if len(values) != len(names):
        raise ValueError(f'{len(names)} names but {len(values)} values')
    if names == list(JOINT_NAMES):
        return np.asarray(values, dtype=float)
    if sorted(names) != sorted(JOINT_NAMES):
        raise ValueError(f'expected joints {list(JOINT_NAMES)}, got {names}')
    return np.asarray([values[names.index(n)] for n in JOINT_NAMES], dtype=float)
