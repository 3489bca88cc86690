"""Full four-bandwidth weight fit on a synthetic experiment, with held-out validation.

Stages (wall time of each is reported):

1. ``experiment``: the synthetic subject. The offline simulator (nonlinear plant + the
   headneck_mpc RtiController, config/mpc.yaml, gravity torque reference) with weights
   :data:`TRUTH` (not the defaults) on the four paper bandwidths ap_0p3_1p2/2p0/4p0/8p0 of
   perturbation_player (``--periods`` multisine periods each, fades included), then 20 dB
   white measurement noise on the four head signals. Trials = the profiles' analysis windows
   (whole periods after the fade-in). Held-out trials: the same four bands with random
   phases (``phases: random``, other seeds), ``--held-out-rms`` amplitude and other noise
   seeds, never shown to the fit.
2. ``ga`` and ``minimax``: headneck_lab.fitting.fit on the linear fast path with the settings
   of config/fit.yaml (five weights; q_upper_pitch fixed at the paper value because a common
   scale of all weights leaves the controller unchanged).
3. ``validate_linear``: VAFs of the fitted weights on the held-out trials, linear fast path
   (the whole profile from rest, then the same window).
4. ``validate_nonlinear``: the same with full nonlinear simulations (plant + RtiController
   with the fitted weights), the confirmation the issue asks for; also on the fitted trials.

Recovered weights are compared with the truth scaled so that q_upper_pitch equals the paper
value (the controller-equivalent member of the truth's scale family). ``vaf_ceiling`` is the
best VAF any model can reach against data with this noise: 100 / (1 + 10^(-SNR/10)) %.

Usage (repository root, development shell; let the machine be quiet)::

    python benchmarks/bench_fit.py [--periods 3] [--workers 2] [--output PATH]

Prints the JSON; the last line printed is the path of the saved JSON (default
bench_results/bench_fit.json under the repository root).
"""

import argparse
from concurrent.futures import ProcessPoolExecutor
import json
import os
from pathlib import Path
import platform
import time
from typing import Any, Dict, List, Sequence, Tuple

import numpy as np
import yaml

from headneck_lab.experiment import Trial
from headneck_lab.fitting import fit, load_fit_settings, scale_invariant
from headneck_lab.linearized import closed_loop, HEAD_SIGNALS, LinearModel, MpcWeights
from headneck_lab.metrics import compare
from headneck_lab.mpc_adapter import default_settings
from headneck_lab.simulator import make_controller, simulate
from headneck_lab.synthetic import add_noise
from headneck_plant.dynamics import Dynamics
from headneck_plant.model import default_body_path, load_body
from headneck_plant.resources import config_path
from perturbation_player.signals import profile_from_dict, profile_path

ROOT = Path(__file__).resolve().parents[1]
DT = 0.005
BANDS = ('ap_0p3_1p2', 'ap_0p3_2p0', 'ap_0p3_4p0', 'ap_0p3_8p0')
"""The paper's four bandwidths (references.md), perturbation_player profiles."""

TRUTH = {'q_lower_pitch': 2e4, 'q_upper_pitch': 3e4, 'qd_lower_pitch': 3e3,
         'qd_upper_pitch': 1e4, 'tau_lower_pitch': 1e2, 'tau_upper_pitch': 2e2}
"""Synthetic subject (ours, as the done-when test): 0.3-1.5 decades from the paper's."""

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
    ctrl = make_controller('rti', dyn, MpcWeights.from_dict(weights))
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


def main(argv: Sequence[str] = ()) -> Path:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--periods', type=int, default=3, help='multisine periods per trial')
    p.add_argument('--held-out-rms', type=float, default=0.7, help='m/s^2, held-out trials')
    p.add_argument('--workers', type=int, default=2)
    p.add_argument('--output', type=Path, default=ROOT / 'bench_results' / 'bench_fit.json')
    args = p.parse_args(list(argv) or None)
    settings = load_fit_settings(config_path('fit.yaml', 'headneck_lab'))
    out: Dict[str, Any] = {'host': platform.node(), 'cpus': os.cpu_count(),
                           'periods': args.periods, 'snr_db': SNR_DB, 'truth': TRUTH,
                           'fit_settings': {k: (list(v) if isinstance(v, tuple) else v)
                                            for k, v in vars(settings).items()},
                           'times_s': {}, 'evaluations': {}}
    times = out['times_s']
    skip = settings.skip_periods
    fit_specs = [(b, args.periods, None, None) for b in BANDS]
    held_specs = [(b, args.periods, 1000 + i, args.held_out_rms) for i, b in enumerate(BANDS)]
    t_all = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as ex:
        t0 = time.perf_counter()
        runs = list(ex.map(_run_nonlinear, [(TRUTH, *s) for s in fit_specs + held_specs]))
        times['experiment'] = time.perf_counter() - t0
        out['truth_fallbacks'] = sum(r['fallbacks'] for r in runs)
        _, fit_trials = _noisy(runs[:4], fit_specs, 10)
        held_clean, held_trials = _noisy(runs[4:], held_specs, 20)

        mpc = default_settings()
        dyn = Dynamics(load_body(default_body_path()))
        t0 = time.perf_counter()
        model = LinearModel(dyn, mpc.dt, mpc.substeps)
        times['linear_model'] = time.perf_counter() - t0
        res = fit(fit_trials, settings, model=model, horizon=mpc.horizon, executor=ex,
                  progress=False, confirm=lambda w, tr: {})
        times['ga'], times['minimax'] = res.times['ga'], res.times['minimax']
        out['evaluations'] = res.evaluations
        fitted = res.weights.as_dict()
        truth_eq = scale_invariant(TRUTH)
        out['weights'] = {k: {'fitted': fitted[k], 'truth_scaled': truth_eq[k],
                              'truth': TRUTH[k], 'start': MpcWeights.from_dict({}).as_dict()[k],
                              'error_decades': float(np.log10(fitted[k] / truth_eq[k]))}
                          for k in TRUTH}
        out['vaf_fit_trials_linear'] = res.vaf_linear

        # held-out, linear fast path: whole profile from rest, same window
        t0 = time.perf_counter()
        cl = closed_loop(model, res.weights, mpc.horizon, settings.torque_reference)
        lin_models = []
        for run, spec, tr in zip(runs[4:], held_specs, held_trials):
            y = cl.simulate_fast(run['d'], outputs=range(len(HEAD_SIGNALS)))
            prof = _profile(*spec)
            lin_models.append(_as_trial(tr.name, run['t'], run['d'],
                                        {k: y[:, i] for i, k in enumerate(HEAD_SIGNALS)},
                                        prof))
        out['vaf_held_out_linear'] = _vafs(held_trials, lin_models, skip)
        times['validate_linear'] = time.perf_counter() - t0

        # nonlinear confirmation: fitted weights, held-out and fitted trials
        t0 = time.perf_counter()
        conf = list(ex.map(_run_nonlinear, [(fitted, *s) for s in held_specs + fit_specs]))
        times['validate_nonlinear'] = time.perf_counter() - t0
        out['confirm_fallbacks'] = sum(r['fallbacks'] for r in conf)
        held_nl, _ = _noisy(conf[:4], held_specs, 0)
        fit_nl, _ = _noisy(conf[4:], fit_specs, 0)
        out['vaf_held_out_nonlinear'] = _vafs(held_trials, held_nl, skip)
        out['vaf_fit_trials_nonlinear'] = _vafs(fit_trials, fit_nl, skip)
        # the same responses against the noise-free truth: how close the model really is
        out['vaf_held_out_nonlinear_vs_clean_truth'] = _vafs(held_clean, held_nl, skip)
    times['total'] = time.perf_counter() - t_all
    out['vaf_ceiling'] = 100.0 / (1.0 + 10 ** (-SNR_DB / 10))
    out['sim_ticks_per_run'] = int(runs[0]['t'].size)
    out['sim_wall_per_run_s'] = float(np.median([r['wall'] for r in runs + conf]))
    worst = {k: min(v[k] for v in out['vaf_held_out_nonlinear'].values())
             for k in HEAD_SIGNALS}
    out['held_out_nonlinear_worst'] = worst
    out['done_when_met'] = bool(worst['x_rh'] >= 95.0 and worst['pitch'] >= 95.0)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(out, indent=2, default=float)
    args.output.write_text(text + '\n', encoding='utf-8')
    print(text)
    print(args.output)
    return args.output


if __name__ == '__main__':
    import sys
    main(sys.argv[1:])
