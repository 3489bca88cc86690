"""Neuromuscular timing fitted with the MPC weights to published FRF readings (ROS-free).

``fit --published NAME --timing``: as :mod:`headneck_analysis.fit_published` (the same nine
weights, residuals, phase weight and readings), on the linear loop with timing
(:func:`headneck_analysis.timed_loop.timed_closed_loop`), with the activation time constant
tau_act and the total delay tau_s + tau_m as further parameters.

Identifiability: with the controller's efference copy only the total delay shapes the
response (the command acting at tick j is planned from what was sensed at j - n_s - n_m;
test_timed_loop.py shows it), so the fit searches the total over whole ticks and splits it
with the motor delay fixed at ``TimingFitSettings.motor_delay``. A delay of the trunk's sensed
motion of its own (``vestibular_delays``, ``fit --vestibular-delays``) is a second total,
tau_v + tau_m, tried with each. Per pair of delays one bounded least-squares search over
(log10 weights, tau_act) from each start; the best pair wins.
"""

from dataclasses import dataclass, field, replace
import math
import time
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
from scipy import optimize

from headneck_analysis.fit_published import (
    FREE, PublishedFitSettings, PublishedObjective, theta_of, UNSTABLE_COST, weights_of)
from headneck_analysis.linearized import LinearModel, MpcWeights
from headneck_analysis.published import PublishedFrf
from headneck_analysis.timed_loop import timed_closed_loop
from headneck_plant.neuromuscular import NeuromuscularTiming


@dataclass(frozen=True)
class TimingFitSettings:
    """Settings of :func:`fit_timing` (ranges from docs/references.md, "Neuromuscular timing").

    Attributes:
        sensory_delays: s, the sensory delays tried (whole ticks; ours 5-25 ms).
        vestibular_delays: s, the delays of the trunk's sensed motion tried with each (whole
            ticks; 0: the sensory delay, the default and only value).
        motor_delay: s, the motor delay (fixed: only the total is identified; ours 10 ms,
            an electromechanical delay of neck muscles).
        activation: s, (lower, upper) bounds of tau_act (ours 10-40 ms).
        activation_starts: s, the starts of tau_act per search.
        span_decades: the weights' box: the start +- this many decades.
        fit_weights: False keeps the start weights (only tau_act and the delay are fitted).
        phase_weight, max_nfev: as :class:`PublishedFitSettings`.
    """

    sensory_delays: Tuple[float, ...] = (0.005, 0.010, 0.015, 0.020, 0.025)
    vestibular_delays: Tuple[float, ...] = (0.0,)
    motor_delay: float = 0.010
    activation: Tuple[float, float] = (0.010, 0.040)
    activation_starts: Tuple[float, ...] = (0.015, 0.030)
    span_decades: float = 3.0
    fit_weights: bool = True
    phase_weight: float = PublishedFitSettings.phase_weight
    max_nfev: int = 150


def vestibular_grid(ms: Optional[Sequence[float]]) -> Tuple[float, ...]:
    """The ``vestibular_delays`` (s) of :class:`TimingFitSettings` for ``fit
    --vestibular-delays MS ...``: 0 (the joint state's delay) and each given one, checked
    (whole ticks of 5 ms, 5-100 ms; UserInputError naming the option)."""
    from headneck_common.conventions import TICK_DT
    from headneck_common.user_input import UserInputError
    from headneck_plant.neuromuscular import MAX_DELAY
    out = [0.0]
    for v in ms or ():
        ticks = v * 1e-3 / TICK_DT
        if not (math.isfinite(v) and 0.0 < v * 1e-3 <= MAX_DELAY
                and abs(ticks - round(ticks)) < 1e-9):
            raise UserInputError(f'--vestibular-delays: {v:g} ms: need whole ticks of '
                                 f'{1e3 * TICK_DT:g} ms in (0, {1e3 * MAX_DELAY:g}] ms')
        out.append(round(ticks) * TICK_DT)
    return tuple(dict.fromkeys(out))


@dataclass
class TimingFitResult:
    """Outcome of :func:`fit_timing`.

    Attributes:
        weights, timing: the best fit.
        cost: 0.5 sum of squared residuals at the best fit; ``cost_by_delay``: the best cost
            per total delay (ms; ", vestibular T": with the sensed trunk motion's total T,
            tau_v + tau_m); ``delay_free_cost``: the start weights without timing.
        rows: per reading point as :meth:`PublishedObjective.rows`.
        at_bounds: parameters that ended on their search box.
        evaluations, seconds: objective evaluations and wall time.
    """

    weights: MpcWeights
    timing: NeuromuscularTiming
    cost: float
    cost_by_delay: Dict[str, float]
    delay_free_cost: float
    rows: List[Dict[str, float]] = field(default_factory=list)
    at_bounds: List[str] = field(default_factory=list)
    evaluations: int = 0
    seconds: float = 0.0


class TimedObjective(PublishedObjective):
    """Residuals of theta = [log10 FREE weights, tau_act (s)] with fixed delays; with
    ``fixed_weights`` theta = [tau_act] and the weights are those."""

    def __init__(self, readings: Sequence[PublishedFrf], model: LinearModel, horizon: int,
                 torque_reference: str, phase_weight: float,
                 timing: NeuromuscularTiming, fixed_weights: Optional[MpcWeights] = None
                 ) -> None:
        super().__init__(readings, model, horizon, torque_reference, phase_weight)
        self.timing = timing
        self.fixed = None if fixed_weights is None else theta_of(fixed_weights)
        self.base: Optional[MpcWeights] = fixed_weights

    def weights(self, theta: np.ndarray) -> MpcWeights:
        """The weights of theta's weight part over :attr:`base`."""
        return weights_of(theta, self.base)

    def model_frf(self, weights: MpcWeights) -> Optional[np.ndarray]:
        cl = timed_closed_loop(self.model, weights, self.horizon, self.timing,
                               self.torque_reference)
        idx = cl.reachable([0])
        if np.max(np.abs(np.linalg.eigvals(cl.a[np.ix_(idx, idx)]))) >= 1.0:
            return None
        return cl.frf(self.freqs, 0)

    def with_activation(self, tau_act: float) -> None:
        """Set tau_act (s) of the timing."""
        self.timing = replace(self.timing, activation=float(tau_act))

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        self.with_activation(theta[-1])
        self.evaluations += 1
        h = self.model_frf(self.weights(theta[:-1] if self.fixed is None else self.fixed))
        if h is None:
            return np.full(self.n, UNSTABLE_COST)
        return self.residuals(h)


def fit_timing(readings: Sequence[PublishedFrf], model: LinearModel, horizon: int,
               torque_reference: str, start: MpcWeights,
               settings: TimingFitSettings = TimingFitSettings(),
               progress: Optional[Callable[[str], None]] = None) -> TimingFitResult:
    """Fit the weights, tau_act and the total delay to ``readings`` (module docstring)."""
    t0 = time.perf_counter()
    base = PublishedObjective(readings, model, horizon, torque_reference,
                              settings.phase_weight)
    delay_free = 0.5 * float(np.sum(base(theta_of(start)) ** 2))
    mid = theta_of(start) if settings.fit_weights else np.zeros(0)
    fixed = None if settings.fit_weights else start
    lo = np.r_[mid - settings.span_decades, settings.activation[0]]
    hi = np.r_[mid + settings.span_decades, settings.activation[1]]
    best: Optional[Tuple[float, np.ndarray, NeuromuscularTiming]] = None
    by_delay: Dict[str, float] = {}
    evaluations = 0
    for tau_s, tau_v in [(s, v) for s in settings.sensory_delays
                         for v in settings.vestibular_delays if v == 0 or abs(v - s) > 1e-12]:
        timing = NeuromuscularTiming(tau_s, settings.motor_delay, settings.activation[0],
                                     vestibular_delay=tau_v)
        obj = TimedObjective(readings, model, horizon, torque_reference,
                             settings.phase_weight, timing, fixed)
        obj.base = start
        key = f'{1e3 * (tau_s + settings.motor_delay):.0f}' + (      # the two totals
            f', vestibular {1e3 * (tau_v + settings.motor_delay):.0f}' if tau_v else '')
        for tau0 in settings.activation_starts:
            th0 = np.clip(np.r_[mid, tau0], lo + 1e-9, hi - 1e-9)
            res = optimize.least_squares(obj, th0, bounds=(lo, hi), diff_step=1e-3,
                                         max_nfev=settings.max_nfev)
            by_delay[key] = min(by_delay.get(key, math.inf), float(res.cost))
            if best is None or res.cost < best[0]:
                best = (float(res.cost), res.x.copy(),
                        replace(timing, activation=float(res.x[-1])))
        evaluations += obj.evaluations
        if progress is not None:
            progress(f'total delay {key} ms: cost {by_delay[key]:.4g}')
    assert best is not None
    cost, theta, timing = best
    weights = weights_of(theta[:-1], start) if settings.fit_weights else start
    obj = TimedObjective(readings, model, horizon, torque_reference, settings.phase_weight,
                         timing)
    names = (list(FREE) if settings.fit_weights else []) + ['activation']
    at_bounds = [n for n, t, a, b in zip(names, theta, lo, hi)
                 if min(t - a, b - t) < 1e-3 * (b - a)]
    return TimingFitResult(weights, timing, cost, by_delay, delay_free, obj.rows(weights),
                           at_bounds, evaluations, time.perf_counter() - t0)


def table_lines(rows: Sequence[Dict[str, float]]) -> List[str]:
    """The per-point table: condition, signal, f (low-power lines marked), gain ratio
    model/published, phase model - published (deg; '(not fitted)' where the reading's phase
    convention is not established)."""
    out = ['| condition | signal | f, Hz | gain model/published | phase model - published, deg |',
           '|---|---|---|---|---|']
    for r in rows:
        dph = (r['model_phase_deg'] - r['published_phase_deg'] + 180.0) % 360.0 - 180.0
        mark = ' (low-power line)' if r.get('low_power') else ''
        fitted = '' if r.get('phase_fitted', True) else ' (not fitted)'
        out.append(f'| {r.get("condition", "")} | {r["signal"]} | {r["frequency_hz"]:.3g}{mark} | '
                   f'{r["gain_ratio"]:.3g} | {dph:+.0f}{fitted} |')
    return out


def run(readings: Sequence[PublishedFrf], out, mpc_config=None, body=None,
        settings: TimingFitSettings = TimingFitSettings(), quiet: bool = False,
        confirm: bool = True) -> Tuple[TimingFitResult, List[str]]:
    """The ``fit --published NAME --timing`` command's work: fit over the MPC settings of
    ``mpc_config`` (default mpc.yaml; its weights are the start) and ``body``; write the weights
    YAML ``out`` (with a ``timing:`` section, s) and ``<out>.fit.json``; with ``confirm``, run
    ``out`` in the nonlinear loop (:func:`headneck_analysis.timing_confirm.confirm`); the
    result and its summary lines."""
    import json
    import sys
    from pathlib import Path
    import yaml
    from headneck_analysis.fit_published import fit_model
    from headneck_analysis.mpc_adapter import weights_from_settings, write_weights_yaml
    out = Path(out)
    mpc, _, model = fit_model(mpc_config, body, timing_ok=True)

    def say(line: str) -> None:
        if not quiet:
            print(f'fit: {line}', file=sys.stderr, flush=True)

    pairs = sum(1 for s in settings.sensory_delays for v in settings.vestibular_delays
                if v == 0 or abs(v - s) > 1e-12)
    say(f'{pairs} pairs of delays x {len(settings.activation_starts)} starts (about 1 s each)')
    res = fit_timing(readings, model, mpc.horizon, mpc.torque_reference,
                     weights_from_settings(mpc), settings, say)
    t = res.timing
    lines = [f'fitted to the published readings {", ".join(r.name for r in readings)} with '
             'neuromuscular timing (linearized loop, efference copy, bounds inactive)',
             f'timing: sensory delay {1e3 * t.sensory_delay:.0f} ms, motor delay '
             f'{1e3 * t.motor_delay:.0f} ms (fixed: only the totals with it are identified), '
             f'activation {1e3 * t.activation:.1f} ms' + (
                 f', trunk motion (vestibular) delay {1e3 * t.vestibular_delay:.0f} ms'
                 if t.vestibular_delay else ''),
             f'cost {res.cost:.4g} (start weights without timing: {res.delay_free_cost:.4g}); '
             f'best cost per total delay (ms): {json.dumps(res.cost_by_delay)}',
             f'at the search bounds (not identified): {", ".join(res.at_bounds) or "none"}',
             f'{res.evaluations} evaluations, {res.seconds:.1f} s'] + table_lines(res.rows)
    write_weights_yaml(res.weights, out, 'headneck fit --published --timing result\n'
                       + '\n'.join(lines))
    with out.open('a', encoding='utf-8') as fh:
        fh.write(yaml.safe_dump({'timing': {k: round(v, 6) for k, v in t.as_dict().items()}},
                                sort_keys=False))
    summary = out.with_suffix('.fit.json')
    summary.write_text(json.dumps({
        'readings': [r.name for r in readings], 'weights': res.weights.as_dict(),
        'timing_s': t.as_dict(), 'cost': res.cost, 'delay_free_cost': res.delay_free_cost,
        'cost_by_total_delay_ms': res.cost_by_delay, 'at_bounds': res.at_bounds,
        'rows': res.rows, 'evaluations': res.evaluations, 'seconds': res.seconds},
        indent=1), encoding='utf-8')
    if confirm:
        from headneck_analysis.timing_confirm import confirm as confirm_nonlinear
        say('nonlinear confirmation (the first run compiles the timed MPC: about 1.5 min)')
        lines += confirm_nonlinear(out, readings, body)
    return res, lines + [f'wrote {out}, {summary}']
