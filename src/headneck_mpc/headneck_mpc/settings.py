"""Settings of the head-neck NMPC (config/mpc.yaml): :class:`MpcSettings`, their checks and
loading (ROS-free).

Units SI (rad, rad/s, N m, s); vectors of 6 in ``JOINT_NAMES`` order. A bad file or field
raises :class:`MpcConfigError` naming the field (``mpc.w_q: expected 6 values, got 5``), a
:class:`~headneck_common.user_input.UserInputError` (exit 2 in every tool). The problem these
settings describe (prediction model, costs, bounds) is :mod:`headneck_mpc.ocp`, which
re-exports every name of this module.
"""

from dataclasses import dataclass, fields, replace
import math
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Tuple, Union

import numpy as np

from headneck_common.conventions import JOINT_NAMES, N_Q, TICK_DT
from headneck_common.user_input import load_yaml, UserInputError
from headneck_plant.neuromuscular import (  # noqa: F401 (DEFAULT_TIMING re-exported)
    DEFAULT_TIMING, NeuromuscularTiming, timing_from_dict, TimingConfigError)

WEIGHT_FIELDS = ('w_q', 'w_qd', 'w_tau', 'w_head_pitch_world', 'wn_q', 'wn_qd',
                 'wn_head_pitch_world')
"""MpcSettings fields that are run-time parameters of the compiled controller."""


UNTIMED_WEIGHTS: Dict[str, Tuple[float, ...]] = {
    'w_q': (3.641e5, 3.641e5, 3.641e5, 9.5e4, 9.5e4, 9.5e4),
    'w_qd': (922.4, 922.4, 922.4, 0.46, 0.46, 0.46),
    'w_tau': (946.5, 946.5, 946.5, 12.63, 12.63, 12.63),
    'wn_q': (7.0, 7.0, 7.0, 9.712, 9.712, 9.712),
    'wn_qd': (1.329, 1.329, 1.329, 0.46, 0.46, 0.46),
}
"""The weights fitted to the same B8EC readings for the model without timing
(config/mpc_b8ec_untimed_fit.yaml): the default of every delay-free controller (linear,
converged, the fits without ``--timing``), :func:`untimed_settings`."""


class MpcConfigError(UserInputError):
    """An MPC settings file has a missing or bad field; the message names the field."""


def _six(*values: float) -> Tuple[float, ...]:
    return tuple(float(v) for v in values)


@dataclass(frozen=True)
class MpcSettings:
    """Settings of the head-neck NMPC (config/mpc.yaml). Vectors of 6 are in JOINT_NAMES order
    (lower_pitch, lower_roll, lower_yaw, upper_pitch, upper_roll, upper_yaw).

    Attributes:
        body_file: the MPC's own body model file, resolved with
            ``headneck_common.resources.config_path`` (may differ from the plant's on purpose).
        dt: control step and shooting interval, s (paper: 0.005).
        horizon: number of shooting intervals N (paper: 25, 0.125 s).
        substeps: RK4 steps per interval of the prediction model. Ours: 1; the fastest
            mode of the default body linearized upright has |lambda| = 13.5 1/s, so
            h |lambda| = 0.07, far inside RK4's stability limit of 2.8; each substep doubles
            the preparation time. The plant integrates with its own setting (2).
        w_q: stage weights of the joint angles, 1/rad^2. Default: the weights fitted to the
            published FRFs with :data:`DEFAULT_TIMING` (config/mpc.yaml gives the fit;
            docs/science.md, "Default weights"; without timing :data:`UNTIMED_WEIGHTS`); the
            paper's own fit (lower pitch 7.4e3, upper pitch 9.5e4, and the
            rates and torques below) is config/mpc_paper.yaml, :data:`PAPER_WEIGHTS`.
            Roll and yaw ours: equal to the pitch weight of the same joint.
        w_qd: stage weights of the joint rates, s^2/rad^2 (paper: 1.0e4, 4.6e3).
        w_tau: stage weights of the torques, 1/(N m)^2 (paper: 3.0e2, 9.8e1).
        w_head_pitch_world: stage weight of the head pitch in the world frame, 1/rad^2
            (0 = off, the default; our optional output term).
        wn_q, wn_qd: terminal weights of angles and rates (not published by the paper;
            fitted with the stage weights in the default, equal to the stage weights in
            config/mpc_paper.yaml).
        wn_head_pitch_world: terminal weight of the head pitch in world (ours: as the stage).
        q_min, q_max: joint angle bounds on x_1..x_N, rad (inf = unbounded). Ours: pitch
            +-0.5 rad, far beyond the few degrees of the experimental responses
            [docs/references.md, Forbes 2013 protocol] and inside the plant's run-stopping
            limits; roll/yaw free.
        qd_min, qd_max: joint rate bounds on x_1..x_N, rad/s. Ours: pitch +-5 rad/s, roll/yaw
            free.
        tau_min, tau_max: torque bounds, N m (paper: -20..20 on every joint).
        pitch_bounds: where the pitch angle and rate bounds of both joints come from:
            'config' (default: q_min/q_max, qd_min/qd_max above) or 'data' (the paper's Eq. 1:
            the experiment's minimum and maximum head pitch rel. trunk, ``data_pitch``, and
            pitch rate, ``data_pitch_rate``, bound the pitch angle and rate of both joints;
            written by ``fit --bounds-from-data``). Roll and yaw keep q_min/q_max, qd_min/
            qd_max. An infeasible QP is handled by ``relax_ticks``.
        data_pitch: (min, max) experimental head pitch rel. trunk, rad (used with 'data').
        data_pitch_rate: (min, max) experimental head pitch rate, rad/s (used with 'data').
        qp_iter_max: HPIPM iteration limit per QP (ours).
        qp_tol: HPIPM tolerance on the stationarity, equality, inequality and complementarity
            residuals (absolute; ours: 1e-6, the torques then agree with 1e-8 to 1e-9 N m).
        qp_mu0: HPIPM initial barrier parameter (ours: 1e4, matched to the cost scale of the
            paper weights 1e2..1e5; measured 3 IPM iterations per RTI QP instead of 7 with the
            HPIPM default of 10).
        feedback_budget_ms: a feedback phase longer than this is counted as a blown budget and
            its result replaced by the fallback (ours: 4 ms of the 5 ms tick; .inf = no
            budget, what the node uses in lockstep, where there is no deadline).
        relax_ticks: after an infeasible QP, solve this many ticks with the state bounds
            dropped (torque bounds only: always feasible), then restore them (ours: N).
        prepare_openmp: compute the N stage sensitivities of the preparation phase in an
            OpenMP parallel loop (threads: OpenMP's default, OMP_NUM_THREADS or all cores).
            Identical results (stages are independent). Ours: false. In-process on an idle
            2-core machine it cuts the preparation from 1.2 to 0.7 ms, but libgomp's
            spinning worker then takes the second core from the plant and player processes:
            measured in the real-time stack test, the MPC fell 50 ms behind and the plant
            fell over (PASSIVE waiting loses the gain).
        converged_tol: step-norm tolerance of the converged (SQP) mode.
        converged_iter_max: iteration limit of the converged (SQP) mode.
        torque_reference: LSQ torque reference, 'gravity' (default: the static torque holding
            q = 0 in the current trunk orientation, see the module docstring) or 'zero' (the
            paper's literal r = 0). A run-time input of the compiled code.
        qp_backend: how the feedback phase solves the RTI QP. 'riccati' (default): the
            preparation also solves the QP without its bounds by a Riccati recursion,
            parametric in the measured state and perturbation (headneck_mpc.riccati); the
            feedback forms that solution (one matrix-vector product) and, only when it would
            violate a bound (or with a perturbation preview), solves the full QP with HPIPM.
            'hpipm': always the full QP with HPIPM. Both solve the same QP (equal torques to
            the QP tolerance: test_solver).
        body_scaling: how the weights and torque bounds carry over to a prediction body other
            than ``reference_body``: 'similar' (default: the body-scaling rule of
            :mod:`headneck_mpc.body_scaling`, which keeps the reference's closed-loop damping
            and natural frequency relative to the body's pendulum frequency) or 'none' (as
            given). The reference body itself always runs the settings unchanged.
        reference_body: the body file the weights and torque bounds are set for (found like
            ``body_file``; default: the body the default weights were fitted to).
        timing: the neuromuscular timing the controller models (s; the file's top-level
            ``timing:`` section, :mod:`headneck_plant.neuromuscular`). Default
            :data:`DEFAULT_TIMING`, for which the default weights are fitted;
            :mod:`headneck_mpc.timed` models it (sensed state delayed, efference-copy
            prediction, activation states in the OCP). Zero timing is the model without
            delays or activation (:func:`untimed_settings`).
    """

    body_file: str = 'body_50th_male.yaml'
    dt: float = TICK_DT
    horizon: int = 25
    substeps: int = 1
    w_q: Tuple[float, ...] = _six(1.276e5, 1.276e5, 1.276e5, 9.5e4, 9.5e4, 9.5e4)
    w_qd: Tuple[float, ...] = _six(319.9, 319.9, 319.9, 4.6e-4, 4.6e-4, 4.6e-4)
    w_tau: Tuple[float, ...] = _six(216.0, 216.0, 216.0, 92.83, 92.83, 92.83)
    w_head_pitch_world: float = 0.0
    wn_q: Tuple[float, ...] = _six(6979.0, 6979.0, 6979.0, 9.712e-3, 9.712e-3, 9.712e-3)
    wn_qd: Tuple[float, ...] = _six(1329.0, 1329.0, 1329.0, 4.6e-4, 4.6e-4, 4.6e-4)
    wn_head_pitch_world: float = 0.0
    q_min: Tuple[float, ...] = _six(-0.5, -math.inf, -math.inf, -0.5, -math.inf, -math.inf)
    q_max: Tuple[float, ...] = _six(0.5, math.inf, math.inf, 0.5, math.inf, math.inf)
    qd_min: Tuple[float, ...] = _six(-5.0, -math.inf, -math.inf, -5.0, -math.inf, -math.inf)
    qd_max: Tuple[float, ...] = _six(5.0, math.inf, math.inf, 5.0, math.inf, math.inf)
    tau_min: Tuple[float, ...] = _six(*([-20.0] * 6))
    tau_max: Tuple[float, ...] = _six(*([20.0] * 6))
    pitch_bounds: str = 'config'
    data_pitch: Tuple[float, float] = (-math.inf, math.inf)
    data_pitch_rate: Tuple[float, float] = (-math.inf, math.inf)
    qp_iter_max: int = 30
    qp_tol: float = 1e-6
    qp_mu0: float = 1e4
    feedback_budget_ms: float = 4.0
    relax_ticks: int = 25
    prepare_openmp: bool = False
    converged_tol: float = 1e-9
    converged_iter_max: int = 50
    torque_reference: str = 'gravity'
    qp_backend: str = 'riccati'
    body_scaling: str = 'similar'
    reference_body: str = 'body_50th_male.yaml'
    timing: NeuromuscularTiming = DEFAULT_TIMING

    def __post_init__(self) -> None:
        _validate(self)

    # -- derived vectors -----------------------------------------------------------------------

    def stage_weights(self) -> np.ndarray:
        """Diagonal of W (19): [w_q, w_qd, w_tau, w_head_pitch_world]."""
        return np.array([*self.w_q, *self.w_qd, *self.w_tau, self.w_head_pitch_world])

    def terminal_weights(self) -> np.ndarray:
        """Diagonal of W_N (13): [wn_q, wn_qd, wn_head_pitch_world]."""
        return np.array([*self.wn_q, *self.wn_qd, self.wn_head_pitch_world])

    def state_bounds(self) -> Tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bounds of x = [q, qd] (12), rad and rad/s."""
        lo = np.array([*self.q_min, *self.qd_min])
        hi = np.array([*self.q_max, *self.qd_max])
        if self.pitch_bounds == 'data':   # the paper's Eq. 1 on both pitch joints
            for j in PITCH_JOINTS:
                lo[j], hi[j] = self.data_pitch
                lo[N_Q + j], hi[N_Q + j] = self.data_pitch_rate
        return lo, hi

    def torque_bounds(self) -> Tuple[np.ndarray, np.ndarray]:
        """(lower, upper) torque bounds (6), N m."""
        return np.array(self.tau_min), np.array(self.tau_max)

    def torque_reference_gain(self) -> float:
        """1.0 for the 'gravity' torque reference, 0.0 for 'zero' (the compiled input)."""
        return 1.0 if self.torque_reference == 'gravity' else 0.0


_VECTOR_FIELDS = ('w_q', 'w_qd', 'w_tau', 'wn_q', 'wn_qd', 'q_min', 'q_max', 'qd_min', 'qd_max',
                  'tau_min', 'tau_max')
_INT_FIELDS = ('horizon', 'substeps', 'qp_iter_max', 'relax_ticks', 'converged_iter_max')
_BOOL_FIELDS = ('prepare_openmp',)
TORQUE_REFERENCES = ('gravity', 'zero')
"""Allowed values of MpcSettings.torque_reference."""
QP_BACKENDS = ('riccati', 'hpipm')
"""Allowed values of MpcSettings.qp_backend."""
PAPER_WEIGHTS: Dict[str, float] = {
    'q_lower_pitch': 7.4e3, 'q_upper_pitch': 9.5e4,
    'qd_lower_pitch': 1.0e4, 'qd_upper_pitch': 4.6e3,
    'tau_lower_pitch': 3.0e2, 'tau_upper_pitch': 9.8e1,
}
"""The six fitted weights of the paper (docs/references.md, 'Fitted weights'): 1/rad^2,
s^2/rad^2, 1/(N m)^2; config/mpc_paper.yaml uses them (terminal = stage, roll/yaw = pitch)."""
PITCH_BOUNDS = ('config', 'data')
"""Allowed values of MpcSettings.pitch_bounds."""
BODY_SCALINGS = ('similar', 'none')
"""Allowed values of MpcSettings.body_scaling."""
_RANGE_FIELDS = ('data_pitch', 'data_pitch_rate')
PITCH_JOINTS: Tuple[int, ...] = tuple(i for i, n in enumerate(JOINT_NAMES) if n.endswith('_pitch'))
"""Indices of the pitch joints (lower, upper) in JOINT_NAMES order."""


def _validate(s: MpcSettings) -> None:
    def positive(name: str) -> None:
        if not (getattr(s, name) > 0 and math.isfinite(getattr(s, name))):
            raise MpcConfigError(f'mpc.{name}: must be finite and > 0, got {getattr(s, name)}')

    for name in ('dt', 'qp_tol', 'qp_mu0', 'converged_tol'):
        positive(name)
    if not s.feedback_budget_ms > 0:   # inf allowed: no budget
        raise MpcConfigError(f'mpc.feedback_budget_ms: must be > 0 (or .inf), got '
                             f'{s.feedback_budget_ms}')
    for name in _INT_FIELDS:
        v = getattr(s, name)
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise MpcConfigError(f'mpc.{name}: must be an integer >= 1, got {v!r}')
    for name in _VECTOR_FIELDS:
        v = getattr(s, name)
        if len(v) != N_Q:
            raise MpcConfigError(f'mpc.{name}: expected {N_Q} values, got {len(v)}')
        if any(math.isnan(c) for c in v):
            raise MpcConfigError(f'mpc.{name}: NaN in {list(v)}')
    for name in ('w_q', 'w_qd', 'w_tau', 'wn_q', 'wn_qd'):
        if any(c < 0 or math.isinf(c) for c in getattr(s, name)):
            raise MpcConfigError(f'mpc.{name}: weights must be finite and >= 0')
    if any(c <= 0 for c in s.w_tau):
        raise MpcConfigError('mpc.w_tau: torque weights must be > 0 (keeps the QP Hessian '
                             'positive definite)')
    for name in ('w_head_pitch_world', 'wn_head_pitch_world'):
        v = getattr(s, name)
        if not (v >= 0 and math.isfinite(v)):
            raise MpcConfigError(f'mpc.{name}: must be finite and >= 0, got {v}')
    for lo, hi in (('q_min', 'q_max'), ('qd_min', 'qd_max'), ('tau_min', 'tau_max')):
        for i, (a, b) in enumerate(zip(getattr(s, lo), getattr(s, hi))):
            if not a < b:
                raise MpcConfigError(f'mpc.{lo}[{i}] = {a} must be < mpc.{hi}[{i}] = {b}')
    if any(math.isinf(c) for c in (*s.tau_min, *s.tau_max)):
        raise MpcConfigError('mpc.tau_min/tau_max: torque bounds must be finite')
    if s.torque_reference not in TORQUE_REFERENCES:
        raise MpcConfigError(f'mpc.torque_reference: expected one of {TORQUE_REFERENCES}, got '
                             f'{s.torque_reference!r}')
    if s.qp_backend not in QP_BACKENDS:
        raise MpcConfigError(f'mpc.qp_backend: expected one of {QP_BACKENDS}, got '
                             f'{s.qp_backend!r}')
    if s.pitch_bounds not in PITCH_BOUNDS:
        raise MpcConfigError(f'mpc.pitch_bounds: expected one of {PITCH_BOUNDS}, got '
                             f'{s.pitch_bounds!r}')
    for name in _RANGE_FIELDS:
        v = getattr(s, name)
        if len(v) != 2 or any(math.isnan(c) for c in v) or not v[0] < v[1]:
            raise MpcConfigError(f'mpc.{name}: expected [min, max] with min < max, got '
                                 f'{list(v)}')
        if s.pitch_bounds == 'data' and not (math.isfinite(v[0]) and math.isfinite(v[1])):
            raise MpcConfigError(f'mpc.{name}: pitch_bounds is data, so the range must be '
                                 f'finite (fit --bounds-from-data writes it), got {list(v)}')
    if s.body_scaling not in BODY_SCALINGS:
        raise MpcConfigError(f'mpc.body_scaling: expected one of {BODY_SCALINGS}, got '
                             f'{s.body_scaling!r}')
    if not isinstance(s.reference_body, str) or not s.reference_body:
        raise MpcConfigError(f'mpc.reference_body: expected a file name, got '
                             f'{s.reference_body!r}')


def paper_settings(**changes: Any) -> MpcSettings:
    """MpcSettings with the paper's weights (:data:`PAPER_WEIGHTS`; roll/yaw = pitch of the
    same joint, terminal = stage, ours) instead of the default's, plus ``changes``: what
    config/mpc_paper.yaml holds over config/mpc.yaml."""
    p = PAPER_WEIGHTS
    q = _six(*[p['q_lower_pitch']] * 3, *[p['q_upper_pitch']] * 3)
    qd = _six(*[p['qd_lower_pitch']] * 3, *[p['qd_upper_pitch']] * 3)
    tau = _six(*[p['tau_lower_pitch']] * 3, *[p['tau_upper_pitch']] * 3)
    return replace(MpcSettings(), **{'w_q': q, 'w_qd': qd, 'w_tau': tau, 'wn_q': q,
                                     'wn_qd': qd, 'timing': NeuromuscularTiming(), **changes})


def without_timing(settings: MpcSettings) -> MpcSettings:
    """``settings`` as the model without neuromuscular timing: zero timing and the weights
    fitted for that model (:data:`UNTIMED_WEIGHTS`)."""
    return replace(settings, timing=NeuromuscularTiming(), **UNTIMED_WEIGHTS)


def untimed_settings(**changes: Any) -> MpcSettings:
    """The default settings without neuromuscular timing (:func:`without_timing`), plus
    ``changes``."""
    return replace(without_timing(MpcSettings()), **changes)


def _parse_number(v: Any, where: str) -> float:
    if isinstance(v, str):
        # YAML 1.1 (PyYAML) reads 7.4e3 (no dot/sign in the exponent) and 'inf' as strings.
        text = v.strip().lower().replace('.inf', 'inf')
        try:
            return float(text)
        except ValueError:
            raise MpcConfigError(f'{where}: expected a number, got {v!r}') from None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise MpcConfigError(f'{where}: expected a number, got {v!r}')
    return float(v)


def settings_from_dict(tree: Mapping[str, Any], where: str = 'mpc',
                       base: Optional[MpcSettings] = None) -> MpcSettings:
    """Build :class:`MpcSettings` from a mapping (the ``mpc:`` section of a YAML file): the
    fields given replace those of ``base`` (None: ``MpcSettings()``).

    Unknown keys are errors (a typo must not silently fall back to a default).
    """
    if not isinstance(tree, Mapping):
        raise MpcConfigError(f'{where}: expected a mapping, got {type(tree).__name__}')
    known = {f.name: f for f in fields(MpcSettings)}
    kwargs = {}
    for key, value in tree.items():
        if key not in known:
            raise MpcConfigError(f'{where}.{key}: unknown field (known: {sorted(known)})')
        path = f'{where}.{key}'
        if key == 'timing':
            raise MpcConfigError(f'{path}: the timing is a top-level section of the file '
                                 '(timing: beside mpc:)')
        if key in ('body_file', 'reference_body'):
            if not isinstance(value, str) or not value:
                raise MpcConfigError(f'{path}: expected a file name, got {value!r}')
            kwargs[key] = value
        elif key in _VECTOR_FIELDS:
            if not isinstance(value, (list, tuple)):
                raise MpcConfigError(f'{path}: expected a list of {N_Q} numbers, got {value!r}')
            kwargs[key] = tuple(_parse_number(v, f'{path}[{i}]') for i, v in enumerate(value))
        elif key in _RANGE_FIELDS:
            if not isinstance(value, (list, tuple)) or len(value) != 2:
                raise MpcConfigError(f'{path}: expected [min, max], got {value!r}')
            kwargs[key] = tuple(_parse_number(v, f'{path}[{i}]') for i, v in enumerate(value))
        elif key in ('torque_reference', 'qp_backend', 'pitch_bounds', 'body_scaling'):
            allowed = {'torque_reference': TORQUE_REFERENCES, 'qp_backend': QP_BACKENDS,
                       'pitch_bounds': PITCH_BOUNDS, 'body_scaling': BODY_SCALINGS}[key]
            if value not in allowed:
                raise MpcConfigError(f'{path}: expected one of {allowed}, got {value!r}')
            kwargs[key] = value
        elif key in _BOOL_FIELDS:
            if not isinstance(value, bool):
                raise MpcConfigError(f'{path}: expected true or false, got {value!r}')
            kwargs[key] = value
        elif key in _INT_FIELDS:
            if isinstance(value, bool) or not isinstance(value, int):
                raise MpcConfigError(f'{path}: expected an integer, got {value!r}')
            kwargs[key] = value
        else:
            kwargs[key] = _parse_number(value, path)
    try:
        return replace(MpcSettings() if base is None else base, **kwargs)
    except MpcConfigError as exc:
        raise MpcConfigError(f'{where}: {exc}') from exc


def load_mpc_settings(path: Union[str, Path]) -> MpcSettings:
    """Load the ``mpc:`` section of a YAML file (e.g. config/mpc.yaml) and its top-level
    ``timing:`` section. A file without ``timing:`` is the model without neuromuscular timing:
    the fields it does not give are those of :func:`untimed_settings` (the weights fitted
    without timing); with ``timing:`` those of ``MpcSettings()``.

    Raises:
        MpcConfigError: the file cannot be read or is not YAML, missing section, unknown field
            or bad value (named with the file).
    """
    path = Path(path)
    tree = load_yaml(path, MpcConfigError)
    if not isinstance(tree, Mapping) or 'mpc' not in tree:
        raise MpcConfigError(f'{path}: missing top-level section "mpc"')
    timing = load_timing_section(tree, path)
    base = MpcSettings() if 'timing' in tree else untimed_settings()
    return replace(settings_from_dict(tree['mpc'], f'{path}: mpc', base), timing=timing)


def load_timing_section(tree: Mapping[str, Any], path: Union[str, Path]) -> NeuromuscularTiming:
    """The top-level ``timing:`` section of a settings file (zero timing without one); a bad
    section raises a :class:`~headneck_common.user_input.UserInputError` naming the file."""
    if not isinstance(tree, Mapping) or 'timing' not in tree:
        return NeuromuscularTiming()
    try:
        return timing_from_dict(tree['timing'], where=f'{path}: timing')
    except TimingConfigError as exc:
        raise MpcConfigError(str(exc)) from None
