"""``fit --published``: weights fitted to the published FRF readings on the linearized loop
(headneck_analysis.fit_published). The weights of config/mpc_b8ec_untimed_fit.yaml (the
delay-free default) are such a fit."""

from dataclasses import replace
import json

import numpy as np
import pytest
import yaml

from headneck_analysis.fit_cli import main as fit_main
from headneck_analysis.fit_published import (
    FREE, fit_published, PublishedFitSettings, theta_of, weights_of)
from headneck_analysis.linearized import LinearModel, paper_weights
from headneck_analysis.mpc_adapter import weights_from_settings
from headneck_analysis.published import load_published
from headneck_mpc.ocp import load_mpc_settings, prediction_dynamics
from headneck_mpc.settings import untimed_settings

pytestmark = pytest.mark.unit

IDENTIFIED = ('q_lower_pitch', 'qd_lower_pitch', 'tau_lower_pitch')
"""Weights the readings pin down (the others move freely along flat directions or sit on the
search bounds: see the fit's at_bounds and docs/science.md)."""


@pytest.fixture(scope='module')
def problem():
    s = untimed_settings()
    return load_published('happee2017_b8ec'), LinearModel(prediction_dynamics(s)), s


def test_weights_of_sets_roll_and_yaw_with_pitch_and_round_trips():
    theta = np.arange(len(FREE), dtype=float) * 0.1 + 1.0
    w = weights_of(theta).as_dict()
    assert w['q_lower_roll'] == w['q_lower_pitch'] == w['q_lower_yaw'] == 10.0
    assert w['terminal_qd_upper_yaw'] == w['terminal_qd_upper_pitch'] == 10.0 ** 1.8
    assert w['q_upper_pitch'] == paper_weights().as_dict()['q_upper_pitch']   # held
    np.testing.assert_allclose(theta_of(weights_of(theta)), theta, rtol=1e-12)


def test_the_untimed_weights_are_a_fit_to_the_readings(problem):
    readings, model, s = problem
    start = weights_from_settings(s)
    res = fit_published(readings, model, s.horizon, s.torque_reference, start,
                        replace(PublishedFitSettings(), global_search=False))
    assert res.start_costs['start'] <= res.start_costs['paper']
    assert res.cost == pytest.approx(res.start_costs['start'])
    assert res.cost < 0.6                   # measured 0.560 (12 points, log gain + phase)
    got, want = res.weights.as_dict(), start.as_dict()
    for name in IDENTIFIED:                 # the fit stays where the untimed fit is
        assert got[name] == pytest.approx(want[name], rel=0.05), name
    ratios = [r['gain_ratio'] for r in res.rows]
    assert len(ratios) == 12 and 1 / 1.7 < min(ratios) and max(ratios) < 1.7, ratios


@pytest.mark.timeout(240)
def test_a_global_search_from_the_paper_finds_the_published_magnitude(problem):
    # from the paper's weights alone the local search stalls at gains ~0.1 of the readings;
    # the seeded differential evolution reaches the default's cost (measured 0.560 and 0.562)
    readings, model, s = problem
    local = fit_published(readings, model, s.horizon, s.torque_reference, None,
                          replace(PublishedFitSettings(), global_search=False))
    assert local.cost > 10.0
    res = fit_published(readings, model, s.horizon, s.torque_reference, None,
                        PublishedFitSettings(popsize=8, maxiter=30))
    assert res.cost < 0.7, res.start_costs
    ratios = [r['gain_ratio'] for r in res.rows]
    assert 1 / 1.7 < min(ratios) and max(ratios) < 1.7, ratios


def test_fit_published_command_writes_loadable_weights(tmp_path, capsys):
    out = tmp_path / 'w.yaml'
    assert fit_main(['--published', 'happee2017_b8ec', '--no-global', '--out', str(out)]) == 0
    s = load_mpc_settings(out)              # a valid MPC settings file
    assert s.w_q[0] == pytest.approx(untimed_settings().w_q[0], rel=0.05)
    summary = json.loads(out.with_suffix('.fit.json').read_text())
    assert summary['cost'] < 0.6 and len(summary['rows']) == 12
    text = capsys.readouterr().out
    assert 'pitch 0.306:' in text and 'weights at the search bounds' in text
    header = [line for line in out.read_text().splitlines() if line.startswith('#')]
    assert any('gain model/published' in line for line in header)
    assert 'mpc' in yaml.safe_load(out.read_text())


@pytest.mark.parametrize('argv, needle', [
    (['--published', 'no_such_reading'], 'published FRF'),
    (['--trials', 'x.csv', '--body', 'b.yaml'],
     '--body and --no-global go with --published'),
])
def test_fit_published_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, needle):
    assert fit_main(argv + ['--out', str(tmp_path / 'w.yaml')]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and '\n' not in err
    assert not (tmp_path / 'w.yaml').exists()
