"""Real-time NMPC benchmark: RTI closed loop vs a converged controller and IPOPT, in-process.

One closed loop of ``--seconds`` (default 10 s = 2000 ticks) on a perturbation profile
(default ``ap_0p3_4p0``, the paper's 0.3-4 Hz AP multisine, from ``--start`` s on, i.e. after
its fade-in), the weights fitted without timing (config/mpc_b8ec_untimed_fit.yaml: the
comparisons with IPOPT and the converged SQP have no timing; ``--config config/mpc_paper.yaml``:
the paper's), plant (``PlantIntegrator``, compiled) and MPC in one process, tick order as the
stack: make_step (feedback) -> prepare -> plant step.

Measured:

- ``feedback_ms``, ``prepare_ms``, ``total_ms`` (feedback + prepare of the same tick): p50, p99,
  max over all ticks but the first (cold start: it linearizes inside the feedback). Max is
  reported separately because the machine shows isolated host stalls of 30-200 ms (kernel
  timer warnings), which say nothing about the controller; ``over_5ms`` counts ticks longer
  than dt.
- ``qp_iterations`` of every HPIPM call (generated code, exported counter).
- ``ipopt_ms``: IPOPT (exact Hessian, tol 1e-10, warm-started from its own previous
  solution) on every ``--ipopt-every``-th state of the RTI loop; ``speedup_vs_ipopt`` =
  median IPOPT time / median RTI total time (same run); ``ipopt_vs_rti_torque`` = max |u|
  difference at those states.
- ``rms_diff_vs_converged``: the same closed loop with the OCP solved to convergence every
  tick (Gauss-Newton SQP on the same compiled functions, ``ConvergedController``); relative
  RMS difference per signal (head pitch, head x relative to trunk, each torque) over the
  first ``--converged-seconds``.
- ``preparation_variant``: the same RTI loop with ``prepare_openmp`` toggled (timings and
  the largest state difference, which must be round-off).
- ``backend`` (``qp_backend`` of the settings, default ``riccati``: Riccati feedback, HPIPM
  only when a bound would bind) and ``bound_active_ticks`` (ticks answered by HPIPM because
  the bound-free solution violated a bound); ``baseline_hpipm``: the same loop with every QP
  solved by HPIPM (``qp_backend: hpipm``), its timings, the ratios against it and the
  largest torque difference (the two solve the same QP).
- ``offline_realtime_factor``: the offline closed loop of ``simulate``
  (headneck_analysis.simulator) over the whole profile (84 s of ap_0p3_4p0), simulated seconds per
  wall second of the loop.
- Closed-loop RMS of head pitch (rad) and head x (m) relative to the trunk
  (``Dynamics.head``: angles[0], displacement[0]).
- ``timing``: the cost of neuromuscular timing (``--timing on``, default): the settings of
  ``--timing-config`` (default config/mpc.yaml, the default model: weights fitted with their
  timing) with their timing (:class:`headneck_mpc.timed.TimedController`, the plant with its
  motor path) and the same settings with zero timing, on the same stretch of the profile and
  over the whole profile offline: feedback, preparation and total per tick, the offline real-
  time factor, and their ratios with / without (targets: tick p99 at most 1.5x, offline
  speed at least 0.7x).

Usage (repository root, development shell; do not run on a loaded machine)::

    python benchmarks/bench_mpc.py [--seconds 10] [--profile ap_0p3_4p0] [--ipopt-every 20]
        [--converged-seconds 10] [--openmp on|off] [--timing on|off] [--output PATH]

Prints the JSON; the last line printed is the path of the saved JSON (default
bench_results/bench_mpc.json under the repository root).
"""

from dataclasses import asdict, replace
import math
from pathlib import Path
import time

import numpy as np

import benchlib
from headneck_common.resources import config_path
from headneck_plant.dynamics import Dynamics
from headneck_plant.integrator import IntegratorSettings, PlantIntegrator
from headneck_plant.model import default_body_path, load_body
from headneck_mpc.ocp import load_mpc_settings, prediction_dynamics
from headneck_mpc.simulate import run_closed_loop
from headneck_mpc.converged import ConvergedController
from headneck_mpc.solver import RtiController
from perturbation_player.signals import load_profile

DT = 0.005


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(v))))


def _rti_loop(rti, plant, d, ipopt, every, motor=None):
    """One closed loop; returns states, torques, per-tick feedback and prepare times (ms) and
    the IPOPT times and torque differences at every ``every``-th state. ``motor``: the plant's
    motor path (neuromuscular timing) between the command and the torque."""
    n_ticks = len(d)
    x = np.zeros(24)
    xs = np.empty((n_ticks + 1, 24))
    us = np.empty((n_ticks, 6))
    xs[0] = x
    fb, prep, ipopt_ms, ipopt_du = [], [], [], []
    clock = time.perf_counter
    for k in range(n_ticks):
        t_a = clock()
        u = rti.make_step(x, d[k])
        t_b = clock()
        rti.prepare()
        t_c = clock()
        fb.append(1e3 * (t_b - t_a))
        prep.append(1e3 * (t_c - t_b))
        us[k] = u
        if ipopt is not None and k > 0 and k % every == 0:
            t_i = clock()
            u_i = ipopt.make_step(x, d[k])
            ipopt_ms.append(1e3 * (clock() - t_i))
            ipopt_du.append(float(np.max(np.abs(u_i - u))))
        x = plant.step(x, u if motor is None else motor.step(u), d[k])
        xs[k + 1] = x
    return xs, us, fb, prep, ipopt_ms, ipopt_du


def main() -> None:
    parser = benchlib.parser(__doc__)
    parser.add_argument('--seconds', type=float, default=10.0, help='closed-loop length, s')
    parser.add_argument('--start', type=float, default=2.0,
                        help='s into the profile where the run starts (after the fade-in)')
    benchlib.add_profile(parser)
    parser.add_argument('--ipopt-every', type=int, default=20,
                        help='IPOPT on every n-th RTI state (0 = skip IPOPT)')
    parser.add_argument('--converged-seconds', type=float, default=10.0,
                        help='length of the converged closed loop for the RMS difference')
    parser.add_argument('--openmp', choices=('on', 'off'), default=None,
                        help='override mpc.prepare_openmp (stage sensitivities in parallel)')
    parser.add_argument('--config', type=Path, default=None, help='MPC settings YAML')
    parser.add_argument('--offline', choices=('on', 'off'), default='on',
                        help='time the offline closed loop over the whole profile')
    parser.add_argument('--timing', choices=('on', 'off'), default='on',
                        help='compare the OCP with and without neuromuscular timing')
    parser.add_argument('--timing-config', type=Path, default=None,
                        help='MPC settings YAML with a timing: section (default: '
                        'config/mpc.yaml)')
    benchlib.add_output(parser, 'bench_mpc')
    args = parser.parse_args()
    n_ticks = int(round(args.seconds / DT))
    if n_ticks < 2:
        parser.error('--seconds must give at least 2 ticks')

    settings = load_mpc_settings(args.config or config_path('mpc_b8ec_untimed_fit.yaml',
                                                            'headneck_mpc'))
    if not settings.timing.is_zero:
        parser.error(f'--config {args.config}: has a timing: section; the comparisons here '
                     '(IPOPT, converged SQP) have no timing: give it as --timing-config')
    if args.openmp is not None:
        settings = replace(settings, prepare_openmp=args.openmp == 'on')
    # No feedback budget in the benchmark: a host stall must show up in the timings, not
    # change the trajectory that the RMS difference compares.
    settings = replace(settings, feedback_budget_ms=math.inf)
    dyn = prediction_dynamics(settings)
    plant_dyn = Dynamics(load_body(default_body_path()))
    # The other preparation variant (OpenMP on/off) is timed in the same run. Its controller
    # is built first when it is the OpenMP one: loading the OpenMP library after a serial
    # controller has run segfaulted here (CasADi 3.8.2 wheel without WITH_OPENMP; not
    # understood, so avoided rather than hidden).
    other = replace(settings, prepare_openmp=not settings.prepare_openmp)
    rti_other = RtiController(other, dyn) if other.prepare_openmp else None
    t0 = time.perf_counter()
    rti = RtiController(settings, dyn)
    build_s = time.perf_counter() - t0
    if rti_other is None:
        rti_other = RtiController(other, dyn)
    plant = PlantIntegrator(plant_dyn, IntegratorSettings(DT, 2), compiled=True)

    samples = load_profile(args.profile).samples(DT)
    k0 = int(round(args.start / DT))
    d = samples[k0:k0 + n_ticks]
    if len(d) < n_ticks:
        parser.error(f'profile {args.profile} has only {len(samples) - k0} samples after '
                     f'--start')
    ipopt = (ConvergedController(settings, dyn, method='ipopt') if args.ipopt_every > 0
             else None)
    xs, us, fb, prep, ipopt_ms, ipopt_du = _rti_loop(rti, plant, d, ipopt, args.ipopt_every)
    # The other backend (every QP by HPIPM, unless that is the settings') on the same loop.
    base_backend = 'hpipm' if settings.qp_backend != 'hpipm' else 'riccati'
    rti_base = RtiController(replace(settings, qp_backend=base_backend), dyn)
    xs_b, us_b, fb_b, prep_b, _, _ = _rti_loop(rti_base, plant, d, None, 0)
    total_b = (np.asarray(fb_b) + np.asarray(prep_b))[1:]
    baseline = {'qp_backend': base_backend, 'feedback_ms': benchlib.distribution(fb_b[1:]),
                'prepare_ms': benchlib.distribution(prep_b[1:]),
                'total_ms': benchlib.distribution(total_b),
                'max_abs_torque_diff': float(np.max(np.abs(us_b - us)))}
    # The same loop with the other preparation variant (OpenMP on/off), timings only.
    xs_o, _, fb_o, prep_o, _, _ = _rti_loop(rti_other, plant, d, None, 0)
    variant = {'prepare_openmp': other.prepare_openmp,
               'feedback_ms': benchlib.distribution(fb_o[1:]),
               'prepare_ms': benchlib.distribution(prep_o[1:]),
               'total_ms': benchlib.distribution((np.asarray(fb_o) + np.asarray(prep_o))[1:]),
               'max_abs_state_diff': float(np.max(np.abs(xs_o - xs)))}
    head = plant_dyn.validation_signals(np.asarray(xs))
    pitch, head_x = head['pitch'], head['x_rh']
    total = np.asarray(fb) + np.asarray(prep)

    n_conv = min(n_ticks, int(round(args.converged_seconds / DT)))
    conv = ConvergedController(settings, dyn)
    t0 = time.perf_counter()
    ref = run_closed_loop(conv, plant_dyn, np.zeros(24), d[:n_conv], plant=plant)
    conv_s = time.perf_counter() - t0
    rms_diff = {
        'head_pitch': _rms(pitch[:n_conv + 1] - ref.head_pitch) / _rms(ref.head_pitch),
        'head_x': _rms(head_x[:n_conv + 1] - ref.head_x) / _rms(ref.head_x),
    }
    for j in range(6):
        if _rms(ref.u[:, j]) > 1e-9:
            rms_diff[f'tau_{j}'] = _rms(us[:n_conv, j] - ref.u[:, j]) / _rms(ref.u[:, j])
    its = np.asarray(rti.stats.qp_iter_history or [0], dtype=int)[-n_ticks:]
    offline = None
    if args.offline == 'on':
        from headneck_analysis.simulator import simulate
        prof = load_profile(args.profile)
        d_all = prof.samples(DT)
        rti.reset()
        sim = simulate(rti, plant_dyn, d_all, plant=plant)
        offline = {'simulated_s': len(d_all) * DT, 'wall_s': sim.wall_time,
                   'completed': sim.completed}
    ipopt_p50 = float(np.median(ipopt_ms)) if ipopt_ms else math.nan
    summary = {
        'benchmark': 'mpc_rti_closed_loop',
        'profile': args.profile, 'start_s': args.start, 'ticks': n_ticks, 'dt': DT,
        'settings': {k: (list(v) if isinstance(v, tuple) else v)
                     for k, v in asdict(settings).items()},
        'build_s': build_s,
        'feedback_ms': benchlib.distribution(fb[1:]),
        'prepare_ms': benchlib.distribution(prep[1:]),
        'total_ms': benchlib.distribution(total[1:]),
        'over_5ms': int(np.sum(total[1:] > 1e3 * DT)),
        'preparation_variant': variant,
        'backend': settings.qp_backend,
        'bound_active_ticks': rti.stats.bound_active_ticks,
        'qp_ticks': rti.stats.qp_ticks,
        'baseline_hpipm': baseline,
        'ratio_vs_baseline': {
            'feedback_p50': float(np.median(fb[1:])) / baseline['feedback_ms']['p50'],
            'feedback_p99': float(np.percentile(fb[1:], 99)) / baseline['feedback_ms']['p99'],
            'total_p50': float(np.median(total[1:])) / baseline['total_ms']['p50'],
            'total_p99': float(np.percentile(total[1:], 99)) / baseline['total_ms']['p99']},
        'offline_realtime_factor': (None if offline is None
                                    else offline['simulated_s'] / offline['wall_s']),
        'offline_closed_loop': offline,
        'first_tick_ms': {'feedback': fb[0], 'prepare': prep[0]},
        'qp_iterations': {'p50': float(np.median(its)), 'max': int(its.max()),
                          'histogram': np.bincount(its).tolist()},
        'qp_failures': rti.stats.qp_failures, 'fallbacks': rti.stats.fallbacks,
        'ipopt_ms': benchlib.distribution(ipopt_ms),
        'ipopt_every': args.ipopt_every,
        'speedup_vs_ipopt': ipopt_p50 / float(np.median(total[1:])),
        'speedup_vs_ipopt_feedback_only': ipopt_p50 / float(np.median(fb[1:])),
        'ipopt_vs_rti_torque_max_abs': max(ipopt_du) if ipopt_du else math.nan,
        'rms_diff_vs_converged': rms_diff,
        'converged_ticks': n_conv, 'converged_s': conv_s,
        'converged_sqp_iterations_last': conv.stats.sqp_iterations,
        'rms': {'head_pitch_rad': _rms(pitch), 'head_x_m': _rms(head_x),
                'head_pitch_rad_converged_stretch': _rms(pitch[:n_conv + 1]),
                'head_x_m_converged_stretch': _rms(head_x[:n_conv + 1]),
                'converged_head_pitch_rad': _rms(ref.head_pitch),
                'converged_head_x_m': _rms(ref.head_x)},
        'max_abs_torque': float(np.max(np.abs(us))),
        'timing': (_timing_costs(args.timing_config, plant, plant_dyn, d, args.profile)
                   if args.timing == 'on' else None),
        'targets': {'feedback_p99_ms': 0.1, 'total_p99_ms': 0.8, 'speedup_vs_ipopt': 1000.0,
                    'rms_diff_vs_converged_max': 5e-3, 'offline_realtime_factor': 10.0},
        'machine': benchlib.machine('platform', 'python', 'cpus', 'loadavg_1m'),
    }
    benchlib.save(summary, args.output)


def _timing_costs(path, plant, plant_dyn, d, profile):
    """The ``timing`` figures (module docstring): one OCP with and without its timing."""
    from headneck_analysis.simulator import simulate
    from headneck_mpc.timed import make_rti
    from headneck_plant.neuromuscular import MotorPath, NeuromuscularTiming
    path = path or config_path('mpc.yaml', 'headneck_mpc')
    timed = replace(load_mpc_settings(path), feedback_budget_ms=math.inf)
    out = {'config': str(path), 'timing_s': timed.timing.as_dict()}
    d_all = load_profile(profile).samples(DT)
    for key, s in (('without', replace(timed, timing=NeuromuscularTiming())),
                   ('with', timed)):
        t0 = time.perf_counter()
        ctrl = make_rti(s, prediction_dynamics(s))
        build = time.perf_counter() - t0
        motor = None if s.timing.is_zero else MotorPath(s.timing, None, DT)
        xs, _, fb, prep, _, _ = _rti_loop(ctrl, plant, d, None, 0, motor)
        total = np.asarray(fb) + np.asarray(prep)
        ctrl.reset()
        sim = simulate(ctrl, plant_dyn, d_all, plant=plant)
        out[key] = {'build_s': build, 'feedback_ms': benchlib.distribution(fb[1:]),
                    'prepare_ms': benchlib.distribution(prep[1:]),
                    'total_ms': benchlib.distribution(total[1:]),
                    'offline_realtime_factor': len(d_all) * DT / sim.wall_time,
                    'offline_completed': sim.completed,
                    'head_pitch_rms_rad': _rms(plant_dyn.validation_signals(xs)['pitch'])}
    w, wo = out['with'], out['without']
    out['ratio_with_vs_without'] = {
        'feedback_p99': w['feedback_ms']['p99'] / wo['feedback_ms']['p99'],
        'total_p99': w['total_ms']['p99'] / wo['total_ms']['p99'],
        'total_p50': w['total_ms']['p50'] / wo['total_ms']['p50'],
        'offline_speed': w['offline_realtime_factor'] / wo['offline_realtime_factor']}
    out['targets'] = {'tick_p99_ratio_max': 1.5, 'offline_speed_ratio_min': 0.7}
    return out


if __name__ == '__main__':
    main()
