"""Published readings against the model: phase conventions on a system of known phase, the
shipped conditions (B8EC, B1EC, LatEC), the per-reading comparison, the lateral (roll) FRF."""

from dataclasses import replace
import math

import numpy as np
import pytest

from headneck_analysis.published import (
    load_published, PublishedFrfError, read_published, roll_rows, SIGNAL_AXIS)
from headneck_analysis.published_compare import (
    compare, reading_frequencies, slope_phase_deg, summary_lines, table_lines, wrap_deg)

pytestmark = pytest.mark.unit

FREQS = np.array([0.3, 0.8, 2.0, 5.0, 8.0])
UNITS = {'pitch': ('deg/m', math.pi / 180.0), 'roll': ('deg/m', math.pi / 180.0),
         'x_rh': ('mm/m', 1e-3)}


def known_system(freqs: np.ndarray) -> np.ndarray:
    """Angle (or displacement) per m/s^2 of a damped oscillator with a 20 ms delay and the
    inertial sign inversion: -0.5 e^(-0.02 s) / (s^2 + 2 0.3 w0 s + w0^2), w0 = 2 pi 1.5 rad/s
    (phase from -180 deg through -360 and beyond over the band)."""
    s = 2j * np.pi * freqs
    w0 = 2 * np.pi * 1.5
    return -0.5 * np.exp(-0.02 * s) / (s ** 2 + 2 * 0.3 * w0 * s + w0 ** 2)


def write_reading(tmp_path, name, signal, p, q, h_published, extra=''):
    """A reading file of the published ratio ``h_published`` (SI) in ``signal``'s unit, its
    phases shifted by whole turns as digitisations print them (e.g. -304 deg)."""
    unit, factor = UNITS[signal]
    turns = np.array([0, -1, 1, -2, 0])[:h_published.size]
    phase = np.degrees(np.angle(h_published)) + 360.0 * turns
    path = tmp_path / f'{name}.csv'
    path.write_text(
        f'# test reading\n# signal: {signal}\n# gain_unit: {unit}\n# output_derivative: {p}\n'
        f'# input_derivative: {q}\n# source: analytic\n# condition: TEST\n{extra}'
        'frequency_hz,gain,phase_deg\n'
        + ''.join(f'{float(f)!r},{float(g)!r},{float(ph)!r}\n' for f, g, ph in
                  zip(FREQS, np.abs(h_published) / factor, phase)), encoding='utf-8')
    return path


@pytest.mark.parametrize('signal', ['pitch', 'x_rh', 'roll'])
@pytest.mark.parametrize('p, q', [(0, 0), (1, 1), (2, 2), (0, 2), (1, 2), (0, 1), (2, 1)])
def test_conversion_returns_the_known_frf_for_every_derivative_pair(tmp_path, signal, p, q):
    # A published ratio Y^(p) / X^(q) of a system whose angle (displacement) per acceleration
    # is H: Y / X = H s^2, so Y^(p) / X^(q) = H s^(2 + p - q). Displacement/displacement,
    # velocity/velocity and acceleration/acceleration readings are the same curve.
    s = 2j * np.pi * FREQS
    h = known_system(FREQS)
    r = read_published(write_reading(tmp_path, 'r', signal, p, q, h * s ** (2 + p - q)))
    rate = {'pitch': 'pitch_rate', 'x_rh': 'v_rh', 'roll': 'roll_rate'}[signal]
    np.testing.assert_allclose(r.in_model_units(signal), h, rtol=1e-12)
    np.testing.assert_allclose(r.in_model_units(rate), s * h, rtol=1e-12)
    assert r.axis == SIGNAL_AXIS[signal] == (1 if signal == 'roll' else 0)


@pytest.mark.parametrize('phase', [-170.0, -90.0, 0.0, 45.0, 120.0, -304.0])
def test_per_acceleration_subtracts_180_deg(tmp_path, phase):
    # angle/displacement (= velocity/velocity) at phase phi -> angle per acceleration at phi -
    # 180 deg and gain / omega^2 (s^-2 = -1 / omega^2)
    h_pub = 10.0 * np.exp(1j * np.radians(phase)) * np.ones(FREQS.size)
    for p, q in ((0, 0), (1, 1)):
        r = read_published(write_reading(tmp_path, f'r{p}', 'pitch', p, q, h_pub))
        h = r.in_model_units('pitch')
        np.testing.assert_allclose(np.abs(h), 10.0 / (2 * np.pi * FREQS) ** 2, rtol=1e-12)
        for got in np.degrees(np.angle(h)):
            assert wrap_deg(got - (phase - 180.0)) == pytest.approx(0.0, abs=1e-9)


def test_compare_is_exact_for_the_known_system_and_flags_points(tmp_path):
    h = known_system(FREQS)
    s = 2j * np.pi * FREQS
    low = write_reading(tmp_path, 'a', 'pitch', 1, 1, h * s ** 2, '# low_power_hz: 0.3\n')
    gain_only = write_reading(tmp_path, 'b', 'roll', 0, 0, h * s ** 2, '# phase_usable: no\n')
    readings = [read_published(low), read_published(gain_only)]
    freqs = reading_frequencies(readings)
    model = {'pitch': h, 'pitch_rate': s * h, 'roll': 2.0 * h * np.exp(0.5j)}
    points = compare(readings, model, freqs)
    assert [(p.signal, p.low_power) for p in points[:2]] == [('pitch', True), ('pitch', False)]
    assert len(points) == 2 * FREQS.size
    for p in points[:FREQS.size]:
        assert p.gain_ratio == pytest.approx(1.0) and p.phase_diff_deg == pytest.approx(0.0)
    for p in points[FREQS.size:]:
        assert p.gain_ratio == pytest.approx(2.0) and math.isnan(p.phase_diff_deg)
    table = table_lines(points)
    assert sum('low-power line' in line for line in table) == 1
    assert sum('phase convention not established' in line for line in table) == FREQS.size
    summary = summary_lines(points)
    assert 'without the low-power lines' in summary[0] and 'phase not compared' in summary[1]
    with pytest.raises(ValueError, match='lacks a at 0.3 Hz'):
        compare(readings, model, freqs[1:])


def test_wrap_and_bad_headers(tmp_path):
    assert [wrap_deg(a) for a in (180.0, -180.0, 190.0, -370.0, 0.0)] == \
        [180.0, 180.0, -170.0, -10.0, 0.0]
    h = known_system(FREQS)
    for extra, match in (('# low_power_hz: 0.31\n', '0.31 Hz is not a data row'),
                         ('# low_power_hz: x\n', "'x' is not a number"),
                         ('# phase_usable: maybe\n', 'phase_usable')):
        with pytest.raises(PublishedFrfError, match=match):
            read_published(write_reading(tmp_path, 'bad', 'pitch', 0, 0, h, extra))


def test_shipped_conditions_load_by_name_condition_and_all():
    every = load_published('all')
    assert {r.condition for r in every} == {'B8EC', 'B1EC', 'LatEC'}
    b1, = load_published('b1ec')
    assert (b1.name, b1.signal, b1.gain_unit, b1.freqs.size) == \
        ('happee2017_b1ec_pitch', 'pitch', 'deg/m', 5)
    assert b1.phase_usable and 'J Biomech 58' in b1.meta['source']
    assert '45946cf05c216c0819ce9467161541adb5d3c0cf' in b1.meta['source']
    lat, = load_published('LatEC')
    assert (lat.signal, lat.axis, lat.freqs.size) == ('roll', 1, 8)
    assert lat.model_signals == ('roll', 'roll_rate')
    for r in load_published('B8EC'):
        assert list(r.freqs[r.low_power]) == [pytest.approx(0.3055, abs=1e-4)]
    assert not b1.low_power.any() and not lat.low_power.any()
    with pytest.raises(PublishedFrfError, match='conditions: B1EC, B8EC, LatEC'):
        load_published('B2EC')


def test_b1ec_lies_on_the_branch_of_the_b8ec_curve():
    # the evidence of happee2017_b1ec_pitch.csv's header, recomputed: B1EC is the B8EC ratio
    # (gain ~half, same slope) and its phase lies on the branch of B8EC's 0.78 / 1.11 Hz points
    # and of Bode's minimum-phase estimate with the inertial sign inversion; B8EC's low-power
    # 0.31 Hz point is the one off that branch (above 2 Hz the delays of the reflex loops make
    # B8EC non-minimum-phase, so the estimate holds in B1EC's band only)
    b1, = load_published('B1EC')
    b8 = next(r for r in load_published('B8EC') if r.signal == 'pitch')
    shared = b8.freqs[b8.freqs < 1.2]
    h1, h8 = b1.interpolate(shared, 'pitch'), b8.in_model_units('pitch')[:shared.size]
    assert np.all((np.abs(h1 / h8) > 0.35) & (np.abs(h1 / h8) < 0.65)), np.abs(h1 / h8)
    mid = ~b8.low_power[:shared.size]
    assert np.all(np.abs(np.degrees(np.angle(h1[mid] / h8[mid]))) < 35.0)
    for r, on in ((b1, np.ones(b1.freqs.size, bool)), (b8, ~b8.low_power & (b8.freqs < 1.2))):
        off = [abs(wrap_deg(a - b)) for a, b in
               zip(r.phase_deg, slope_phase_deg(r.freqs, r.gain) - 180.0)]
        assert max(np.array(off)[on]) < 40.0, (r.name, off)
    assert min(np.array(off)[b8.low_power]) > 60.0


@pytest.fixture(scope='module')
def default_body():
    from headneck_plant.dynamics import Dynamics
    from headneck_plant.model import default_body_path, load_body
    return Dynamics(load_body(default_body_path()))


def test_roll_rows_are_the_two_roll_joints(default_body):
    # small angles: the head's gimbal roll rel. trunk is lower + upper roll, its rate likewise
    from headneck_common.conventions import JOINT_NAMES, N_Q
    rows = roll_rows(default_body)
    want = np.zeros((2, 24))
    for j in ('lower_roll', 'upper_roll'):
        want[0, JOINT_NAMES.index(j)] = want[1, N_Q + JOINT_NAMES.index(j)] = 1.0
    np.testing.assert_allclose(rows, want, atol=1e-12)


def test_model_roll_frf_matches_the_linear_mpc_on_the_nonlinear_plant(default_body):
    # the lateral loop of model_frf (head roll per trunk y acceleration) against the same MPC
    # law driving the nonlinear plant through a small 1 Hz lateral sine, head roll from the
    # plant's own head kinematics (lock-in over the last 4 s of 8 s); the linear MPC has no
    # timing: the settings of the fit without it
    from headneck_analysis.published import model_frf
    from headneck_analysis.simulator import make_controller, simulate
    from headneck_common.resources import config_path
    cfg = config_path('mpc_b8ec_untimed_fit.yaml', 'headneck_mpc')
    dyn = default_body
    dt, f = 0.005, 1.0
    t = np.arange(int(8.0 / dt)) * dt
    d = np.zeros((t.size, 6))
    d[:, 1] = 0.02 * np.sin(2 * np.pi * f * t)
    res = simulate(make_controller('linear', dyn, mpc_config=cfg), dyn, d)
    assert res.completed
    out = dyn.head.map(t.size)(res.x.T)
    roll = np.asarray(out[dyn.head.name_out().index('angles')])[1]
    sel = t >= 4.0
    e = np.exp(-2j * np.pi * f * t[sel])
    measured = np.sum(roll[sel] * e) / np.sum(d[sel, 1] * e)
    model = model_frf([f], mpc_config=cfg)['roll'][0]
    assert abs(measured / model) == pytest.approx(1.0, abs=1e-3)
    assert abs(np.angle(measured / model)) < np.radians(0.1)


def test_report_compares_all_three_conditions(tmp_path, capsys):
    from headneck_analysis.report import main as report_main
    assert report_main(['--published', 'all', '--out', str(tmp_path)]) == 0
    md = (tmp_path / 'published.md').read_text()
    rows = [line for line in md.splitlines() if line.startswith('| default body | ')
            and ('| B1EC |' in line or '| B8EC |' in line or '| LatEC |' in line)]
    assert len(rows) == 5 + 6 + 6 + 8
    low = [r for r in rows if 'low-power line' in r]
    assert len(low) == 2 and all('| 0.306 |' in r and '| B8EC |' in r for r in low)
    csv = (tmp_path / 'published_comparison.csv').read_text().splitlines()
    assert len(csv) == 1 + 25 and csv[0].startswith('body,condition,reading,signal')
    assert (tmp_path / 'published_bode.png').stat().st_size > 10_000
    printed = capsys.readouterr().out
    assert '| default body | LatEC | head roll' in printed
    for r in rows:                           # every point compared: finite ratio and phase
        cells = [c.strip() for c in r.split('|')]
        assert 0.2 < float(cells[7]) < 5.0 and abs(float(cells[8])) <= 180.0


def test_fit_objective_drops_an_unusable_phase_and_marks_the_low_power_line():
    from headneck_analysis.fit_published import PublishedObjective, theta_of
    from headneck_analysis.linearized import LinearModel
    from headneck_analysis.mpc_adapter import weights_from_settings
    from headneck_mpc.ocp import MpcSettings, prediction_dynamics
    s = MpcSettings()
    b8 = [r for r in load_published('B8EC') if r.signal == 'pitch']
    b1, = load_published('B1EC')
    turned = replace(b1, phase_deg=b1.phase_deg + 90.0)
    model = LinearModel(prediction_dynamics(s))
    theta = theta_of(weights_from_settings(s))
    res = {}
    for label, r in (('usable', turned), ('unusable', replace(turned, phase_usable=False))):
        obj = PublishedObjective(b8 + [r], model, s.horizon, s.torque_reference, 0.5)
        res[label] = obj(theta)
    n8 = 2 * b8[0].freqs.size
    phase = slice(n8 + b1.freqs.size, None)
    assert np.all(np.abs(res['usable'][phase]) > 0.1) and np.all(res['unusable'][phase] == 0)
    np.testing.assert_array_equal(res['usable'][:n8 + b1.freqs.size],
                                  res['unusable'][:n8 + b1.freqs.size])
    rows = obj.rows(weights_from_settings(s))
    assert [r['low_power'] for r in rows[:2]] == [True, False]
    assert {r['condition'] for r in rows} == {'B8EC', 'B1EC'}
    assert not rows[-1]['phase_fitted'] and rows[0]['phase_fitted']


def test_fit_published_of_a_roll_only_condition_fits_the_roll_weights(tmp_path, capsys):
    from headneck_analysis.fit_cli import main as fit_main
    from headneck_analysis.fit_published import PublishedObjective
    from headneck_analysis.linearized import default_weights
    from headneck_analysis.mpc_adapter import load_weights_yaml
    out = tmp_path / 'w.yaml'
    assert fit_main(['--published', 'LatEC', '--no-global', '--out', str(out)]) == 0
    assert '| LatEC | roll |' in capsys.readouterr().out
    fitted, start = load_weights_yaml(out).as_dict(), default_weights().as_dict()
    assert fitted['q_lower_pitch'] == pytest.approx(start['q_lower_pitch'], rel=1e-12)
    assert any(fitted[k] != pytest.approx(start[k]) for k in start if '_roll' in k)
    with pytest.raises(PublishedFrfError, match='no reading of head pitch or X_RH'):
        PublishedObjective(load_published('LatEC'), None, 25, 'gravity', 0.5)
