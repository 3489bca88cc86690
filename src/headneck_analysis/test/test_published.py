"""Published FRF readings: file format, unit conversion to the model's FRFs, report overlay."""

import math

import matplotlib
import numpy as np
import pytest

from headneck_analysis.published import (
    available, comparison_rows, load_published, PublishedFrfError, read_published)
from headneck_analysis.report import main as report_main, overlay_published

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402

pytestmark = pytest.mark.unit

HEADER = """# test reading
# signal: {signal}
# gain_unit: {unit}
# output_derivative: {p}
# input_derivative: {q}
# source: a test, continued
#   on the next line
frequency_hz,gain,phase_deg
"""


def write(tmp_path, rows, name='r.csv', signal='pitch', unit='deg/m', p=1, q=1):
    path = tmp_path / name
    path.write_text(HEADER.format(signal=signal, unit=unit, p=p, q=q)
                    + ''.join(f'{f},{g},{ph}\n' for f, g, ph in rows), encoding='utf-8')
    return path


def test_shipped_set_loads_with_units_signals_and_sources():
    names = available()
    assert {'happee2017_b8ec_pitch', 'happee2017_b8ec_x_rh', 'happee2017_b8ec_x_global'} <= \
        set(names)
    readings = {r.signal: r for r in load_published('happee2017_b8ec')}
    assert set(readings) == {'pitch', 'x_rh', 'x_global'}
    for r in readings.values():
        assert 'Happee' in r.meta['source'] and 'J Biomech 58' in r.meta['source']
        assert r.meta['input'] and r.meta['frame']
        assert r.freqs.size == 6 and np.all(np.diff(r.freqs) > 0)
    assert readings['pitch'].model_signals == ('pitch', 'pitch_rate')
    assert readings['x_global'].model_signals == ()


def test_conversion_to_pitch_per_trunk_acceleration():
    # 87.53 deg/m (head angular velocity over torso velocity) at 0.3055 Hz, by hand:
    # 87.53 * pi/180 / (2 pi 0.3055)^2 = 0.4145 rad/(m/s^2) = 23.7 deg/(m/s^2), phase - 180.
    pitch = next(r for r in load_published('happee2017_b8ec') if r.signal == 'pitch')
    h = pitch.in_model_units('pitch')
    assert abs(h[0]) == pytest.approx(0.4145, rel=1e-3)
    assert math.degrees(abs(h[0])) == pytest.approx(23.75, rel=1e-3)
    assert np.degrees(np.angle(h[0])) == pytest.approx(4.52 - 180.0, abs=0.01)
    # pitch rate = j omega * pitch
    hr = pitch.in_model_units('pitch_rate')
    assert np.allclose(hr, 2j * np.pi * pitch.freqs * h)
    with pytest.raises(PublishedFrfError, match='does not convert'):
        pitch.in_model_units('x_rh')


def test_relative_and_global_translation_readings_are_consistent():
    # Relative = global - 1 as displacement ratios (the check that both are ratios of like
    # quantities); digitisation scatter: gains within 12 % from 0.78 Hz up.
    rs = {r.signal: r for r in load_published('happee2017_b8ec')}
    rel, glob = rs['x_rh'].published(), rs['x_global'].published()
    assert np.allclose(rs['x_rh'].freqs, rs['x_global'].freqs)
    sel = rs['x_rh'].freqs > 0.7
    assert np.allclose(np.abs(glob[sel] - 1.0), np.abs(rel[sel]), rtol=0.12)
    assert np.all(np.abs(np.angle((glob[sel] - 1.0) / rel[sel])) < np.radians(6.0))


def test_displacement_input_and_mm_units(tmp_path):
    # x_rh in mm per m of torso displacement (p = q = 0): per acceleration = -1e-3 g / w^2
    r = read_published(write(tmp_path, [(1.0, 500.0, 0.0)], signal='x_rh', unit='mm/m',
                             p=0, q=0))
    h = r.in_model_units('x_rh')[0]
    w2 = (2 * np.pi) ** 2
    assert h.real == pytest.approx(-0.5 / w2) and abs(h.imag) < 1e-15
    assert r.in_model_units('v_rh')[0] == pytest.approx(2j * np.pi * h)
    assert r.meta['source'] == 'a test, continued on the next line'


def test_interpolation_is_log_log_and_flags_extrapolation(tmp_path):
    r = read_published(write(tmp_path, [(1.0, 10.0, -90.0), (4.0, 40.0, -180.0)],
                             unit='rad/m', p=0, q=2))     # already per acceleration
    h = r.interpolate([1.0, 2.0, 4.0, 8.0], 'pitch')
    assert abs(h[0]) == pytest.approx(10.0) and abs(h[2]) == pytest.approx(40.0)
    assert abs(h[1]) == pytest.approx(20.0)               # geometric mean: log-log
    assert np.degrees(np.angle(h[1])) == pytest.approx(-135.0)
    assert abs(h[3]) == pytest.approx(80.0)               # end slope extended
    rows = comparison_rows([r], {'pitch': np.array([10.0, 10.0])}, np.array([1.0, 8.0]))
    assert [row['extrapolated'] for row in rows] == [0.0, 1.0]
    assert rows[0]['gain_ratio'] == pytest.approx(1.0)
    assert rows[1]['gain_ratio'] == pytest.approx(10.0 / 80.0)


@pytest.mark.parametrize('edit, match', [
    (lambda s: s.replace('# signal: pitch\n', ''), "'signal' missing"),
    (lambda s: s.replace('deg/m', 'furlong'), 'gain_unit'),
    (lambda s: s.replace('deg/m', 'm/m'), 'not a unit of'),
    (lambda s: s.replace('# output_derivative: 1', '# output_derivative: 3'),
     'output_derivative'),
    (lambda s: s.replace('2.0,20.0', '0.5,20.0'), 'ascending'),
    (lambda s: s.replace('2.0,20.0,0.0', '2.0,abc,0.0'),
     r":\d+: column 2 \(gain\): 'abc' is not a number"),
    (lambda s: s.replace('frequency_hz,gain,phase_deg', 'f,g,p'), 'column header'),
])
def test_malformed_files_name_the_field(tmp_path, edit, match):
    path = write(tmp_path, [(1.0, 10.0, 0.0), (2.0, 20.0, 0.0)])
    path.write_text(edit(path.read_text()), encoding='utf-8')
    with pytest.raises(PublishedFrfError, match=match) as exc:
        read_published(path)
    assert str(path) in str(exc.value)


def test_unknown_name_lists_what_is_available(tmp_path):
    write(tmp_path, [(1.0, 1.0, 0.0)], name='set_a.csv')
    with pytest.raises(PublishedFrfError, match='available: set_a'):
        load_published('nothing', tmp_path)
    assert [r.name for r in load_published('set', tmp_path)] == ['set_a']


def test_overlay_draws_the_converted_reading():
    pitch = next(r for r in load_published('happee2017_b8ec') if r.signal == 'pitch')
    fig, (ag, ap) = plt.subplots(1, 2)
    model_phase = np.full(3, -180.0)
    overlay_published(ag, ap, 'pitch', [pitch], np.array([0.3, 1.0, 3.0]), model_phase)
    overlay_published(ag, ap, 'x_rh', [pitch], np.array([0.3]), model_phase[:1])  # no-op
    assert len(ag.lines) == 1 and len(ap.lines) == 1
    assert np.allclose(ag.lines[0].get_ydata(), np.abs(pitch.in_model_units('pitch')))
    # phase branch chosen near the model's: first point within 180 deg of -180
    assert abs(ap.lines[0].get_ydata()[0] + 180.0) <= 180.0
    plt.close(fig)


def test_report_published_only_writes_table_and_figure(tmp_path, capsys):
    assert report_main(['--published', 'happee2017_b8ec', '--out', str(tmp_path)]) == 0
    md = (tmp_path / 'published.md').read_text()
    assert (tmp_path / 'published.png').is_file()
    for f in ('| 0.3* |', '| 1 |', '| 2.5 |', '| 8* |'):
        assert f in md
    assert md.count('| happee2017_b8ec_pitch | pitch |') == 4
    assert md.count('| happee2017_b8ec_x_rh | v_rh |') == 4


def test_report_compares_bodies_in_one_figure_and_table(tmp_path):
    # The default (C0/C1) body and the two-rod body of the paper's text, side by
    # side on the readings, the two-rod body with its own fitted weights (BODY:WEIGHTS) and
    # with the default weights, which do not stabilise it: listed as unstable, not dropped
    from headneck_common.resources import config_path
    default, two_rod = config_path('body_50th_male.yaml'), config_path('body_two_rod.yaml')
    own = config_path('mpc_two_rod_fit.yaml', 'headneck_mpc')
    args = ['--published', 'happee2017_b8ec', '--out', str(tmp_path), '--body', str(default),
            '--body', f'{two_rod}:{own}', '--body', str(two_rod)]
    assert report_main(args) == 0
    md = (tmp_path / 'published.md').read_text()
    rows = {label: [line for line in md.splitlines() if line.startswith(f'| {label} |')]
            for label in ('body_50th_male', 'body_two_rod (mpc_two_rod_fit)', 'body_two_rod')}
    for label in ('body_50th_male', 'body_two_rod (mpc_two_rod_fit)'):
        assert len(rows[label]) >= 16 and not any('unstable' in r for r in rows[label])
        pitch = [r for r in rows[label] if '| pitch | 0.3* |' in r]
        ratio = float(pitch[0].split('|')[7])
        assert 1 / 1.7 < ratio < 1.7, pitch          # both respond like the readings
    assert len(rows['body_two_rod']) == 1 and 'unstable' in rows['body_two_rod'][0]
    assert (tmp_path / 'published.png').stat().st_size > 10_000


def test_report_unknown_published_name_exits_2_with_one_line(tmp_path, capsys):
    assert report_main(['--published', 'no_such_reading', '--out', str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith('report: published FRF') and '\n' not in err


def test_trial_report_overlays_the_readings(tmp_path):
    from headneck_plant.dynamics import Dynamics
    from headneck_plant.model import default_body_path, load_body
    from headneck_analysis.experiment import write_csv
    from headneck_analysis.linear_loop import LinearMpcController
    from headneck_analysis.simulator import simulate
    from headneck_analysis.synthetic import add_noise, Multisine
    dyn = Dynamics(load_body(default_body_path()))
    ms = Multisine(4.0, periods=2, lines=8, rms=0.5)
    mod = simulate(LinearMpcController(dyn), dyn, ms.samples(0.005)).trial(
        'model', ms.period, ms.excited_frequencies)
    pe = write_csv(add_noise(mod, 20.0, 1), tmp_path / 'exp.csv')
    pm = write_csv(mod, tmp_path / 'mod.csv')
    args = ['--experiment', str(pe), '--model', str(pm), '--label', 'bw4']
    assert report_main(args + ['--out', str(tmp_path / 'plain')]) == 0
    assert report_main(args + ['--published', 'happee2017_b8ec_pitch',
                               '--out', str(tmp_path / 'pub')]) == 0
    md = (tmp_path / 'pub' / 'report.md').read_text()
    assert 'Published readings overlaid' in md and '`happee2017_b8ec_pitch`' in md
    assert 'Published readings' not in (tmp_path / 'plain' / 'report.md').read_text()
    # the overlay adds curves to the pitch figure
    pitch = [(tmp_path / d / 'bw4_pitch.png').read_bytes() for d in ('plain', 'pub')]
    assert pitch[0] != pitch[1]


def test_the_default_weights_respond_with_the_published_magnitude():
    """config/mpc.yaml (the default: weights fitted to the published readings): its
    linearized head pitch and X_RH gains lie within a factor 1.7 of the Happee 2017 readings
    at 0.3, 1, 2.5 and 8 Hz (measured ratios 0.64-1.15), where the paper's weights
    (config/mpc_paper.yaml) are 30-100x too small."""
    from headneck_common.resources import config_path
    from headneck_analysis.published import comparison_rows, load_published, model_frf
    paper = config_path('mpc_paper.yaml', 'headneck_mpc')
    freqs = np.array([0.3, 1.0, 2.5, 8.0])
    readings = load_published('happee2017_b8ec')
    for cfg, low, high in ((None, 1 / 1.7, 1.7), (paper, 0.0, 0.05)):
        rows = [r for r in comparison_rows(readings, model_frf(freqs, mpc_config=cfg), freqs)
                if r['signal'] in ('pitch', 'x_rh')]
        assert {r['signal'] for r in rows} == {'pitch', 'x_rh'}
        for r in rows:
            assert low < r['gain_ratio'] < high, (cfg, r)
