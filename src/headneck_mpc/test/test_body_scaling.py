"""The body-scaling rule of the MPC settings (headneck_mpc.body_scaling), no ROS."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from headneck_mpc.body_scaling import (
    _pitch_step, body_scale, BodyScalingError, dominant_pole, pitch_poles, settings_for_body,
    similarity, upright_model)
from headneck_mpc.settings import (
    MpcConfigError, MpcSettings, settings_from_dict, untimed_settings)
from headneck_plant.model import load_body, scale_body

pytestmark = pytest.mark.unit

CONFIG = Path(__file__).resolve().parents[3] / 'config'
REFERENCE = load_body(CONFIG / 'body_50th_male.yaml')


def test_the_reference_body_keeps_its_settings_bit_for_bit():
    s = MpcSettings()
    assert settings_for_body(s, REFERENCE, REFERENCE) is s
    assert settings_for_body(s, load_body(CONFIG / 'body_50th_male.yaml')) is s
    scale = body_scale(s, REFERENCE, REFERENCE)       # the rule itself: exactly the identity
    assert scale.time == 1.0 and scale.torque == (1.0,) * 6
    assert scale.torque_weight == 1.0 and scale.rate_weight == 1.0
    assert scale.apply(s) == s


def test_opt_out_leaves_other_bodies_as_given():
    s = replace(MpcSettings(), body_scaling='none')
    assert settings_for_body(s, load_body(CONFIG / 'body_p95_male.yaml')) is s


def test_geometric_scaling_gives_m_g_l_torques_and_the_length_time_scale():
    km, kl = 1.3, 1.08                     # a male subject: masses x km, lengths x kl
    body = scale_body(REFERENCE, REFERENCE.subject.stature * kl,
                      REFERENCE.subject.body_mass * km)
    sim = similarity(upright_model(body), upright_model(REFERENCE))
    assert np.allclose(sim.torque, km * kl, rtol=1e-9)
    assert sim.time ** 2 == pytest.approx(kl, rel=1e-9)


@pytest.mark.parametrize('s, moved', [(MpcSettings(), 0.03), (untimed_settings(), 0.05)],
                         ids=['default', 'untimed'])
def test_similarity_is_exact_when_time_scales_too(s, moved):
    # With dt (and so the horizon) scaled by c the similar body's pitch loop has the
    # reference's poles in units of its own omega_0: what the horizon correction is for.
    body = load_body(CONFIG / 'body_p95_male.yaml')
    up, up_r = upright_model(body), upright_model(REFERENCE)
    sim = similarity(up, up_r)
    ref = dominant_pole(pitch_poles(_pitch_step(REFERENCE, up_r, s.dt, 1), s)) / up_r.omega0
    fixed = dominant_pole(pitch_poles(_pitch_step(body, up, s.dt, 1), sim.apply(s))) / up.omega0
    s_c = replace(sim.apply(s), dt=s.dt * sim.time)
    timed = dominant_pole(pitch_poles(_pitch_step(body, up, s_c.dt, 1), s_c)) / up.omega0
    assert abs(timed - ref) < 1e-3 * abs(ref)
    # the fixed horizon alone moves it (measured: by 11.9 % of the pole with the untimed
    # weights, 4.1 % with the default's)
    assert abs(fixed - ref) > moved * abs(ref)


@pytest.mark.parametrize('name', ['body_p05_female', 'body_p50_male', 'body_p95_male',
                                  'body_two_rod'])
def test_the_scaled_prediction_loop_has_the_reference_slowest_pole(name):
    s = MpcSettings()
    body = load_body(CONFIG / f'{name}.yaml')
    scale = body_scale(s, body, REFERENCE)
    up, up_r = upright_model(body), upright_model(REFERENCE)
    ref = dominant_pole(pitch_poles(_pitch_step(REFERENCE, up_r, s.dt, 1), s)) / up_r.omega0
    scaled = scale.apply(s)
    poles = pitch_poles(_pitch_step(body, up, s.dt, 1), scaled)
    assert abs(dominant_pole(poles) / up.omega0 - ref) < 1e-6
    assert np.all(poles.real < 0.0)
    assert scaled.w_q == s.w_q and scaled.wn_q == s.wn_q
    assert np.allclose(scaled.tau_max, np.array(s.tau_max) * scale.torque)


def test_population_scales_follow_the_bodies():
    s = MpcSettings()
    small = body_scale(s, load_body(CONFIG / 'body_p05_female.yaml'), REFERENCE)
    large = body_scale(s, load_body(CONFIG / 'body_p95_male.yaml'), REFERENCE)
    assert max(small.torque) < 0.6 and min(large.torque) > 1.4     # m g l ratios
    assert small.time < 1.0 < large.time                            # sqrt of the lengths
    for k in (small, large):   # the horizon correction stays a correction
        assert 0.7 < k.torque_weight < 1.3 and 0.7 < k.rate_weight < 1.3


def test_a_body_without_gravity_cannot_be_scaled():
    with pytest.raises(BodyScalingError, match='pendulum'):
        settings_for_body(MpcSettings(), replace(REFERENCE, gravity=0.0), REFERENCE)


@pytest.mark.parametrize('tree, field', [
    ({'body_scaling': 'linear'}, 'mpc.body_scaling'),
    ({'reference_body': ''}, 'mpc.reference_body'),
    ({'reference_body': 3}, 'mpc.reference_body'),
])
def test_bad_body_scaling_fields_are_named(tree, field):
    with pytest.raises(MpcConfigError, match=field):
        settings_from_dict(tree)
    with pytest.raises(MpcConfigError, match=field):
        MpcSettings(**tree)


def test_settings_file_fields_load():
    s = settings_from_dict({'body_scaling': 'none', 'reference_body': 'body_two_rod.yaml'})
    assert (s.body_scaling, s.reference_body) == ('none', 'body_two_rod.yaml')
