"""MPC weight fitting to experimental trials: GA on time signals, then FRF minimax.

ROS-free. As the paper (section 2.3): stage 1 a genetic algorithm (scipy's
``differential_evolution``) over log10 of the fitted weights minimising the time-signal
RMSE; stage 2 a gradient-based minimax ("MAX4", like MATLAB's fminimax) over the eight FRF
objectives (:data:`headneck_analysis.metrics.FRF_OBJECTIVES`) from the GA's best, in epigraph
form ``min t s.t. f_i(w) <= t`` with SLSQP and forward-difference gradients.

Both stages run on the LINEARIZED FAST PATH (:mod:`headneck_analysis.linearized`): the closed loop
of the unconstrained linear MPC, simulated from rest over each whole trial by
``scipy.signal.lfilter`` (milliseconds instead of a nonlinear run). The final weights are
then confirmed by full nonlinear simulations (plant + RTI MPC) and both VAF sets reported.

Scale: multiplying every LSQ weight by the same factor multiplies the MPC cost and leaves its
minimiser, i.e. the controller, unchanged (bounds inactive: exactly). Fitting all six pitch
weights would leave that flat direction in the search, so one weight is fixed: the upper
pitch angle weight ``q_upper_pitch`` at the paper value 9.5e4 (our choice: the paper's
largest weight; :data:`FIXED_WEIGHT`), and the other five are fitted relative to it.
:func:`scale_invariant` compares weight sets up to that common factor.

Objectives (per trial, averaged over the trials fitted jointly):
- GA (``ga_objective``, :data:`GA_OBJECTIVES`): ``angles`` (default, the paper's section 2.3:
  RMSE between the model's and the experiment's angle, head pitch rel. trunk, rad) or
  ``signals`` (ours: mean over the four head signals of RMSE / std(experiment)), in the
  steady window.
- minimax: normalised magnitude RMSE and phase RMSE (rad) of the periodic FRFs (metrics).

Parallel evaluation through any ``concurrent.futures.Executor`` (default a
ProcessPoolExecutor of ``workers`` processes); a progress bar; a JSON checkpoint after every
GA generation and after the minimax, from which a run resumes.

Modules: settings and objective in :mod:`headneck_analysis.fit_objective`, the checks of a
result in :mod:`headneck_analysis.fit_checks`, the command in :mod:`headneck_analysis.fit_cli`
(``fit``); this module holds the two stages (:func:`fit`) and re-exports the public names of
the other two.
"""

from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
import json
from pathlib import Path
import time
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np
from scipy import optimize

from headneck_analysis.experiment import Trial
from headneck_analysis.linearized import LinearModel, MpcWeights
from headneck_analysis.metrics import compare, FRF_OBJECTIVES
from headneck_analysis.progress import Progress
from headneck_common.conventions import HEAD_SIGNALS
from headneck_analysis.fit_checks import (  # noqa: F401 (re-exported)
    _vafs_of, confirm_nonlinear, identifiability, identifiability_from_curvature,
    identifiability_table, IDENTIFIABILITY_LOSS, linear_vafs, nonlinear_runs)
from headneck_analysis.fit_objective import (  # noqa: F401 (re-exported)
    _frf_costs_call, _map, DEFAULT_PARAMETERS, FAILED, FastObjective, FIXED_WEIGHT, FitConfigError,
    FitSettings, GA_OBJECTIVES, is_failure, load_fit_settings, scale_invariant, TIMING_BOUNDS,
    TIMING_PARAMETERS)
from headneck_plant.neuromuscular import NeuromuscularTiming, refuse_timing


@dataclass
class FitResult:
    """Outcome of :func:`fit`.

    Attributes:
        parameters: fitted weight names.
        theta_ga, theta: log10 weights after the GA and after the minimax.
        weights: final weights.
        ga_cost: GA objective at theta_ga.
        frf_ga, frf_final: the eight FRF objectives at theta_ga and theta.
        vaf_linear: VAF (%) per trial and signal of the linear fast path, final weights.
        vaf_nonlinear: the same from nonlinear simulations (empty if not confirmed).
        vaf_fast_vs_nonlinear: VAF (%) of the fast path against the nonlinear loop on the
            fitted trials' inputs at the final weights (its faithfulness there).
        identifiability: :func:`identifiability` at the final weights.
        mpc: the MPC settings the fit used (horizon, dt, substeps, torque reference, file).
        timing: the fitted neuromuscular timing (s, ``NeuromuscularTiming.as_dict``), None
            without ``settings.timing``; ``parameters`` and ``theta`` then end with log10 of
            :data:`TIMING_PARAMETERS`.
        times: wall time per stage, s.
        evaluations: objective evaluations per stage; ``ga_failed``, ``minimax_failed``:
            evaluations that failed or were not finite (caught, never used as numbers),
            ``minimax_jacobian_columns_dropped``: gradient columns without two finite values.
    """

    parameters: Tuple[str, ...]
    theta_ga: List[float]
    theta: List[float]
    weights: MpcWeights
    ga_cost: float
    frf_ga: Dict[str, float]
    frf_final: Dict[str, float]
    vaf_linear: Dict[str, Dict[str, float]] = field(default_factory=dict)
    vaf_nonlinear: Dict[str, Dict[str, float]] = field(default_factory=dict)
    vaf_fast_vs_nonlinear: Dict[str, Dict[str, float]] = field(default_factory=dict)
    identifiability: Dict[str, Dict[str, float]] = field(default_factory=dict)
    mpc: Dict[str, Any] = field(default_factory=dict)
    times: Dict[str, float] = field(default_factory=dict)
    evaluations: Dict[str, int] = field(default_factory=dict)
    timing: Optional[Dict[str, float]] = None

    def summary(self) -> Dict[str, Any]:
        """Plain-data summary (JSON/YAML-safe)."""
        out = asdict(self)
        out['weights'] = {p: 10.0 ** t for p, t in zip(self.parameters, self.theta)
                          if p not in TIMING_PARAMETERS}
        return out


def _save(path: Optional[Path], state: Dict[str, Any]) -> None:
    if path is None:
        return
    tmp = path.with_suffix(path.suffix + '.tmp')
    tmp.write_text(json.dumps(state), encoding='utf-8')
    tmp.replace(path)  # atomic: a crash never leaves half a checkpoint


def fit(trials: Sequence[Trial], settings: FitSettings = FitSettings(),
        base: Optional[MpcWeights] = None, model: Optional[LinearModel] = None,
        horizon: Optional[int] = None, executor: Optional[Executor] = None,
        checkpoint: Optional[Path] = None, progress: bool = True,
        confirm: Optional[Any] = None, mpc_config: Optional[Path] = None) -> FitResult:
    """Fit the weights ``settings.parameters`` to ``trials`` jointly (module docstring).

    Args:
        trials: periodic trials at the MPC rate (see :mod:`experiment`).
        base: start/non-fitted weights (default the paper's).
        model: fast-path model (default: the MPC's prediction body with the MPC settings' dt
            and substeps); its dt/substeps must match the MPC settings.
        horizon: MPC horizon (default and normally: the MPC settings').
        executor: parallel map (default: ProcessPoolExecutor(settings.workers); pass any
            concurrent.futures.Executor, e.g. a Dask client's executor).
        checkpoint: JSON file written after every GA generation and the minimax; an existing
            file is resumed from.
        confirm: callable(weights, trials) -> {trial: {signal: VAF}} for the nonlinear
            confirmation (default :func:`confirm_nonlinear` when settings.confirm, which also
            fills ``vaf_fast_vs_nonlinear``).
        mpc_config: MPC settings YAML (default the installed config/mpc.yaml without its
            timing): dt, horizon, substeps, torque reference and body of the controllers the
            fit builds.

    Raises:
        FitConfigError: the model or the fit's torque reference disagrees with the MPC
            settings.
    """
    from headneck_analysis.mpc_adapter import default_settings
    t_start = time.perf_counter()
    mpc = default_settings(mpc_config, timed=False)
    horizon = mpc.horizon if horizon is None else horizon
    if not settings.timing:
        refuse_timing(mpc.timing, str(mpc_config), 'the MPC settings have a timing: section; '
                      'fit the timing with the weights (fit.timing, fit --timing) or start '
                      'from settings without one', FitConfigError)
    if settings.torque_reference != mpc.torque_reference:
        raise FitConfigError(f'fit.torque_reference {settings.torque_reference!r} differs from '
                             f'the MPC settings\' {mpc.torque_reference!r}')
    base = base or MpcWeights.from_dict({})
    if model is None:
        from headneck_mpc.ocp import prediction_dynamics
        model = LinearModel(prediction_dynamics(mpc), mpc.dt, mpc.substeps)
    elif (model.dt, model.substeps) != (mpc.dt, mpc.substeps):
        raise FitConfigError(f'fast-path model dt {model.dt} s / substeps {model.substeps} '
                             f'differ from the MPC settings ({mpc.dt} s, {mpc.substeps})')
    obj = FastObjective(model, base, horizon, settings.parameters, trials,
                        settings.skip_periods, settings.torque_reference, settings.ga_objective,
                        settings.timing)
    start = np.log10([base.as_dict()[p] for p in settings.parameters])
    bounds = [(s - settings.span_decades, s + settings.span_decades) for s in start]
    if settings.timing:
        bounds += [tuple(np.log10(TIMING_BOUNDS[p])) for p in TIMING_PARAMETERS]
    state: Dict[str, Any] = {'stage': 'ga', 'generation': 0}
    if checkpoint is not None and Path(checkpoint).is_file():
        try:
            state = json.loads(Path(checkpoint).read_text(encoding='utf-8'))
        except json.JSONDecodeError as exc:
            raise FitConfigError(f'{checkpoint}:{exc.lineno}: checkpoint is not JSON '
                                 f'({exc.msg})') from None
        if not isinstance(state, dict):
            raise FitConfigError(f'{checkpoint}: checkpoint is not a JSON object')
        if state.get('parameters') != list(obj.parameters):
            raise FitConfigError(f'{checkpoint}: checkpoint is for parameters '
                                 f'{state.get("parameters")}, not {list(obj.parameters)}')
    state['parameters'] = list(obj.parameters)
    own = executor is None
    if own:
        executor = ProcessPoolExecutor(settings.workers)
    times: Dict[str, float] = dict(state.get('times', {}))
    evals: Dict[str, int] = dict(state.get('evaluations', {}))
    try:
        # -- stage 1: GA on time signals ------------------------------------------------------
        if state['stage'] == 'ga':
            t0 = time.perf_counter()
            done = int(state.get('generation', 0))
            remaining = max(settings.maxiter - done, 1)
            init: Any = 'latinhypercube'
            if 'population' in state:
                init = np.clip(np.array(state['population']), [b[0] for b in bounds],
                               [b[1] for b in bounds])
            bar = Progress(remaining, 'GA', progress)

            def callback(intermediate_result: optimize.OptimizeResult) -> None:
                state['generation'] = state.get('generation', 0) + 1
                state['population'] = intermediate_result.population.tolist()
                state['best'] = intermediate_result.x.tolist()
                state['best_cost'] = float(intermediate_result.fun)
                _save(checkpoint, state)
                bar.update(note=f'cost {intermediate_result.fun:.4g}')

            def ga_map(f: Any, xs: Iterable[np.ndarray]) -> List[float]:
                vals = _map(executor, f, list(xs), settings.workers)
                evals['ga_failed'] = evals.get('ga_failed', 0) + sum(map(is_failure, vals))
                return vals

            res = optimize.differential_evolution(
                obj, bounds, popsize=settings.popsize, maxiter=remaining,
                seed=settings.seed + done, tol=settings.tol, init=init, polish=False,
                updating='deferred', callback=callback,
                workers=ga_map)
            bar.close()
            best = res.x if res.fun <= state.get('best_cost', np.inf) else np.array(
                state['best'])
            state.update(stage='minimax', theta_ga=list(map(float, best)),
                         ga_cost=float(obj(best)))
            times['ga'] = times.get('ga', 0.0) + time.perf_counter() - t0
            evals['ga'] = evals.get('ga', 0) + int(res.nfev)
            state['times'], state['evaluations'] = times, evals
            _save(checkpoint, state)
        theta_ga = np.array(state['theta_ga'])

        # -- stage 2: minimax over the eight FRF objectives ------------------------------------
        if state['stage'] == 'minimax':
            t0 = time.perf_counter()
            theta, n_eval = _minimax(obj, theta_ga, bounds, settings, executor, progress)
            state.update(stage='confirm', theta=list(map(float, theta)))
            times['minimax'] = time.perf_counter() - t0
            evals.update(n_eval)
            state['times'], state['evaluations'] = times, evals
            _save(checkpoint, state)
        theta = np.array(state['theta'])
    finally:
        if own:
            executor.shutdown()
    weights = obj.weights(theta)
    timing = obj.timing(theta)
    result = FitResult(obj.parameters, list(map(float, theta_ga)), list(map(float, theta)),
                       weights, float(state['ga_cost']),
                       dict(zip(FRF_OBJECTIVES, map(float, obj.frf_costs(theta_ga)))),
                       dict(zip(FRF_OBJECTIVES, map(float, obj.frf_costs(theta)))),
                       times=times, evaluations=evals,
                       timing=None if timing is None else timing.as_dict())
    result.vaf_linear = linear_vafs(obj, theta, trials)
    result.mpc = {'horizon': horizon, 'dt': mpc.dt, 'substeps': mpc.substeps,
                  'torque_reference': mpc.torque_reference,
                  'config': (str(mpc_config) if mpc_config
                             else 'mpc.yaml (installed), without its timing')}
    t0 = time.perf_counter()
    result.identifiability = identifiability(obj, theta)
    times['identifiability'] = time.perf_counter() - t0
    if confirm is None and settings.confirm:
        t0 = time.perf_counter()
        runs = nonlinear_runs(weights, trials, settings.controller, settings.workers,
                              torque_reference=settings.torque_reference,
                              mpc_config=mpc_config,
                              timing=timing or NeuromuscularTiming())   # the fitted model's
        result.vaf_nonlinear = _vafs_of(trials, runs, settings.skip_periods)
        # the fast path checked at the final weights: its responses against the nonlinear
        # loop's on the same inputs (the fit reports how far its fast path can be trusted)
        mods = obj.responses(theta)
        result.vaf_fast_vs_nonlinear = {
            t.name or f'trial{i}': ({k: float('-inf') for k in HEAD_SIGNALS} if mods is None
                                    else compare(t.with_signals(r), mods[i],
                                                 settings.skip_periods).vaf)
            for i, (t, r) in enumerate(zip(trials, runs))}
        times['confirm'] = time.perf_counter() - t0
    elif confirm is not None:
        t0 = time.perf_counter()
        result.vaf_nonlinear = confirm(weights, trials)
        times['confirm'] = time.perf_counter() - t0
    times['total'] = time.perf_counter() - t_start
    return result


def _minimax(obj: FastObjective, theta0: np.ndarray, bounds: List[Tuple[float, float]],
             settings: FitSettings, executor: Optional[Executor], progress: bool
             ) -> Tuple[np.ndarray, Dict[str, int]]:
    """Epigraph minimax with SLSQP; gradients by parallel forward differences. Returns the
    weights and the evaluation counts (all, failed, Jacobian columns without two finite
    values)."""
    p = theta0.size
    h = settings.fd_step
    cache: Dict[bytes, Tuple[np.ndarray, np.ndarray]] = {}
    count, failed, dropped = [0], [0], [0]
    bar = Progress(settings.minimax_maxiter, 'minimax', progress)

    def evaluate(pts: List[np.ndarray]) -> List[np.ndarray]:
        vals = _map(executor, _frf_costs_call, [(obj, x) for x in pts], settings.workers)
        count[0] += len(pts)
        failed[0] += sum(is_failure(v) for v in vals)
        return vals

    def values_and_jac(theta: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        # Forward differences; a failed/non-finite neighbour is retried backwards, and a
        # column without two finite values is zero (never a NaN in the Jacobian).
        key = np.asarray(theta, dtype=float).tobytes()
        if key not in cache:
            eye = np.eye(p)
            vals = evaluate([theta] + [theta + h * eye[j] for j in range(p)])
            f0 = vals[0]
            jac = np.zeros((f0.size, p))
            if np.all(np.isfinite(f0)):
                bad = [j for j in range(p) if not np.all(np.isfinite(vals[j + 1]))]
                back = dict(zip(bad, evaluate([theta - h * eye[j] for j in bad]))) \
                    if bad else {}
                for j in range(p):
                    if j not in back:
                        jac[:, j] = (vals[j + 1] - f0) / h
                    elif np.all(np.isfinite(back[j])):
                        jac[:, j] = (f0 - back[j]) / h
                    else:
                        dropped[0] += 1
            cache.clear()
            cache[key] = (f0, jac)
        return cache[key]

    f_start, _ = values_and_jac(theta0)
    if not np.all(np.isfinite(f_start)):
        bar.close()
        return theta0, {'minimax': count[0], 'minimax_failed': failed[0],
                        'minimax_jacobian_columns_dropped': dropped[0]}
    z0 = np.append(theta0, f_start.max())

    def cons(z: np.ndarray) -> np.ndarray:
        f, _ = values_and_jac(z[:p])
        return z[p] - np.where(np.isfinite(f), f, 1e6)

    def cons_jac(z: np.ndarray) -> np.ndarray:
        _, jac = values_and_jac(z[:p])
        return np.hstack([-jac, np.ones((jac.shape[0], 1))])

    res = optimize.minimize(
        lambda z: z[p], z0, jac=lambda z: np.append(np.zeros(p), 1.0), method='SLSQP',
        bounds=bounds + [(0.0, None)], constraints=[{'type': 'ineq', 'fun': cons,
                                                     'jac': cons_jac}],
        options={'maxiter': settings.minimax_maxiter, 'ftol': 1e-6},
        callback=lambda z: bar.update(note=f'max {z[p]:.4g}'))
    bar.close()
    theta = np.clip(res.x[:p], [b[0] for b in bounds], [b[1] for b in bounds])
    # Keep the minimax result only if it lowers the largest objective (SLSQP may stop on an
    # infeasible iterate).
    f_end, _ = values_and_jac(theta)
    if not np.max(f_end) <= np.max(f_start):   # False for NaN too
        theta = theta0
    return theta, {'minimax': count[0], 'minimax_failed': failed[0],
                   'minimax_jacobian_columns_dropped': dropped[0]}
