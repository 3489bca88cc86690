"""Sweep grids (:mod:`headneck_analysis.sweep`): the grid YAML (:func:`load_grid`) and its
cases (:class:`Case`, :class:`Grid`); a bad grid raises :class:`SweepConfigError` naming the
file and the field."""

from dataclasses import dataclass, field, replace
import hashlib
import math
from pathlib import Path
import re
from typing import Any, Dict, List, Mapping, Optional, Tuple
import zlib

import yaml

from headneck_common.user_input import load_yaml, UserInputError
from headneck_analysis.linearized import MpcWeights

DT = 0.005
"""s: the offline loop's tick (SimulationSettings default; the paper's 5 ms)."""


class SweepConfigError(UserInputError):
    """Bad grid YAML; the message names the file and the field."""


# -- grid and cases ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    """One run of the grid (picklable; a pure description, resolved on the client).

    Attributes:
        body: body label (grid key).
        body_model: the body (headneck_plant.model.BodyModel), plant and MPC prediction model.
        profile: profile label (grid entry).
        profile_yaml: text of the profile YAML file (perturbation_player format).
        amplitude: scale of the perturbation d (all six channels).
        weights: weight-set label.
        weights_value: MPC weights (MpcWeights), or None for the MPC settings' own.
        timing: the neuromuscular timing of the weight set (a weights YAML's ``timing:``
            section, zero without one or for weight fields: weights fitted without timing run
            without it), or None for the MPC settings' own (with their own weights).
        seed: case seed (module docstring).
        random_phases: draw the multisine phases from ``seed`` (else the profile's own).
        duration: s, crop of the profile, or None (the whole profile).
        mpc_config_yaml: text of an MPC settings YAML, or None for the installed mpc.yaml.
        body_scaling: the MPC settings' ``body_scaling`` for this case ('similar' or 'none'),
            or None for the settings' own: how the weights carry over from the settings'
            reference body to this body (:mod:`headneck_mpc.body_scaling`).
        kill_marker: testing aid: if set and the file does not exist, the worker creates it
            and kills its own process (SIGKILL) in the middle of the case, once.
    """

    body: str
    body_model: Any
    profile: str
    profile_yaml: str
    amplitude: float
    weights: str
    weights_value: Optional[MpcWeights]
    seed: int
    random_phases: bool = False
    duration: Optional[float] = None
    mpc_config_yaml: Optional[str] = None
    kill_marker: Optional[str] = None
    body_scaling: Optional[str] = None
    timing: Optional[Any] = None

    @property
    def case_id(self) -> str:
        """Readable label body__profile__a<scale>__weights (file-name safe)."""
        text = f'{self.body}__{Path(self.profile).stem}__a{self.amplitude:g}__{self.weights}'
        return re.sub(r'[^A-Za-z0-9._-]', '_', text)

    @property
    def key(self) -> str:
        """Hash of everything that determines the result (not the testing aid)."""
        return hashlib.sha256(repr(replace(self, kill_marker=None)).encode()).hexdigest()[:12]

    @property
    def file_name(self) -> str:
        """Name of the case's result file."""
        return f'{self.case_id}-{self.key}.json'


@dataclass(frozen=True)
class Grid:
    """A parsed grid (:func:`load_grid`).

    Attributes:
        source: the grid file.
        cases: the cases, bodies outermost, then profiles, amplitude scales, weight sets.
        references: profile label -> reference Trial (headneck_analysis.experiment) for the VAF.
    """

    source: Path
    cases: Tuple[Case, ...]
    references: Dict[str, Any] = field(default_factory=dict)


def _err(path: Path, name: str, text: str) -> SweepConfigError:
    return SweepConfigError(f'{path}: {name}: {text}')


def _resolve(base: Path, spec: str) -> Optional[Path]:
    p = Path(spec)
    if not p.is_absolute():
        p = base / p
    return p if p.is_file() else None


def _body(path: Path, name: str, spec: Any) -> Any:
    from headneck_common.resources import config_path
    from headneck_plant.model import BodyConfigError, load_body
    if not isinstance(spec, str) or not spec:
        raise _err(path, name, f'expected a body YAML file name, got {spec!r}')
    file = _resolve(path.parent, spec)
    if file is None:
        try:
            file = config_path(spec)
        except FileNotFoundError:
            raise _err(path, name, f'{spec}: no such body file (relative to {path.parent} '
                       'or installed in headneck_plant config)') from None
    try:
        return load_body(file)
    except BodyConfigError as exc:
        raise _err(path, name, str(exc)) from None


def _weights(path: Path, name: str, spec: Any) -> Tuple[Optional[MpcWeights], Any]:
    """(weights, timing) of a weight set: (None, None) for the settings' own; a weights file's
    ``timing:`` section (zero without one); zero timing for weight fields."""
    from headneck_analysis.mpc_adapter import (
        load_weights_yaml, WEIGHT_FIELDS, weights_from_fields)
    from headneck_plant.neuromuscular import (
        load_timing_file, NeuromuscularTiming, TimingConfigError)
    if spec is None:
        return None, None
    if isinstance(spec, str):
        file = _resolve(path.parent, spec)
        if file is None:
            raise _err(path, name, f'{spec}: no such weights file')
        try:
            return load_weights_yaml(file), load_timing_file(file)
        except (ValueError, OSError, yaml.YAMLError, TimingConfigError) as exc:
            raise _err(path, name, str(exc)) from None
    if not isinstance(spec, Mapping):
        raise _err(path, name, f'expected null, a weights YAML file or a mapping of '
                   f'{", ".join(WEIGHT_FIELDS)}, got {spec!r}')
    for key in spec:
        if key not in WEIGHT_FIELDS:
            raise _err(path, f'{name}.{key}', f'unknown weight field (allowed: '
                       f'{", ".join(WEIGHT_FIELDS)})')
    try:
        return weights_from_fields(spec, where=name), NeuromuscularTiming()
    except ValueError as exc:      # UserInputError is one: named <name>.<field>
        raise SweepConfigError(f'{path}: {exc}') from None


def _profile(path: Path, name: str, spec: Any) -> Tuple[str, Any]:
    """(YAML text, Profile) of a profile name or file."""
    from perturbation_player.profiles import ProfileError
    from perturbation_player.signals import profile_from_dict, profile_path
    if not isinstance(spec, str) or not spec:
        raise _err(path, name, f'expected a profile name or YAML file, got {spec!r}')
    file = _resolve(path.parent, spec) if spec.endswith(('.yaml', '.yml')) else None
    try:
        file = file or profile_path(spec)
        text = file.read_text(encoding='utf-8')
        prof = profile_from_dict(yaml.safe_load(text), file.stem, str(file))
        prof.samples(DT)    # checks the lines against the Nyquist frequency of the tick
    except (ProfileError, OSError, yaml.YAMLError) as exc:
        raise _err(path, name, str(exc)) from None
    return text, prof


def _number_list(path: Path, name: str, value: Any, positive: bool = True) -> List[float]:
    if not isinstance(value, list) or not value:
        raise _err(path, name, f'expected a non-empty list of numbers, got {value!r}')
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or (positive and v <= 0):
            raise _err(path, f'{name}[{i}]', f'expected a finite number > 0, got {v!r}')
        out.append(float(v))
    return out


def _mapping(path: Path, name: str, value: Any, allow_empty: bool = False) -> Mapping:
    if not isinstance(value, Mapping) or (not value and not allow_empty):
        raise _err(path, name, f'expected a non-empty mapping name: value, got {value!r}')
    return value


GRID_FIELDS = ('bodies', 'profiles', 'amplitude_scales', 'weight_sets', 'duration', 'seed',
               'random_phases', 'mpc_config', 'references', 'body_scaling', 'pair_weights')


def case_seed(grid_seed: int, profile: str) -> int:
    """Seed of the cases of ``profile``: CRC32 of 'grid_seed:profile' (31 bits)."""
    return zlib.crc32(f'{grid_seed}:{profile}'.encode()) & 0x7FFFFFFF


def load_grid(path: Path) -> Grid:
    """Parse a grid YAML (top-level ``sweep``; see config/sweep.yaml for the fields).

    Relative file names are relative to the grid file; body names not found there are looked
    up in the installed headneck_plant config, profile names in perturbation_player's.

    Raises:
        SweepConfigError: naming the file and the first bad field.
    """
    from headneck_analysis.experiment import read_csv, TrialFormatError
    path = Path(path)
    tree = load_yaml(path, SweepConfigError)
    if not isinstance(tree, Mapping) or not isinstance(tree.get('sweep'), Mapping):
        raise SweepConfigError(f'{path}: sweep: missing (expected a top-level mapping sweep)')
    top = tree['sweep']
    for key in top:
        if key not in GRID_FIELDS:
            raise _err(path, f'sweep.{key}', f'unknown field (allowed: {", ".join(GRID_FIELDS)})')
    for key in ('bodies', 'profiles', 'amplitude_scales', 'weight_sets'):
        if key not in top:
            raise _err(path, f'sweep.{key}', 'missing')
    bodies = {str(k): _body(path, f'sweep.bodies.{k}', v)
              for k, v in _mapping(path, 'sweep.bodies', top['bodies']).items()}
    if not isinstance(top['profiles'], list) or not top['profiles']:
        raise _err(path, 'sweep.profiles', f'expected a non-empty list, got {top["profiles"]!r}')
    profiles = {}
    for i, p in enumerate(top['profiles']):
        if p in profiles:
            raise _err(path, f'sweep.profiles[{i}]', f'{p!r} listed twice')
        profiles[p] = _profile(path, f'sweep.profiles[{i}]', p)
    scales = _number_list(path, 'sweep.amplitude_scales', top['amplitude_scales'])
    weights = {str(k): _weights(path, f'sweep.weight_sets.{k}', v)
               for k, v in _mapping(path, 'sweep.weight_sets', top['weight_sets']).items()}
    duration = top.get('duration')
    if duration is not None:
        if isinstance(duration, bool) or not isinstance(duration, (int, float)) \
                or not (math.isfinite(duration) and duration > 0):
            raise _err(path, 'sweep.duration', f'expected a number of s > 0, got {duration!r}')
        duration = float(duration)
    seed = top.get('seed', 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _err(path, 'sweep.seed', f'expected an integer >= 0, got {seed!r}')
    random_phases = top.get('random_phases', False)
    if not isinstance(random_phases, bool):
        raise _err(path, 'sweep.random_phases', f'expected true or false, got {random_phases!r}')
    mpc_yaml = None
    if top.get('mpc_config') is not None:
        mpc_file = _resolve(path.parent, str(top['mpc_config']))
        if mpc_file is None:
            raise _err(path, 'sweep.mpc_config', f'{top["mpc_config"]}: no such file')
        mpc_yaml = mpc_file.read_text(encoding='utf-8')
    refs = {}
    for k, v in _mapping(path, 'sweep.references', top.get('references') or {},
                         allow_empty=True).items():
        name = f'sweep.references.{k}'
        if k not in profiles:
            raise _err(path, name, f'{k!r} is not one of sweep.profiles')
        file = _resolve(path.parent, str(v))
        if file is None:
            raise _err(path, name, f'{v}: no such trial CSV')
        try:
            refs[k] = read_csv(file)
        except (TrialFormatError, OSError, ValueError) as exc:
            raise _err(path, name, str(exc)) from None
        prof = profiles[k][1]
        need = n_samples(prof, duration)
        if refs[k].t.size < need:
            raise _err(path, name, f'{refs[k].t.size} samples at {DT} s, the cases need {need}')
    scaling, pairs = _scaling(path, top, bodies, weights)
    cases = [Case(b, body, p, text, a, w, wv, case_seed(seed, p), random_phases, duration,
                  mpc_yaml, body_scaling='none' if pairs else scaling, timing=wt)
             for b, body in bodies.items() for p, (text, _) in profiles.items()
             for a in scales for w, (wv, wt) in weights.items() if not pairs or w == b]
    return Grid(path, tuple(cases), refs)


def _scaling(path: Path, top: Mapping[str, Any], bodies: Mapping[str, Any],
             weights: Mapping[str, Any]) -> Tuple[Optional[str], bool]:
    """(body_scaling or None, pair_weights) of a grid. ``pair_weights: true`` runs each body
    with the weight set of its own label only, as given (body_scaling none: the weights are
    that body's own); else every body runs every weight set, scaled from the MPC settings'
    reference body by ``body_scaling`` (default: the settings')."""
    from headneck_mpc.settings import BODY_SCALINGS
    scaling = top.get('body_scaling')
    if scaling is not None and scaling not in BODY_SCALINGS:
        raise _err(path, 'sweep.body_scaling', f'expected one of {BODY_SCALINGS}, got '
                   f'{scaling!r}')
    pairs = top.get('pair_weights', False)
    if not isinstance(pairs, bool):
        raise _err(path, 'sweep.pair_weights', f'expected true or false, got {pairs!r}')
    if pairs:
        if scaling is not None:
            raise _err(path, 'sweep.body_scaling', 'not with pair_weights (paired weights are '
                       'the body\'s own, run as given)')
        if set(bodies) != set(weights):
            raise _err(path, 'sweep.weight_sets', f'pair_weights: expected one weight set per '
                       f'body label {sorted(bodies)}, got {sorted(weights)}')
    return scaling, pairs


def n_samples(prof: Any, duration: Optional[float]) -> int:
    n = prof.n_samples(DT)
    return n if duration is None else min(n, int(round(duration / DT)))
