"""Offline closed loop: plant integrator and a controller in one process, tick by tick, no ROS.

Same tick order as the stack (docs/interfaces.md): at tick k the controller answers x_k with
u_k (perturbation d_k known), then ``prepare()`` runs (outside the feedback latency), then the
plant integrates x_k -> x_{k+1} with u_k and d_k held (with a plant ``timing``: with the
torque its motor path makes of u_k, :class:`headneck_plant.neuromuscular.MotorPath`, as the
plant node does). The one offline closed loop of the
workspace: the MPC tests, the benchmarks and headneck_analysis.simulator (``simulate``, the
report's offline reference, the fit's confirmation, the sweeps) all run it.
"""

from dataclasses import dataclass
import time
from typing import Callable, Dict, Optional, Protocol

import numpy as np

from headneck_common.conventions import HEAD_SIGNALS, N_Q, N_STATE
from headneck_plant.dynamics import Dynamics
from headneck_plant.integrator import IntegratorSettings, PlantIntegrator
from headneck_plant.neuromuscular import MotorPath, NeuromuscularTiming


class Controller(Protocol):
    """What the loop needs from a controller (RtiController, ConvergedController)."""

    def make_step(self, x: np.ndarray, d: np.ndarray,
                  d_preview: Optional[np.ndarray] = None) -> np.ndarray: ...

    def prepare(self) -> None: ...


@dataclass
class ClosedLoopResult:
    """Trajectories of a closed-loop run (K ticks).

    Attributes:
        x: plant states x_0..x_K (K+1, 24); NaN from the tick a ``stop`` ended the run.
        u: torques u_0..u_{K-1} (K, 6), N m; NaN from the stop.
        d: perturbations d_0..d_{K-1} (K, 6).
        signals: the head validation signals of x_0..x_K (``Dynamics.validation_signals``:
            x_rh m, v_rh m/s, pitch rad, pitch_rate rad/s), (K+1,) each; NaN from the stop.
        applied: the joint torques applied over each tick (K, 6), N m: ``u`` without a
            plant timing, else the motor path's output; NaN from the stop.
        wall_time: s spent in the tick loop (without the head signals).
        stopped_at: the tick k whose state x_k met ``stop`` (not stored), None if none did.
    """

    x: np.ndarray
    u: np.ndarray
    d: np.ndarray
    signals: Dict[str, np.ndarray]
    wall_time: float
    stopped_at: Optional[int] = None
    applied: Optional[np.ndarray] = None

    @property
    def head_pitch(self) -> np.ndarray:
        """Head pitch relative to the trunk (rad) at x_0..x_K."""
        return self.signals['pitch']

    @property
    def head_x(self) -> np.ndarray:
        """Head CoM x displacement relative to the trunk (m) at x_0..x_K (X_RH)."""
        return self.signals['x_rh']


def run_closed_loop(controller: Controller, plant_dynamics: Dynamics, x0: np.ndarray,
                    d: np.ndarray, integrator: IntegratorSettings = IntegratorSettings(),
                    plant: Optional[PlantIntegrator] = None, preview: int = 0,
                    stop: Optional[Callable[[np.ndarray], bool]] = None,
                    on_tick: Optional[Callable[[], None]] = None,
                    timing: Optional[NeuromuscularTiming] = None) -> ClosedLoopResult:
    """Run K = len(d) ticks from x0 (24) under perturbations d (K, 6): THE offline closed loop
    (headneck_analysis.simulator wraps it with limits, progress and the CLI).

    Args:
        preview: > 0: pass the next ``preview`` samples d_k..d_{k+preview-1} (the last sample
            repeated past the end) as the controller's d_preview; 0: None (the controller
            holds d_k over its horizon, as the nodes do).
        stop: called with x_k before tick k; True ends the run there (``stopped_at`` = k).
        on_tick: called after every tick (progress).
        timing: the plant's neuromuscular timing (its motor path between u_k and the joint
            torque); None or zero: u_k is the torque.
    """
    d = np.asarray(d, dtype=float)
    x = np.asarray(x0, dtype=float).copy()
    if x.shape != (N_STATE,):
        raise ValueError(f'x0: expected {N_STATE} values, got {x.size}')
    plant = plant or PlantIntegrator(plant_dynamics, integrator)
    n = len(d)
    xs = np.full((n + 1, N_STATE), np.nan)
    us = np.full((n, N_Q), np.nan)
    applied = us if timing is None or timing.is_zero else np.full((n, N_Q), np.nan)
    motor = None if applied is us else MotorPath(timing, None, plant.settings.dt)
    dpad = np.vstack([d, np.repeat(d[-1:], preview, axis=0)]) if preview > 0 else None
    stopped: Optional[int] = None
    start = time.perf_counter()
    for k in range(n):
        if stop is not None and stop(x):
            stopped = k
            break
        xs[k] = x
        window = dpad[k:k + preview] if dpad is not None else None
        us[k] = np.asarray(controller.make_step(x, d[k], window), dtype=float).ravel()
        controller.prepare()
        if motor is not None:
            applied[k] = motor.step(us[k])
        x = plant.step(x, applied[k], d[k])
        if on_tick is not None:
            on_tick()
    else:
        xs[n] = x
    wall = time.perf_counter() - start
    good = n + 1 if stopped is None else stopped
    signals = {k: np.full(n + 1, np.nan) for k in HEAD_SIGNALS}
    if good > 0:
        for k, v in plant_dynamics.validation_signals(xs[:good]).items():
            signals[k][:good] = v
    return ClosedLoopResult(xs, us, d, signals, wall, stopped, applied)
