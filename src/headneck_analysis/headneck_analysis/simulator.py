"""Offline closed-loop simulator: perturbation -> plant -> MPC, tick by tick, in one process.

ROS-free; the same core objects the nodes use (PlantIntegrator, the MPC controller). Tick k
(t_k = k dt):

    d_k = profile sample k
    u_k = controller.make_step(x_k, d_k[, d_preview])
    x_{k+1} = plant.step(x_k, u_k, d_k)      (u_k, d_k held over [t_k, t_{k+1}))
    controller.prepare()

The result holds x_k, u_k, d_k for k = 0 .. n-1 and the head signals of x_k (X_RH m,
x velocity m/s, pitch rad, pitch rate rad/s, trunk frame, + pitch = flexion).

CLI (``simulate``)::

    simulate --profile ap_0p3_2p0 [--duration 20] [--controller rti|linear]
             [--weights fit_result.yaml] --out run.npz|run.csv [--progress]
"""

import argparse
from dataclasses import dataclass, replace
from pathlib import Path
import sys
from typing import Any, Dict, List, Optional, Protocol, Sequence, Union

import numpy as np

from headneck_analysis.experiment import read_csv, Trial, write_csv
from headneck_analysis.linearized import LinearMpcSpec, MpcWeights
from headneck_analysis.linear_loop import LinearMpcController
from headneck_analysis.progress import Progress
from headneck_common.conventions import N_STATE
from headneck_common.user_input import run_cli
from headneck_mpc.simulate import run_closed_loop
from headneck_plant.dynamics import Dynamics
from headneck_plant.integrator import IntegratorSettings, PlantIntegrator
from headneck_plant.neuromuscular import NeuromuscularTiming, refuse_timing
from perturbation_player.signals import ProfileError


class Controller(Protocol):
    """What the simulator needs of a controller (headneck_mpc.solver.RtiController has it)."""

    def make_step(self, x: np.ndarray, d: np.ndarray,
                  d_preview: Optional[np.ndarray] = None) -> np.ndarray:
        """Torques (6, N m) for state x (24) and perturbation d (6)."""

    def prepare(self) -> None:
        """Preparation phase after a command is sent."""

    def reset(self) -> None:
        """Forget warm starts."""


@dataclass(frozen=True)
class SimulationSettings:
    """Settings of one offline run.

    Attributes:
        dt: tick, s (paper: 0.005).
        plant_substeps: RK4 substeps of the plant integrator per tick.
        preview: pass the next ``horizon`` perturbation samples as d_preview (False: the
            controller holds d_k over its horizon, as the nodes do).
        horizon: preview length (MPC horizon N).
        stop_on_limits: stop when the state leaves the body's run-stopping limits.
        progress: draw a progress bar on stderr.
    """

    dt: float = 0.005
    plant_substeps: int = 2
    preview: bool = False
    horizon: int = 25
    stop_on_limits: bool = True
    progress: bool = False


@dataclass
class SimulationResult:
    """Output of :func:`simulate`.

    Attributes:
        t: tick times t_k, s (n,).
        x: plant states x_k (n, 24).
        u: torques u_k (n, 6), N m.
        d: perturbations d_k (n, 6).
        signals: head signals of x_k by ``HEAD_SIGNALS`` name (conventions), (n,) each.
        wall_time: s spent in the loop.
        completed: False if the run stopped at a limit (arrays are then NaN from there).
        stopped_at: tick index of the stop, or None.
        applied: joint torques applied over each tick (n, 6), N m: ``u`` through the plant's
            motor path with neuromuscular timing, else ``u`` itself.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    d: np.ndarray
    signals: Dict[str, np.ndarray]
    wall_time: float
    completed: bool = True
    stopped_at: Optional[int] = None
    applied: Optional[np.ndarray] = None

    @property
    def real_time_factor(self) -> float:
        """Simulated time / wall time (> 1: faster than real time)."""
        sim = self.t.size * (self.t[1] - self.t[0]) if self.t.size > 1 else 0.0
        return sim / self.wall_time if self.wall_time > 0 else float('inf')

    def trial(self, name: str = 'simulation', period: Optional[float] = None,
              excited: Optional[np.ndarray] = None) -> Trial:
        """The run as a :class:`Trial` (for metrics, reports and the CSV format)."""
        return Trial(self.t.copy(), self.d.copy(), {k: v.copy() for k, v in self.signals.items()},
                     name, period, None if excited is None else np.asarray(excited))

    def save_npz(self, path: Union[str, Path]) -> Path:
        """Write all arrays to an .npz file."""
        np.savez(path, t=self.t, x=self.x, u=self.u, d=self.d, wall_time=self.wall_time,
                 completed=self.completed, **self.signals)
        return Path(path)


def simulate(controller: Controller, dynamics: Dynamics, d: np.ndarray,
             settings: SimulationSettings = SimulationSettings(),
             x0: Optional[np.ndarray] = None,
             plant: Optional[PlantIntegrator] = None) -> SimulationResult:
    """Run the closed loop over the perturbation samples ``d`` (n, 6); see module docstring.

    The loop is :func:`headneck_mpc.simulate.run_closed_loop` (the one offline loop); this
    adds the body's run-stopping limits, the preview window, the progress bar and the result
    on the tick grid t_k, k = 0..n-1. The plant's neuromuscular timing is the controller's
    (:func:`controller_timing`: one person's muscles and the brain's model of them).
    """
    d = np.asarray(d, dtype=float)
    if d.ndim != 2 or d.shape[1] != 6 or not np.all(np.isfinite(d)):
        raise ValueError(f'd must be a finite (n, 6) array, got shape {d.shape}')
    n = d.shape[0]
    plant = plant or PlantIntegrator(dynamics, IntegratorSettings(settings.dt,
                                                                  settings.plant_substeps))
    lim = dynamics.body.limits
    q_min, q_max = np.asarray(lim.q_min), np.asarray(lim.q_max)
    qd_max = np.asarray(lim.qd_max)

    def outside(x: np.ndarray) -> bool:
        return bool(np.any(x[0:6] < q_min) or np.any(x[0:6] > q_max)
                    or np.any(np.abs(x[6:12]) > qd_max) or not np.all(np.isfinite(x)))

    x = np.zeros(N_STATE) if x0 is None else np.asarray(x0, dtype=float)
    controller.reset()
    with Progress(n, 'simulate', settings.progress) as bar:
        res = run_closed_loop(controller, dynamics, x, d, plant=plant,
                              preview=settings.horizon if settings.preview else 0,
                              stop=outside if settings.stop_on_limits else None,
                              on_tick=bar.update, timing=controller_timing(controller))
    t = np.arange(n) * settings.dt
    sig = {k: v[:n] for k, v in res.signals.items()}
    return SimulationResult(t, res.x[:n], res.u, d, sig, res.wall_time, res.stopped_at is None,
                            res.stopped_at, res.applied)


def controller_timing(controller: Controller) -> Optional[NeuromuscularTiming]:
    """The neuromuscular timing of a controller's settings (``settings.timing``), or None."""
    return getattr(getattr(controller, 'settings', None), 'timing', None)


# -- controllers and profiles ---------------------------------------------------------------

def make_controller(kind: str, dynamics: Dynamics, weights: Optional[MpcWeights] = None,
                    mpc_config: Optional[Path] = None,
                    torque_reference: Optional[str] = None,
                    body_scaling: Optional[str] = None,
                    timing: Optional[NeuromuscularTiming] = None) -> Any:
    """Controller ``kind``: 'rti' (headneck_mpc RtiController from ``mpc_config``, default
    mpc.yaml) or 'linear' (the MPC policy expanded to second order about upright,
    :mod:`headneck_analysis.linearized`, dt/horizon/substeps from ``mpc_config`` if given, clipped
    to +-20 N m, the paper's torque bounds). ``torque_reference`` ('gravity' or
    'zero') overrides the controller's default (LinearMpcSpec's / the MPC settings'). Both
    scale the weights (and the linear one's +-20 N m) to ``dynamics``' body by the settings'
    ``body_scaling`` (:mod:`headneck_mpc.body_scaling`; the reference body unchanged), which
    ``body_scaling`` ('similar' or 'none') overrides. ``timing``: the RTI MPC's neuromuscular
    timing instead of the settings' (the linear controller has none: refused)."""
    if kind == 'linear':
        why = 'the linear controller has no neuromuscular timing (use rti)'
        refuse_timing(timing, 'controller linear', why)
        if mpc_config is not None:
            from headneck_analysis.mpc_adapter import default_settings, linear_spec
            settings = default_settings(mpc_config)
            refuse_timing(settings.timing, str(mpc_config), why)
            spec = linear_spec(settings, weights)
        else:
            spec = LinearMpcSpec() if weights is None else LinearMpcSpec(weights=weights)
        if torque_reference is not None:
            spec = replace(spec, torque_reference=torque_reference)
        from headneck_analysis.mpc_adapter import body_scaled_spec
        spec, tau_max = body_scaled_spec(spec, dynamics, mpc_config, body_scaling)
        return LinearMpcController(dynamics, spec, tau_max=tau_max)
    if kind == 'rti':
        from headneck_analysis.mpc_adapter import rti_controller
        return rti_controller(dynamics, weights, mpc_config, torque_reference, body_scaling,
                              timing)
    raise ValueError(f'controller must be rti or linear, got {kind!r}')


def load_profile(name: str) -> Any:
    """A perturbation profile of perturbation_player.signals by name."""
    from perturbation_player.signals import load_profile as _load
    return _load(name)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='simulate', description=__doc__.split('\n')[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument('--profile', help='perturbation profile name (perturbation_player)')
    src.add_argument('--trial', type=Path, help='trial CSV whose trunk input drives the run')
    p.add_argument('--duration', type=float, help='s; default the whole profile/trial')
    p.add_argument('--controller', choices=('rti', 'linear'), default='rti')
    p.add_argument('--weights', type=Path,
                   help='weights YAML (fit output / mpc.yaml; its timing: section, if any, '
                        'too)')
    p.add_argument('--mpc-config', type=Path, help='MPC settings YAML (default mpc.yaml)')
    p.add_argument('--body', type=Path, help='body YAML (default body_50th_male.yaml)')
    p.add_argument('--out', type=Path, required=True, help='.npz or .csv')
    p.add_argument('--progress', action='store_true')
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``simulate``: 0, 1 (the run left the body limits) or 2 (bad input,
    one line on stderr)."""
    args = _parser().parse_args(argv)
    return run_cli('simulate', lambda: _run(args), errors=(ProfileError,))


def _run(args: argparse.Namespace) -> int:
    from headneck_analysis.mpc_adapter import load_weights_yaml
    from headneck_plant.model import default_body_path, load_body
    from headneck_plant.neuromuscular import load_timing_file
    dyn = Dynamics(load_body(args.body or default_body_path()))
    weights = load_weights_yaml(args.weights) if args.weights else None
    timing = load_timing_file(args.weights) if args.weights else None   # zero: an untimed fit
    if args.profile:
        prof = load_profile(args.profile)
        d = prof.samples(0.005)
        name, period, excited = args.profile, prof.period, prof.excited_frequencies
    else:
        trial = read_csv(args.trial)
        d, name, period, excited = trial.d, trial.name, trial.period, trial.excited
    if args.duration is not None:
        d = d[:int(round(args.duration / 0.005))]
    ctrl = make_controller(args.controller, dyn, weights, args.mpc_config, timing=timing)
    res = simulate(ctrl, dyn, d, SimulationSettings(progress=args.progress))
    if args.out.suffix == '.csv':
        write_csv(res.trial(name, period, excited), args.out)
    else:
        res.save_npz(args.out)
    msg: List[str] = [f'{res.t.size} ticks in {res.wall_time:.2f} s: real-time factor '
                      f'{res.real_time_factor:.2f}', f'wrote {args.out}']
    if not res.completed:
        msg.append(f'STOPPED at tick {res.stopped_at}: state left the body limits')
    print('\n'.join(msg))
    return 0 if res.completed else 1


if __name__ == '__main__':
    sys.exit(main())
