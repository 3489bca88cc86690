"""MPC weights fitted to published FRF readings on the linearized loop (ROS-free).

``fit --published NAME``: the weights whose linearized closed loop (the unconstrained MPC about
upright closed around the linearized plant, bounds inactive: :func:`headneck_analysis.
published.model_frf`'s loop) answers a trunk x acceleration like the readings
(:mod:`headneck_analysis.published`) at the readings' own frequencies, for head pitch and X_RH.

Least squares over log10 of nine pitch weights (:data:`FREE`): five stage weights (the upper
pitch angle weight stays at the paper's 9.5e4: scaling every weight together leaves the MPC
unchanged) and the four terminal weights, which the paper does not publish. Roll and yaw take
the pitch weight of the same joint (ours). Residual per reading point: ln(|H_model| /
|H_published|) and ``phase_weight`` times the wrapped phase difference (rad; zero weight for a
reading whose phase convention is not established, ``phase_usable: no``); an unstable
loop costs a large constant plus its spectral radius, so the search leaves it. The box is the
paper's weights +- ``span_decades``. Search: scipy's ``least_squares`` (trust region reflective,
forward differences) from each start (the MPC settings' weights, the paper's and, with
``global_search``, the best of a seeded differential evolution over the box). The weights
fitted without timing, config/mpc_b8ec_untimed_fit.yaml, are such a fit (docs/science.md,
"Default weights and the magnitude people show"); rerunning it from them returns them
(test_fit_published.py). The default model's weights are fitted with its timing
(:mod:`headneck_analysis.fit_timing`).
"""

from dataclasses import dataclass, field
import math
from pathlib import Path
import time
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from scipy import optimize

from headneck_analysis.linearized import LinearModel, MpcWeights, PAPER_WEIGHTS
from headneck_analysis.published import linear_frf, PublishedFrf, PublishedFrfError
from headneck_analysis.published_compare import wrap_deg
from headneck_common.conventions import HEAD_SIGNALS, JOINT_NAMES

FREE: Tuple[str, ...] = (
    'q_lower_pitch', 'qd_lower_pitch', 'qd_upper_pitch', 'tau_lower_pitch', 'tau_upper_pitch',
    'terminal_q_lower_pitch', 'terminal_q_upper_pitch', 'terminal_qd_lower_pitch',
    'terminal_qd_upper_pitch')
"""The fitted weights (names of :func:`headneck_analysis.linearized.weight_names`)."""

FIT_SIGNALS = ('pitch', 'x_rh')
"""Model head signals fitted: head pitch rel. trunk (rad) and X_RH (m), per m/s^2."""

UNSTABLE_COST = 10.0
"""Residual of every point for an unstable loop (ours: far above a fitted point's ~0.3)."""


@dataclass(frozen=True)
class PublishedFitSettings:
    """Settings of :func:`fit_published`.

    Attributes:
        phase_weight: weight of the phase difference (rad) against the log-gain difference
            (ours: 0.5; the readings' phases are less certain than their gains).
        span_decades: search box = the paper's weights +- this many decades (ours: 4).
        max_nfev: least-squares evaluations per start.
        global_search: run differential evolution over the box first (seeded; ~12 s here),
            whose best is a third start (ours: on; without it the paper's start ends in a
            poor local minimum, gains ~0.1 of the readings).
        popsize, maxiter, seed: differential evolution's settings.
    """

    phase_weight: float = 0.5
    span_decades: float = 4.0
    max_nfev: int = 400
    global_search: bool = True
    popsize: int = 10
    maxiter: int = 60
    seed: int = 1


def _base_value(name: str) -> float:
    """The paper's value of a fitted weight (terminal = stage, the paper gives none)."""
    return PAPER_WEIGHTS[name.replace('terminal_', '')]


def weights_of(theta: Sequence[float], base: Optional[MpcWeights] = None) -> MpcWeights:
    """MpcWeights with the :data:`FREE` weights at 10**theta over ``base`` (default the
    paper's); roll and yaw of each joint take its pitch weight."""
    values: Dict[str, float] = {}
    for name, t in zip(FREE, theta):
        joint = 'lower' if '_lower_' in name else 'upper'
        prefix = name[:name.index(f'_{joint}_pitch')]
        for j in JOINT_NAMES:
            if j.startswith(joint):
                values[f'{prefix}_{j}'] = 10.0 ** float(t)
    return MpcWeights.from_dict(values, base, terminal_follows=False)


def theta_of(weights: MpcWeights) -> np.ndarray:
    """log10 of the :data:`FREE` weights of ``weights``."""
    d = weights.as_dict()
    return np.log10([d[n] for n in FREE])


@dataclass
class PublishedFitResult:
    """Outcome of :func:`fit_published`.

    Attributes:
        weights: the fitted weights.
        cost: 0.5 * sum of squared residuals at the result (and ``start_costs`` per start).
        at_bounds: fitted weights that ended on the search box (not identified values).
        rows: per reading point: condition, signal, frequency (Hz), published and model gain
            (SI per m/s^2), their ratio and phases (deg), ``low_power`` (a low-power line of
            the perturbation) and ``phase_fitted`` (False: the reading's phase is unusable).
        evaluations, seconds: objective evaluations and wall time.
    """

    weights: MpcWeights
    cost: float
    start_costs: Dict[str, float]
    at_bounds: List[str]
    rows: List[Dict[str, float]] = field(default_factory=list)
    evaluations: int = 0
    seconds: float = 0.0


class PublishedObjective:
    """Residuals of a weight vector against the readings (see the module docstring)."""

    def __init__(self, readings: Sequence[PublishedFrf], model: LinearModel, horizon: int,
                 torque_reference: str, phase_weight: float) -> None:
        self.model, self.horizon = model, horizon
        self.torque_reference, self.phase_weight = torque_reference, phase_weight
        used = [(r, sig) for r in readings for sig in r.model_signals if sig in FIT_SIGNALS]
        self.targets: List[Tuple[str, np.ndarray, np.ndarray]] = [
            (sig, r.freqs, r.in_model_units(sig)) for r, sig in used]
        # per target: condition, low-power mask, phase weight (0: phase convention unknown)
        self.flags = [(r.condition, r.low_power, phase_weight * float(r.phase_usable))
                      for r, _ in used]
        if not self.targets:
            raise PublishedFrfError('fit --published: no reading of head pitch or X_RH '
                                    f'(readings: {", ".join(r.name for r in readings)}; '
                                    'head roll: headneck_analysis.fit_lateral)')
        self.freqs = np.unique(np.concatenate([f for _, f, _ in self.targets]))
        self.n = sum(2 * f.size for _, f, _ in self.targets)
        self.evaluations = 0

    def model_frf(self, weights: MpcWeights) -> Optional[np.ndarray]:
        """(len(freqs), signals) first-order FRF (published.linear_frf), or None for an
        unstable loop."""
        try:
            return linear_frf(self.model, weights, self.horizon, self.torque_reference,
                              self.freqs)
        except PublishedFrfError:
            return None

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        self.evaluations += 1
        h = self.model_frf(weights_of(theta))
        if h is None:
            return np.full(self.n, UNSTABLE_COST)
        return self.residuals(h)

    def residuals(self, h: np.ndarray) -> np.ndarray:
        """Residuals (module docstring) of a model FRF ``h`` (:meth:`model_frf`'s)."""
        out = []
        for (sig, f, hp), (_, _, pw) in zip(self.targets, self.flags):
            hm = h[np.searchsorted(self.freqs, f), HEAD_SIGNALS.index(sig)]
            out += [np.log(np.abs(hm) / np.abs(hp)), pw * np.angle(hm / hp)]
        return np.concatenate(out)

    def rows(self, weights: MpcWeights) -> List[Dict[str, float]]:
        """Per reading point: signal, f, published/model gain and phase (see the result)."""
        h = self.model_frf(weights)
        out = []
        for (sig, f, hp), (cond, low, pw) in zip(self.targets, self.flags):
            hm = (h[np.searchsorted(self.freqs, f), HEAD_SIGNALS.index(sig)] if h is not None
                  else np.full(f.size, np.nan))
            for i, fi in enumerate(f):
                out.append({'condition': cond, 'low_power': bool(low[i]),
                            'phase_fitted': pw > 0.0, 'signal': sig, 'frequency_hz': float(fi),
                            'published_gain': float(abs(hp[i])), 'model_gain': float(abs(hm[i])),
                            'gain_ratio': float(abs(hm[i]) / abs(hp[i])),
                            'published_phase_deg': math.degrees(np.angle(hp[i])),
                            'model_phase_deg': math.degrees(np.angle(hm[i]))})
        return out


def search(obj, starts: Dict[str, np.ndarray], lo: np.ndarray, hi: np.ndarray,
           settings: PublishedFitSettings) -> Tuple[optimize.OptimizeResult, Dict[str, float]]:
    """The fits' search: with ``settings.global_search`` a seeded differential evolution over
    the box [lo, hi] adds its best as the start 'global'; then bounded least squares of the
    residuals ``obj(theta)`` from every start. (The best result, the cost per start.)"""
    starts = dict(starts)
    if settings.global_search:
        inner = 1e-9 * (hi - lo)
        de = optimize.differential_evolution(
            lambda th: 0.5 * float(np.sum(obj(th) ** 2)), list(zip(lo, hi)),
            popsize=settings.popsize, maxiter=settings.maxiter, seed=settings.seed,
            polish=False, tol=1e-8)
        starts['global'] = np.clip(de.x, lo + inner, hi - inner)
    best, costs = None, {}
    for label, th in starts.items():
        res = optimize.least_squares(obj, th, bounds=(lo, hi), diff_step=1e-3,
                                     max_nfev=settings.max_nfev)
        costs[label] = float(res.cost)
        if best is None or res.cost < best.cost:
            best = res
    return best, costs


def fit_published(readings: Sequence[PublishedFrf], model: LinearModel, horizon: int,
                  torque_reference: str, start: Optional[MpcWeights] = None,
                  settings: PublishedFitSettings = PublishedFitSettings()) -> PublishedFitResult:
    """Fit the :data:`FREE` weights to ``readings`` (module docstring).

    Args:
        readings: published FRF readings (head pitch and X_RH ones are used).
        model: the linearized plant and prediction model (body, dt, substeps).
        horizon, torque_reference: the MPC's (as in its settings).
        start: a start besides the paper's weights (e.g. the MPC settings' weights).
        settings: search settings.
    """
    t0 = time.perf_counter()
    obj = PublishedObjective(readings, model, horizon, torque_reference, settings.phase_weight)
    mid = np.log10([_base_value(n) for n in FREE])
    lo, hi = mid - settings.span_decades, mid + settings.span_decades
    inner = 1e-9 * (hi - lo)
    starts = {'paper': mid}
    if start is not None:
        starts['start'] = np.clip(theta_of(start), lo + inner, hi - inner)
    best, costs = search(obj, starts, lo, hi, settings)
    weights = weights_of(best.x)
    at_bounds = [n for n, t, a, b in zip(FREE, best.x, lo, hi)
                 if min(t - a, b - t) < 1e-3]
    return PublishedFitResult(weights, float(best.cost), costs, at_bounds, obj.rows(weights),
                              obj.evaluations, time.perf_counter() - t0)


def fit_model(mpc_config: Optional[Path] = None, body: Optional[Path] = None,
              timing_ok: bool = False) -> Tuple[object, object, LinearModel]:
    """(MPC settings of ``mpc_config`` (default mpc.yaml without its timing, with the weights
    fitted without timing: the start of every fit), the Dynamics of ``body`` (default the
    settings'), their LinearModel at the settings' dt and substeps): what every
    ``fit --published`` variant fits on. A ``mpc_config`` with a ``timing:`` section is
    refused unless ``timing_ok`` (a fit without timing would not fit the controller it
    describes)."""
    from headneck_analysis.mpc_adapter import default_settings
    from headneck_plant.dynamics import Dynamics
    from headneck_plant.neuromuscular import refuse_timing
    from headneck_plant.model import load_body
    mpc = default_settings(mpc_config, timed=False)
    if not timing_ok:
        refuse_timing(mpc.timing, str(mpc_config), 'the settings have a timing: section; fit '
                      'the timing with the weights (--timing) or start from settings without '
                      'one')
    if body is not None:
        dyn = Dynamics(load_body(body))
    else:
        from headneck_mpc.ocp import prediction_dynamics
        dyn = prediction_dynamics(mpc)
    return mpc, dyn, LinearModel(dyn, mpc.dt, mpc.substeps)


def run(readings: Sequence[PublishedFrf], out: Path, mpc_config: Optional[Path] = None,
        body: Optional[Path] = None, settings: PublishedFitSettings = PublishedFitSettings()
        ) -> Tuple[PublishedFitResult, List[str]]:
    """The ``fit --published`` command's work: fit over the MPC settings of ``mpc_config``
    (default mpc.yaml without its timing; its weights, fitted without timing, are a start) and
    the body ``body`` (default the settings'),
    write the weights YAML ``out`` and ``<out>.fit.json``; returns the result and its summary
    lines."""
    import json
    from headneck_analysis.mpc_adapter import weights_from_settings, write_weights_yaml
    mpc, _, model = fit_model(mpc_config, body)
    res = fit_published(readings, model, mpc.horizon, mpc.torque_reference,
                        weights_from_settings(mpc), settings)
    used = [r.name for r in readings if set(r.model_signals) & set(FIT_SIGNALS)]
    lines = [f'fitted to the published readings {", ".join(used)} '
             f'(linearized loop, bounds inactive; head pitch and X_RH)',
             f'body: {body or mpc.body_file}; MPC settings: {mpc_config or "mpc.yaml"} (dt '
             f'{mpc.dt}, horizon {mpc.horizon}, torque reference {mpc.torque_reference})',
             f'cost {res.cost:.4g} (per start: {json.dumps(res.start_costs)}), '
             f'{res.evaluations} evaluations, {res.seconds:.1f} s',
             'weights at the search bounds (not identified): '
             f'{", ".join(res.at_bounds) or "none"}',
             'gain model/published per point (condition signal f Hz: ratio, phase '
             'model-published deg):']
    for r in res.rows:
        dph = wrap_deg(r['model_phase_deg'] - r['published_phase_deg'])
        lines.append(f'  {r["condition"]} {r["signal"]} {r["frequency_hz"]:.3g}: '
                     f'{r["gain_ratio"]:.3g}, {dph:+.0f}'
                     + (' (phase not fitted)' if not r['phase_fitted'] else '')
                     + (' (low-power line)' if r['low_power'] else ''))
    write_weights_yaml(res.weights, out, 'headneck fit --published result\n' + '\n'.join(lines))
    summary = out.with_suffix('.fit.json')
    summary.write_text(json.dumps({
        'readings': used, 'body': str(body or mpc.body_file),
        'weights': {k: v for k, v in res.weights.as_dict().items()}, 'cost': res.cost,
        'start_costs': res.start_costs, 'at_bounds': res.at_bounds, 'rows': res.rows,
        'evaluations': res.evaluations, 'seconds': res.seconds,
        'settings': settings.__dict__}, indent=1), encoding='utf-8')
    return res, lines + [f'wrote {out}, {summary}']
