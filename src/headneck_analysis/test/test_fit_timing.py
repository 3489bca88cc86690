"""fit --published --timing: the timing of readings made by the timed model comes back."""

import numpy as np
import pytest

from headneck_analysis.fit_timing import fit_timing, table_lines, TimingFitSettings
from headneck_analysis.linearized import default_weights, LinearModel
from headneck_analysis.published import PublishedFrf
from headneck_analysis.timed_loop import timed_closed_loop
from headneck_common.conventions import HEAD_SIGNALS
from headneck_plant.dynamics import Dynamics
from headneck_plant.model import default_body_path, load_body
from headneck_plant.neuromuscular import NeuromuscularTiming

pytestmark = pytest.mark.unit

FREQS = np.array([0.31, 0.78, 1.11, 2.48, 5.52, 7.95])


@pytest.fixture(scope='module')
def model():
    return LinearModel(Dynamics(load_body(default_body_path())))


def _readings(model, timing, weights=None):
    h = timed_closed_loop(model, weights or default_weights(), 25, timing).frf(FREQS)
    out = []
    for sig, unit in (('pitch', 'rad/m'), ('x_rh', 'm/m')):
        hh = h[:, HEAD_SIGNALS.index(sig)]
        out.append(PublishedFrf(name=f'synthetic_{sig}', signal=sig, freqs=FREQS,
                                gain=np.abs(hh), phase_deg=np.degrees(np.angle(hh)),
                                gain_unit=unit, output_derivative=0, input_derivative=2,
                                condition='synthetic', low_power_hz=(0.31,)))
    return out


def test_recovers_total_delay_and_activation(model):
    truth = NeuromuscularTiming(sensory_delay=0.015, motor_delay=0.01, activation=0.016)
    settings = TimingFitSettings(sensory_delays=(0.005, 0.015, 0.025), activation_starts=(0.015,),
                                 fit_weights=False, max_nfev=30)
    res = fit_timing(_readings(model, truth), model, 25, 'gravity', default_weights(), settings)
    assert res.timing.sensory_delay == pytest.approx(0.015)
    assert res.timing.activation == pytest.approx(0.016, abs=1e-5)
    assert res.cost < 1e-8 and res.delay_free_cost > 1e-3
    # the wrong delays cannot reach the readings
    assert min(res.cost_by_delay['15'], res.cost_by_delay['35']) > 100 * res.cost
    assert res.weights == default_weights() and res.at_bounds == []
    lines = table_lines(res.rows)
    assert len(lines) == 2 + 2 * FREQS.size and '(low-power line)' in lines[2]


def test_free_weights_reach_readings_of_other_weights(model):
    from dataclasses import replace
    truth = NeuromuscularTiming(sensory_delay=0.01, motor_delay=0.01, activation=0.018)
    other = replace(default_weights(), control=tuple(0.7 * w for w in default_weights().control))
    cl = timed_closed_loop(model, other, 25, truth)
    idx = cl.reachable([0])
    assert np.max(np.abs(np.linalg.eigvals(cl.a[np.ix_(idx, idx)]))) < 0.99   # a stable truth
    readings = _readings(model, truth, other)
    settings = TimingFitSettings(sensory_delays=(0.01,), activation_starts=(0.018,),
                                 span_decades=1.0, max_nfev=10)
    free = fit_timing(readings, model, 25, 'gravity', default_weights(), settings)
    fixed = fit_timing(readings, model, 25, 'gravity', default_weights(),
                       replace(settings, fit_weights=False))
    assert free.cost < 0.5 * fixed.cost


def test_run_writes_weights_with_their_timing_that_the_mpc_loads(tmp_path):
    import json
    from headneck_analysis import fit_timing
    from headneck_analysis.published import load_published
    from headneck_mpc.settings import load_mpc_settings
    import yaml
    out = tmp_path / 'timed.yaml'
    settings = TimingFitSettings(sensory_delays=(0.01,), activation_starts=(0.015,),
                                 fit_weights=False, max_nfev=3)
    res, lines = fit_timing.run(load_published('B8EC'), out, settings=settings, quiet=True,
                                confirm=False)
    tree = yaml.safe_load(out.read_text(encoding='utf-8'))
    assert tree['timing']['sensory_delay'] == pytest.approx(0.01)
    assert tree['timing']['activation'] == pytest.approx(res.timing.activation, abs=1e-6)
    summary = json.loads(out.with_suffix('.fit.json').read_text(encoding='utf-8'))
    assert summary['timing_s'] == res.timing.as_dict() and len(summary['rows']) == 12
    assert any('(low-power line)' in line for line in lines)
    timing = load_mpc_settings(out).timing     # the MPC runs with the fitted timing
    assert timing.sensory_delay == pytest.approx(0.01)
    assert timing.activation == pytest.approx(res.timing.activation, abs=1e-6)


def test_recovers_a_vestibular_delay_of_its_own(model):
    truth = NeuromuscularTiming(sensory_delay=0.015, motor_delay=0.01, activation=0.02,
                                vestibular_delay=0.005)
    settings = TimingFitSettings(sensory_delays=(0.005, 0.015), activation_starts=(0.02,),
                                 vestibular_delays=(0.0, 0.005), fit_weights=False, max_nfev=30)
    res = fit_timing(_readings(model, truth), model, 25, 'gravity', default_weights(), settings)
    assert (res.timing.sensory_delay, res.timing.vestibular_delay) == pytest.approx(
        (0.015, 0.005))
    assert res.cost < 1e-8 and res.cost == min(res.cost_by_delay.values())
    # the same joint-state delay without a vestibular one of its own cannot reach them; 5 ms
    # with 5 ms is one delay (tried once)
    assert res.cost_by_delay['25'] > 100 * res.cost
    assert sorted(res.cost_by_delay) == ['15', '25', '25, vestibular 15']   # the totals


def test_vestibular_grid_takes_whole_ticks_only():
    from headneck_analysis.fit_timing import vestibular_grid
    from headneck_common.user_input import UserInputError
    assert vestibular_grid(None) == (0.0,)
    assert vestibular_grid([5, 10.0, 5]) == pytest.approx((0.0, 0.005, 0.01))
    for bad in (7, 0, -5, 150, float('nan')):
        with pytest.raises(UserInputError, match='--vestibular-delays'):
            vestibular_grid([bad])


def test_fit_refuses_vestibular_delays_without_a_timed_published_fit(tmp_path, capsys):
    from headneck_analysis.fit_cli import main
    assert main(['--published', 'B8EC', '--vestibular-delays', '5',
                 '--out', str(tmp_path / 'w.yaml')]) == 2
    assert 'goes with --published and --timing' in capsys.readouterr().err
    assert not (tmp_path / 'w.yaml').exists()


def test_published_report_takes_the_timing_of_the_weights_file(tmp_path):
    # report --published --weights FILE: a timing: section in FILE is the model's timing
    from headneck_analysis.published import load_published
    from headneck_analysis.report import published_report
    from headneck_common.resources import config_path
    timed = config_path('mpc.yaml', 'headneck_mpc')
    untimed = tmp_path / 'untimed.yaml'
    untimed.write_text(timed.read_text().split('\ntiming:')[0] + '\n')   # its weights only
    readings = load_published('B8EC')

    def ratio_at_8hz(weights):
        text = published_report(readings, tmp_path / weights.stem, weights=weights).read_text()
        row = [r for r in text.splitlines() if '| head pitch' in r and '| 7.95 |' in r][0]
        return float(row.split('|')[7])

    assert ratio_at_8hz(timed) == pytest.approx(1.04, abs=0.01)    # the fit's own table
    assert abs(ratio_at_8hz(untimed) - 1.04) > 0.1


def test_shipped_timed_fits_run_in_the_nonlinear_loop_as_fitted():
    # config/mpc_b8ec_timing_fit.yaml (fit --published B8EC --timing) in the offline loop of
    # the stack (nonlinear RTI MPC with timing, nonlinear plant with its motor path) through
    # the B8 multisine: its FRF against the linear timed loop the fit used, at all 155 lines.
    # Measured: |gain ratio - 1| <= 0.023, |phase| <= 1.1 deg (the 0.8 m/s^2 rms multisine
    # is not small-signal); limits 0.05 and 3 deg (ours). The vestibular fit (the trunk's
    # motion sensed 10 ms sooner than the joint state): 0.025 and 1.2 deg.
    from headneck_analysis.published import load_published
    from headneck_analysis.timing_confirm import confirm
    from headneck_common.resources import config_path
    for name in ('mpc_b8ec_timing_fit.yaml', 'mpc.yaml'):
        _check_confirmation(confirm(config_path(name, 'headneck_mpc'), load_published('B8EC')))


def _check_confirmation(lines):
    import re
    m = re.search(r'\|gain ratio - 1\| <= ([0-9.]+), \|phase difference\| <= ([0-9.]+) deg',
                  lines[0])
    assert m, lines
    assert float(m.group(1)) < 0.05 and float(m.group(2)) < 3.0, lines[0]
    rows = [line for line in lines if line.startswith('| pitch |') or line.startswith('| x_rh |')]
    assert len(rows) == 12


def test_the_default_weights_and_timing_are_the_timed_fit(model):
    # config/mpc.yaml is fit --published B8EC --timing --vestibular-delays 5 (its header),
    # rounded to 4 digits: the same fit at its best pair of delays, from the untimed weights
    # (the fit's start), returns its timing, the weights the readings identify and its cost.
    from headneck_analysis.mpc_adapter import weights_from_settings
    from headneck_analysis.published import load_published
    from headneck_mpc.settings import MpcSettings
    settings = TimingFitSettings(sensory_delays=(0.015,), vestibular_delays=(0.005,))
    res = fit_timing(load_published('B8EC'), model, 25, 'gravity', default_weights(), settings)
    shipped = MpcSettings()
    for name, v in shipped.timing.as_dict().items():
        assert getattr(res.timing, name) == pytest.approx(v, abs=1e-6), name
    assert res.cost == pytest.approx(0.2784, abs=5e-4)
    got, want = res.weights.as_dict(), weights_from_settings(shipped).as_dict()
    for name in ('q_lower_pitch', 'qd_lower_pitch', 'tau_lower_pitch', 'tau_upper_pitch'):
        assert got[name] == pytest.approx(want[name], rel=1e-3), name
