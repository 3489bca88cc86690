"""Full four-bandwidth weight fit on a synthetic experiment, with held-out validation.

Stages (wall time of each is reported):

1. ``experiment``: the synthetic subject. The offline simulator (nonlinear plant + the
   headneck_mpc RtiController, config/mpc.yaml without its timing, gravity torque reference)
   with weights :data:`TRUTH` (not the defaults) on the four paper bandwidths
   ap_0p3_1p2/2p0/4p0/8p0 of perturbation_player (``--periods`` multisine periods each, fades
   included), then 20 dB white measurement noise on the four head signals. Trials = the
   profiles' analysis windows (whole periods after the fade-in). Held-out trials: the same
   four bands with random phases (``phases: random``, other seeds), ``--held-out-rms``
   amplitude and other noise seeds, never shown to the fit.
2. ``ga`` and ``minimax``: headneck_analysis.fitting.fit on the linear fast path with the settings
   of config/fit.yaml (five weights; q_upper_pitch fixed at the paper value because a common
   scale of all weights leaves the controller unchanged).
3. ``validate_linear``: VAFs of the fitted weights on the held-out trials, linear fast path
   (the whole profile from rest, then the same window).
4. ``validate_nonlinear``: the same with full nonlinear simulations (plant + RtiController
   with the fitted weights), the check that the fast path did not drift; also on the fitted
   trials.

Recovered weights are compared with the truth scaled so that q_upper_pitch equals the paper
value (the controller-equivalent member of the truth's scale family). ``vaf_ceiling`` is the
best VAF any model can reach against data with this noise: 100 / (1 + 10^(-SNR/10)) %.

Two subjects: :data:`TRUTH` (A) and :data:`TRUTH_FAR` (B, one decade from the paper on every
fitted weight); each is fitted and validated on its own; the target is :data:`TARGET_VAF`
against the noise-free truth on both.

Usage (repository root, development shell; let the machine be quiet)::

    python benchmarks/bench_fit.py [--periods 3] [--workers 2] [--truths A B] [--output PATH]
    # reduced budget (smoke test only): --periods 2 --maxiter 2 --popsize 3 --minimax-maxiter 2

Prints the JSON; the last line printed is the path of the saved JSON (default
bench_results/bench_fit.json under the repository root).
"""

from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
import os
from pathlib import Path
import platform
import time
from typing import Any, Dict, List, Sequence, Tuple

import numpy as np
import yaml

import benchlib
from headneck_analysis.experiment import Trial
from headneck_analysis.fitting import fit, load_fit_settings, scale_invariant
from headneck_analysis.linearized import LinearModel, MpcWeights
from headneck_analysis.linear_loop import closed_loop
from headneck_analysis.metrics import compare
from headneck_analysis.mpc_adapter import default_settings
from headneck_analysis.simulator import make_controller, simulate
from headneck_analysis.synthetic import add_noise
from headneck_common.conventions import HEAD_SIGNALS
from headneck_common.resources import config_path
from headneck_plant.dynamics import Dynamics
from headneck_plant.model import default_body_path, load_body
from headneck_plant.neuromuscular import NeuromuscularTiming
from perturbation_player.signals import profile_from_dict, profile_path

DT = 0.005
BANDS = ('ap_0p3_1p2', 'ap_0p3_2p0', 'ap_0p3_4p0', 'ap_0p3_8p0')
"""The paper's four bandwidths (docs/references.md), perturbation_player profiles."""

TRUTH = {'q_lower_pitch': 2e4, 'q_upper_pitch': 3e4, 'qd_lower_pitch': 3e3,
         'qd_upper_pitch': 1e4, 'tau_lower_pitch': 1e2, 'tau_upper_pitch': 2e2}
"""Synthetic subject A (ours, as the done-when test): 0.3-1.5 decades from the paper's."""

TRUTH_FAR = {'q_lower_pitch': 7.4e4, 'q_upper_pitch': 9.5e4, 'qd_lower_pitch': 1.0e3,
             'qd_upper_pitch': 4.6e4, 'tau_lower_pitch': 3.0e1, 'tau_upper_pitch': 9.8e2}
"""Synthetic subject B (ours): every fitted weight exactly 1 decade from the
paper's, alternating up/down (q_upper_pitch at the paper value), inside the fit's search box
(+-1.5 decades); its loop is stable (spectral radius 0.9988) but slow, so the MPC's
second-order terms matter (first-order fast path: far below 97 % pitch VAF)."""

TRUTHS = {'A': TRUTH, 'B': TRUTH_FAR}

TARGET_VAF = 97.0
"""The target: held-out VAF against the noise-free truth, X_RH and pitch, both truths (%)."""

SNR_DB = 20.0
"""Measurement noise (ours): noise RMS 10 % of each signal's RMS."""


def _profile(name: str, periods: int, random_phase_seed: Any = None,
             rms: Any = None) -> Any:
    """A bandwidth profile, optionally with random phases and another RMS."""
    tree = yaml.safe_load(profile_path(name).read_text(encoding='utf-8'))
    tag = name
    for comp in tree['components']:
        if random_phase_seed is not None:
            comp['phases'] = 'random'
            comp['seed'] = int(random_phase_seed)
            tag = f'{name}_held'
        if rms is not None:
            comp['rms'] = float(rms)
    tree['name'] = tag
    return profile_from_dict(tree, tag, str(profile_path(name)), n_periods=periods)


def _window(profile: Any) -> Tuple[int, int]:
    t0, t1 = profile.analysis_window
    return int(round(t0 / DT)), int(round(t1 / DT))


def _as_trial(name: str, t: np.ndarray, d: np.ndarray, sig: Dict[str, np.ndarray],
              profile: Any) -> Trial:
    a, b = _window(profile)
    return Trial(t[a:b].copy(), d[a:b].copy(), {k: v[a:b].copy() for k, v in sig.items()},
                 name, profile.period, profile.excited_frequencies.copy())


def _run_nonlinear(args: Tuple[Dict[str, float], str, int, Any, Any]) -> Dict[str, Any]:
    """One full nonlinear run (plant + RtiController) of a whole profile (worker process)."""
    weights, band, periods, seed, rms = args
    prof = _profile(band, periods, seed, rms)
    dyn = Dynamics(load_body(default_body_path()))
    ctrl = make_controller('rti', dyn, MpcWeights.from_dict(weights),
                           timing=NeuromuscularTiming())      # the fit's model: no timing
    d = prof.samples(DT)
    res = simulate(ctrl, dyn, d)
    if not res.completed:
        raise RuntimeError(f'{band}: nonlinear run stopped at tick {res.stopped_at}')
    return {'t': res.t, 'd': d, 'signals': res.signals, 'wall': res.wall_time,
            'fallbacks': int(ctrl.stats.fallbacks), 'name': prof.name}


def _vafs(trials: Sequence[Trial], models: Sequence[Trial], skip: int
          ) -> Dict[str, Dict[str, float]]:
    return {t.name: compare(t, m, skip).vaf for t, m in zip(trials, models)}


def _noisy(runs: List[Dict[str, Any]], specs: List[Tuple[str, int, Any, Any]], seed0: int
           ) -> Tuple[List[Trial], List[Trial]]:
    clean, noisy = [], []
    for i, (run, (band, periods, ps, rms)) in enumerate(zip(runs, specs)):
        prof = _profile(band, periods, ps, rms)
        tr = _as_trial(run['name'], run['t'], run['d'], run['signals'], prof)
        clean.append(tr)
        noisy.append(add_noise(tr, SNR_DB, seed0 + i))
    return clean, noisy


def _timed_runs(ex: Any, weights: Dict[str, float], specs: List[Tuple[str, int, Any, Any]],
                times: Dict[str, float], key: str) -> List[Dict[str, Any]]:
    """Nonlinear closed loops with ``weights`` on the profiles ``specs`` (in parallel on
    ``ex``); their wall time goes to ``times[key]``."""
    t0 = time.perf_counter()
    runs = list(ex.map(_run_nonlinear, [(weights, *s) for s in specs]))
    times[key] = time.perf_counter() - t0
    return runs


def _fit_truth(truth: Dict[str, float], ex: Any, args: Any, settings: Any) -> Dict[str, Any]:
    """Experiment, fit and validation for one synthetic subject (see the module docstring)."""
    out: Dict[str, Any] = {'truth': truth, 'times_s': {}}
    times = out['times_s']
    skip = settings.skip_periods
    fit_specs = [(b, args.periods, None, None) for b in BANDS]
    held_specs = [(b, args.periods, 1000 + i, args.held_out_rms) for i, b in enumerate(BANDS)]
    runs = _timed_runs(ex, truth, fit_specs + held_specs, times, 'experiment')
    out['truth_fallbacks'] = sum(r['fallbacks'] for r in runs)
    _, fit_trials = _noisy(runs[:4], fit_specs, 10)
    held_clean, held_trials = _noisy(runs[4:], held_specs, 20)

    mpc = default_settings(timed=False)
    dyn = Dynamics(load_body(default_body_path()))
    t0 = time.perf_counter()
    model = LinearModel(dyn, mpc.dt, mpc.substeps)
    times['linear_model'] = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = fit(fit_trials, settings, model=model, executor=ex, progress=False,
              confirm=lambda w, tr: {})
    times['fit'] = time.perf_counter() - t0
    times['ga'], times['minimax'] = res.times['ga'], res.times['minimax']
    out['evaluations'] = res.evaluations
    out['identifiability'] = res.identifiability
    fitted = res.weights.as_dict()
    truth_eq = scale_invariant(truth)
    out['weights'] = {k: {'fitted': fitted[k], 'truth_scaled': truth_eq[k],
                          'truth': truth[k], 'start': MpcWeights.from_dict({}).as_dict()[k],
                          'error_decades': float(np.log10(fitted[k] / truth_eq[k]))}
                      for k in truth}
    out['vaf_fit_trials_fast'] = res.vaf_linear

    # held-out, fast path: whole profile from rest, same window
    t0 = time.perf_counter()
    cl = closed_loop(model, res.weights, mpc.horizon, settings.torque_reference,
                     channels=(0,))
    lin_models = []
    for run, spec, tr in zip(runs[4:], held_specs, held_trials):
        y = cl.simulate_fast(run['d'], outputs=range(len(HEAD_SIGNALS)))
        prof = _profile(*spec)
        lin_models.append(_as_trial(tr.name, run['t'], run['d'],
                                    {k: y[:, i] for i, k in enumerate(HEAD_SIGNALS)}, prof))
    out['vaf_held_out_fast'] = _vafs(held_trials, lin_models, skip)
    times['validate_fast'] = time.perf_counter() - t0

    # nonlinear confirmation: fitted weights, held-out and fitted trials
    conf = _timed_runs(ex, fitted, held_specs + fit_specs, times, 'validate_nonlinear')
    out['confirm_fallbacks'] = sum(r['fallbacks'] for r in conf)
    held_nl, _ = _noisy(conf[:4], held_specs, 0)
    fit_nl, _ = _noisy(conf[4:], fit_specs, 0)
    out['vaf_held_out_nonlinear'] = _vafs(held_trials, held_nl, skip)
    out['vaf_fit_trials_nonlinear'] = _vafs(fit_trials, fit_nl, skip)
    # the fast path checked at the final weights (held-out inputs)
    out['vaf_held_out_fast_vs_nonlinear'] = _vafs(held_nl, lin_models, skip)
    # the same responses against the noise-free truth: how close the model really is
    clean = _vafs(held_clean, held_nl, skip)
    out['vaf_held_out_nonlinear_vs_clean_truth'] = clean
    worst = {k: min(v[k] for v in clean.values()) for k in HEAD_SIGNALS}
    out['held_out_vs_clean_truth_worst'] = worst
    out['target_met'] = bool(worst['x_rh'] >= TARGET_VAF and worst['pitch'] >= TARGET_VAF)
    out['sim_wall_per_run_s'] = float(np.median([r['wall'] for r in runs + conf]))
    return out


def main(argv: Sequence[str] = ()) -> Path:
    p = benchlib.parser(__doc__)
    p.add_argument('--periods', type=int, default=3, help='multisine periods per trial')
    p.add_argument('--held-out-rms', type=float, default=0.7, help='m/s^2, held-out trials')
    p.add_argument('--workers', type=int, default=2)
    p.add_argument('--truths', nargs='+', choices=sorted(TRUTHS), default=sorted(TRUTHS))
    p.add_argument('--maxiter', type=int, help='GA generations (reduced budget; default fit.yaml)')
    p.add_argument('--popsize', type=int, help='GA population multiplier (reduced budget)')
    p.add_argument('--minimax-maxiter', type=int, help='SLSQP iterations (reduced budget)')
    benchlib.add_output(p, 'bench_fit')
    args = p.parse_args(list(argv) or None)
    settings = load_fit_settings(config_path('fit.yaml', 'headneck_analysis'))
    over = {k: v for k, v in (('maxiter', args.maxiter), ('popsize', args.popsize),
                              ('minimax_maxiter', args.minimax_maxiter)) if v is not None}
    settings = replace(settings, confirm=False, **over)
    out: Dict[str, Any] = {'host': platform.node(), 'cpus': os.cpu_count(),
                           'periods': args.periods, 'snr_db': SNR_DB,
                           'fit_settings': {k: (list(v) if isinstance(v, tuple) else v)
                                            for k, v in vars(settings).items()},
                           'target_vaf': TARGET_VAF, 'truths': {}}
    t_all = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as ex:
        for name in args.truths:
            out['truths'][name] = _fit_truth(TRUTHS[name], ex, args, settings)
    out['total_s'] = time.perf_counter() - t_all
    out['vaf_ceiling'] = 100.0 / (1.0 + 10 ** (-SNR_DB / 10))
    out['targets_met'] = all(t['target_met'] for t in out['truths'].values())
    return benchlib.save(out, args.output, default=float)


if __name__ == '__main__':
    import sys
    main(sys.argv[1:])
