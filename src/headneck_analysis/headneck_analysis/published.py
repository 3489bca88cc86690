"""Published experimental FRF readings (``config/published_frf/*.csv``) in the model's units.

ROS-free. A reading is one digitised Bode curve of a seated torso perturbation experiment
(anterior-posterior, or lateral for ``roll``): columns ``frequency_hz, gain, phase_deg`` and a
``#`` comment header of ``key: value`` lines (continuation lines start with ``#`` and two
spaces) naming

- ``signal``: the quantity, one of :data:`SIGNALS` (``pitch`` = head pitch, ``x_rh`` = head
  x translation relative to the trunk, ``x_global`` = head x translation in space, ``roll`` =
  head roll under a lateral (y) trunk perturbation);
- ``gain_unit``: unit of the gain as published (:data:`GAIN_UNITS`);
- ``output_derivative`` / ``input_derivative``: which time derivative of the signal and of
  the torso displacement the published ratio uses (0 displacement/angle, 1 velocity,
  2 acceleration; e.g. head angular velocity over torso velocity: 1 / 1);
- ``source``, ``frame``, ``input``, ``description``: free text (kept in :attr:`meta`);
- optional ``condition``: the experimental condition (e.g. ``B8EC``, ``B1EC``, ``LatEC``;
  default the file stem), which :func:`load_published` selects by;
- optional ``phase_usable``: ``yes`` (default) or ``no`` (the phase convention could not be
  established: compare and fit the gain only);
- optional ``low_power_hz``: frequencies (Hz, comma-separated, each one of the data rows')
  that are low-power lines of the perturbation (the least certain points; flagged in the
  comparison, :mod:`headneck_analysis.published_compare`).

The model's FRFs (:mod:`headneck_analysis.metrics`, :mod:`headneck_analysis.linearized`) are per
m/s^2 of trunk acceleration along the reading's axis (:data:`SIGNAL_AXIS`: x for pitch and the
x translations, y for roll), in SI (rad, m, rad/s, m/s). With s = j 2 pi f, a published ratio
H_p = Y^(p) / X^(q) (Y the signal, X the torso displacement, ^(k) the k-th derivative) gives
the model signal Y^(m) per trunk acceleration X^(2) as

    H = c * H_p * s^(m - p) * s^(q - 2)

with c the unit factor to SI (:data:`GAIN_UNITS`). Example: head rotation 87.5 deg/m
(angular velocity over torso velocity, p = q = 1) at 0.306 Hz is
87.5 * pi / 180 / (2 pi 0.306)^2 = 0.41 rad/(m/s^2) = 23.7 deg/(m/s^2) of head pitch, with
the phase shifted by -180 deg (s^-2 = -1 / omega^2).

Sign convention: we read the published phases with the model's signs (pitch + = flexion,
x + = forward, trunk acceleration + = forward; roll + = lateral bend to the right, lateral
trunk acceleration + = to the left, y); the digitisations do not state the papers'.
"""

from dataclasses import dataclass, field
import math
import os
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from headneck_common.csvio import read_table
from headneck_common.user_input import UserInputError

SIGNALS: Dict[str, Tuple[Optional[str], ...]] = {
    'pitch': ('pitch', 'pitch_rate'),
    'x_rh': ('x_rh', 'v_rh'),
    'x_global': (),
    'roll': ('roll', 'roll_rate'),
}
"""Published signal -> the model head signals (:data:`linearized.HEAD_SIGNALS`) it converts
to, in derivative order (index = derivative m). ``x_global`` has no model signal (the trunk
motion is not a model output)."""

GAIN_UNITS: Dict[str, Tuple[str, float]] = {
    'deg/m': ('angle', math.pi / 180.0),
    'rad/m': ('angle', 1.0),
    'm/m': ('length', 1.0),
    'mm/m': ('length', 1e-3),
}
"""Published gain unit -> (kind, factor to SI: rad or m per m)."""

SIGNAL_KIND = {'pitch': 'angle', 'x_rh': 'length', 'x_global': 'length', 'roll': 'angle'}
"""Kind of quantity of each published signal (checked against the gain unit)."""

SIGNAL_AXIS = {'pitch': 0, 'x_rh': 0, 'x_global': 0, 'roll': 1}
"""Perturbation channel (index of d: 0 = trunk x, 1 = trunk y acceleration) of each signal."""

ROLL_SIGNALS = ('roll', 'roll_rate')
"""Model signals of the lateral loop: head roll rel. trunk (rad, + = bend to the right; the
gimbal roll of the head rotation, ``Dynamics.head`` ``angles[1]``) and its rate (rad/s)."""

REQUIRED = ('signal', 'gain_unit', 'output_derivative', 'input_derivative', 'source')
"""Header keys every reading must have."""


class PublishedFrfError(UserInputError):
    """A published FRF file is missing or malformed; the message names the file and field."""


@dataclass(frozen=True)
class PublishedFrf:
    """One published FRF reading, as published (units of :attr:`gain_unit`).

    Attributes:
        name: file stem.
        signal: key of :data:`SIGNALS`.
        freqs: frequencies, Hz (ascending).
        gain: gain in :attr:`gain_unit`.
        phase_deg: phase, deg.
        gain_unit: key of :data:`GAIN_UNITS`.
        output_derivative: derivative order p of the signal in the published ratio.
        input_derivative: derivative order q of the torso displacement.
        meta: every header key (source, frame, input, description, ...).
        condition: experimental condition (header ``condition``, default the file stem).
        phase_usable: False if the phase convention is not established (gain only).
        low_power_hz: frequencies (Hz) of the low-power lines among :attr:`freqs`.
    """

    name: str
    signal: str
    freqs: np.ndarray
    gain: np.ndarray
    phase_deg: np.ndarray
    gain_unit: str
    output_derivative: int
    input_derivative: int
    meta: Dict[str, str] = field(default_factory=dict)
    condition: str = ''
    phase_usable: bool = True
    low_power_hz: Tuple[float, ...] = ()

    @property
    def axis(self) -> int:
        """Perturbation channel of the reading (:data:`SIGNAL_AXIS`)."""
        return SIGNAL_AXIS[self.signal]

    @property
    def low_power(self) -> np.ndarray:
        """Boolean mask over :attr:`freqs`: the low-power lines."""
        return np.array([any(math.isclose(f, g, rel_tol=1e-6) for g in self.low_power_hz)
                         for f in self.freqs], dtype=bool)

    @property
    def model_signals(self) -> Tuple[str, ...]:
        """Model head signals this reading converts to (may be empty)."""
        return tuple(s for s in SIGNALS[self.signal] if s)

    def published(self) -> np.ndarray:
        """Complex FRF as published (gain_unit, phase)."""
        return self.gain * np.exp(1j * np.radians(self.phase_deg))

    def in_model_units(self, signal: str) -> np.ndarray:
        """Complex FRF of model head signal ``signal`` per m/s^2 of trunk acceleration along
        :attr:`axis` (SI; module docstring) at :attr:`freqs`."""
        if signal not in self.model_signals:
            raise PublishedFrfError(f'{self.name}: signal {self.signal!r} does not convert to '
                                    f'{signal!r} (converts to {list(self.model_signals)})')
        m = SIGNALS[self.signal].index(signal)
        s = 2j * np.pi * self.freqs
        factor = GAIN_UNITS[self.gain_unit][1]
        return factor * self.published() * s ** (m - self.output_derivative) * \
            s ** (self.input_derivative - 2)

    def interpolate(self, freqs: Sequence[float], signal: str) -> np.ndarray:
        """:meth:`in_model_units` at ``freqs`` (Hz): log gain and unwrapped phase linear in
        log frequency, held constant-slope beyond the ends (extrapolation: flagged by the
        caller; ours)."""
        h = self.in_model_units(signal)
        lf = np.log(self.freqs)
        x = np.log(np.asarray(freqs, dtype=float))
        lg = np.log(np.abs(h))
        ph = np.unwrap(np.angle(h))
        out_g = _interp_extrap(x, lf, lg)
        out_p = _interp_extrap(x, lf, ph)
        return np.exp(out_g + 1j * out_p)


def _interp_extrap(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation, linear extrapolation with the end segments' slopes."""
    y = np.interp(x, xp, fp)
    if xp.size >= 2:
        lo, hi = x < xp[0], x > xp[-1]
        y[lo] = fp[0] + (x[lo] - xp[0]) * (fp[1] - fp[0]) / (xp[1] - xp[0])
        y[hi] = fp[-1] + (x[hi] - xp[-1]) * (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
    return y


def _header(lines: List[str]) -> Dict[str, str]:
    meta: Dict[str, str] = {}
    key: Optional[str] = None
    for raw in lines:
        text = raw[1:]
        if text.startswith('  ') and key is not None:
            meta[key] += ' ' + text.strip()
            continue
        if ':' in text and not text.startswith(' ' * 2):
            k, v = text.split(':', 1)
            k = k.strip()
            if k and ' ' not in k:
                key = k
                meta[key] = v.strip()
                continue
        key = None
    return meta


def read_published(path: Union[str, Path]) -> PublishedFrf:
    """Read one reading (module docstring for the format).

    Raises:
        PublishedFrfError: unreadable file, missing/invalid header field or data row (named).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as exc:
        raise PublishedFrfError(f'{path}: cannot read ({exc.strerror})') from exc
    lines = text.splitlines()
    comments = [ln for ln in lines if ln.startswith('#')]
    meta = _header(comments)
    for k in REQUIRED:
        if k not in meta or not meta[k]:
            raise PublishedFrfError(f'{path}: header field {k!r} missing')
    if meta['signal'] not in SIGNALS:
        raise PublishedFrfError(f'{path}: signal: {meta["signal"]!r} unknown (known: '
                                f'{", ".join(SIGNALS)})')
    if meta['gain_unit'] not in GAIN_UNITS:
        raise PublishedFrfError(f'{path}: gain_unit: {meta["gain_unit"]!r} unknown (known: '
                                f'{", ".join(GAIN_UNITS)})')
    if GAIN_UNITS[meta['gain_unit']][0] != SIGNAL_KIND[meta['signal']]:
        raise PublishedFrfError(f'{path}: gain_unit: {meta["gain_unit"]!r} is not a unit of '
                                f'{meta["signal"]!r}')
    orders = []
    for k in ('output_derivative', 'input_derivative'):
        if meta[k] not in ('0', '1', '2'):
            raise PublishedFrfError(f'{path}: {k}: expected 0, 1 or 2, got {meta[k]!r}')
        orders.append(int(meta[k]))

    def header(cells: List[str], line: int) -> Sequence[int]:
        if ','.join(cells).replace(' ', '') != 'frequency_hz,gain,phase_deg':
            raise PublishedFrfError(f'{path}:{line}: first data line must be the column header '
                                    'frequency_hz,gain,phase_deg')
        return range(3)

    arr = read_table(path, header, PublishedFrfError).data
    if arr.shape[0] < 1:
        raise PublishedFrfError(f'{path}: no data rows')
    if np.any(arr[:, 0] <= 0.0) or np.any(np.diff(arr[:, 0]) <= 0.0):
        raise PublishedFrfError(f'{path}: frequency_hz must be > 0 and strictly ascending')
    if np.any(arr[:, 1] <= 0.0):
        raise PublishedFrfError(f'{path}: gain must be > 0')
    usable = meta.get('phase_usable', 'yes')
    if usable not in ('yes', 'no'):
        raise PublishedFrfError(f'{path}: phase_usable: expected yes or no, got {usable!r}')
    return PublishedFrf(path.stem, meta['signal'], arr[:, 0], arr[:, 1], arr[:, 2],
                        meta['gain_unit'], orders[0], orders[1], meta,
                        meta.get('condition') or path.stem, usable == 'yes',
                        _low_power(path, meta.get('low_power_hz', ''), arr[:, 0]))


def _low_power(path: Path, text: str, freqs: np.ndarray) -> Tuple[float, ...]:
    """``low_power_hz`` of a header: numbers, each one of the data rows' frequencies."""
    out = []
    for cell in (c.strip() for c in text.split(',') if c.strip()):
        try:
            f = float(cell.split()[0])
        except ValueError:
            raise PublishedFrfError(f'{path}: low_power_hz: {cell!r} is not a number') from None
        if not np.any(np.isclose(freqs, f, rtol=1e-6)):
            raise PublishedFrfError(f'{path}: low_power_hz: {f:g} Hz is not a data row')
        out.append(float(freqs[np.argmin(np.abs(freqs - f))]))
    return tuple(out)


def published_dir() -> Path:
    """Directory of the shipped readings: ``$HEADNECK_CONFIG_DIR/published_frf`` if set, else
    the installed ``share/headneck_analysis/config/published_frf`` (as
    :func:`headneck_common.resources.config_path`)."""
    override = os.environ.get('HEADNECK_CONFIG_DIR')
    if override:
        return Path(override) / 'published_frf'
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory('headneck_analysis')) / 'config' / 'published_frf'


def available(directory: Optional[Path] = None) -> List[str]:
    """Names (file stems) of the shipped readings."""
    d = published_dir() if directory is None else Path(directory)
    return sorted(p.stem for p in d.glob('*.csv'))


ALL = 'all'
"""``load_published`` name of every shipped reading."""


def load_published(name: str, directory: Optional[Path] = None) -> List[PublishedFrf]:
    """Readings named ``name``: a CSV path, a file stem in the published directory, a set
    prefix (every ``<name>_*.csv``, e.g. ``happee2017_b8ec``), a condition (the readings whose
    ``condition`` is ``name``, case-insensitive, e.g. ``B1EC``) or :data:`ALL`.

    Raises:
        PublishedFrfError: nothing matches (the message lists what is available), or a file
            is malformed.
    """
    as_path = Path(name)
    if as_path.suffix == '.csv':
        return [read_published(as_path)]
    d = published_dir() if directory is None else Path(directory)
    exact = d / f'{name}.csv'
    files = [exact] if exact.is_file() else sorted(d.glob(f'{name}_*.csv'))
    if files:
        return [read_published(f) for f in files]
    every = [read_published(f) for f in sorted(d.glob('*.csv'))]
    chosen = [r for r in every if name == ALL or r.condition.lower() == name.lower()]
    if not chosen:
        names = [r.name for r in every]
        conditions = sorted({r.condition for r in every})
        raise PublishedFrfError(f'published FRF {name!r}: not found in {d} (available: '
                                f'{", ".join(names) if names else "none"}; conditions: '
                                f'{", ".join(conditions) if conditions else "none"})')
    return chosen


def comparison_rows(readings: Sequence[PublishedFrf], model: Dict[str, np.ndarray],
                    freqs: np.ndarray) -> List[Dict[str, float]]:
    """Rows (signal, frequency, published and model gain and phase, gain ratio) comparing
    model FRFs ``model[signal]`` (complex, per m/s^2, SI) at ``freqs`` (Hz) with the readings
    interpolated there (:meth:`PublishedFrf.interpolate`). ``extrapolated`` is 1.0 outside
    the reading's frequency range."""
    rows = []
    for r in readings:
        for sig in r.model_signals:
            if sig not in model:
                continue
            hp = r.interpolate(freqs, sig)
            hm = np.asarray(model[sig])
            for f, a, b in zip(freqs, hp, hm):
                rows.append({'reading': r.name, 'signal': sig, 'frequency_hz': float(f),
                             'published_gain': float(abs(a)),
                             'published_phase_deg': float(np.degrees(np.angle(a))),
                             'model_gain': float(abs(b)),
                             'model_phase_deg': float(np.degrees(np.angle(b))),
                             'gain_ratio': float(abs(b) / abs(a)),
                             'extrapolated': float(f < r.freqs[0] or f > r.freqs[-1])})
    return rows


F_REPORT = (0.3, 1.0, 2.5, 8.0)
"""Frequencies (Hz) of the report's comparison table (two decades of the readings, 0.3-8 Hz)."""


def model_frf(freqs: Sequence[float], mpc_config: Optional[Path] = None,
              body_path: Optional[Path] = None, weights: Optional[object] = None,
              timing: Optional[object] = None) -> Dict[str, np.ndarray]:
    """First-order (linearized, bounds inactive) FRF of the MPC of ``mpc_config`` (default the
    installed mpc.yaml: body, weights, dt, horizon, torque reference) closed around the plant,
    at ``freqs`` (Hz): each head signal of :data:`headneck_common.conventions.HEAD_SIGNALS`
    per m/s^2 of trunk x acceleration and each of :data:`ROLL_SIGNALS` per m/s^2 of trunk y
    acceleration (SI). ``body_path`` replaces the MPC settings' body (plant and prediction),
    ``weights`` (an :class:`headneck_analysis.linearized.MpcWeights`) their weights,
    ``timing`` (a :class:`headneck_plant.neuromuscular.NeuromuscularTiming`) their timing.

    Raises:
        PublishedFrfError: the closed loop is unstable (no FRF).
    """
    from headneck_analysis.linearized import LinearModel
    from headneck_analysis.mpc_adapter import default_settings, weights_from_settings
    from headneck_plant.dynamics import Dynamics
    from headneck_plant.model import load_body
    settings = default_settings(mpc_config)
    if body_path is not None:
        dyn = Dynamics(load_body(body_path))
    else:
        from headneck_mpc.ocp import prediction_dynamics
        dyn = prediction_dynamics(settings)
    w = weights if weights is not None else weights_from_settings(settings)
    model = LinearModel(dyn, settings.dt, settings.substeps)
    return head_frf(model, roll_rows(dyn), w, settings.horizon, settings.torque_reference,
                    freqs, settings.timing if timing is None else timing)


def roll_rows(dynamics: Any) -> np.ndarray:
    """(2, 24) Jacobian at upright rest (all states zero) of head roll rel. trunk (rad) and its
    rate (rad/s) with respect to the plant state (``Dynamics.head`` ``angles[1]`` and
    ``angle_rates[1]``): the output rows of :data:`ROLL_SIGNALS`."""
    import casadi as ca
    from headneck_common.conventions import N_STATE
    x = ca.SX.sym('x', N_STATE)
    out = dynamics.head(x)
    names = dynamics.head.name_out()
    rows = ca.vertcat(out[names.index('angles')][1], out[names.index('angle_rates')][1])
    jac = ca.Function('roll_rows', [x], [ca.jacobian(rows, x)])
    return np.asarray(jac(np.zeros(N_STATE)))


def head_frf(model: Any, rows_roll: np.ndarray, weights: Any, horizon: int,
             torque_reference: str, freqs: Sequence[float], timing: Any = None
             ) -> Dict[str, np.ndarray]:
    """First-order FRF of the linearized MPC loop of ``model`` (a
    :class:`headneck_analysis.linearized.LinearModel`): the head signals per trunk x
    acceleration and :data:`ROLL_SIGNALS` (output rows ``rows_roll``, :func:`roll_rows`) per
    trunk y acceleration, at ``freqs`` (Hz), SI. With a neuromuscular ``timing`` (a
    :class:`headneck_plant.neuromuscular.NeuromuscularTiming`) the loop is
    :func:`headneck_analysis.timed_loop.timed_closed_loop`'s.

    Raises:
        PublishedFrfError: the loop is unstable on the states either input reaches.
    """
    from dataclasses import replace
    from headneck_analysis.linear_loop import closed_loop
    from headneck_common.conventions import HEAD_SIGNALS
    if timing is not None and not timing.is_zero:
        from headneck_analysis.timed_loop import timed_closed_loop
        cl = timed_closed_loop(model, weights, horizon, timing, torque_reference)
    else:
        cl = closed_loop(model, weights, horizon, torque_reference, order=1)
    for channel, what in ((SIGNAL_AXIS['pitch'], 'anterior-posterior'),
                          (SIGNAL_AXIS['roll'], 'lateral')):
        idx = cl.reachable([channel])
        if np.max(np.abs(np.linalg.eigvals(cl.a[np.ix_(idx, idx)]))) >= 1.0:
            raise PublishedFrfError(f'model FRF: the linearized closed loop is unstable '
                                    f'({what}) for these weights and body')
    f = np.asarray(freqs, dtype=float)
    h = cl.frf(f, SIGNAL_AXIS['pitch'])
    extra = cl.a.shape[0] - len(model.keep)     # timing's states follow the plant's
    c_roll = np.hstack([np.asarray(rows_roll)[:, model.keep],
                        np.zeros((len(ROLL_SIGNALS), extra))])
    lateral = replace(cl, c=c_roll,
                      d=np.zeros((len(ROLL_SIGNALS), cl.d.shape[1])))
    hr = lateral.frf(f, SIGNAL_AXIS['roll'])
    out = {k: h[:, i] for i, k in enumerate(HEAD_SIGNALS)}
    out.update({k: hr[:, i] for i, k in enumerate(ROLL_SIGNALS)})
    return out


def linear_frf(model: Any, weights: Any, horizon: int, torque_reference: str,
               freqs: Sequence[float]) -> np.ndarray:
    """(len(freqs), outputs) first-order FRF from trunk x acceleration of the linearized MPC
    loop of ``model`` (a :class:`headneck_analysis.linearized.LinearModel`) with ``weights``;
    columns in :data:`headneck_common.conventions.HEAD_SIGNALS` order first.

    Raises:
        PublishedFrfError: the loop is unstable on the states the input reaches.
    """
    from headneck_analysis.linear_loop import closed_loop
    cl = closed_loop(model, weights, horizon, torque_reference, order=1)
    idx = cl.reachable([0])
    if np.max(np.abs(np.linalg.eigvals(cl.a[np.ix_(idx, idx)]))) >= 1.0:
        raise PublishedFrfError('model FRF: the linearized closed loop is unstable for these '
                                'weights and body')
    return cl.frf(np.asarray(freqs, dtype=float), 0)
