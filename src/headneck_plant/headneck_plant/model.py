"""Body parameters of the head-neck double inverted pendulum: dataclasses, YAML loading, scaling.

ROS-free. All quantities SI (kg, m, kg m^2, rad). Frames and joint order: see
:mod:`headneck_common.conventions`. Sources of the default numbers are given in
``config/body_50th_male.yaml``.

Longer than ~400 lines because it is one thing: the body file's schema (one dataclass per YAML
section, with units), its validation with the field named, and the scaling of a body to a
subject; splitting the schema from its validator would write each field twice.
"""

from dataclasses import dataclass, field, replace
import math
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from headneck_common.conventions import JOINT_NAMES, N_Q
from headneck_common.user_input import load_yaml, UserInputError


class BodyConfigError(UserInputError):
    """A body file is missing a field or has a bad value; the message names the field."""


SEXES: Tuple[str, ...] = ('male', 'female')
"""Sexes with a segment table (:data:`DE_LEVA_HEAD`)."""


@dataclass(frozen=True)
class SegmentTable:
    """Sex-specific parameters of one de Leva (1996) segment (adjusted Zatsiorsky-Seluyanov).

    Attributes:
        mass_fraction: segment mass / body mass.
        length: segment length (m) of the table's mean subject.
        stature: stature (m) of the table's mean subject.
        com_fraction: CoM distance from the segment's origin (vertex) / segment length.
        r_sagittal: radius of gyration about the sagittal (anteroposterior, x) axis / length.
        r_transverse: radius of gyration about the transverse (mediolateral, y: pitch) axis
            / length.
        r_longitudinal: radius of gyration about the longitudinal (z) axis / length.
    """

    mass_fraction: float
    length: float
    stature: float
    com_fraction: float
    r_sagittal: float
    r_transverse: float
    r_longitudinal: float

    @property
    def length_fraction(self) -> float:
        """Segment length / stature."""
        return self.length / self.stature

    @property
    def radii(self) -> Tuple[float, float, float]:
        """Radii of gyration / length about x, y, z (sagittal, transverse, longitudinal)."""
        return (self.r_sagittal, self.r_transverse, self.r_longitudinal)


DE_LEVA_HEAD: Dict[str, SegmentTable] = {
    'female': SegmentTable(0.0668, 0.2002, 1.735, 0.5894, 0.330, 0.359, 0.318),
    'male': SegmentTable(0.0694, 0.2033, 1.741, 0.5976, 0.362, 0.376, 0.312),
}
"""de Leva 1996 (J Biomech 29:1223-1230) Tables 1 and 4, segment "head" (vertex to mid-gonion;
the head and neck), by sex: mass 6.68 / 6.94 % of body mass, length 200.2 / 203.3 mm of mean
statures 1735 / 1741 mm, CoM 58.94 / 59.76 % from the vertex, radii of gyration (% of length)
33.0 / 36.2 (sagittal), 35.9 / 37.6 (transverse), 31.8 / 31.2 (longitudinal), female / male.
The table gives one head-and-neck segment; :func:`scale_body` applies its sex ratios to both
links of the model (neck and head)."""


@dataclass(frozen=True)
class Rod:
    """A solid cylinder along its link's +z axis, starting at the link's joint.

    Attributes:
        mass: kg (may be 0 for a purely visual rod).
        length: m.
        radius: m.
    """

    mass: float
    length: float
    radius: float

    def inertia_about_com(self) -> np.ndarray:
        """Inertia tensor (kg m^2) about the rod CoM, link axes."""
        m, r, ln = self.mass, self.radius, self.length
        ixx = m * (3.0 * r * r + ln * ln) / 12.0
        return np.diag([ixx, ixx, 0.5 * m * r * r])


@dataclass(frozen=True)
class Head:
    """The head (skull) as a rigid spheroid carried by link 2.

    Attributes:
        mass: kg.
        com: CoM position (m) in the link2 frame, from joint 2 (C0/C1).
        inertia: principal moments (kg m^2) about the CoM along link2 x, y (pitch), z axes.
        semi_axes: spheroid semi-axes (m) along x, y, z, for visualisation only.
    """

    mass: float
    com: Tuple[float, float, float]
    inertia: Tuple[float, float, float]
    semi_axes: Tuple[float, float, float]


@dataclass(frozen=True)
class Passive:
    """Optional passive joint visco-elasticity, per DoF in JOINT_NAMES order.

    tau_passive = -stiffness * (q - neutral) - damping * qd.

    Attributes:
        stiffness: N m/rad.
        damping: N m s/rad.
        neutral: rad.
    """

    stiffness: Tuple[float, ...] = (0.0,) * N_Q
    damping: Tuple[float, ...] = (0.0,) * N_Q
    neutral: Tuple[float, ...] = (0.0,) * N_Q


@dataclass(frozen=True)
class Limits:
    """Run-stopping state limits (not control constraints), per DoF in JOINT_NAMES order.

    Attributes:
        q_min: rad.
        q_max: rad.
        qd_max: absolute joint rate limit, rad/s.
    """

    q_min: Tuple[float, ...]
    q_max: Tuple[float, ...]
    qd_max: Tuple[float, ...]


@dataclass(frozen=True)
class Subject:
    """The subject the parameters describe (used by :func:`scale_body`).

    Attributes:
        stature: m.
        body_mass: kg.
        sex: 'male' or 'female' (:data:`SEXES`): which de Leva 1996 segment table
            :func:`scale_body` applies when scaling to the other sex.
    """

    stature: float
    body_mass: float
    sex: str = 'male'

    def __post_init__(self) -> None:
        if self.sex not in SEXES:
            raise BodyConfigError(f'subject.sex: {self.sex!r} is not one of {SEXES}')


@dataclass(frozen=True)
class LinkInertial:
    """Mass properties of one link in its own frame.

    Attributes:
        mass: kg.
        com: CoM position (m) from the link's joint, link axes.
        inertia: 3x3 tensor (kg m^2) about the CoM, link axes.
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray


@dataclass(frozen=True)
class BodyModel:
    """Complete parameter set of the 3D double inverted pendulum on a moving trunk.

    Attributes:
        subject: who the numbers describe.
        gravity: magnitude of gravitational acceleration, m/s^2 (acts along world -z).
        link1: lower neck rod, joint 1 (T1) to joint 2 (C0/C1).
        rod2: upper rod of link 2, from joint 2 towards the head.
        head: head spheroid, rigidly fixed to link 2.
        passive: passive joint stiffness and damping.
        limits: state limits that stop a run.
    """

    subject: Subject
    gravity: float
    link1: Rod
    rod2: Rod
    head: Head
    passive: Passive = field(default_factory=Passive)
    limits: Limits = field(default_factory=lambda: Limits(
        (-1.2, -0.9, -1.4) * 2, (1.2, 0.9, 1.4) * 2, (30.0,) * N_Q))

    @property
    def joint2_position(self) -> np.ndarray:
        """Joint 2 position (m) in the link1 frame."""
        return np.array([0.0, 0.0, self.link1.length])

    def link1_inertial(self) -> LinkInertial:
        """Mass properties of link 1 (the lower rod)."""
        return LinkInertial(self.link1.mass, np.array([0.0, 0.0, 0.5 * self.link1.length]),
                            self.link1.inertia_about_com())

    def link2_inertial(self) -> LinkInertial:
        """Mass properties of link 2: upper rod and head combined (parallel-axis theorem)."""
        parts = [
            (self.rod2.mass, np.array([0.0, 0.0, 0.5 * self.rod2.length]),
             self.rod2.inertia_about_com()),
            (self.head.mass, np.asarray(self.head.com, dtype=float),
             np.diag(np.asarray(self.head.inertia, dtype=float))),
        ]
        mass = sum(p[0] for p in parts)
        com = sum(p[0] * p[1] for p in parts) / mass
        inertia = np.zeros((3, 3))
        for m, c, i_c in parts:
            d = c - com
            inertia += i_c + m * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
        return LinkInertial(mass, com, inertia)

    @property
    def total_mass(self) -> float:
        """Mass of both links, kg."""
        return self.link1.mass + self.rod2.mass + self.head.mass


def sex_factors(from_sex: str, to_sex: str) -> Tuple[float, float, Tuple[float, float, float]]:
    """Factors from one sex's segment table to the other's at equal body mass and stature (de
    Leva 1996, :data:`DE_LEVA_HEAD`): (mass, length, (r_x^2, r_y^2, r_z^2)), the ratios of the
    mass fractions, of the length / stature fractions and of the squared radii of gyration
    about x, y, z. An inertia scales by mass * length^2 * r^2 (I = m (r L)^2). All 1 for
    ``from_sex == to_sex``."""
    for s in (from_sex, to_sex):
        if s not in SEXES:
            raise BodyConfigError(f'sex: {s!r} is not one of {SEXES}')
    a, b = DE_LEVA_HEAD[from_sex], DE_LEVA_HEAD[to_sex]
    if from_sex == to_sex:
        return 1.0, 1.0, (1.0, 1.0, 1.0)
    kr = tuple((rb / ra) ** 2 for ra, rb in zip(a.radii, b.radii))
    return (b.mass_fraction / a.mass_fraction, b.length_fraction / a.length_fraction,
            (kr[0], kr[1], kr[2]))


def scale_body(body: BodyModel, stature: float, body_mass: float,
               sex: Optional[str] = None) -> BodyModel:
    """Scale a body to another subject by geometric similarity, optionally of the other sex.

    Masses scale with body mass (segment mass fractions constant, as in de Leva 1996), lengths
    and CoM offsets with stature (segment length fractions constant), inertias with
    mass * length^2 (radii of gyration as fractions of segment length constant, de Leva 1996).
    Passive stiffness scales like a gravitational torque per rad (mass * length) and damping
    likewise; limits are unchanged.

    With ``sex`` different from ``body.subject.sex`` the fractions change too, by the ratios of
    the two sexes' de Leva 1996 head-segment tables (:func:`sex_factors`): mass fraction,
    length / stature, and the radii of gyration of the head about x, y, z (the neck rod's
    inertia follows from its scaled mass, length and radius).

    Args:
        body: the reference body (its ``subject`` says whom it describes).
        stature: target stature, m.
        body_mass: target body mass, kg.
        sex: target sex ('male' or 'female'); None keeps the reference body's.
    """
    if not (math.isfinite(stature) and 1.0 <= stature <= 2.5):
        raise BodyConfigError(f'stature: {stature} m outside 1.0..2.5 m')
    if not (math.isfinite(body_mass) and 20.0 <= body_mass <= 250.0):
        raise BodyConfigError(f'body_mass: {body_mass} kg outside 20..250 kg')
    sex = body.subject.sex if sex is None else sex
    sm, sl, sr = sex_factors(body.subject.sex, sex)
    km = body_mass / body.subject.body_mass * sm
    kl = stature / body.subject.stature * sl

    def rod(r: Rod) -> Rod:
        return Rod(r.mass * km, r.length * kl, r.radius * kl)

    head = Head(body.head.mass * km, tuple(c * kl for c in body.head.com),
                tuple(i * km * kl * kl * r for i, r in zip(body.head.inertia, sr)),
                tuple(a * kl for a in body.head.semi_axes))
    passive = Passive(tuple(k * km * kl for k in body.passive.stiffness),
                      tuple(c * km * kl for c in body.passive.damping), body.passive.neutral)
    return replace(body, subject=Subject(stature, body_mass, sex), link1=rod(body.link1),
                   rod2=rod(body.rod2), head=head, passive=passive)


# ---------------------------------------------------------------------------------------------
# YAML loading with field-named errors


def _get(tree: Mapping[str, Any], key: str, path: str) -> Any:
    if not isinstance(tree, Mapping):
        raise BodyConfigError(f'{path}: expected a mapping, got {type(tree).__name__}')
    if key not in tree:
        raise BodyConfigError(f'{path}.{key}: missing' if path else f'{key}: missing')
    return tree[key]


def _number(tree: Mapping[str, Any], key: str, path: str, lo: float, hi: float) -> float:
    name = f'{path}.{key}' if path else key
    value = _get(tree, key, path)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise BodyConfigError(f'{name}: expected a number, got {value!r}')
    value = float(value)
    if not (math.isfinite(value) and lo <= value <= hi):
        raise BodyConfigError(f'{name}: {value} outside {lo}..{hi}')
    return value


def _vector(tree: Mapping[str, Any], key: str, path: str, n: int, lo: float,
            hi: float) -> Tuple[float, ...]:
    name = f'{path}.{key}' if path else key
    value = _get(tree, key, path)
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != n:
        raise BodyConfigError(f'{name}: expected a list of {n} numbers, got {value!r}')
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise BodyConfigError(f'{name}[{i}]: expected a number, got {v!r}')
        v = float(v)
        if not (math.isfinite(v) and lo <= v <= hi):
            raise BodyConfigError(f'{name}[{i}]: {v} outside {lo}..{hi}')
        out.append(v)
    return tuple(out)


def _sex(tree: Mapping[str, Any], path: str) -> str:
    """Optional ``sex`` field (default 'male', the reference body's)."""
    value = tree.get('sex', 'male')
    if value not in SEXES:
        raise BodyConfigError(f'{path}.sex: {value!r} is not one of {", ".join(SEXES)}')
    return value


def _rod(tree: Mapping[str, Any], path: str, min_mass: float) -> Rod:
    return Rod(mass=_number(tree, 'mass', path, min_mass, 50.0),
               length=_number(tree, 'length', path, 1e-3, 1.0),
               radius=_number(tree, 'radius', path, 1e-3, 0.5))


def body_from_dict(tree: Mapping[str, Any]) -> BodyModel:
    """Build a :class:`BodyModel` from the ``body`` mapping of a body YAML file.

    Raises:
        BodyConfigError: naming the first missing or invalid field.
    """
    subject_t = _get(tree, 'subject', '')
    subject = Subject(stature=_number(subject_t, 'stature', 'subject', 1.0, 2.5),
                      body_mass=_number(subject_t, 'body_mass', 'subject', 20.0, 250.0),
                      sex=_sex(subject_t, 'subject'))
    gravity = _number(tree, 'gravity', '', 0.0, 30.0)
    link1 = _rod(_get(tree, 'link1', ''), 'link1', 1e-3)
    link2_t = _get(tree, 'link2', '')
    rod2 = _rod(_get(link2_t, 'rod', 'link2'), 'link2.rod', 0.0)
    head_t = _get(link2_t, 'head', 'link2')
    head = Head(mass=_number(head_t, 'mass', 'link2.head', 1e-2, 50.0),
                com=_vector(head_t, 'com', 'link2.head', 3, -1.0, 1.0),
                inertia=_vector(head_t, 'inertia', 'link2.head', 3, 1e-6, 10.0),
                semi_axes=_vector(head_t, 'semi_axes', 'link2.head', 3, 1e-3, 0.5))
    ixx, iyy, izz = head.inertia
    if ixx + iyy < izz or iyy + izz < ixx or izz + ixx < iyy:
        raise BodyConfigError('link2.head.inertia: principal moments violate the triangle '
                              'inequality (not a physical rigid body)')
    passive_t = tree.get('passive') or {}
    if not isinstance(passive_t, Mapping):
        raise BodyConfigError(f'passive: expected a mapping, got {type(passive_t).__name__}')
    passive = Passive(
        stiffness=_vector(passive_t, 'stiffness', 'passive', N_Q, 0.0, 1e4)
        if 'stiffness' in passive_t else Passive.stiffness,
        damping=_vector(passive_t, 'damping', 'passive', N_Q, 0.0, 1e3)
        if 'damping' in passive_t else Passive.damping,
        neutral=_vector(passive_t, 'neutral', 'passive', N_Q, -math.pi, math.pi)
        if 'neutral' in passive_t else Passive.neutral)
    limits_t = _get(tree, 'limits', '')
    limits = Limits(q_min=_vector(limits_t, 'q_min', 'limits', N_Q, -math.pi, 0.0),
                    q_max=_vector(limits_t, 'q_max', 'limits', N_Q, 0.0, math.pi),
                    qd_max=_vector(limits_t, 'qd_max', 'limits', N_Q, 0.0, 1e3))
    for i, name in enumerate(JOINT_NAMES[:]):
        if abs(limits.q_min[i]) >= 0.5 * math.pi and name.endswith('roll'):
            raise BodyConfigError(f'limits.q_min[{i}]: |roll| must stay below pi/2 '
                                  '(gimbal lock of the pitch-roll-yaw gimbal)')
        if abs(limits.q_max[i]) >= 0.5 * math.pi and name.endswith('roll'):
            raise BodyConfigError(f'limits.q_max[{i}]: |roll| must stay below pi/2 '
                                  '(gimbal lock of the pitch-roll-yaw gimbal)')
    return BodyModel(subject=subject, gravity=gravity, link1=link1, rod2=rod2, head=head,
                     passive=passive, limits=limits)


def load_body(path: Union[str, Path]) -> BodyModel:
    """Load a body YAML file (top-level key ``body``), optionally scaled.

    If the file has ``body.scale_to: {stature, body_mass[, sex]}``, the result is scaled with
    :func:`scale_body` (``subject.sex``, default male, says whom the numbers describe).

    Raises:
        BodyConfigError: the file cannot be read or a field is missing or invalid (named).
    """
    path = Path(path)
    tree = load_yaml(path, BodyConfigError)
    if not isinstance(tree, Mapping) or 'body' not in tree:
        raise BodyConfigError(f'{path}: body: missing (expected a top-level key body)')
    body_t = tree['body']
    if not isinstance(body_t, Mapping):
        raise BodyConfigError(f'{path}: body: expected a mapping, got {type(body_t).__name__}')
    try:
        body = body_from_dict(body_t)
        scale_t = body_t.get('scale_to')
        if scale_t is not None:
            if not isinstance(scale_t, Mapping):
                raise BodyConfigError(f'scale_to: expected a mapping, got {scale_t!r}')
            body = scale_body(body, _number(scale_t, 'stature', 'scale_to', 1.0, 2.5),
                              _number(scale_t, 'body_mass', 'scale_to', 20.0, 250.0),
                              _sex(scale_t, 'scale_to') if 'sex' in scale_t else None)
    except BodyConfigError as exc:
        raise BodyConfigError(f'{path}: body.{exc}') from None
    return body


def default_body_path() -> Path:
    """Path of the installed default body file (share/headneck_plant/config)."""
    from headneck_common.resources import config_path
    return config_path('body_50th_male.yaml')
