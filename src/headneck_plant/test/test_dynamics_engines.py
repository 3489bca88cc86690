"""Our TMT dynamics against two independent engines (MuJoCo and Pinocchio).

The same bodies are built in code from the BodyModel (headneck_plant.reference_models): a
free-floating trunk whose acceleration is prescribed, two pitch-roll-yaw gimbals, full link
inertia tensors. Joint accelerations are compared over random states, torques and trunk
motions, including large angles and a moving, rotating trunk.

Norm: for each sample, err = ||qdd_ours - qdd_ref||_inf / ||qdd_ref||_inf; the test asserts
max over samples < 1e-8 (the acceptance bound). Measured on the default body: ~3e-14 (both
engines), i.e. round-off; the engines agree with each other to the same level.
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from headneck_plant.dynamics import Dynamics
from headneck_plant.model import load_body, Passive
from headneck_plant.reference_models import (
    base_input, BaseMotion, MujocoReference, PinocchioReference)

pytestmark = pytest.mark.unit

CONFIG = Path(__file__).resolve().parents[3] / 'config' / 'body_50th_male.yaml'
N_SAMPLES = 1000
"""Random samples per engine (at least 1000: the acceptance)."""
REL_TOL = 1e-8
"""Max relative joint-acceleration disagreement (inf-norm), the acceptance bound."""
Q_RANGE = np.array([1.2, 0.9, 1.4] * 2)
"""rad, uniform +-range per joint (pitch, roll, yaw): the default body's limits."""
QD_RANGE = 5.0      # rad/s, our choice: several times the rates seen in closed loop
TAU_RANGE = 20.0    # N m, the MPC's torque bound (paper)
W_RANGE = 3.0       # rad/s, our choice: a fast-rotating trunk
A_RANGE = 20.0      # m/s^2, our choice: ~2 g trunk acceleration
ALPHA_RANGE = 50.0  # rad/s^2, our choice
V_RANGE = 2.0       # m/s, trunk velocity (must not matter)


def _body():
    return load_body(CONFIG)


def _samples(n: int, seed: int):
    """Random (q, qd, tau, BaseMotion) tuples; every 4th sample has zero torque and every 8th
    a trunk at rest (upright), so gravity/inertial terms are not hidden behind tau."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        q = rng.uniform(-1.0, 1.0, 6) * Q_RANGE
        qd = rng.uniform(-QD_RANGE, QD_RANGE, 6)
        tau = np.zeros(6) if k % 4 == 0 else rng.uniform(-TAU_RANGE, TAU_RANGE, 6)
        if k % 8 == 1:
            motion = BaseMotion(np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
        else:
            motion = BaseMotion(Rotation.random(random_state=rng).as_matrix(),
                                rng.uniform(-V_RANGE, V_RANGE, 3),
                                rng.uniform(-W_RANGE, W_RANGE, 3),
                                rng.uniform(-A_RANGE, A_RANGE, 3),
                                rng.uniform(-ALPHA_RANGE, ALPHA_RANGE, 3))
        out.append((q, qd, tau, motion))
    return out


def _rel(a: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(a - ref)) / np.max(np.abs(ref)))


def _max_disagreement(body, samples):
    dyn = Dynamics(body)
    mj, pn = MujocoReference(body), PinocchioReference(body)
    worst = {'mujoco': 0.0, 'pinocchio': 0.0, 'mujoco_vs_pinocchio': 0.0}
    for q, qd, tau, motion in samples:
        ours = dyn.forward_dynamics(q, qd, tau, base_input(body, motion))
        a_mj = mj.forward(q, qd, tau, motion)
        a_pn = pn.forward(q, qd, tau, motion)
        worst['mujoco'] = max(worst['mujoco'], _rel(ours, a_mj))
        worst['pinocchio'] = max(worst['pinocchio'], _rel(ours, a_pn))
        worst['mujoco_vs_pinocchio'] = max(worst['mujoco_vs_pinocchio'], _rel(a_mj, a_pn))
    return worst


def test_joint_accelerations_agree_with_mujoco_and_pinocchio():
    worst = _max_disagreement(_body(), _samples(N_SAMPLES, seed=1))
    print(f'max relative disagreement (inf-norm) over {N_SAMPLES} samples: {worst}')
    assert worst['mujoco_vs_pinocchio'] < REL_TOL, worst
    assert worst['mujoco'] < REL_TOL, worst
    assert worst['pinocchio'] < REL_TOL, worst


def test_engines_agree_with_passive_visco_elasticity():
    """Joint stiffness/damping: MuJoCo applies them itself (joint stiffness, springref,
    damping); for Pinocchio the passive torque is added to tau."""
    passive = Passive(stiffness=(3.0, 2.0, 1.0, 2.5, 1.5, 0.5),
                      damping=(0.5, 0.4, 0.3, 0.5, 0.4, 0.3),
                      neutral=(0.1, -0.05, 0.02, -0.1, 0.05, -0.02))
    body = replace(_body(), passive=passive)
    worst = _max_disagreement(body, _samples(200, seed=2))
    print(f'with passive terms: {worst}')
    assert max(worst.values()) < REL_TOL, worst


def test_mass_matrix_and_bias_agree_with_pinocchio():
    """Separately from the solve: M(q) and h(q, qd, b) against Pinocchio's CRBA and RNEA
    (joint rows), so an error in a small entry cannot hide behind large accelerations.
    Tolerance 1e-10 relative to the largest entry: round-off of sums of O(1) terms."""
    body = _body()
    dyn = Dynamics(body)
    pn = PinocchioReference(body)
    import pinocchio as pin
    for q, qd, _, motion in _samples(200, seed=3):
        config = np.concatenate([np.zeros(3), pin.Quaternion(motion.rot).coeffs(), q])
        full_m = pin.crba(pn.model, pn.data, config)
        full_m = np.triu(full_m) + np.triu(full_m, 1).T
        ours_m = np.asarray(dyn.mass_matrix(q))
        assert _rel(ours_m, full_m[6:, 6:]) < 1e-10
        v_local = motion.rot.T @ motion.v_world
        vel = np.concatenate([v_local, motion.w_trunk, qd])
        a_base = np.concatenate([motion.rot.T @ motion.a_world
                                 - np.cross(motion.w_trunk, v_local),
                                 motion.rot.T @ motion.alpha_world])
        h_ref = pin.rnea(pn.model, pn.data, config, vel, np.concatenate([a_base, np.zeros(6)]))
        ours_h = np.asarray(dyn.bias(q, qd, base_input(body, motion))).ravel()
        assert _rel(ours_h, h_ref[6:]) < 1e-10


def test_comparison_detects_a_wrong_model():
    """The check can fail: our dynamics of a body with a 1 % heavier head disagree with the
    engines built from the true body far beyond the tolerance."""
    body = _body()
    wrong = replace(body, head=replace(body.head, mass=1.01 * body.head.mass))
    dyn = Dynamics(wrong)
    mj = MujocoReference(body)
    worst = 0.0
    for q, qd, tau, motion in _samples(20, seed=4):
        ours = dyn.forward_dynamics(q, qd, tau, base_input(body, motion))
        worst = max(worst, _rel(ours, mj.forward(q, qd, tau, motion)))
    assert worst > 1e3 * REL_TOL


@pytest.mark.parametrize('engine', [MujocoReference, PinocchioReference])
def test_trunk_velocity_does_not_matter(engine):
    """A constant trunk linear velocity (Galilean invariance) leaves the joints unchanged."""
    body = _body()
    ref = engine(body)
    q, qd, tau, motion = _samples(3, seed=5)[2]  # a moving, rotating trunk
    still = replace(motion, v_world=np.zeros(3))
    assert _rel(ref.forward(q, qd, tau, motion), ref.forward(q, qd, tau, still)) < 1e-12


def test_kinematics_and_signs_agree_with_mujoco():
    """Link CoM and joint 2 positions (trunk frame) from Dynamics.points against MuJoCo's
    forward kinematics (trunk at the origin, identity orientation), and the documented signs:
    positive lower pitch moves the head forward (+x), positive lower roll to the right (-y).
    Tolerance 1e-14 m: round-off of products of O(0.1 m) terms."""
    import mujoco
    body = _body()
    dyn = Dynamics(body)
    ref = MujocoReference(body)
    rng = np.random.default_rng(6)
    link1, link2 = (mujoco.mj_name2id(ref.model, mujoco.mjtObj.mjOBJ_BODY, n)
                    for n in ('link1', 'link2'))
    for _ in range(50):
        q = rng.uniform(-1.0, 1.0, 6) * Q_RANGE
        ref.data.qpos[:] = np.concatenate([np.zeros(3), [1.0, 0.0, 0.0, 0.0], q])
        mujoco.mj_kinematics(ref.model, ref.data)
        joint2, com1, com2 = (np.asarray(v).ravel() for v in dyn.points(q))
        np.testing.assert_allclose(com1, ref.data.xipos[link1], rtol=0, atol=1e-14)
        np.testing.assert_allclose(com2, ref.data.xipos[link2], rtol=0, atol=1e-14)
        np.testing.assert_allclose(joint2, ref.data.xpos[link2], rtol=0, atol=1e-14)
    neutral = np.asarray(dyn.points(np.zeros(6))[2]).ravel()
    flexed = np.asarray(dyn.points(np.array([0.2, 0, 0, 0, 0, 0]))[2]).ravel()
    bent_right = np.asarray(dyn.points(np.array([0, 0.2, 0, 0, 0, 0]))[2]).ravel()
    assert flexed[0] > neutral[0] + 0.01 and bent_right[1] < neutral[1] - 0.01
