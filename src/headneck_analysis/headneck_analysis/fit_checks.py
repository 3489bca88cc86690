"""Checks of a fitted weight set (ROS-free): identifiability and nonlinear confirmation.

:func:`identifiability`: how far each fitted weight can move for a small VAF loss of the
fast path (the fit's ``<out>.identifiability.csv``); :func:`confirm_nonlinear`: VAFs of full
nonlinear simulations (plant + RTI MPC) with the fitted weights, the check that the fast path
did not drift off the model.
"""

from concurrent.futures import Executor, ProcessPoolExecutor
import math
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from headneck_analysis.experiment import Trial
from headneck_analysis.fit_objective import _map, FastObjective
from headneck_analysis.linearized import MpcWeights
from headneck_analysis.metrics import compare
from headneck_common.conventions import HEAD_SIGNALS
from headneck_plant.neuromuscular import NeuromuscularTiming


IDENTIFIABILITY_LOSS = 0.1
"""VAF loss (percentage points of the mean VAF over trials and head signals) the
identifiability table is computed for."""


def identifiability(obj: FastObjective, theta: np.ndarray, loss: float = IDENTIFIABILITY_LOSS,
                    step: float = 0.05) -> Dict[str, Dict[str, float]]:
    """How far each fitted weight can move for a ``loss`` (percentage points) drop in the mean
    VAF of the fast path at ``theta``.

    The mean VAF V(theta) (theta = log10 weights) is expanded to second order by central
    differences with ``step`` (log10 units): V(theta + delta) ~ V0 - 0.5 delta' C delta. Per
    weight: ``conditional`` = sqrt(2 loss / C_ii) (the others held at the fit), ``marginal`` =
    sqrt(2 loss (C^+)_ii) (the others re-optimised: the profile of a quadratic; inf along a
    direction in which the VAF does not fall), C first made positive semi-definite
    (:func:`identifiability_from_curvature`). Both in decades and as factors 10^delta. Large
    values: the data do not determine that weight. Evaluation failures give NaN entries.
    """
    p = theta.size

    def mean_vaf(th: np.ndarray) -> float:
        vafs = linear_vafs(obj, th, obj.trials)
        v = [x for row in vafs.values() for x in row.values()]
        return float(np.mean(v))

    eye = np.eye(p) * step
    v0 = mean_vaf(theta)
    curv = np.zeros((p, p))
    plus = [mean_vaf(theta + eye[i]) for i in range(p)]
    minus = [mean_vaf(theta - eye[i]) for i in range(p)]
    slope = [(plus[i] - minus[i]) / (2.0 * step) for i in range(p)]
    for i in range(p):
        curv[i, i] = -(plus[i] + minus[i] - 2.0 * v0) / step ** 2
        for j in range(i + 1, p):
            vpp = mean_vaf(theta + eye[i] + eye[j])
            vmm = mean_vaf(theta - eye[i] - eye[j])
            # V_ij from the second difference along e_i + e_j: d2 = V_ii + V_jj + 2 V_ij
            d2 = (vpp + vmm - 2.0 * v0) / step ** 2
            curv[i, j] = curv[j, i] = -0.5 * (d2 + curv[i, i] + curv[j, j])
    return identifiability_from_curvature(obj.parameters, theta, v0, curv, slope, loss)


def identifiability_from_curvature(names: Sequence[str], theta: np.ndarray, v0: float,
                                   curv: np.ndarray, slope: Sequence[float],
                                   loss: float = IDENTIFIABILITY_LOSS
                                   ) -> Dict[str, Dict[str, float]]:
    """The table of :func:`identifiability` from the curvature ``curv`` (= minus the Hessian of
    the mean VAF in log10 weights, percentage points per decade^2) and the slopes.

    The fit optimises the minimax FRF objectives, not the mean VAF, so ``curv`` need not be
    positive semi-definite at the fit (a finite-difference estimate of a surface that is not
    at its maximum): it is projected onto the PSD cone first (eigenvalues below ``1e-9`` of the
    largest set to zero); ``conditional`` = sqrt(2 loss / c_ii) of the projection (never wider
    than the raw estimate's). ``marginal`` is then infinite when the weight's axis has a component
    (> 1e-6) in the null space of the projection (a direction along which the VAF does not
    fall), else sqrt(2 loss (C^+)_ii) >= ``conditional``. ``slope`` (percentage points per
    decade) says how far the point is from stationary.
    """
    p = len(names)
    curv = np.nan_to_num(0.5 * (curv + curv.T), nan=0.0)
    lam, vec = np.linalg.eigh(curv)
    lam_max = max(float(lam.max()), 0.0)
    keep = lam > 1e-9 * lam_max if lam_max > 0.0 else np.zeros(p, dtype=bool)
    null = vec[:, ~keep]
    cov = (vec[:, keep] / lam[keep]) @ vec[:, keep].T
    out: Dict[str, Dict[str, float]] = {}
    for i, name in enumerate(names):
        c_ii = float(vec[i, keep] ** 2 @ lam[keep]) if keep.any() else 0.0
        cond = math.sqrt(2.0 * loss / c_ii) if c_ii > 0.0 else math.inf
        flat = null.shape[1] > 0 and float(np.linalg.norm(null[i, :])) > 1e-6
        marg = math.inf if flat or cov[i, i] <= 0.0 else math.sqrt(2.0 * loss * cov[i, i])
        out[name] = {'value': float(10.0 ** theta[i]), 'conditional_decades': cond,
                     'marginal_decades': marg,
                     'conditional_factor': 10.0 ** cond if math.isfinite(cond) else math.inf,
                     'marginal_factor': 10.0 ** marg if math.isfinite(marg) else math.inf,
                     'slope_pct_per_decade': float(slope[i])}
    out['_mean_vaf'] = {'value': v0}
    return out


def identifiability_table(table: Dict[str, Dict[str, float]]) -> str:
    """The identifiability table as aligned text (one row per weight)."""
    rows = [f'{"weight":<18}{"fitted":>11}{"x/÷ alone":>12}{"x/÷ others refit":>18}'
            f'   (for a {IDENTIFIABILITY_LOSS:g} % VAF loss)']
    for name, r in table.items():
        if name.startswith('_'):
            continue
        rows.append(f'{name:<18}{r["value"]:>11.4g}{r["conditional_factor"]:>12.3g}'
                    f'{r["marginal_factor"]:>18.3g}')
    return '\n'.join(rows)


def linear_vafs(obj: FastObjective, theta: np.ndarray, trials: Sequence[Trial]
                ) -> Dict[str, Dict[str, float]]:
    """VAF (%) per trial and signal of the linear fast path."""
    mods = obj.responses(theta)
    out = {}
    for i, t in enumerate(trials):
        key = t.name or f'trial{i}'
        if mods is None:
            out[key] = {k: float('-inf') for k in HEAD_SIGNALS}
        else:
            out[key] = compare(t, mods[i], obj.skip).vaf
    return out


def _nonlinear_run(args: Tuple[MpcWeights, Trial, str, Optional[str], Optional[Path],
                               Optional[NeuromuscularTiming]]) -> Dict[str, np.ndarray]:
    from headneck_plant.dynamics import Dynamics
    from headneck_plant.model import default_body_path, load_body
    from headneck_analysis.simulator import make_controller, simulate
    weights, trial, kind, torque_reference, mpc_config, timing = args
    dyn = Dynamics(load_body(default_body_path()))
    res = simulate(make_controller(kind, dyn, weights, mpc_config=mpc_config,
                                   torque_reference=torque_reference, timing=timing),
                   dyn, trial.d)
    return res.signals


def nonlinear_runs(weights: MpcWeights, trials: Sequence[Trial], controller: str = 'rti',
                   workers: int = 2, executor: Optional[Executor] = None,
                   torque_reference: Optional[str] = None, mpc_config: Optional[Path] = None,
                   timing: Optional[NeuromuscularTiming] = None
                   ) -> List[Dict[str, np.ndarray]]:
    """Head signals of full nonlinear simulations (plant + ``controller`` with ``weights``, and
    ``timing`` if given, over the settings of ``mpc_config``) driven by each trial's
    perturbation."""
    items = [(weights, t, controller, torque_reference, mpc_config, timing) for t in trials]
    own = executor is None and len(items) > 1 and workers > 1
    ex = ProcessPoolExecutor(min(workers, len(items))) if own else executor
    try:
        return _map(ex, _nonlinear_run, items, workers)
    finally:
        if own:
            ex.shutdown()


def _vafs_of(trials: Sequence[Trial], runs: Sequence[Dict[str, np.ndarray]],
             skip_periods: int) -> Dict[str, Dict[str, float]]:
    return {t.name or f'trial{i}': compare(t, t.with_signals(sig), skip_periods).vaf
            for i, (t, sig) in enumerate(zip(trials, runs))}


def confirm_nonlinear(weights: MpcWeights, trials: Sequence[Trial], controller: str = 'rti',
                      skip_periods: int = 1, workers: int = 2,
                      executor: Optional[Executor] = None,
                      torque_reference: Optional[str] = None,
                      mpc_config: Optional[Path] = None,
                      timing: Optional[NeuromuscularTiming] = None
                      ) -> Dict[str, Dict[str, float]]:
    """VAF (%) per trial and signal of full nonlinear simulations with ``weights`` and
    ``torque_reference`` (pass the fit's; None: the controller's default) and ``timing`` (None:
    the settings') over the MPC settings of ``mpc_config`` (default the installed mpc.yaml)."""
    runs = nonlinear_runs(weights, trials, controller, workers, executor, torque_reference,
                          mpc_config, timing)
    return _vafs_of(trials, runs, skip_periods)
