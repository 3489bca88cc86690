"""Neuromuscular timing: sensory delay, motor delay and muscle activation (ROS-free).

A person senses head motion through the vestibular organs and the neck muscles' spindles, and
acts through muscles; both paths take time (docs/references.md, "Neuromuscular timing"):

- **sensory delay** tau_s: the controller acts on the state and the trunk acceleration sensed
  tau_s ago (vestibulo-collic and cervico-collic reflex latencies); optionally the trunk's
  motion (its state and acceleration, which the brain knows through the vestibular organs:
  the head in space less the neck's angles) with a delay of its own, tau_v, and the joint
  state (neck muscle spindles, joint receptors) with tau_s;
- **motor delay** tau_m: a command reaches the muscles tau_m after it is issued;
- **activation** tau_act (and optionally a slower deactivation tau_deact): first-order
  excitation-activation dynamics between the delayed command and the joint torque.

Discrete form at the tick dt (s), with n_s = round(tau_s / dt), n_m = round(tau_m / dt) and
the command c_k (N m, the torque the controller asks for at tick k):

    a_k = a_{k-1} + alpha (c_{k - n_m} - a_{k-1}),   alpha = 1 - exp(-dt / tau)

a_k the joint torque applied over tick k (N m; the activation reached at the tick's end, held
over the tick), tau = tau_act while |c| exceeds |a| (activating) and tau_deact otherwise.
tau = 0 gives alpha = 1, a_k = c_{k - n_m}; all zero give the model without timing exactly: the
command is the torque of the tick it was computed for.

Delays are whole ticks (5 ms at 200 Hz): :meth:`NeuromuscularTiming.ticks` rounds and
:func:`timing_from_dict` refuses values that are not multiples of dt within 1e-9 s.
"""

from collections import deque
from dataclasses import dataclass, fields
import math
from pathlib import Path
from typing import Any, Deque, Dict, Mapping, Optional, Tuple, Union

import numpy as np

from headneck_common.conventions import N_Q, TICK_DT
from headneck_common.user_input import load_yaml, UserInputError

MAX_DELAY = 0.1
"""s, the largest sensory or motor delay accepted (ours: 4x the slowest neck reflex
latency, ~25 ms, of docs/references.md)."""
MAX_TIME_CONSTANT = 0.2
"""s, the largest activation / deactivation time constant accepted (ours: 3x the slowest
deactivation of docs/references.md, 60 ms)."""


class TimingConfigError(UserInputError):
    """A neuromuscular timing setting is invalid (the message names it)."""


@dataclass(frozen=True)
class NeuromuscularTiming:
    """Sensory and motor delays and activation time constants, s (all >= 0).

    Attributes:
        sensory_delay: tau_s, from the body's motion to the controller's sensed state.
        motor_delay: tau_m, from a command to the muscles.
        activation: tau_act, first-order activation time constant (0: none).
        deactivation: tau_deact, the time constant while the torque falls (0: tau_act).
        vestibular_delay: tau_v, the delay of the trunk's sensed motion (trunk state and
            acceleration; 0: sensory_delay, the joint state's).
    """

    sensory_delay: float = 0.0
    motor_delay: float = 0.0
    activation: float = 0.0
    deactivation: float = 0.0
    vestibular_delay: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            top = MAX_DELAY if f.name.endswith('delay') else MAX_TIME_CONSTANT
            if not isinstance(v, (int, float)) or not math.isfinite(v) or not 0.0 <= v <= top:
                raise TimingConfigError(f'timing.{f.name}: {v!r}: need a number of seconds in '
                                        f'[0, {top:g}]')
            object.__setattr__(self, f.name, float(v))

    @property
    def is_zero(self) -> bool:
        """True when the model has no delay and no activation (the model without timing)."""
        return not (self.sensory_delay or self.motor_delay or self.activation
                    or self.deactivation or self.vestibular_delay)

    def ticks(self, dt: float = TICK_DT) -> Tuple[int, int]:
        """(n_s, n_m): the delays in whole ticks of ``dt`` (s), rounded."""
        return int(round(self.sensory_delay / dt)), int(round(self.motor_delay / dt))

    def vestibular_ticks(self, dt: float = TICK_DT) -> int:
        """n_v: the trunk motion's sensory delay in whole ticks (n_s when not set)."""
        return int(round((self.vestibular_delay or self.sensory_delay) / dt))

    def alphas(self, dt: float = TICK_DT) -> Tuple[float, float]:
        """(alpha_act, alpha_deact): the activation update factors per tick (1: none)."""
        act = 1.0 - math.exp(-dt / self.activation) if self.activation > 0.0 else 1.0
        tau_d = self.deactivation or self.activation
        deact = 1.0 - math.exp(-dt / tau_d) if tau_d > 0.0 else 1.0
        return act, deact

    def as_dict(self) -> dict:
        """The values by name, s."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def timing_from_dict(tree: Mapping[str, Any], where: str = 'timing',
                     dt: float = TICK_DT) -> NeuromuscularTiming:
    """Timing from a mapping of the field names (s); unknown names and delays that are not
    whole ticks of ``dt`` raise :class:`TimingConfigError` naming ``where``."""
    if not isinstance(tree, Mapping):
        raise TimingConfigError(f'{where}: expected a mapping of {", ".join(_names())}')
    unknown = sorted(set(tree) - set(_names()))
    if unknown:
        raise TimingConfigError(f'{where}.{unknown[0]}: unknown; known: {", ".join(_names())}')
    values = {}
    for key, v in tree.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise TimingConfigError(f'{where}.{key}: {v!r}: need a number of seconds')
        values[key] = float(v)
    try:
        timing = NeuromuscularTiming(**values)
    except TimingConfigError as exc:
        raise TimingConfigError(f'{where}: {exc}') from None
    for key in ('sensory_delay', 'motor_delay', 'vestibular_delay'):
        v = getattr(timing, key)
        if abs(v / dt - round(v / dt)) * dt > 1e-9:
            raise TimingConfigError(f'{where}.{key}: {v:g} s is not a whole number of ticks of '
                                    f'{dt:g} s')
    return timing


DEFAULT_TIMING = NeuromuscularTiming(sensory_delay=0.015, motor_delay=0.010, activation=0.040,
                                     vestibular_delay=0.005)
"""The default model's neuromuscular timing, s (config/mpc.yaml's ``timing:`` section, for
which its weights are fitted to the B8EC readings within the literature's ranges:
docs/science.md, "Neuromuscular timing"; docs/references.md): joint state sensed 15 ms late,
trunk motion 5 ms, motor delay 10 ms, activation 40 ms (deactivation = activation). The
plant node's muscles when it is given no ``timing_file``, the MPC's (``MpcSettings()``)."""


def refuse_timing(timing: Optional[NeuromuscularTiming], where: str, why: str,
                  error: type = TimingConfigError) -> None:
    """Raise ``error`` (a UserInputError subclass: one line, exit 2) as ``<where>: timing:
    <why>`` when ``timing`` is set: for a consumer without neuromuscular timing, so that timed
    settings never run without their timing."""
    if timing is not None and not timing.is_zero:
        raise error(f'{where}: timing: {why}')


def load_timing_file(path: Union[str, Path]) -> NeuromuscularTiming:
    """The top-level ``timing:`` section of a YAML file (an MPC settings file written by
    ``fit --published NAME --timing``, or a file of its own); zero timing without one. An
    unreadable file or a bad section raises :class:`TimingConfigError` naming the file."""
    timing = timing_section(path)
    return NeuromuscularTiming() if timing is None else timing


def timing_section(path: Union[str, Path]) -> Optional[NeuromuscularTiming]:
    """As :func:`load_timing_file`, but None when the file has no ``timing:`` section."""
    tree = load_yaml(Path(path), TimingConfigError)
    if not isinstance(tree, Mapping) or 'timing' not in tree:
        return None
    return timing_from_dict(tree['timing'], where=f'{path}: timing')


def _names() -> Tuple[str, ...]:
    return tuple(f.name for f in fields(NeuromuscularTiming))


def activation_step(a: np.ndarray, c: np.ndarray, alpha_act: float,
                    alpha_deact: Optional[float] = None) -> np.ndarray:
    """One tick of the activation from the torque ``a`` toward the delayed command ``c``
    (both N m, 6; a new array): alpha_act per joint while |c| > |a|, else alpha_deact
    (default alpha_act); alpha 1 is the command itself (module docstring)."""
    alpha_deact = alpha_act if alpha_deact is None else alpha_deact
    if alpha_act == 1.0 and alpha_deact == 1.0:
        return np.array(c, dtype=float)
    if alpha_act == alpha_deact:
        return a + alpha_act * (c - a)
    return a + np.where(np.abs(c) > np.abs(a), alpha_act, alpha_deact) * (c - a)


class MotorPath:
    """The motor side of the timing in the plant: the command delay line and the activation.

    ``step(c_k)`` takes the command of tick k (N m, 6) and returns a_k, the torque applied over
    tick k (module docstring). The delay line starts filled with ``initial`` (the start
    torque), the activation at ``initial``; ``initial`` None: at the first command (a person
    already holding the torque the controller first asks for; what
    :class:`headneck_mpc.timed.TimedController` assumes of its own past).
    """

    def __init__(self, timing: NeuromuscularTiming, initial: Optional[np.ndarray] = None,
                 dt: float = TICK_DT) -> None:
        self.timing = timing
        _, self.n_m = timing.ticks(dt)
        self.alpha_act, self.alpha_deact = timing.alphas(dt)
        self.reset(initial)

    def reset(self, initial: Optional[np.ndarray] = None) -> None:
        """Delay line and activation at ``initial`` (N m, 6; None: at the first command)."""
        self.activation: Optional[np.ndarray] = None
        self._line: Deque[np.ndarray] = deque()
        if initial is not None:
            initial = np.asarray(initial, dtype=float).reshape(N_Q).copy()
            self.activation = initial.copy()
            self._line.extend(initial.copy() for _ in range(self.n_m))

    def step(self, command: np.ndarray) -> np.ndarray:
        """a_k for the command c_k (both N m, 6)."""
        c = np.asarray(command, dtype=float).reshape(N_Q)
        if self.activation is None:
            self.reset(c)
        if self.n_m:
            self._line.append(c.copy())
            c = self._line.popleft()
        self.activation = activation_step(self.activation, c, self.alpha_act, self.alpha_deact)
        return self.activation.copy()

    @property
    def pending(self) -> np.ndarray:
        """(n_m, 6) the commands issued but not yet at the muscles, oldest first (N m; empty
        before the first command)."""
        return np.array(list(self._line)).reshape(len(self._line), N_Q)


class DelayedCommands:
    """The commands of a plant with a motor delay of n_m ticks, by stamp (integer ns): the
    command whose muscles act at tick k is the one stamped t_{k - n_m}, so in real time a
    command is in time until n_m ticks after its own tick (the MPC's latency budget grows by
    the motor delay). Before the first command's stamp its slots hold the first command (as
    :class:`MotorPath` with ``initial`` None). Used by :class:`headneck_plant.plant.PlantLoop`
    with a :class:`MotorPath` of the activation only.
    """

    def __init__(self, n_m: int, dt_ns: int) -> None:
        self.n_m = int(n_m)
        self.dt_ns = int(dt_ns)
        self._by_stamp: Dict[int, np.ndarray] = {}
        self._first: Optional[Tuple[int, np.ndarray]] = None

    def put(self, stamp_ns: int, command: np.ndarray) -> None:
        """Store an accepted command (N m, 6) stamped ``stamp_ns``."""
        c = np.asarray(command, dtype=float).reshape(N_Q).copy()
        if self._first is None or stamp_ns <= self._first[0]:
            self._first = (int(stamp_ns), c)
        self._by_stamp[int(stamp_ns)] = c

    def prefill(self, t0_ns: int, command: np.ndarray, held_ns: Optional[int] = None) -> None:
        """The muscles held ``command`` (N m, 6) before tick 0 = ``t0_ns``: it fills the slots
        t0 - n_m dt .. t0 - dt (and ``held_ns``, the stamp it was accepted with, if given)."""
        stamps = {int(t0_ns) - j * self.dt_ns for j in range(1, self.n_m + 1)}
        if held_ns is not None:
            stamps.add(int(held_ns))
        for stamp in sorted(stamps):
            self.put(stamp, command)

    def due(self, tick_ns: int) -> Tuple[int, Optional[np.ndarray]]:
        """(slot stamp t_{k - n_m}, its command or None if it has not come) for tick t_k;
        forgets the commands older than the slot but the newest of them (the held one)."""
        slot = int(tick_ns) - self.n_m * self.dt_ns
        older = [s for s in self._by_stamp if s < slot]
        for s in sorted(older)[:-1]:
            del self._by_stamp[s]
        if self._first is not None and slot < self._first[0]:
            return slot, self._first[1].copy()
        c = self._by_stamp.get(slot)
        return slot, None if c is None else c.copy()

    def held(self, slot_ns: int) -> np.ndarray:
        """The newest command stamped before ``slot_ns`` (zeros before any)."""
        older = [s for s in self._by_stamp if s < slot_ns]
        return self._by_stamp[max(older)].copy() if older else np.zeros(N_Q)
