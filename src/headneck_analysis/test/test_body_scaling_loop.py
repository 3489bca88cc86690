"""The body-scaling rule checked on the linearized closed loop of the plant (headneck_analysis
linear_loop: 18 states, the plant's own RK4 with 2 substeps, trunk states included), not the
rule's own pitch model: every shipped body keeps the reference body's damping ratio and
natural frequency relative to its pendulum frequency (no ROS)."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from headneck_analysis.linear_loop import closed_loop
from headneck_analysis.linearized import LinearModel, LinearMpcSpec
from headneck_analysis.mpc_adapter import body_scaled_spec, weights_from_settings
from headneck_common.conventions import N_JOINT_STATE
from headneck_mpc.body_scaling import settings_for_body, upright_model
from headneck_mpc.settings import MpcSettings, paper_settings, untimed_settings
from headneck_plant.dynamics import Dynamics
from headneck_plant.model import load_body

pytestmark = pytest.mark.unit

CONFIG = Path(__file__).resolve().parents[3] / 'config'
REFERENCE = load_body(CONFIG / 'body_50th_male.yaml')
PITCH_STATES = (0, 3, 6, 9)
PITCH_TOL = 1e-5
"""The slowest pitch mode, which the rule matches on its own pitch model (RK4 with the MPC's 1
substep): omega_n / omega_0 (relative) and damping ratio (absolute) within this of the
reference's in the plant loop (measured <= 4e-8 and 2e-7)."""
ROLL_WN_TOL = 0.03
"""The slowest roll-yaw mode, which follows: omega_n / omega_0 within this of the reference's
(relative; measured 2.4 % for the p05 female, whose head inertia ratios differ from the male
ones, 1.5 % for the two-rod body, <= 1e-4 for the male occupants)."""
ROLL_ZETA_TOL = 0.01
"""Its damping ratio within this (absolute; measured <= 0.0033)."""


def _modes(body, s):
    """(pitch, other) slowest joint modes of the plant loop, each (omega_n / omega_0, zeta),
    and the spectral radius of the joint modes."""
    loop = closed_loop(LinearModel(Dynamics(body)), weights_from_settings(s), s.horizon,
                       order=1)
    z, vec = np.linalg.eig(loop.a)
    joint = np.abs(vec[:N_JOINT_STATE]).sum(axis=0) > 1e-6 * np.abs(vec).sum(axis=0)
    joint &= np.abs(z - 1.0) > 1e-9          # the trunk orientation integrators stay out
    w0 = upright_model(body).omega0
    out = {}
    share = np.abs(vec[list(PITCH_STATES)]).sum(axis=0) / np.maximum(
        np.abs(vec[:N_JOINT_STATE]).sum(axis=0), 1e-300)
    for pitch in (True, False):
        sel = joint & ((share > 0.5) if pitch else (share < 0.5))
        s_k = np.log(z[sel].astype(complex)) / loop.dt
        slow = s_k[np.argmin(np.abs(s_k))]
        out[pitch] = (abs(slow) / w0, -slow.real / abs(slow))
    return out[True], out[False], float(np.abs(z[joint]).max())


REF_PITCH, REF_ROLL, _ = _modes(REFERENCE, MpcSettings())


@pytest.mark.parametrize('name', ['body_p05_female', 'body_p50_male', 'body_p95_male',
                                  'body_two_rod'])
def test_scaled_loop_keeps_the_reference_damping_and_relative_frequency(name):
    body = load_body(CONFIG / f'{name}.yaml')
    pitch, roll, radius = _modes(body, settings_for_body(MpcSettings(), body, REFERENCE))
    assert radius < 1.0
    assert pitch[0] == pytest.approx(REF_PITCH[0], rel=PITCH_TOL), (pitch, REF_PITCH)
    assert abs(pitch[1] - REF_PITCH[1]) < PITCH_TOL, (pitch, REF_PITCH)
    assert roll[0] == pytest.approx(REF_ROLL[0], rel=ROLL_WN_TOL), (roll, REF_ROLL)
    assert abs(roll[1] - REF_ROLL[1]) < ROLL_ZETA_TOL, (roll, REF_ROLL)


def test_unscaled_weights_do_not_carry_over():
    # What the rule is for: as given, the weights fitted without timing leave the p95 male's
    # loop unstable (measured spectral radius 1.015) and the p05 female's slowest mode at 3x
    # the reference's relative frequency (measured 1.73 against 0.574: a stiff head, 0.03x the
    # readings). The default weights, fitted with timing, keep the p95 male stable here
    # (0.996) but move the p05 female's slowest mode to 1.96x the reference's (2.10 against
    # 1.07).
    p95, p05 = (load_body(CONFIG / f'{n}.yaml') for n in ('body_p95_male', 'body_p05_female'))
    u = untimed_settings()
    assert _modes(p95, u)[2] > 1.0
    assert _modes(p05, u)[0][0] > 2.0 * _modes(REFERENCE, u)[0][0]
    ratio = _modes(p05, MpcSettings())[0][0] / REF_PITCH[0]
    assert not 1 / 1.5 < ratio < 1.5, ratio


def test_other_weight_sets_scale_too():
    s = paper_settings()
    body = load_body(CONFIG / 'body_p95_male.yaml')
    ref_pitch = _modes(REFERENCE, s)[0]
    pitch = _modes(body, settings_for_body(s, body, REFERENCE))[0]
    assert pitch[0] == pytest.approx(ref_pitch[0], rel=PITCH_TOL)
    assert abs(pitch[1] - ref_pitch[1]) < PITCH_TOL


def test_linear_controller_scales_and_leaves_the_reference_alone():
    spec = LinearMpcSpec()
    dyn = Dynamics(REFERENCE)
    same, tau = body_scaled_spec(spec, dyn)
    assert same is spec and tau == 20.0
    body = load_body(CONFIG / 'body_p95_male.yaml')
    scaled, tau = body_scaled_spec(spec, Dynamics(body))
    s = settings_for_body(replace(untimed_settings(), tau_min=(-20.0,) * 6,
                                  tau_max=(20.0,) * 6),
                          body, REFERENCE)
    assert scaled.weights == weights_from_settings(s)
    assert np.allclose(tau, s.tau_max) and np.all(tau > 20.0)
    none, tau = body_scaled_spec(spec, Dynamics(body), body_scaling='none')
    assert none is spec and tau == 20.0
