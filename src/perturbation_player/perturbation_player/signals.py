"""Trunk perturbation signals: multisines, manoeuvres, CSV and bag sources (ROS-free).

A :class:`Profile` gives the perturbation vector ``d`` (6) of the whole stack as a function of
time: columns ``ax, ay, az`` = trunk linear acceleration (m/s^2) and ``alpha_x, alpha_y,
alpha_z`` = trunk angular acceleration (rad/s^2), world frame (REP-103: x forward, y left,
z up), gravity NOT included (a trunk at rest has d = 0). Time t (s) runs from 0 (start of the
profile); outside ``[0, duration)`` the profile is zero.

Synthesised signals are built from displacements (m or rad) with analytic derivatives, so the
acceleration, velocity and displacement of the trunk are consistent: a multisine displacement
is periodic, so its acceleration has zero mean and the trunk does not drift. Fades multiply the
displacement (not the acceleration), so the trunk starts and ends at rest at its start position.

Profile YAML (``config/profiles/<name>.yaml``), top-level keys::

    name: ap_0p3_4p0            # optional, default = file stem
    description: text
    duration: 30.0              # s, optional; default = end of the last component
    components:                 # summed; each drives one channel
      - type: multisine | step | ramp | pulse | lane_change | slalom
        channel: ax | ay | az | alpha_x | alpha_y | alpha_z
        ...                     # fields of the type, see the _build_* functions

A CSV source (:func:`load_csv`) and a recorded bag topic
(:func:`perturbation_player.bag_source.load_bag`) give a :class:`SampledProfile`.
"""

import csv
from dataclasses import dataclass
import math
import os
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import yaml

CHANNELS: Tuple[str, ...] = ('ax', 'ay', 'az', 'alpha_x', 'alpha_y', 'alpha_z')
"""Columns of d: linear acceleration (m/s^2) x, y, z, angular acceleration (rad/s^2) x, y, z."""

N_CHANNELS = len(CHANNELS)

PACKAGE = 'perturbation_player'

DEFAULT_DT = 0.005
"""s, the stack's tick (paper: control step 0.005 s)."""

SPECTRA = ('flat_acceleration', 'flat_velocity', 'flat_displacement')
"""Multisine amplitude-spectrum shapes (which derivative has equal line amplitudes)."""

QUANTITIES = ('acceleration', 'velocity', 'displacement')
"""What a multisine ``rms`` refers to."""

_CREST_GRID_MIN = 4096
"""Our choice: samples per period of the grid on which the crest factor is computed/reduced
(at least 16 per period of the highest line, see _crest_grid)."""

_CLIP_LEVEL = 0.85
"""Our choice: clipping level (fraction of the current peak) of the crest-factor reduction
iterations (Van der Ouderaa et al. 1988 clip-and-restore-amplitudes scheme)."""

_EVAL_CHUNK = 4096
"""Our choice: samples evaluated at once (bounds the lines x samples work array to ~5 MB)."""


class ProfileError(ValueError):
    """A profile, CSV or bag is malformed; the message names the file and the line or field."""


# ----------------------------------------------------------------------------- components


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


class _Fields:
    """Typed access to a YAML mapping; errors name the file and the field path."""

    def __init__(self, data: Any, where: str, path: str):
        if not isinstance(data, Mapping):
            raise ProfileError(f'{where}: {path or "top level"}: expected a mapping, '
                               f'got {type(data).__name__}')
        self.data = data
        self.where = where
        self.path = path
        self.used = set()

    def name(self, key: str) -> str:
        return f'{self.path}.{key}' if self.path else key

    def error(self, key: str, text: str) -> ProfileError:
        return ProfileError(f'{self.where}: {self.name(key)}: {text}')

    def get(self, key: str, default: Any = ..., *, kind: type = float,
            low: Optional[float] = None, high: Optional[float] = None,
            low_open: bool = False, choices: Optional[Sequence[str]] = None) -> Any:
        self.used.add(key)
        if key not in self.data or self.data[key] is None:
            if default is ...:
                raise self.error(key, 'missing (required)')
            return default
        value = self.data[key]
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise self.error(key, f'expected a number, got {value!r}')
            value = float(value)
            if not math.isfinite(value):
                raise self.error(key, f'not finite ({value})')
        elif kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise self.error(key, f'expected an integer, got {value!r}')
        elif kind is str:
            if not isinstance(value, str):
                raise self.error(key, f'expected a string, got {value!r}')
            if choices is not None and value not in choices:
                raise self.error(key, f'{value!r} is not one of {", ".join(choices)}')
        if low is not None and (value < low or (low_open and value == low)):
            raise self.error(key, f'must be {">" if low_open else ">="} {low} (got {value})')
        if high is not None and value > high:
            raise self.error(key, f'must be <= {high} (got {value})')
        return value

    def check_unknown(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise ProfileError(f'{self.where}: {self.path or "top level"}: unknown field(s) '
                               f'{", ".join(map(str, extra))}')


FADE_SHAPES = ('raised_cosine', 'smooth')
"""Fade shapes: ``raised_cosine`` w = (1 - cos(pi s)) / 2; ``smooth`` w = s - sin(2 pi s) /
(2 pi), whose rate is a raised cosine (w, w', w'' all continuous at the ends: no acceleration
step when the fade starts); s = tau / fade in [0, 1]."""


def fade_window(tau: np.ndarray, fade: float, total: float, shape: str = 'raised_cosine'
                ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Window w(tau) and its first two derivatives (1/s, 1/s^2) for 0 <= tau <= total.

    w rises from 0 to 1 over [0, fade] (shape from FADE_SHAPES), is 1 in between and falls
    symmetrically over [total - fade, total]; ``fade = 0`` gives w = 1 everywhere. With the
    raised cosine, w'' = (pi / fade)^2 / 2 at the ends, so a windowed displacement x has an
    acceleration step w''(0) x(0) at the start and end of the fade.
    """
    w = np.ones_like(tau)
    dw = np.zeros_like(tau)
    ddw = np.zeros_like(tau)
    if fade > 0.0:
        for mask, u, sign in (((tau < fade), tau, 1.0),
                              ((tau > total - fade), total - tau, -1.0)):
            if np.any(mask):
                s = u[mask] / fade
                if shape == 'raised_cosine':
                    c = math.pi
                    w[mask] = 0.5 * (1.0 - np.cos(c * s))
                    dw[mask] = sign * 0.5 * c * np.sin(c * s) / fade
                    ddw[mask] = 0.5 * c * c * np.cos(c * s) / fade ** 2
                else:
                    c = 2.0 * math.pi
                    w[mask] = s - np.sin(c * s) / c
                    dw[mask] = sign * (1.0 - np.cos(c * s)) / fade
                    ddw[mask] = c * np.sin(c * s) / fade ** 2
    return w, dw, ddw


def _windowed_sum_of_cosines(freqs: np.ndarray, disp_amps: np.ndarray, phases: np.ndarray,
                             fade: float, total: float, shape: str
                             ) -> Callable[[np.ndarray], np.ndarray]:
    """Acceleration of x(tau) = w(tau) sum_k A_k cos(2 pi f_k tau + phi_k) (exact derivative)."""
    omega = 2.0 * math.pi * freqs

    def func(tau: np.ndarray) -> np.ndarray:
        out = np.empty_like(tau)
        for i in range(0, tau.size, _EVAL_CHUNK):
            tc = tau[i:i + _EVAL_CHUNK]
            arg = np.outer(omega, tc) + phases[:, None]
            cos_a, sin_a = np.cos(arg), np.sin(arg)
            x = disp_amps @ cos_a
            v = -(disp_amps * omega) @ sin_a
            a = -(disp_amps * omega ** 2) @ cos_a
            w, dw, ddw = fade_window(tc, fade, total, shape)
            out[i:i + _EVAL_CHUNK] = ddw * x + 2.0 * dw * v + w * a
        return out

    return func


def schroeder_phases(power: np.ndarray, harmonics: np.ndarray) -> np.ndarray:
    """Schroeder (1970) low-crest-factor phases for lines of relative power ``power``.

    phi_k = -2 pi sum_{l<k} (h_k - h_l) p_l, with p the normalised line powers and h the
    harmonic numbers (the general-amplitude form; for equal powers it reduces to
    -pi k (k - 1) / N on consecutive lines).
    """
    p = power / np.sum(power)
    h = harmonics.astype(float)
    phases = np.empty_like(p)
    for k in range(p.size):
        phases[k] = -2.0 * math.pi * np.sum((h[k] - h[:k]) * p[:k])
    return np.mod(phases, 2.0 * math.pi)


def _crest_grid(harmonics: np.ndarray) -> int:
    return int(max(_CREST_GRID_MIN, 2 ** math.ceil(math.log2(16 * int(harmonics.max())))))


def _periodic_signal(amps: np.ndarray, phases: np.ndarray, harmonics: np.ndarray,
                     m: int) -> np.ndarray:
    """One period of sum_k amps_k cos(2 pi h_k j / m + phi_k), j = 0..m-1 (via inverse FFT)."""
    spec = np.zeros(m // 2 + 1, dtype=complex)
    spec[harmonics] = 0.5 * m * amps * np.exp(1j * phases)
    return np.fft.irfft(spec, n=m)


def crest_factor(signal: np.ndarray) -> float:
    """Peak / RMS of a signal (dimensionless); RMS about zero."""
    rms = float(np.sqrt(np.mean(np.square(signal))))
    return float(np.max(np.abs(signal)) / rms) if rms > 0.0 else math.inf


def reduce_crest_factor(amps: np.ndarray, phases: np.ndarray, harmonics: np.ndarray,
                        iterations: int) -> Tuple[np.ndarray, float]:
    """Clip-and-restore iterations on the phases; return the best phases and crest factor.

    Each iteration clips one period at ``_CLIP_LEVEL`` of its peak, takes the phases of the
    clipped signal at the excited lines and keeps the amplitudes (Van der Ouderaa, Schoukens,
    Renneboog 1988). The amplitude spectrum is never changed, only the phases.
    """
    m = _crest_grid(harmonics)
    best_phases = phases.copy()
    best_cf = crest_factor(_periodic_signal(amps, phases, harmonics, m))
    current = phases.copy()
    for _ in range(iterations):
        sig = _periodic_signal(amps, current, harmonics, m)
        level = _CLIP_LEVEL * np.max(np.abs(sig))
        spec = np.fft.rfft(np.clip(sig, -level, level))
        current = np.angle(spec[harmonics])
        cf = crest_factor(_periodic_signal(amps, current, harmonics, m))
        if cf < best_cf:
            best_cf, best_phases = cf, current.copy()
    return np.mod(best_phases, 2.0 * math.pi), best_cf


def _channel(f: _Fields, default: Optional[str] = None) -> int:
    name = f.get('channel', ... if default is None else default, kind=str, choices=CHANNELS)
    return CHANNELS.index(name)


def _build_multisine(f: _Fields, n_periods_override: Optional[int]) -> Component:
    """Periodic multisine on harmonics of 1/period.

    Fields: channel; f_min, f_max (Hz, band edges, inclusive); period (s); n_periods (whole
    periods kept intact between the fades); fade (s, fade of the displacement at each end,
    default 0); fade_shape (one of FADE_SHAPES, default raised_cosine); start (s, default
    0); line_step (every line_step-th harmonic from the first in band, default 1 = every
    line); spectrum (one of SPECTRA, default
    flat_acceleration); rms (RMS of the steady signal, in units of ``rms_of``); rms_of (one
    of QUANTITIES, default acceleration: m/s^2 or rad/s^2; velocity m/s or rad/s;
    displacement m or rad); phases (schroeder or random, default schroeder); seed (int,
    random phases only); crest_iterations (int, default 100).
    """
    channel = _channel(f)
    period = f.get('period', low=0.0, low_open=True)
    f_min = f.get('f_min', low=0.0, low_open=True)
    f_max = f.get('f_max', low=0.0, low_open=True)
    if f_max < f_min:
        raise f.error('f_max', f'must be >= f_min ({f_min}) (got {f_max})')
    n_periods = f.get('n_periods', kind=int, low=1)
    if n_periods_override is not None:
        n_periods = int(n_periods_override)
    fade = f.get('fade', 0.0, low=0.0)
    fade_shape = f.get('fade_shape', 'raised_cosine', kind=str, choices=FADE_SHAPES)
    start = f.get('start', 0.0, low=0.0)
    line_step = f.get('line_step', 1, kind=int, low=1)
    spectrum = f.get('spectrum', 'flat_acceleration', kind=str, choices=SPECTRA)
    rms = f.get('rms', low=0.0, low_open=True)
    rms_of = f.get('rms_of', 'acceleration', kind=str, choices=QUANTITIES)
    phase_kind = f.get('phases', 'schroeder', kind=str, choices=('schroeder', 'random'))
    seed = f.get('seed', 0, kind=int, low=0)
    iterations = f.get('crest_iterations', 100, kind=int, low=0)
    f.check_unknown()

    tol = 1e-9  # relative tolerance for band edges on the harmonic grid (round-off only)
    h_lo = math.ceil(f_min * period * (1.0 - tol))
    h_hi = math.floor(f_max * period * (1.0 + tol))
    harmonics = np.arange(max(h_lo, 1), h_hi + 1, line_step, dtype=int)
    if harmonics.size == 0:
        raise f.error('f_min', f'no harmonic of 1/period = {1.0 / period:g} Hz lies in '
                      f'[{f_min}, {f_max}] Hz')
    freqs = harmonics / period
    omega = 2.0 * math.pi * freqs
    # Relative acceleration amplitude of each line for the chosen spectrum shape.
    shape_power = {'flat_acceleration': 0, 'flat_velocity': 1, 'flat_displacement': 2}[spectrum]
    acc_shape = omega ** shape_power
    if phase_kind == 'schroeder':
        phases = schroeder_phases(acc_shape ** 2, harmonics)
    else:
        phases = np.random.default_rng(seed).uniform(0.0, 2.0 * math.pi, harmonics.size)
    phases, cf = reduce_crest_factor(acc_shape, phases, harmonics, iterations)
    # Scale: steady RMS of a sum of sines = sqrt(sum(amp^2) / 2).
    quantity_shape = acc_shape / omega ** {'acceleration': 0, 'velocity': 1,
                                           'displacement': 2}[rms_of]
    scale = rms / math.sqrt(0.5 * float(np.sum(quantity_shape ** 2)))
    acc_amps = scale * acc_shape
    disp_amps = acc_amps / omega ** 2
    # The cosine sum of the acceleration is -w^2 A cos(.): same phases, sign flipped; the crest
    # factor is unchanged by the sign.
    total = 2.0 * fade + n_periods * period
    func = _windowed_sum_of_cosines(freqs, disp_amps, phases, fade, total, fade_shape)
    acc_rms = math.sqrt(0.5 * float(np.sum(acc_amps ** 2)))
    return Component('multisine', channel, start, start + total, func, freqs, period,
                     (start + fade, start + fade + n_periods * period), cf, acc_rms)


def _build_step(f: _Fields) -> Component:
    """Acceleration step: ``amplitude`` (m/s^2 or rad/s^2) from ``start`` (s) for ``hold`` (s,
    default: to the end of the profile)."""
    channel = _channel(f)
    amplitude = f.get('amplitude')
    start = f.get('start', 0.0, low=0.0)
    hold = f.get('hold', math.inf, low=0.0, low_open=True)
    f.check_unknown()
    return Component('step', channel, start, start + hold,
                     lambda tau: np.full_like(tau, amplitude), np.zeros(0))


def _trapezoid(amplitude: float, rise: float, hold: float, fall: float
               ) -> Callable[[np.ndarray], np.ndarray]:
    def func(tau: np.ndarray) -> np.ndarray:
        out = np.full_like(tau, amplitude)
        if rise > 0.0:
            m = tau < rise
            out[m] = amplitude * tau[m] / rise
        if fall > 0.0 and math.isfinite(hold):
            m = tau > rise + hold
            out[m] = amplitude * (rise + hold + fall - tau[m]) / fall
        return out
    return func


def _build_ramp(f: _Fields) -> Component:
    """Acceleration ramp from 0 to ``amplitude`` over ``rise`` (s) from ``start`` (s), then held
    for ``hold`` (s, default: to the end of the profile)."""
    channel = _channel(f)
    amplitude = f.get('amplitude')
    start = f.get('start', 0.0, low=0.0)
    rise = f.get('rise', low=0.0, low_open=True)
    hold = f.get('hold', math.inf, low=0.0)
    f.check_unknown()
    return Component('ramp', channel, start, start + rise + hold,
                     _trapezoid(amplitude, rise, hold, 0.0), np.zeros(0))


def _build_pulse(f: _Fields) -> Component:
    """Trapezoidal acceleration pulse (braking, accelerating): 0 -> ``amplitude`` over ``rise``
    (s), held ``hold`` (s), back to 0 over ``fall`` (s), from ``start`` (s)."""
    channel = _channel(f)
    amplitude = f.get('amplitude')
    start = f.get('start', 0.0, low=0.0)
    rise = f.get('rise', low=0.0)
    hold = f.get('hold', low=0.0)
    fall = f.get('fall', low=0.0)
    f.check_unknown()
    if rise + hold + fall <= 0.0:
        raise f.error('hold', 'rise + hold + fall must be > 0')
    return Component('pulse', channel, start, start + rise + hold + fall,
                     _trapezoid(amplitude, rise, hold, fall), np.zeros(0))


def _build_lane_change(f: _Fields) -> Component:
    """Lane change: one sine period of acceleration a = (2 pi W / T^2) sin(2 pi tau / T) on
    channel (default ay) over ``duration`` T (s) from ``start`` (s); the trunk moves sideways by
    ``width`` W (m, + = left) and ends at rest (velocity (W/T)(1 - cos) returns to 0)."""
    channel = _channel(f, 'ay')
    width = f.get('width')
    duration = f.get('duration', low=0.0, low_open=True)
    start = f.get('start', 0.0, low=0.0)
    f.check_unknown()
    amp = 2.0 * math.pi * width / duration ** 2
    return Component('lane_change', channel, start, start + duration,
                     lambda tau: amp * np.sin(2.0 * math.pi * tau / duration), np.zeros(0))


def _build_slalom(f: _Fields) -> Component:
    """Slalom: sinusoidal acceleration a = A sin(2 pi f tau) of ``frequency`` f (Hz) and
    amplitude ``peak_accel`` A (m/s^2), ``n_cycles`` whole cycles at full amplitude between a
    half cycle at A/2 before and after (channel default ay; from ``start``, s).

    The half-amplitude half cycles make the velocity oscillate about zero during the full
    cycles and return it to zero at the end (no drift: the trunk only ends with a lateral
    offset), with no acceleration overshoot and a continuous acceleration.
    """
    channel = _channel(f, 'ay')
    freq = f.get('frequency', low=0.0, low_open=True)
    peak = f.get('peak_accel', low=0.0, low_open=True)
    n_cycles = f.get('n_cycles', kind=int, low=1)
    start = f.get('start', 0.0, low=0.0)
    f.check_unknown()
    period = 1.0 / freq
    total = (n_cycles + 1) * period

    def func(tau: np.ndarray) -> np.ndarray:
        gain = np.where((tau < 0.5 * period) | (tau >= total - 0.5 * period), 0.5 * peak, peak)
        return gain * np.sin(2.0 * math.pi * freq * tau)

    return Component('slalom', channel, start, start + total, func, np.zeros(0))


# ----------------------------------------------------------------------------- profiles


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

    def n_samples(self, dt: float = DEFAULT_DT) -> int:
        """Number of samples of :meth:`samples`: round(duration / dt)."""
        return int(round(self.duration / dt))

    def samples(self, dt: float = DEFAULT_DT) -> np.ndarray:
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

    def samples(self, dt: float = DEFAULT_DT) -> np.ndarray:
        if math.isfinite(dt) and dt > 0.0 and abs(dt * self.rate - 1.0) < 1e-9:
            return self.data.copy()
        return super().samples(dt)


def _build_component(f: _Fields, n_periods: Optional[int]) -> Component:
    kind = f.get('type', kind=str, choices=COMPONENT_TYPES)
    if kind == 'multisine':
        return _build_multisine(f, n_periods)
    return {'step': _build_step, 'ramp': _build_ramp, 'pulse': _build_pulse,
            'lane_change': _build_lane_change, 'slalom': _build_slalom}[kind](f)


COMPONENT_TYPES: Tuple[str, ...] = ('multisine', 'step', 'ramp', 'pulse', 'lane_change',
                                    'slalom')
"""Values of a component's ``type``."""


def profile_from_dict(data: Any, name: str, where: str = '<dict>',
                      n_periods: Optional[int] = None) -> Profile:
    """Build a synthesised profile from a parsed YAML mapping (see the module docstring).

    Args:
        data: the mapping.
        name: default name (file stem).
        where: file name used in error messages.
        n_periods: if given, overrides ``n_periods`` of every multisine (short trials).
    """
    top = _Fields(data, where, '')
    name = top.get('name', name, kind=str)
    description = top.get('description', '', kind=str)
    duration = top.get('duration', None, low=0.0, low_open=True)
    top.used.add('components')
    comps = data.get('components')
    if not isinstance(comps, list) or not comps:
        raise ProfileError(f'{where}: components: expected a non-empty list')
    top.check_unknown()
    built = [_build_component(_Fields(c, where, f'components[{i}]'), n_periods)
             for i, c in enumerate(comps)]
    if duration is None:
        ends = [c.end for c in built if math.isfinite(c.end)]
        if len(ends) < len(built):
            raise ProfileError(f'{where}: duration: required when a component holds to the '
                               'end of the profile')
        duration = max(ends)
    return Profile(name, description, duration, built, 'synth')


def _installed_profiles_dir() -> Path:
    try:
        from ament_index_python.packages import (
            get_package_share_directory, PackageNotFoundError)
    except ImportError as exc:
        raise ProfileError('HEADNECK_CONFIG_DIR is not set and ament_index_python is not '
                           'available to find the installed profiles') from exc
    try:
        share = Path(get_package_share_directory(PACKAGE))
    except PackageNotFoundError as exc:
        raise ProfileError(f'HEADNECK_CONFIG_DIR is not set and package {PACKAGE!r} is not '
                           'installed (source install/setup.sh)') from exc
    return share / 'config' / 'profiles'


def profile_path(spec: Union[str, Path]) -> Path:
    """Path of a profile: a name in the profiles directory or a path to a YAML file.

    A spec containing a path separator or ending in .yaml/.yml is a path. A name is looked up
    as ``$HEADNECK_CONFIG_DIR/profiles/<name>.yaml`` if that variable is set, otherwise in the
    installed ``share/perturbation_player/config/profiles``.
    """
    text = str(spec)
    if os.sep in text or '/' in text or text.endswith(('.yaml', '.yml')):
        path = Path(text)
        if not path.is_file():
            raise ProfileError(f'{path}: no such profile file')
        return path
    override = os.environ.get('HEADNECK_CONFIG_DIR')
    base = Path(override) / 'profiles' if override else _installed_profiles_dir()
    path = base / f'{text}.yaml'
    if not path.is_file():
        known = sorted(p.stem for p in base.glob('*.yaml')) if base.is_dir() else []
        raise ProfileError(f'{path}: no profile named {text!r} (known: '
                           f'{", ".join(known) or "none"})')
    return path


def load_profile(spec: Union[str, Path], n_periods: Optional[int] = None) -> Profile:
    """Load a synthesised profile by name or path (see :func:`profile_path`).

    Args:
        spec: profile name (e.g. 'ap_0p3_4p0') or path to a YAML file.
        n_periods: if given, overrides every multisine's ``n_periods`` (e.g. 1 for a short
            trial).

    Raises:
        ProfileError: file missing, bad YAML (with line), missing/bad field (with its path).
    """
    path = profile_path(spec)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        line = f'line {mark.line + 1}: ' if mark is not None else ''
        raise ProfileError(f'{path}: {line}invalid YAML ({exc})') from exc
    return profile_from_dict(data, path.stem, str(path), n_periods)


# ----------------------------------------------------------------------------- sampled data

UNIT_ALIASES: Dict[str, Tuple[str, ...]] = {
    't': ('s',),
    'ax': ('m/s^2', 'm/s2', 'm s^-2'), 'ay': ('m/s^2', 'm/s2', 'm s^-2'),
    'az': ('m/s^2', 'm/s2', 'm s^-2'),
    'alpha_x': ('rad/s^2', 'rad/s2', 'rad s^-2'), 'alpha_y': ('rad/s^2', 'rad/s2', 'rad s^-2'),
    'alpha_z': ('rad/s^2', 'rad/s2', 'rad s^-2'),
}
"""CSV columns and accepted units (a header cell is ``name`` or ``name [unit]``)."""

CSV_COLUMNS: Tuple[str, ...] = ('t',) + CHANNELS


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


def load_csv(path: Union[str, Path], rate: Optional[float] = None) -> SampledProfile:
    """Load trunk acceleration from a CSV file.

    Format: optional comment lines starting with '#' (a comment ``# rate: <Hz>`` declares the
    rate, checked against the t column); one header line naming the columns
    ``t,ax,ay,az,alpha_x,alpha_y,alpha_z`` in any order, each optionally with its unit in
    brackets (``t [s]``, ``ax [m/s^2]``, ``alpha_x [rad/s^2]``); then one row per sample:
    t in s, linear acceleration in m/s^2, angular acceleration in rad/s^2, world frame,
    gravity not included. Times must be uniformly spaced; t is shifted to start at 0.

    Args:
        path: the file.
        rate: if given (Hz), the file's rate must equal it.

    Raises:
        ProfileError: naming the file and line (and column) of the first problem: missing or
            unknown column, wrong unit, wrong field count, non-numeric or non-finite value,
            non-increasing or non-uniform time, wrong rate, no data rows.
    """
    path = Path(path)
    where = str(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ProfileError(f'{where}: cannot read ({exc.strerror})') from exc
    declared: Optional[float] = None
    header: Optional[List[str]] = None
    rows: List[List[float]] = []
    lines: List[int] = []
    columns: List[int] = []
    for lineno, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or all(not c.strip() for c in row):
            continue
        if row[0].lstrip().startswith('#'):
            comment = ','.join(row).lstrip()[1:].strip()
            if comment.lower().startswith('rate:'):
                value = comment[5:].strip().split()[0] if comment[5:].strip() else ''
                try:
                    declared = float(value)
                except ValueError as exc:
                    raise ProfileError(f'{where}: line {lineno}: bad rate comment '
                                       f'{comment!r} (expected "# rate: <Hz>")') from exc
            continue
        if header is None:
            header = []
            for cell in row:
                name, unit = cell.strip(), None
                if '[' in name:
                    name, _, rest = name.partition('[')
                    name = name.strip()
                    if not rest.endswith(']'):
                        raise ProfileError(f'{where}: line {lineno}: column {cell!r}: '
                                           'unit must be written as name [unit]')
                    unit = rest[:-1].strip()
                if name not in UNIT_ALIASES:
                    raise ProfileError(f'{where}: line {lineno}: unknown column {name!r} '
                                       f'(expected {",".join(CSV_COLUMNS)})')
                if unit is not None and unit not in UNIT_ALIASES[name]:
                    raise ProfileError(f'{where}: line {lineno}: column {name!r}: wrong unit '
                                       f'{unit!r}, expected {UNIT_ALIASES[name][0]}')
                if name in header:
                    raise ProfileError(f'{where}: line {lineno}: duplicate column {name!r}')
                header.append(name)
            missing = [c for c in CSV_COLUMNS if c not in header]
            if missing:
                raise ProfileError(f'{where}: line {lineno}: missing column(s) '
                                   f'{", ".join(missing)}')
            columns = [header.index(c) for c in CSV_COLUMNS]
            continue
        if len(row) != len(header):
            raise ProfileError(f'{where}: line {lineno}: {len(row)} fields, the header has '
                               f'{len(header)}')
        values = []
        for j in columns:
            cell = row[j].strip()
            try:
                v = float(cell)
            except ValueError as exc:
                raise ProfileError(f'{where}: line {lineno}, column {header[j]!r}: not a '
                                   f'number ({cell!r})') from exc
            if not math.isfinite(v):
                raise ProfileError(f'{where}: line {lineno}, column {header[j]!r}: not finite '
                                   f'({cell!r})')
            values.append(v)
        rows.append(values)
        lines.append(lineno)
    if header is None:
        raise ProfileError(f'{where}: empty file (no header line)')
    if not rows:
        raise ProfileError(f'{where}: no data rows after the header')
    arr = np.array(rows)
    t = arr[:, 0]
    file_rate = uniform_rate(t, where, lambda i: f'line {lines[i]}')
    check_rate(file_rate, declared, where, 't column vs "# rate:" comment')
    check_rate(file_rate, rate, where, 't column')
    return SampledProfile(path.stem, f'CSV {path.name}', arr[:, 1:], file_rate, 'csv')


def write_csv(path: Union[str, Path], d: np.ndarray, rate: float) -> None:
    """Write samples d (n, 6) at ``rate`` (Hz) in the format :func:`load_csv` reads (with units
    and a rate comment); values with 17 significant digits (exact round trip of float64)."""
    d = np.asarray(d, dtype=float)
    if d.ndim != 2 or d.shape[1] != N_CHANNELS:
        raise ValueError(f'd must have shape (n, {N_CHANNELS}), got {d.shape}')
    units = ['s'] + [UNIT_ALIASES[c][0] for c in CHANNELS]
    with open(path, 'w', newline='') as fh:
        fh.write(f'# rate: {rate:.17g}\n')
        fh.write(','.join(f'{c} [{u}]' for c, u in zip(CSV_COLUMNS, units)) + '\n')
        for k, row in enumerate(d):
            fh.write(','.join([f'{k / rate:.17g}'] + [f'{v:.17g}' for v in row]) + '\n')


SOURCES = ('synth', 'csv', 'bag')
"""Values of the player's ``source`` parameter."""


def load_source(source: str, spec: Union[str, Path], *, topic: str = '/trunk/accel',
                rate: Optional[float] = None, n_periods: Optional[int] = None) -> Profile:
    """Load a profile from any source.

    Args:
        source: 'synth' (profile name or YAML path), 'csv' (CSV path) or 'bag' (rosbag2
            directory or .mcap file).
        spec: the name or path.
        topic: bag topic (AccelStamped).
        rate: Hz, expected rate of a CSV/bag (None = any uniform rate).
        n_periods: multisine periods override (synth only).
    """
    if source == 'synth':
        return load_profile(spec, n_periods=n_periods)
    if source == 'csv':
        return load_csv(spec, rate=rate)
    if source == 'bag':
        from perturbation_player.bag_source import load_bag
        return load_bag(spec, topic=topic, rate=rate)
    raise ProfileError(f'source: {source!r} is not one of {", ".join(SOURCES)}')
