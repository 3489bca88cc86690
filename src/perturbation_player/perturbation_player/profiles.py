"""Profile types (ROS-free): d(t) of a synthesised or sampled trunk perturbation, and the
checks of a sampled source's time axis.

A :class:`Profile` gives the perturbation vector ``d`` (6) of the whole stack as a function of
time: columns ``ax, ay, az`` = trunk linear acceleration (m/s^2) and ``alpha_x, alpha_y,
alpha_z`` = trunk angular acceleration (rad/s^2), world frame (REP-103: x forward, y left,
z up), gravity NOT included (a trunk at rest has d = 0). Time t (s) runs from 0 (start of the
profile); outside ``[0, duration)`` the profile is zero. Synthesised profiles are sums of
:class:`Component` (:mod:`perturbation_player.synthesis`); CSV files
(:mod:`perturbation_player.csv_source`) and bag topics (:mod:`perturbation_player.bag_source`)
give a :class:`SampledProfile`.
"""

from dataclasses import dataclass
import math
from typing import Callable, Optional, Sequence, Tuple

import numpy as np

from headneck_common.conventions import MAX_ANGULAR_ACCEL, MAX_LINEAR_ACCEL, TICK_DT
from headneck_common.user_input import UserInputError

CHANNELS: Tuple[str, ...] = ('ax', 'ay', 'az', 'alpha_x', 'alpha_y', 'alpha_z')
"""Columns of d: linear acceleration (m/s^2) x, y, z, angular acceleration (rad/s^2) x, y, z."""

N_CHANNELS = len(CHANNELS)


class ProfileError(UserInputError):
    """A profile, CSV or bag is malformed; the message names the file and the line or field
    (a UserInputError, so :func:`headneck_common.csvio.read_table` raises it for the CSV
    sources)."""


@dataclass(frozen=True)
class Component:
    """One additive signal on one channel of d.

    Attributes:
        kind: component type name (YAML ``type``).
        channel: index into :data:`CHANNELS`.
        start: s, profile time at which the component begins.
        end: s, profile time after which it is zero (``math.inf`` = until the profile end).
        func: acceleration (m/s^2 or rad/s^2) as a function of the local time tau = t - start
            (s, ndarray); called only for 0 <= tau < end - start.
        lines: excited line frequencies (Hz), empty unless a multisine.
        period: s, multisine period, else None.
        steady: (t0, t1) s, profile times of the whole, intact periods (multisine), else None.
        crest_factor: peak / RMS of the steady acceleration (multisine), else None.
        rms: RMS of the steady acceleration (multisine), else None.
    """

    kind: str
    channel: int
    start: float
    end: float
    func: Callable[[np.ndarray], np.ndarray]
    lines: np.ndarray
    period: Optional[float] = None
    steady: Optional[Tuple[float, float]] = None
    crest_factor: Optional[float] = None
    rms: Optional[float] = None

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """Acceleration at profile times t (s); zero outside [start, end)."""
        out = np.zeros_like(t)
        mask = (t >= self.start) & (t < self.end)
        if np.any(mask):
            out[mask] = self.func(t[mask] - self.start)
        return out


class Profile:
    """A trunk perturbation d(t) (6), see the module docstring for units and frames.

    Attributes:
        name: profile name.
        description: free text.
        duration: s; samples cover [0, duration).
        period: s, multisine period (common to all multisine components), else None.
        excited_frequencies: Hz, sorted excited multisine lines (empty for non-multisines).
        analysis_window: (t0, t1) s, the whole intact periods of the multisine(s), or None.
        crest_factor: peak/RMS of the steady multisine acceleration (largest over the
            multisine components), or None.
        components: the synthesised components (empty for sampled sources).
        source: 'synth', 'csv' or 'bag'.
    """

    def __init__(self, name: str, description: str, duration: float,
                 components: Sequence[Component] = (), source: str = 'synth'):
        self.name = name
        self.description = description
        self.duration = float(duration)
        self.components: Tuple[Component, ...] = tuple(components)
        self.source = source
        multi = [c for c in self.components if c.kind == 'multisine']
        periods = {c.period for c in multi}
        self.period: Optional[float] = periods.pop() if len(periods) == 1 else None
        lines = np.unique(np.concatenate([c.lines for c in multi])) if multi else np.zeros(0)
        self.excited_frequencies: np.ndarray = lines
        self.analysis_window: Optional[Tuple[float, float]] = None
        self.crest_factor: Optional[float] = None
        if multi:
            t0 = max(c.steady[0] for c in multi)
            t1 = min(c.steady[1] for c in multi)
            self.analysis_window = (t0, t1) if t1 > t0 else None
            self.crest_factor = max(c.crest_factor for c in multi)

    def _evaluate(self, t: np.ndarray) -> np.ndarray:
        out = np.zeros((t.size, N_CHANNELS))
        for c in self.components:
            out[:, c.channel] += c.evaluate(t)
        out[(t < 0.0) | (t >= self.duration)] = 0.0
        return out

    def at(self, t: float) -> np.ndarray:
        """d (6) at profile time t (s); zeros outside [0, duration)."""
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f'time t must be finite (got {t})')
        return self._evaluate(np.array([t]))[0]

    def n_samples(self, dt: float = TICK_DT) -> int:
        """Number of samples of :meth:`samples`: round(duration / dt)."""
        return int(round(self.duration / dt))

    def samples(self, dt: float = TICK_DT) -> np.ndarray:
        """d at t_k = k dt, k = 0..n-1, n = round(duration / dt): ndarray (n, 6).

        Raises:
            ProfileError: dt not positive, or an excited line at or above the Nyquist
                frequency 1 / (2 dt).
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise ProfileError(f'{self.name}: dt must be > 0 (got {dt})')
        nyquist = 0.5 / dt
        if self.excited_frequencies.size and self.excited_frequencies.max() >= nyquist:
            raise ProfileError(f'{self.name}: excited line {self.excited_frequencies.max():g} '
                               f'Hz >= Nyquist {nyquist:g} Hz of dt = {dt} s')
        return self._evaluate(np.arange(self.n_samples(dt)) * dt)


class SampledProfile(Profile):
    """A profile from uniformly sampled data (CSV file or bag topic).

    ``data`` (m, 6) holds d at t_i = i / rate (s from the first sample). Between samples the
    profile is linearly interpolated; over the last interval [(m-1)/rate, m/rate) the last
    sample is held; ``duration = m / rate``. At the file's own rate :meth:`samples` returns the
    data unchanged; at another rate it resamples by linear interpolation (no anti-alias
    filter: downsampling data with content above the new Nyquist frequency aliases).
    """

    def __init__(self, name: str, description: str, data: np.ndarray, rate: float,
                 source: str):
        super().__init__(name, description, data.shape[0] / rate, (), source)
        self.data = np.asarray(data, dtype=float)
        self.rate = float(rate)

    def _evaluate(self, t: np.ndarray) -> np.ndarray:
        grid = np.arange(self.data.shape[0]) / self.rate
        out = np.empty((t.size, N_CHANNELS))
        for j in range(N_CHANNELS):
            out[:, j] = np.interp(t, grid, self.data[:, j])
        out[(t < 0.0) | (t >= self.duration)] = 0.0
        return out

    def samples(self, dt: float = TICK_DT) -> np.ndarray:
        if math.isfinite(dt) and dt > 0.0 and abs(dt * self.rate - 1.0) < 1e-9:
            return self.data.copy()
        return super().samples(dt)


def uniform_rate(t: np.ndarray, where: str, label: Callable[[int], str]) -> float:
    """Sample rate (Hz) of strictly increasing, uniformly spaced times t (s).

    Tolerance (our choice): each step within 1e-6 s + 1e-4 of the median step, which admits
    times printed with 6 decimals or stored in integer ns, and rejects any dropped or repeated
    sample. ``label(i)`` names sample i in errors (e.g. its CSV line).
    """
    if t.size < 2:
        raise ProfileError(f'{where}: need at least 2 samples to define a rate (got {t.size})')
    steps = np.diff(t)
    bad = np.nonzero(steps <= 0.0)[0]
    if bad.size:
        i = int(bad[0]) + 1
        raise ProfileError(f'{where}: {label(i)}: time {float(t[i]):.9g} s does not increase '
                           f'(previous {float(t[i - 1]):.9g} s)')
    step = float(np.median(steps))
    bad = np.nonzero(np.abs(steps - step) > 1e-6 + 1e-4 * step)[0]
    if bad.size:
        i = int(bad[0]) + 1
        raise ProfileError(f'{where}: {label(i)}: non-uniform sampling, step '
                           f'{steps[i - 1]:.9g} s, expected {step:.9g} s ({1.0 / step:.6g} Hz)')
    return 1.0 / step


def check_rate(rate: float, expected: Optional[float], where: str, what: str) -> None:
    """Raise a ProfileError if ``expected`` (Hz) is given and rate differs by > 1e-6 relative."""
    if expected is not None and abs(rate - expected) > 1e-6 * expected:
        raise ProfileError(f'{where}: {what}: wrong rate {rate:.9g} Hz, expected {expected:g} Hz')


def check_magnitudes(d: np.ndarray, where: str, row_name: Callable[[int], str],
                     max_linear: float = MAX_LINEAR_ACCEL,
                     max_angular: float = MAX_ANGULAR_ACCEL) -> None:
    """Raise ProfileError at the first sample of ``d`` (n, 6) whose linear acceleration norm
    exceeds ``max_linear`` (m/s^2) or whose angular acceleration norm exceeds ``max_angular``
    (rad/s^2): the bounds above which plant and MPC refuse a perturbation (a car gives under
    ~20 m/s^2), so a file beyond them would run a trial without an input. ``row_name(i)``
    names sample i (a line, a message)."""
    for cols, limit, what, unit in ((slice(0, 3), max_linear, 'linear', 'm/s^2'),
                                    (slice(3, 6), max_angular, 'angular', 'rad/s^2')):
        norm = np.linalg.norm(d[:, cols], axis=1)
        over = np.flatnonzero(norm > limit)
        if over.size:
            i = int(over[0])
            names = ','.join(CHANNELS[cols])
            raise ProfileError(f'{where}: {row_name(i)}: {what} acceleration |{names}| '
                               f'{norm[i]:.6g} {unit} > {limit:g} {unit}, the bound of plant '
                               'and MPC (wrong unit or column?)')
