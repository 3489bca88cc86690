"""Bridge to headneck_mpc: MPC settings <-> :class:`MpcWeights`, the RTI controller, YAML.

The weights YAML written by the fit is an ``mpc:`` section with the MpcSettings weight
fields (w_q, w_qd, w_tau: stage; wn_q, wn_qd: terminal; 6 values each, JOINT_NAMES order),
so ``headneck_mpc.ocp.load_mpc_settings`` reads it and it can be merged into config/mpc.yaml.
"""

from dataclasses import replace
from pathlib import Path
import textwrap
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import yaml

from headneck_analysis.linearized import LinearMpcSpec, MpcWeights, WEIGHT_VECTORS
from headneck_common.user_input import load_yaml, UserInputError
from headneck_plant.dynamics import Dynamics
from headneck_plant.neuromuscular import NeuromuscularTiming

WEIGHT_FIELDS = tuple(name for name, _ in WEIGHT_VECTORS)
"""MpcSettings fields the fit writes (:data:`headneck_analysis.linearized.WEIGHT_VECTORS`)."""


def _weights(vectors: Sequence[Sequence[float]]) -> MpcWeights:
    """MpcWeights of the five weight vectors in :data:`WEIGHT_FIELDS` order."""
    w_q, w_qd, w_tau, wn_q, wn_qd = (tuple(v) for v in vectors)
    return MpcWeights(w_q + w_qd, w_tau, wn_q + wn_qd)


def weights_from_settings(settings: Any) -> MpcWeights:
    """MpcWeights of a headneck_mpc MpcSettings."""
    return _weights([getattr(settings, name) for name in WEIGHT_FIELDS])


def weight_fields(weights: MpcWeights) -> Dict[str, List[float]]:
    """The MpcSettings weight fields of ``weights``."""
    v = weights.state + weights.control + weights.terminal
    return {name: list(v[6 * i:6 * i + 6]) for i, name in enumerate(WEIGHT_FIELDS)}


def default_settings(mpc_config: Optional[Path] = None, timed: bool = True) -> Any:
    """MpcSettings from ``mpc_config`` or the installed/dev config mpc.yaml. ``timed`` False
    (only without ``mpc_config``): mpc.yaml without its neuromuscular timing and with the
    weights fitted for that model (``headneck_mpc.settings.without_timing``), the default of
    every delay-free controller.

    Raises:
        FileNotFoundError: the MPC settings file is missing (named).
    """
    from headneck_common.resources import config_path
    from headneck_mpc.ocp import load_mpc_settings
    from headneck_mpc.settings import without_timing
    if mpc_config is not None:
        return load_mpc_settings(mpc_config)
    try:
        path = config_path('mpc.yaml', 'headneck_mpc')
    except FileNotFoundError as exc:
        raise FileNotFoundError(f'MPC settings mpc.yaml (package headneck_mpc): {exc}') from exc
    settings = load_mpc_settings(path)
    return settings if timed else without_timing(settings)


def linear_spec(settings: Any, weights: Optional[MpcWeights] = None) -> LinearMpcSpec:
    """The linear MPC matching ``settings`` (dt, horizon, substeps, weights, torque reference)."""
    return LinearMpcSpec(dt=settings.dt, horizon=settings.horizon, substeps=settings.substeps,
                         weights=weights or weights_from_settings(settings),
                         torque_reference=settings.torque_reference)


def body_scaled_spec(spec: LinearMpcSpec, dynamics: Dynamics,
                     mpc_config: Optional[Path] = None, body_scaling: Optional[str] = None
                     ) -> Tuple[LinearMpcSpec, Union[float, np.ndarray]]:
    """(spec, torque bound N m) of the linear MPC on ``dynamics``' body: ``spec`` and 20 N m
    (the paper's bound) for the reference body or ``body_scaling: none`` (settings of
    ``mpc_config``, default mpc.yaml's); else the weights scaled by
    :func:`headneck_mpc.body_scaling.settings_for_body` and the bound per joint (6).
    ``body_scaling`` overrides the settings'."""
    from headneck_mpc.body_scaling import settings_for_body
    base = default_settings(mpc_config, timed=False)
    base = replace(base, dt=spec.dt, horizon=spec.horizon, substeps=spec.substeps,
                   torque_reference=spec.torque_reference, tau_min=(-20.0,) * 6,
                   tau_max=(20.0,) * 6,
                   body_scaling=body_scaling or base.body_scaling,
                   **{k: tuple(v) for k, v in weight_fields(spec.weights).items()})
    scaled = settings_for_body(base, dynamics.body)
    if scaled is base:
        return spec, 20.0
    return replace(spec, weights=weights_from_settings(scaled)), np.array(scaled.tau_max)


def rti_controller(dynamics: Dynamics, weights: Optional[MpcWeights] = None,
                   mpc_config: Optional[Path] = None,
                   torque_reference: Optional[str] = None,
                   body_scaling: Optional[str] = None,
                   timing: Optional[NeuromuscularTiming] = None) -> Any:
    """headneck_mpc RtiController (TimedController when the settings file has a ``timing:``
    section, or ``timing`` if given) with ``weights`` (and ``torque_reference``,
    ``body_scaling`` if given) over the settings of ``mpc_config``.

    The controller predicts with ``dynamics`` (pass the MPC's own body if it differs); the
    weights (the settings' or ``weights``) and torque bounds are those of the settings'
    reference body, scaled to ``dynamics``' body by the settings' ``body_scaling``
    (:func:`headneck_mpc.body_scaling.settings_for_body`; unchanged for the reference body).
    Offline there is no deadline: the feedback time budget is switched off (as the MPC node
    does in lockstep), so a loaded machine cannot swap solutions for fallbacks and the run
    is deterministic (measured: with the 4 ms budget, 200-300 fallbacks in 2000 ticks on the
    busy 2-core machine, head pitch differing by 50 % between identical runs).
    """
    from headneck_mpc.body_scaling import settings_for_body
    from headneck_mpc.timed import make_rti
    settings = replace(default_settings(mpc_config), feedback_budget_ms=float('inf'))
    if weights is not None:
        settings = replace(settings, **{k: tuple(v) for k, v in weight_fields(weights).items()})
    if torque_reference is not None:
        settings = replace(settings, torque_reference=torque_reference)
    if body_scaling is not None:
        settings = replace(settings, body_scaling=body_scaling)
    if timing is not None:
        settings = replace(settings, timing=timing)
    return make_rti(settings_for_body(settings, dynamics.body), dynamics)


def write_weights_yaml(weights: MpcWeights, path: Union[str, Path], comment: str = '',
                       extra: Optional[Mapping[str, Any]] = None) -> Path:
    """Write ``weights`` as an ``mpc:`` weights section (header lines from ``comment``),
    followed by the MpcSettings fields in ``extra`` (e.g. :func:`data_bounds`)."""
    path = Path(path)
    head = ''.join(f'# {part}\n' for line in comment.splitlines()
                   for part in textwrap.wrap(line, 96, subsequent_indent='    ') or [''])
    section: Dict[str, Any] = dict(weight_fields(weights))
    section.update(extra or {})
    body = yaml.safe_dump({'mpc': section}, default_flow_style=None, sort_keys=False)
    path.write_text(head + body, encoding='utf-8')
    return path


def weights_from_fields(fields: Mapping[str, Any], base: Optional[MpcWeights] = None,
                        where: str = 'mpc') -> MpcWeights:
    """MpcWeights from MpcSettings weight fields (:data:`WEIGHT_FIELDS`, lists of 6 numbers,
    JOINT_NAMES order) over ``base`` (default: the paper weights): the one reader of the
    ``w_q``... vocabulary in files (weights YAML, sweep grids). Other keys are ignored.

    Raises:
        UserInputError: a field is not a list of 6 numbers or a weight is invalid, named
            ``<where>.<field>``.
    """
    cur = weight_fields(base or MpcWeights.from_dict({}))
    for key in WEIGHT_FIELDS:
        if key in fields:
            v = fields[key]
            if (not isinstance(v, list) or len(v) != 6
                    or any(isinstance(a, bool) for a in v)):
                raise UserInputError(f'{where}.{key}: expected a list of 6 numbers, got {v!r}')
            try:
                cur[key] = [float(a) for a in v]
            except (TypeError, ValueError):
                raise UserInputError(f'{where}.{key}: not numbers: {v!r}') from None
    try:
        return _weights([cur[name] for name in WEIGHT_FIELDS])
    except ValueError as exc:
        raise UserInputError(f'{where}: {exc}') from None


def load_weights_yaml(path: Union[str, Path], base: Optional[MpcWeights] = None
                      ) -> MpcWeights:
    """Weights from the ``mpc:`` section of a YAML file (fit output or mpc.yaml).

    Missing weight fields keep ``base`` (default: the paper weights); other MPC fields are
    ignored here. Raises UserInputError naming the file and field.
    """
    path = Path(path)
    tree = load_yaml(path)
    if not isinstance(tree, dict) or not isinstance(tree.get('mpc'), dict):
        raise UserInputError(f'{path}: missing top-level mapping "mpc"')
    return weights_from_fields(tree['mpc'], base, f'{path}: mpc')


def data_bounds(trials: Sequence[Any]) -> Dict[str, Any]:
    """The paper's Eq. 1 bounds from experimental trials: MpcSettings fields
    ``pitch_bounds: data``, ``data_pitch`` = [min, max] of the head pitch rel. trunk (rad) and
    ``data_pitch_rate`` = [min, max] of its rate (rad/s) over every sample of ``trials``."""
    pitch = np.concatenate([np.asarray(t.signals['pitch'], dtype=float) for t in trials])
    rate = np.concatenate([np.asarray(t.signals['pitch_rate'], dtype=float) for t in trials])
    return {'pitch_bounds': 'data',
            'data_pitch': [float(np.min(pitch)), float(np.max(pitch))],
            'data_pitch_rate': [float(np.min(rate)), float(np.max(rate))]}


def write_mpc_config(fields: Mapping[str, Any], path: Union[str, Path],
                     base: Optional[Path] = None, comment: str = '') -> Path:
    """Write an MPC settings YAML: the ``mpc:`` section of ``base`` (default the installed
    mpc.yaml without its timing, with the weights fitted without timing, as
    ``default_settings(timed=False)``) with ``fields`` replaced; checked by loading it back
    (MpcConfigError named)."""
    from headneck_common.resources import config_path
    from headneck_mpc.ocp import load_mpc_settings
    from headneck_mpc.settings import UNTIMED_WEIGHTS
    src = Path(base) if base is not None else config_path('mpc.yaml', 'headneck_mpc')
    tree = load_yaml(src)
    if not isinstance(tree, dict) or not isinstance(tree.get('mpc'), dict):
        raise UserInputError(f'{src}: missing top-level mapping "mpc"')
    if base is None:
        tree.pop('timing', None)
        tree['mpc'].update({k: list(v) for k, v in UNTIMED_WEIGHTS.items()})
    tree['mpc'].update(fields)   # body_file is looked up in the config, wherever this is
    path = Path(path)
    head = ''.join(f'# {line}\n' for line in comment.splitlines())
    path.write_text(head + yaml.safe_dump(tree, default_flow_style=None, sort_keys=False),
                    encoding='utf-8')
    load_mpc_settings(path)
    return path
