"""The fit's settings and its objective on the linearized fast path (ROS-free).

:class:`FitSettings` (config/fit.yaml, section ``fit``) and :class:`FastObjective`: the GA
stage's time-signal cost and the minimax stage's eight FRF objectives of a weight vector
(log10 of the fitted weights), evaluated on the closed loop of the unconstrained linear MPC
(:mod:`headneck_analysis.linearized`). The stages themselves are in
:mod:`headneck_analysis.fitting`, the checks of a result in :mod:`headneck_analysis.fit_checks`.
"""

from concurrent.futures import Executor
from dataclasses import dataclass, fields
import math
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from headneck_analysis.experiment import Trial
from headneck_analysis.linearized import LinearModel, MpcWeights, PAPER_WEIGHTS
from headneck_analysis.linear_loop import closed_loop
from headneck_analysis.timed_loop import timed_closed_loop
from headneck_analysis.metrics import (
    frf, FRF_OBJECTIVES, frf_objectives, normalised_rmse, steady_window)
from headneck_common.conventions import HEAD_SIGNALS
from headneck_common.user_input import load_yaml, UserInputError
from headneck_plant.neuromuscular import NeuromuscularTiming


class FitConfigError(UserInputError):
    """A fit settings file has a bad field; the message names it."""


FAILED = 1e300
"""GA cost of a failed or non-finite evaluation (finite, so differential evolution's
population statistics stay finite; counted as a failure by :func:`is_failure`). An unstable
loop costs inf (a legitimate, checked answer)."""


def is_failure(value: Any) -> bool:
    """True for a failed objective evaluation (NaN or the :data:`FAILED` cost)."""
    v = np.asarray(value, dtype=float)
    return bool(np.any(np.isnan(v)) or np.any(v == FAILED))


GA_OBJECTIVES: Dict[str, str] = {
    'angles': 'RMSE of head pitch rel. trunk (rad), the paper (section 2.3)',
    'signals': 'mean RMSE / std(experiment) of the four head signals (ours)',
}
"""The GA stage objectives (``FitSettings.ga_objective``)."""

FIXED_WEIGHT = 'q_upper_pitch'
"""The weight held at its base (paper) value to remove the common-scale flat direction."""

DEFAULT_PARAMETERS: Tuple[str, ...] = tuple(p for p in PAPER_WEIGHTS if p != FIXED_WEIGHT)
"""The fitted weights: the paper's six pitch weights except :data:`FIXED_WEIGHT`."""

TIMING_PARAMETERS: Tuple[str, ...] = ('activation', 'total_delay')
"""The timing parameters a fit with ``timing`` adds (s, fitted in log10 like the weights)."""
TIMING_BOUNDS: Dict[str, Tuple[float, float]] = {'activation': (0.010, 0.040),
                                                 'total_delay': (0.015, 0.035)}
"""s, their search box (docs/references.md, "Neuromuscular timing": activation 10-40 ms;
total delay = sensory 5-25 ms + :data:`MOTOR_DELAY`)."""
MOTOR_DELAY = 0.010
"""s, the motor delay a timing fit holds (only the total delay is identified: with the
efference copy the split does not change the response; ours 10 ms, an electromechanical delay
of neck muscles)."""


def timing_of(values: Dict[str, float], dt: float) -> NeuromuscularTiming:
    """The timing of fitted ``activation`` and ``total_delay`` (s): the total rounded to
    whole ticks of ``dt``, of which :data:`MOTOR_DELAY` is the motor delay."""
    total = round(values['total_delay'] / dt) * dt
    motor = min(MOTOR_DELAY, total)
    return NeuromuscularTiming(round(total - motor, 9), motor, values['activation'])


def scale_invariant(weights: Dict[str, float], reference: str = FIXED_WEIGHT
                    ) -> Dict[str, float]:
    """``weights`` divided by ``weights[reference]`` times its paper value: the member of the
    (controller-equivalent) family ``c * weights`` with ``reference`` at the paper value."""
    c = PAPER_WEIGHTS[reference] / float(weights[reference])
    return {k: c * float(v) for k, v in weights.items()}


@dataclass(frozen=True)
class FitSettings:
    """Settings of a fit (config/fit.yaml, section ``fit``).

    Attributes:
        parameters: names of the fitted weights (:func:`linearized.weight_names`; a stage
            state weight also sets its terminal weight). Default: the paper's six pitch
            weights but ``q_upper_pitch`` (fixed: module docstring, scale). All six together
            are rejected (the flat direction).
        span_decades: search box = start weight x 10^(+-span) (log10 scale; ours).
        popsize: GA population multiplier (scipy: popsize x number of parameters).
        maxiter: GA generations.
        seed: GA random seed.
        tol: GA relative convergence tolerance (scipy ``tol``).
        minimax_maxiter: SLSQP iterations of the minimax.
        fd_step: forward-difference step of the minimax gradients, in log10 units (ours).
        skip_periods: leading multisine periods left out as transient.
        workers: processes of the default executor.
        confirm: run nonlinear confirmations of the final weights.
        controller: nonlinear confirmation controller, 'rti' or 'linear' (nonlinear plant).
        torque_reference: the MPC's LSQ torque reference, 'gravity' or 'zero' (must match
            the MPC's ``torque_reference``, config/mpc.yaml).
        ga_objective: the GA stage objective, a key of :data:`GA_OBJECTIVES` (default
            ``angles``, the paper's).
        timing: also fit the neuromuscular timing (:data:`TIMING_PARAMETERS` within
            :data:`TIMING_BOUNDS`) on the linear loop with timing
            (:mod:`headneck_analysis.timed_loop`); the confirmation then runs the RTI MPC
            with the fitted timing (controller ``rti`` only).
    """

    parameters: Tuple[str, ...] = DEFAULT_PARAMETERS
    span_decades: float = 1.5
    popsize: int = 8
    maxiter: int = 40
    seed: int = 1
    tol: float = 1e-3
    minimax_maxiter: int = 30
    fd_step: float = 1e-3
    skip_periods: int = 1
    workers: int = 2
    confirm: bool = True
    controller: str = 'rti'
    torque_reference: str = 'gravity'
    ga_objective: str = 'angles'
    timing: bool = False

    def __post_init__(self) -> None:
        names = MpcWeights.from_dict({}).as_dict()
        for p in self.parameters:
            if p not in names:
                raise FitConfigError(f'fit.parameters: unknown weight {p!r}')
        if set(PAPER_WEIGHTS) <= set(self.parameters):
            raise FitConfigError(
                f'fit.parameters: all six pitch weights {sorted(PAPER_WEIGHTS)} are fitted; '
                'scaling them together leaves the controller unchanged (a flat direction): '
                f'fix one, e.g. leave out {FIXED_WEIGHT!r}')
        if self.torque_reference not in ('gravity', 'zero'):
            raise FitConfigError(f"fit.torque_reference: 'gravity' or 'zero', got "
                                 f'{self.torque_reference!r}')
        for name in ('span_decades', 'tol', 'fd_step'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
                raise FitConfigError(f'fit.{name}: must be a number > 0, got {v!r}')
        for name in ('popsize', 'maxiter', 'minimax_maxiter', 'workers'):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise FitConfigError(f'fit.{name}: must be an integer >= 1, got {v!r}')
        if not isinstance(self.skip_periods, int) or self.skip_periods < 0:
            raise FitConfigError(f'fit.skip_periods: integer >= 0, got {self.skip_periods!r}')
        if self.controller not in ('rti', 'linear'):
            raise FitConfigError(f"fit.controller: 'rti' or 'linear', got {self.controller!r}")
        if not isinstance(self.timing, bool):
            raise FitConfigError(f'fit.timing: true or false, got {self.timing!r}')
        if self.timing and self.controller != 'rti':
            raise FitConfigError("fit.timing: the confirmation needs fit.controller 'rti' (the "
                                 'linear controller has no neuromuscular timing)')
        if self.ga_objective not in GA_OBJECTIVES:
            raise FitConfigError(f'fit.ga_objective: one of {", ".join(GA_OBJECTIVES)}, got '
                                 f'{self.ga_objective!r}')


def load_fit_settings(path: Path) -> FitSettings:
    """FitSettings from the ``fit:`` section of a YAML file (unknown keys are errors)."""
    tree = load_yaml(path, FitConfigError)
    if not isinstance(tree, dict) or not isinstance(tree.get('fit'), dict):
        raise FitConfigError(f'{path}: missing top-level mapping "fit"')
    known = {f.name for f in fields(FitSettings)}
    kw: Dict[str, Any] = {}
    for k, v in tree['fit'].items():
        if k not in known:
            raise FitConfigError(f'{path}: fit.{k}: unknown field (known: {sorted(known)})')
        if k == 'parameters' and not isinstance(v, list):
            raise FitConfigError(f'{path}: fit.parameters: expected a list of weight names, '
                                 f'got {v!r}')
        kw[k] = tuple(v) if k == 'parameters' else v
    try:
        return FitSettings(**kw)
    except FitConfigError as exc:
        raise FitConfigError(f'{path}: {exc}') from exc


class FastObjective:
    """Picklable objectives on the linearized closed loop for a set of trials.

    ``theta`` = log10 of the weights ``parameters`` (other weights from ``base``), with
    ``timing`` followed by log10 of :data:`TIMING_PARAMETERS` (s; the loop is then
    :func:`headneck_analysis.timed_loop.timed_closed_loop`, first order); ``ga_objective``
    selects :meth:`time_cost` (:data:`GA_OBJECTIVES`). ``parameters`` (the attribute) names
    every entry of theta.
    """

    def __init__(self, model: LinearModel, base: MpcWeights, horizon: int,
                 parameters: Sequence[str], trials: Sequence[Trial], skip_periods: int,
                 torque_reference: str = 'gravity', ga_objective: str = 'angles',
                 timing: bool = False) -> None:
        if ga_objective not in GA_OBJECTIVES:
            raise FitConfigError(f'ga_objective: one of {", ".join(GA_OBJECTIVES)}, got '
                                 f'{ga_objective!r}')
        self.ga_objective = ga_objective
        self.model = model
        # the perturbation channels the trials use (the second-order terms cover these)
        self.channels = tuple(int(j) for j in np.nonzero(np.any(
            np.vstack([t.d for t in trials]) != 0.0, axis=0))[0])
        self.torque_reference = torque_reference
        self.base = base
        self.horizon = horizon
        self.n_weights = len(parameters)
        self.timed = timing
        self.parameters = tuple(parameters) + (TIMING_PARAMETERS if timing else ())
        self.trials = list(trials)
        self.skip = skip_periods
        self.frf_exp = [frf(t, skip_periods) for t in self.trials]
        self.windows = [steady_window(t, skip_periods) for t in self.trials]

    def weights(self, theta: np.ndarray) -> MpcWeights:
        """Weights of a log10 parameter vector."""
        w = 10.0 ** np.asarray(theta)[:self.n_weights]
        return MpcWeights.from_dict(dict(zip(self.parameters, w)), self.base)

    def timing(self, theta: np.ndarray) -> Optional[NeuromuscularTiming]:
        """The timing of a parameter vector (None without ``timing``)."""
        if not self.timed:
            return None
        values = 10.0 ** np.asarray(theta)[self.n_weights:]
        return timing_of(dict(zip(TIMING_PARAMETERS, values)), self.model.dt)

    def responses(self, theta: np.ndarray) -> Optional[List[Trial]]:
        """Model head signals for every trial, or None if the loop is unstable."""
        timing = self.timing(theta)
        if timing is not None:
            cl = timed_closed_loop(self.model, self.weights(theta), self.horizon, timing,
                                   self.torque_reference)
        else:
            cl = closed_loop(self.model, self.weights(theta), self.horizon,
                             self.torque_reference, channels=self.channels)
        idx = cl.reachable(list(self.channels))
        if np.max(np.abs(np.linalg.eigvals(cl.a[np.ix_(idx, idx)]))) >= 1.0:
            return None
        out = []
        for t in self.trials:
            y = cl.simulate_fast(t.d, outputs=range(len(HEAD_SIGNALS)))
            if not np.all(np.isfinite(y)):
                return None
            out.append(t.with_signals({k: y[:, i] for i, k in enumerate(HEAD_SIGNALS)},
                                      name='fast path'))
        return out

    def time_cost(self, theta: np.ndarray) -> float:
        """GA objective, mean over the trials: ``angles`` the RMSE (rad) of head pitch,
        ``signals`` the normalised RMSE averaged over the head signals (inf: unstable; FAILED:
        non-finite or a failed evaluation; see :func:`is_failure`)."""
        try:
            return self._time_cost(theta)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError):
            return FAILED

    def _time_cost(self, theta: np.ndarray) -> float:
        mods = self.responses(theta)
        if mods is None:
            return float('inf')
        if self.ga_objective == 'angles':
            costs = [float(np.sqrt(np.mean((t.signals['pitch'][a:b] - m.signals['pitch'][a:b])
                                           ** 2)))
                     for t, m, (a, b) in zip(self.trials, mods, self.windows)]
        else:
            costs = [normalised_rmse(t.signals[k][a:b], m.signals[k][a:b])
                     for t, m, (a, b) in zip(self.trials, mods, self.windows)
                     for k in HEAD_SIGNALS]
        c = float(np.mean(costs))
        return c if math.isfinite(c) else FAILED

    def frf_costs(self, theta: np.ndarray) -> np.ndarray:
        """The eight FRF objectives, averaged over the trials (inf: unstable; NaN: a failed
        or non-finite evaluation)."""
        try:
            return self._frf_costs(theta)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError):
            return np.full(len(FRF_OBJECTIVES), np.nan)

    def _frf_costs(self, theta: np.ndarray) -> np.ndarray:
        mods = self.responses(theta)
        if mods is None:
            return np.full(len(FRF_OBJECTIVES), np.inf)
        rows = []
        for m, fe in zip(mods, self.frf_exp):
            fm = frf(m, self.skip)
            o = frf_objectives(fm, fe)
            rows.append([o[k] for k in FRF_OBJECTIVES])
        out = np.mean(np.array(rows), axis=0)
        return np.where(np.isfinite(out), out, np.nan)

    def __call__(self, theta: np.ndarray) -> float:
        return self.time_cost(theta)


def _frf_costs_call(args: Tuple[FastObjective, np.ndarray]) -> np.ndarray:
    obj, theta = args
    return obj.frf_costs(theta)


def _map(executor: Optional[Executor], fn: Any, items: List[Any], workers: int) -> List[Any]:
    if executor is None:
        return [fn(i) for i in items]
    chunk = max(1, len(items) // (2 * workers))
    return list(executor.map(fn, items, chunksize=chunk))
