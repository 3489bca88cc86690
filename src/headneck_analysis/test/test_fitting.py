"""Done-when check (CI-sized): fit synthetic weights from noisy simulated trials.

The synthetic 'experiment': the nonlinear plant closed by the linear MPC (gravity torque
reference, clipped to +-20 N m) with weights different from the defaults, 20 dB measurement
noise, the four bandwidths. The fit (reduced GA + minimax on the linear fast path, five
weights, q_upper_pitch fixed) is validated on held-out trials that were not fitted: other
multisine realisations (random phases), another amplitude and other noise, simulated
nonlinearly with the fitted weights.
"""

import math

import numpy as np
import pytest

from headneck_plant.dynamics import Dynamics
from headneck_plant.model import default_body_path, load_body
from headneck_analysis.fitting import (
    confirm_nonlinear, DEFAULT_PARAMETERS, fit, FitConfigError, FitSettings, FIXED_WEIGHT,
    identifiability_from_curvature, load_fit_settings, scale_invariant)
from headneck_analysis.linearized import LinearModel, LinearMpcSpec, MpcWeights, PAPER_WEIGHTS
from headneck_analysis.linear_loop import closed_loop, LinearMpcController
from headneck_analysis.mpc_adapter import load_weights_yaml, write_weights_yaml
from headneck_analysis.simulator import simulate
from headneck_analysis.synthetic import Multisine, PAPER_BANDS, synthetic_trial

pytestmark = pytest.mark.unit

TRUTH = {'q_lower_pitch': 2e4, 'q_upper_pitch': 3e4, 'qd_lower_pitch': 3e3,
         'qd_upper_pitch': 1e4, 'tau_lower_pitch': 1e2, 'tau_upper_pitch': 2e2}
"""Synthetic subject (ours): every weight 0.3-1.5 decades away from the paper's."""

SNR_DB = 20.0
"""Measurement noise (ours): noise RMS = 10 % of the signal RMS, so even the true model
reaches only VAF = 100 / (1 + 0.01) = 99.0 % against the noisy data."""


@pytest.fixture(scope='module')
def setup():
    dyn = Dynamics(load_body(default_body_path()))
    model = LinearModel(dyn)
    ctrl = LinearMpcController(dyn, LinearMpcSpec(weights=MpcWeights.from_dict(TRUTH)),
                               tau_max=20.0, model=model)

    def run(d):
        return simulate(ctrl, dyn, d).trial()

    fit_trials = [synthetic_trial(Multisine(f, periods=2, rms=0.5, name=f'bw{f}'), run,
                                  SNR_DB, 10 + i) for i, f in enumerate(PAPER_BANDS)]
    held_out = [synthetic_trial(Multisine(f, periods=2, rms=0.7, name=f'held{f}',
                                          phase_seed=100 + i), run, SNR_DB, 20 + i)
                for i, f in enumerate(PAPER_BANDS)]
    return dyn, model, fit_trials, held_out


@pytest.mark.timeout(240)
def test_fit_recovers_vaf_on_held_out_trials(setup, tmp_path):
    dyn, model, fit_trials, held_out = setup
    settings = FitSettings(popsize=8, maxiter=25, minimax_maxiter=10, span_decades=1.5,
                           workers=2, confirm=False)
    assert FIXED_WEIGHT not in settings.parameters
    ckpt = tmp_path / 'fit.json'
    res = fit(fit_trials, settings, model=model, checkpoint=ckpt, progress=False)
    assert ckpt.is_file()
    # The minimax must not worsen the largest FRF objective it minimises.
    assert max(res.frf_final.values()) <= max(res.frf_ga.values()) + 1e-12
    assert res.weights.as_dict()[FIXED_WEIGHT] == PAPER_WEIGHTS[FIXED_WEIGHT]
    path = write_weights_yaml(res.weights, tmp_path / 'w.yaml', 'test')
    w = load_weights_yaml(path)
    assert np.allclose(w.state, res.weights.state)
    # The held-out trials were not fitted (other phases, amplitude and noise).
    assert not {t.name for t in fit_trials} & {t.name for t in held_out}
    assert not np.allclose(fit_trials[0].d, held_out[0].d)
    vafs = confirm_nonlinear(w, held_out, controller='linear', workers=1)
    ceiling = 100.0 / (1.0 + 10 ** (-SNR_DB / 10))
    for name, v in vafs.items():  # the fit's acceptance: >= 95 % on held-out trials
        assert v['x_rh'] >= 95.0, (name, v)
        assert v['pitch'] >= 95.0, (name, v)
        # sanity: nobody beats the noise (0.5 % margin: variance estimate of 2 periods)
        assert max(v.values()) <= ceiling + 0.5, (name, v)


def test_all_six_pitch_weights_are_rejected_as_a_flat_direction():
    with pytest.raises(FitConfigError, match='flat direction'):
        FitSettings(parameters=tuple(PAPER_WEIGHTS))
    assert set(DEFAULT_PARAMETERS) == set(PAPER_WEIGHTS) - {FIXED_WEIGHT}


def test_common_weight_scale_leaves_the_linear_loop_unchanged(setup):
    # Why one weight is fixed: c * weights gives the same controller (gains equal to 1e-9
    # relative, round-off of the Riccati recursion).
    _, model, _, _ = setup
    w = MpcWeights.from_dict(TRUTH)
    w2 = MpcWeights.from_dict(scale_invariant(TRUTH))
    assert not np.allclose(w.state[:12], w2.state[:12])
    a, b = closed_loop(model, w, 25), closed_loop(model, w2, 25)
    pitch = [0, 3, 6, 9]   # the pitch columns of K (roll/yaw weights are not scaled)
    assert np.allclose(a.k[:, pitch], b.k[:, pitch], rtol=0, atol=1e-9 * np.abs(a.k).max())


def test_checkpoint_resume_skips_done_stages(setup, tmp_path):
    _, model, fit_trials, _ = setup
    settings = FitSettings(popsize=3, maxiter=2, minimax_maxiter=2, confirm=False, workers=1)
    ckpt = tmp_path / 'fit.json'
    first = fit(fit_trials[:1], settings, model=model, checkpoint=ckpt, progress=False,
                executor=None)
    again = fit(fit_trials[:1], settings, model=model, checkpoint=ckpt, progress=False)
    assert again.theta == first.theta
    assert 'ga' not in again.times or again.times['ga'] == first.times['ga']


def test_fit_yaml_loads():
    from headneck_common.resources import config_path
    s = load_fit_settings(config_path('fit.yaml', 'headneck_analysis'))
    assert set(s.parameters) == set(TRUTH) - {FIXED_WEIGHT}
    assert s.torque_reference == 'gravity'


def test_fit_takes_horizon_and_dt_from_the_mpc_config(setup, tmp_path, monkeypatch):
    # The fit builds its controllers from the MPC settings file, not from built-in horizon,
    # dt and substeps (here horizon 12, substeps 2).
    from headneck_common.resources import config_path
    import headneck_analysis.fit_objective as fit_objective
    import headneck_analysis.fitting as fitting
    text = config_path('mpc.yaml', 'headneck_mpc').read_text(encoding='utf-8')
    text = text.split('\ntiming:')[0] + '\n'      # the fit without --timing: no timing
    text = text.replace('horizon: 25', 'horizon: 12').replace('substeps: 1', 'substeps: 2')
    assert 'horizon: 12' in text and 'substeps: 2' in text
    cfg = tmp_path / 'mpc.yaml'
    cfg.write_text(text, encoding='utf-8')
    seen = []
    real = fit_objective.closed_loop

    def spy(model, weights, horizon, *args, **kw):
        seen.append((horizon, model.dt, model.substeps))
        return real(model, weights, horizon, *args, **kw)

    monkeypatch.setattr(fit_objective, 'closed_loop', spy)
    _, _, fit_trials, _ = setup
    settings = FitSettings(popsize=2, maxiter=1, minimax_maxiter=1, confirm=False, workers=1)
    res = fitting.fit(fit_trials[:1], settings, mpc_config=cfg, progress=False,
                      executor=None)
    assert seen and set(seen) == {(12, 0.005, 2)}
    assert res.mpc['horizon'] == 12 and res.mpc['substeps'] == 2


class _HalfNanObjective:
    """Stand-in FRF objective: a smooth bowl at theta = (0.3, -0.2), NaN for theta[1] > 0.05
    (a failing region inside the box, next to the optimum's path)."""

    def frf_costs(self, theta):
        from headneck_analysis.metrics import FRF_OBJECTIVES
        theta = np.asarray(theta, dtype=float)
        if theta[1] > 0.05:
            return np.full(len(FRF_OBJECTIVES), np.nan)
        base = (theta[0] - 0.3) ** 2 + (theta[1] + 0.2) ** 2
        return np.array([base + 0.01 * i for i in range(len(FRF_OBJECTIVES))])


def test_minimax_counts_nan_evaluations_and_keeps_them_out_of_the_jacobian():
    import warnings
    from headneck_analysis.fitting import _minimax
    settings = FitSettings(minimax_maxiter=20, fd_step=1e-3, workers=1)
    theta0 = np.array([0.0, 0.05 - 0.5e-3])   # forward step in theta[1] lands in the NaN region
    with warnings.catch_warnings():
        warnings.simplefilter('error', RuntimeWarning)   # e.g. numpy's 'invalid value' warning
        theta, counts = _minimax(_HalfNanObjective(), theta0, [(-1.0, 1.0), (-1.0, 1.0)],
                                 settings, None, False)
    assert counts['minimax_failed'] >= 1
    assert np.all(np.isfinite(theta))
    assert theta[1] <= 0.05
    # it still moved towards the optimum (the NaN column was replaced by a backward step)
    assert abs(theta[0] - 0.3) < 0.05 and abs(theta[1] + 0.2) < 0.05, theta


def test_failed_fast_evaluations_are_caught_and_flagged(setup, monkeypatch):
    from headneck_analysis.fitting import FastObjective, is_failure
    _, model, fit_trials, _ = setup
    obj = FastObjective(model, MpcWeights.from_dict({}), 25, DEFAULT_PARAMETERS,
                        fit_trials[:1], 1)

    def boom(theta):
        raise np.linalg.LinAlgError('singular')

    monkeypatch.setattr(obj, 'responses', boom)
    theta = np.log10([PAPER_WEIGHTS[p] for p in DEFAULT_PARAMETERS])
    assert is_failure(obj.time_cost(theta))
    assert is_failure(obj.frf_costs(theta))
    assert not is_failure(float('inf'))   # an unstable loop is an answer, not a failure


def test_ga_objective_angles_is_the_default_and_sees_only_the_angle():
    # The paper's GA minimises the RMSE of the angles; 'signals' (ours) the mean
    # normalised RMSE of all four head signals. A wrong head x must not move 'angles'.
    from headneck_analysis.experiment import Trial
    from headneck_analysis.fitting import FastObjective, GA_OBJECTIVES
    from headneck_analysis.synthetic import Multisine
    assert FitSettings().ga_objective == 'angles' and set(GA_OBJECTIVES) == {'angles', 'signals'}
    with pytest.raises(FitConfigError, match='ga_objective'):
        FitSettings(ga_objective='pitch_only')
    model = LinearModel(Dynamics(load_body(default_body_path())))
    prof = Multisine(2.0, periods=2, lines=8, name='ga')
    d = prof.samples(0.005)
    t = np.arange(d.shape[0]) * 0.005
    rng = np.random.default_rng(3)
    placeholder = Trial(t, d, {k: rng.normal(size=t.size) for k in
                               ('x_rh', 'v_rh', 'pitch', 'pitch_rate')}, 'ga', prof.period,
                        prof.excited_frequencies)
    theta = np.log10([TRUTH[p] for p in DEFAULT_PARAMETERS])
    base = MpcWeights.from_dict(TRUTH)
    truth = FastObjective(model, base, 25, DEFAULT_PARAMETERS, [placeholder], 1).responses(
        theta)[0]
    bad_x = truth.with_signals({**truth.signals, 'x_rh': truth.signals['x_rh'] + 0.01})
    bad_pitch = truth.with_signals({**truth.signals, 'pitch': truth.signals['pitch'] + 0.01})

    def cost(trial, kind):
        return FastObjective(model, base, 25, DEFAULT_PARAMETERS, [trial], 1,
                             ga_objective=kind).time_cost(theta)

    assert cost(truth, 'angles') < 1e-12 and cost(truth, 'signals') < 1e-9
    assert cost(bad_x, 'angles') < 1e-12           # head x does not enter the paper's GA
    assert cost(bad_x, 'signals') > 0.05
    assert cost(bad_pitch, 'angles') == pytest.approx(0.01, rel=1e-6)   # RMSE in rad


def test_identifiability_of_a_known_quadratic_flat_direction_and_indefinite_estimate():
    # V = V0 - 0.5 d' C d with C = diag(4, 0) rotated: weight 0 and 1 move together freely
    # along (1, 1)/sqrt(2); weight 2 is determined alone.
    names = ['a', 'b', 'c']
    r = np.array([[1.0, 1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 0.0, np.sqrt(2.0)]]) / np.sqrt(2.0)
    curv = r.T @ np.diag([0.0, 4.0, 9.0]) @ r
    table = identifiability_from_curvature(names, np.zeros(3), 99.0, curv, [0.0] * 3, 0.1)
    assert math.isinf(table['a']['marginal_decades'])
    assert math.isinf(table['b']['marginal_decades'])
    assert table['c']['marginal_decades'] == pytest.approx(math.sqrt(2 * 0.1 / 9.0))
    assert table['a']['conditional_decades'] == pytest.approx(math.sqrt(2 * 0.1 / 2.0))
    # an indefinite finite-difference estimate (a negative eigenvalue): projected, so the
    # marginal is never below the conditional (it was: 1.02 against 1.47 in a fit)
    noisy = np.array([[2.0, 1.9, 0.0], [1.9, 1.0, 0.0], [0.0, 0.0, 3.0]])
    table = identifiability_from_curvature(names, np.zeros(3), 99.0, noisy, [0.5, 0, 0], 0.1)
    for name in names:
        assert table[name]['marginal_decades'] >= table[name]['conditional_decades'] - 1e-12
    assert table['a']['slope_pct_per_decade'] == 0.5


@pytest.mark.timeout(300)
def test_fit_bounds_from_data_writes_eq1_bounds_and_confirms_with_them(
        setup, tmp_path, capsys):
    # `fit --bounds-from-data`: the pitch bounds of both joints = the fitted trials' min/max
    # head pitch and pitch rate (the paper's Eq. 1), in the output weights YAML and in the MPC
    # settings the nonlinear confirmation ran with (<out>.mpc.yaml, loadable)
    from headneck_analysis.experiment import write_csv
    from headneck_analysis.fit_cli import main
    from headneck_mpc.ocp import load_mpc_settings, PITCH_JOINTS
    import yaml
    _, _, fit_trials, _ = setup
    trial = fit_trials[0]
    csv = write_csv(trial, tmp_path / 'bw.csv')
    cfg = tmp_path / 'fit.yaml'
    cfg.write_text(yaml.safe_dump({'fit': {
        'popsize': 2, 'maxiter': 1, 'minimax_maxiter': 1, 'workers': 1, 'confirm': True}}),
        encoding='utf-8')
    out = tmp_path / 'w.yaml'
    assert main(['--trials', str(csv), '--config', str(cfg), '--out', str(out), '--quiet',
                 '--bounds-from-data']) == 0
    from headneck_analysis.experiment import read_csv
    read = read_csv(csv)
    want_q = [float(np.min(read.signals['pitch'])), float(np.max(read.signals['pitch']))]
    want_qd = [float(np.min(read.signals['pitch_rate'])),
               float(np.max(read.signals['pitch_rate']))]
    written = yaml.safe_load(out.read_text(encoding='utf-8'))['mpc']
    assert written['pitch_bounds'] == 'data'
    assert written['data_pitch'] == pytest.approx(want_q, rel=1e-12)
    assert written['data_pitch_rate'] == pytest.approx(want_qd, rel=1e-12)
    mpc = load_mpc_settings(out.with_suffix('.mpc.yaml'))
    lo, hi = mpc.state_bounds()
    for j in PITCH_JOINTS:
        assert (lo[j], hi[j]) == pytest.approx(tuple(want_q), rel=1e-12)
        assert (lo[6 + j], hi[6 + j]) == pytest.approx(tuple(want_qd), rel=1e-12)
    load_mpc_settings(out)          # the output itself is a valid MPC settings file
    text = capsys.readouterr().out
    assert 'pitch bounds: {"pitch_bounds": "data"' in text and 'VAF nonlinear' in text
