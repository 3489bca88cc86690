"""Experimental (or simulated) trials: a documented CSV format, MCAP bag import, resampling.

ROS-free (bags are read with :func:`headneck_common.bag_reader.read_decoded`; no rclpy).

CSV format (``write_csv`` writes it, ``read_csv`` reads it)::

    # headneck trial v1
    # name: ap_0p3_2p0
    # period_s: 10.0
    # excited_hz: 0.3 0.4 0.5 ...
    t [s],trunk_ax [m/s^2],x_rh [m],v_rh [m/s],pitch [rad],pitch_rate [rad/s]
    0.000,0.0123,...

- Lines starting with ``#`` before the header are metadata ``key: value``; known keys:
  ``name``, ``period_s`` (multisine period, s), ``excited_hz`` (excited lines, Hz,
  space-separated). Unknown keys are kept in ``Trial.meta``.
- The header names every column as ``name [unit]``; the units must be exactly the ones below.
  Required: ``t [s]``, ``trunk_ax [m/s^2]`` (trunk linear acceleration x, world, gravity
  excluded), ``x_rh [m]`` (head CoM x displacement relative to trunk, trunk frame), ``v_rh
  [m/s]`` (its x velocity), ``pitch [rad]`` (head pitch relative to trunk, + = flexion),
  ``pitch_rate [rad/s]``. Optional: ``trunk_ay``, ``trunk_az`` [m/s^2], ``trunk_alpha_x``,
  ``trunk_alpha_y``, ``trunk_alpha_z`` [rad/s^2] (zero when absent).
- Samples must be uniform in time (relative jitter <= :data:`UNIFORM_TOL`) and finite.

Resampling (:func:`resample`) to 200 Hz: a rational rate ratio uses
``scipy.signal.resample_poly`` (polyphase FIR with anti-aliasing, Kaiser window); otherwise
linear interpolation (``numpy.interp``) after a zero-phase Butterworth low-pass at 0.8 x the
new Nyquist when downsampling.
"""

from dataclasses import dataclass, field, replace
from fractions import Fraction
import math
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from scipy import signal

from headneck_common.csvio import read_table
from headneck_common.conventions import (
    HEAD_POSE_TOPIC, HEAD_SIGNALS, HEAD_TWIST_TOPIC, HEAD_UNITS, JOINT_STATES_TOPIC,
    PERTURBATION_TOPIC, PLANT_START_TOPIC)
from headneck_common.user_input import UserInputError

D_COLUMNS: Tuple[str, ...] = ('trunk_ax', 'trunk_ay', 'trunk_az', 'trunk_alpha_x',
                              'trunk_alpha_y', 'trunk_alpha_z')
"""Perturbation columns, in the order of the d vector (conventions)."""

UNITS: Dict[str, str] = {'t': 's', **{c: 'm/s^2' for c in D_COLUMNS[:3]},
                         **{c: 'rad/s^2' for c in D_COLUMNS[3:]}, **HEAD_UNITS}
"""Required unit of every CSV column."""

REQUIRED: Tuple[str, ...] = ('t', 'trunk_ax') + HEAD_SIGNALS
"""Columns every trial CSV must have."""

UNIFORM_TOL = 1e-3
"""Allowed relative deviation of a sample interval from the median (our choice: tolerates
timestamps written with ~6 significant digits, rejects dropped samples)."""

DEFAULT_RATE = 200.0
"""Hz, the stack's tick rate (dt = 5 ms, paper)."""


class TrialFormatError(UserInputError):
    """A trial file is malformed; the message names the file, line and column."""


@dataclass
class Trial:
    """One trial: trunk perturbation and the four head signals, uniformly sampled.

    Attributes:
        t: sample times, s (n,).
        d: perturbation (n, 6): trunk linear acceleration (m/s^2) and angular acceleration
            (rad/s^2), world frame, gravity excluded.
        signals: head signals by :data:`HEAD_SIGNALS` name, each (n,), SI units.
        name: label (profile name or file stem).
        period: multisine period, s (None if not periodic/unknown).
        excited: excited frequency lines, Hz (None if unknown).
        meta: further metadata.
    """

    t: np.ndarray
    d: np.ndarray
    signals: Dict[str, np.ndarray]
    name: str = ''
    period: Optional[float] = None
    excited: Optional[np.ndarray] = None
    meta: Dict[str, str] = field(default_factory=dict)

    @property
    def dt(self) -> float:
        """Sample interval, s."""
        return float(self.t[1] - self.t[0])

    @property
    def rate(self) -> float:
        """Sample rate, Hz."""
        return 1.0 / self.dt

    def slice(self, start: int, stop: int) -> 'Trial':
        """Samples [start, stop) as a new trial (time kept)."""
        return replace(self, t=self.t[start:stop], d=self.d[start:stop],
                       signals={k: v[start:stop] for k, v in self.signals.items()})

    def with_signals(self, signals: Dict[str, np.ndarray], name: Optional[str] = None
                     ) -> 'Trial':
        """Same input and timing with other head signals."""
        return replace(self, signals=dict(signals), name=self.name if name is None else name)


def _header_field(text: str, path: Path, line: int, col: int) -> str:
    text = text.strip()
    if '[' not in text or not text.endswith(']'):
        raise TrialFormatError(f'{path}:{line}: column {col} header {text!r} is not '
                               "'name [unit]'")
    name, unit = text[:-1].split('[', 1)
    name, unit = name.strip(), unit.strip()
    if name not in UNITS:
        raise TrialFormatError(f'{path}:{line}: column {col} {name!r} is unknown; known: '
                               f'{", ".join(UNITS)}')
    if unit != UNITS[name]:
        raise TrialFormatError(f'{path}:{line}: column {col} {name!r} has unit {unit!r}, '
                               f'expected {UNITS[name]!r}')
    return name


def read_csv(path: Union[str, Path], rate: Optional[float] = DEFAULT_RATE) -> Trial:
    """Read a trial CSV (format in the module docstring), resampled to ``rate`` Hz.

    ``rate=None`` keeps the file's rate. Raises :class:`TrialFormatError` naming file, line
    and column.
    """
    path = Path(path)
    names: List[str] = []

    def header(cells: List[str], line: int) -> Sequence[int]:
        names[:] = [_header_field(c, path, line, i + 1) for i, c in enumerate(cells)]
        missing = [c for c in REQUIRED if c not in names]
        if missing:
            raise TrialFormatError(f'{path}:{line}: missing column(s) {", ".join(missing)}')
        if len(set(names)) != len(names):
            raise TrialFormatError(f'{path}:{line}: duplicate column names')
        return range(len(cells))

    table = read_table(path, header, TrialFormatError)
    if table.data.shape[0] < 3:
        raise TrialFormatError(f'{path}: fewer than 3 samples')
    meta = table.meta
    cols = {n: table.data[:, i] for i, n in enumerate(names)}
    t = cols['t']
    check_uniform(t, str(path))
    d = np.column_stack([cols.get(c, np.zeros_like(t)) for c in D_COLUMNS])
    period = _meta_float(meta, 'period_s', path)
    excited = None
    if 'excited_hz' in meta:
        try:
            excited = np.array([float(v) for v in meta['excited_hz'].split()])
        except ValueError:
            raise TrialFormatError(f'{path}: metadata excited_hz is not a list of '
                                   'numbers') from None
    trial = Trial(t, d, {k: cols[k] for k in HEAD_SIGNALS}, meta.get('name', path.stem),
                  period, excited, meta)
    return resample(trial, rate) if rate is not None else trial


def _meta_float(meta: Dict[str, str], key: str, path: Path) -> Optional[float]:
    if key not in meta:
        return None
    try:
        return float(meta[key])
    except ValueError:
        raise TrialFormatError(f'{path}: metadata {key}: {meta[key]!r} is not a '
                               'number') from None


def check_uniform(t: np.ndarray, where: str) -> float:
    """Return the sample interval of ``t`` (s); raise TrialFormatError if not uniform."""
    dts = np.diff(t)
    if dts.size == 0 or not np.all(dts > 0):
        bad = int(np.argmin(dts)) if dts.size else 0
        raise TrialFormatError(f'{where}: time not strictly increasing at sample {bad + 1}')
    med = float(np.median(dts))
    dev = np.abs(dts - med) / med
    if dev.max() > UNIFORM_TOL:
        bad = int(np.argmax(dev))
        raise TrialFormatError(
            f'{where}: sampling not uniform: interval {dts[bad]:.6g} s after sample {bad + 1} '
            f'(t = {t[bad]:.6g} s) vs median {med:.6g} s')
    return med


def write_csv(trial: Trial, path: Union[str, Path], all_inputs: bool = True) -> Path:
    """Write ``trial`` in the CSV format of this module; returns the path."""
    path = Path(path)
    cols = ['t'] + (list(D_COLUMNS) if all_inputs else ['trunk_ax']) + list(HEAD_SIGNALS)
    data = [trial.t] + [trial.d[:, D_COLUMNS.index(c)] for c in cols[1:-4]] + [
        trial.signals[k] for k in HEAD_SIGNALS]
    lines = ['# headneck trial v1', f'# name: {trial.name}']
    if trial.period is not None:
        lines.append(f'# period_s: {trial.period:.9g}')
    if trial.excited is not None:
        lines.append('# excited_hz: ' + ' '.join(f'{f:.9g}' for f in trial.excited))
    lines.append(','.join(f'{c} [{UNITS[c]}]' for c in cols))
    arr = np.column_stack(data)
    path.write_text('\n'.join(lines) + '\n' + '\n'.join(
        ','.join(f'{v:.9g}' for v in row) for row in arr) + '\n', encoding='utf-8')
    return path


def resample(trial: Trial, rate: float = DEFAULT_RATE) -> Trial:
    """Resample ``trial`` to ``rate`` Hz (method in the module docstring)."""
    old = trial.rate
    if abs(old - rate) <= 1e-9 * rate:
        return trial
    frac = Fraction(old / rate).limit_denominator(1000)
    arrays = [trial.d] + [trial.signals[k][:, None] for k in HEAD_SIGNALS]
    stacked = np.hstack(arrays)
    if abs(float(frac) - old / rate) <= 1e-9:
        up, down = frac.denominator, frac.numerator
        out = signal.resample_poly(stacked, up, down, axis=0)
        t = trial.t[0] + np.arange(out.shape[0]) / rate
    else:
        src = stacked
        if rate < old:
            sos = signal.butter(8, 0.8 * rate / old, output='sos')  # 0.8 x new Nyquist, ours
            src = signal.sosfiltfilt(sos, stacked, axis=0)
        t = np.arange(trial.t[0], trial.t[-1] + 0.5 / rate, 1.0 / rate)
        out = np.column_stack([np.interp(t, trial.t, src[:, i]) for i in range(src.shape[1])])
    sig = {k: out[:, 6 + i] for i, k in enumerate(HEAD_SIGNALS)}
    return replace(trial, t=t, d=out[:, :6], signals=sig)


# -- MCAP bags recorded by this stack ----------------------------------------------------------

BAG_TOPICS = {'accel': PERTURBATION_TOPIC, 'pose': HEAD_POSE_TOPIC, 'twist': HEAD_TWIST_TOPIC,
              'joints': JOINT_STATES_TOPIC}
"""Default topic names (interfaces.md)."""


def _stamp_ns(msg: object) -> int:
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def _signals_from_pose(dynamics, poses: List[object],
                       twists: List[object]) -> Dict[str, np.ndarray]:
    """The validation signals from head poses and twists (frame trunk) of a bag without joint
    states."""
    neutral_x = float(dynamics.head_neutral[0])
    x_rh, pitch, v_rh, rate_y = [], [], [], []
    for p, tw in zip(poses, twists):
        x_rh.append(p.position.x - neutral_x)
        qx, qy, qz, qw = p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w
        r02 = 2.0 * (qx * qz + qw * qy)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        pitch.append(math.atan2(r02, r22))
        v_rh.append(tw.linear.x)
        rate_y.append(tw.angular.y)
    return {'x_rh': np.array(x_rh), 'v_rh': np.array(v_rh), 'pitch': np.array(pitch),
            'pitch_rate': np.array(rate_y)}


def read_mcap(path: Union[str, Path], dynamics: Optional[object] = None,
              topics: Optional[Dict[str, str]] = None, rate: Optional[float] = DEFAULT_RATE,
              name: Optional[str] = None) -> Trial:
    """Read a trial from an MCAP bag (a rosbag2 .mcap file or a bag directory holding one).

    Samples are joined on header stamps (t_k). d comes from /trunk/accel. With
    /headneck/joint_states (every trial of this stack: the canonical per-tick state) the four
    signals are computed from q, qd by ``Dynamics.validation_signals`` of ``dynamics`` (default
    body), the plant's own head function, so they are exact at every tick whatever rate the
    head pose was published at. Without joint states (a foreign bag): X_RH = head_pose position
    x minus the neutral head CoM x, v_rh = head_twist linear x, pitch from the head_pose
    quaternion (gimbal pitch = atan2(R02, R22)), pitch rate = head_twist angular y (equal at
    zero roll/yaw). Only stamps present on every used topic are kept, from tick 0 on (the
    stamp of /headneck/plant_start, if recorded: the start gate's copies of x_0 precede it).
    """
    from headneck_common.bag_reader import mcap_files, read_decoded

    path = Path(path)
    topics = {**BAG_TOPICS, **(topics or {})}
    wanted = {v: k for k, v in topics.items()}
    data: Dict[str, Dict[int, object]] = {k: {} for k in topics}
    t0: Optional[int] = None
    for topic, _, msg in read_decoded(path, list(wanted) + [PLANT_START_TOPIC]):
        if topic == PLANT_START_TOPIC:
            t0 = int(msg.stamp.sec) * 1_000_000_000 + int(msg.stamp.nanosec)
        else:
            data[wanted[topic]][_stamp_ns(msg)] = msg
    path = mcap_files(path)[0]
    used = ('accel', 'joints') if data['joints'] else ('accel', 'pose', 'twist')
    if t0 is not None:
        for key in used:
            data[key] = {s: m for s, m in data[key].items() if s >= t0}
    for key in used:
        if not data[key]:
            raise TrialFormatError(f'{path}: no messages on {topics[key]}')
    stamps = sorted(set.intersection(*(set(data[k]) for k in used)))
    if len(stamps) < 3:
        raise TrialFormatError(f'{path}: fewer than 3 stamps common to {", ".join(used)}')
    t = (np.array(stamps, dtype=np.int64) - stamps[0]) * 1e-9
    check_uniform(t, f'{path} (common stamps of {", ".join(topics[k] for k in used)})')
    if dynamics is None:
        from headneck_plant.dynamics import Dynamics
        from headneck_plant.model import default_body_path, load_body
        dynamics = Dynamics(load_body(default_body_path()))
    d = np.array([[a.accel.linear.x, a.accel.linear.y, a.accel.linear.z,
                   a.accel.angular.x, a.accel.angular.y, a.accel.angular.z]
                  for a in (data['accel'][s] for s in stamps)])
    if data['joints']:
        xs = np.zeros((len(stamps), 24))
        for i, s in enumerate(stamps):
            js = data['joints'][s]
            xs[i, 0:6] = js.position
            xs[i, 6:12] = js.velocity
        sig = {k: np.asarray(v) for k, v in dynamics.validation_signals(xs).items()}
    else:
        sig = _signals_from_pose(dynamics, [data['pose'][s].pose for s in stamps],
                                 [data['twist'][s].twist for s in stamps])
    for k, v in sig.items():
        if not np.all(np.isfinite(v)):
            raise TrialFormatError(f'{path}: non-finite {k} samples')
    trial = Trial(t, d, sig, name or path.stem)
    return resample(trial, rate) if rate is not None else trial
