"""Whole-stack trial figures: the real-time acceptance run, its baseline and the lockstep speed.

Runs, one after the other in this process (the machine is shared: compare within one run), each
a complete ``launch_trial`` (player, plant, MPC, recorder as separate processes) of the
``--profile`` perturbation, recorded and counted with ``rosbags`` (headneck_bag.trial_summary):

- ``realtime``: the shipped ``config/stack.yaml`` in real time for ``--duration`` s (the
  acceptance targets: plant 200 +- 0.5 Hz, deadline misses <= 0.1 %, every tick's joint state,
  command and perturbation in the bag, every node exits 0).
- ``realtime_baseline`` (unless ``--no-baseline``): the same stack without its real-time
  measures: every node on rclpy's SingleThreadedExecutor (``executor: single``), the
  MPC's preparation inline (``prepare_thread: false``), no scheduling (no nice, no CPU
  affinity, for the launcher neither), no Fast DDS profile (the environment's
  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: UDP + shared memory, 3 s heartbeats). Deep
  writer histories, gc.freeze, the plant's wall-clock catch-up and the MPC's plan answers to
  late states stay (they are not switchable).
- ``lockstep``: the shipped stack in lockstep for the same duration; speed-up = plant ticks
  per wall second / 200 (the plant's own whole-run tick rate).

Figures per run (units in the keys): exit code, ticks, whole-run tick rate, deadline misses and
their fraction, tick jitter p50/p99/max, command round trip (x_k published -> u_k received)
p50/p99/max, ticks k = 0..n-1 with a message in the bag per topic; ratios shipped /
baseline. Prints the JSON; the last line printed is the path of the saved file (default
bench_results/bench_trial.json under the repository root).

Usage (from the repository root, in the development shell; about 3.5 min with the defaults)::

    python benchmarks/bench_trial.py [--duration 60] [--profile ap_0p3_4p0] [--no-baseline]
"""

import os
from pathlib import Path
import sys
import tempfile
from typing import Any, Dict, List, Optional

import yaml

import benchlib
from headneck_bag.trial_summary import read_trial, TICK_TOPICS

TICK_HZ = 200.0
"""The plant's tick rate (dt 5 ms, the paper's)."""


def baseline_stack(path: Path, out: Path) -> Path:
    """The shipped stack with every node on SingleThreadedExecutor, no scheduling and no Fast
    DDS profile (the environment's discovery settings)."""
    data = yaml.safe_load(path.read_text())
    stack = data['stack']
    stack.pop('scheduling', None)
    stack.pop('environment', None)
    stack['record'].pop('scheduling', None)
    stack['record'].setdefault('parameters', {})['executor'] = 'single'
    for node in stack['nodes'].values():
        node.pop('scheduling', None)
        node.setdefault('parameters', {})['executor'] = 'single'
    stack['nodes']['mpc']['parameters']['prepare_thread'] = False
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


def run_trial(stack: Path, mode: str, duration: float, profile: str, bag: Path,
              env: Optional[Dict[str, str]] = None) -> Dict[str, Any]:
    """One launch_trial; its figures (see the module docstring)."""
    cmd = benchlib.launcher_command(stack, mode, duration, bag, profile, progress=True)
    print(f'[bench_trial] {mode} ({stack.name}): {" ".join(cmd[2:])}', flush=True)
    proc, wall = benchlib.run_launcher(cmd, env)
    out: Dict[str, Any] = {'mode': mode, 'stack': str(stack), 'exit_code': proc.returncode,
                           'launcher_wall_s': wall}
    if not (bag / 'metadata.yaml').is_file():
        out['error'] = 'no bag'
        return out
    n = read_trial(bag)
    p = n.plant_number
    ticks = int(p('tick'))
    out.update({
        'plant_state': n.plant.get('state', '?'),
        'ticks': ticks,
        'tick_rate_hz': p('run_tick_rate_hz'),
        'deadline_misses': int(p('deadline_misses')),
        'deadline_miss_fraction': n.deadline_miss_fraction,
        'late_ticks': int(p('late_ticks')),
        **benchlib.plant_timing(p),
        'ticks_covered': {t: n.ticks_covered.get(t, 0) for t in TICK_TOPICS},
        'messages_from_t0': {t: n.distinct_from_t0.get(t, 0) for t in TICK_TOPICS},
    })
    return out


def ratio(a: float, b: float) -> float:
    return a / b if b else float('nan')


def main(argv: List[str] = None) -> int:
    parser = benchlib.parser(__doc__)
    parser.add_argument('--duration', type=float, default=60.0, help='trial length, s')
    benchlib.add_profile(parser)
    parser.add_argument('--no-baseline', action='store_true', help='skip the baseline run')
    benchlib.add_keep(parser)
    benchlib.add_output(parser, 'bench_trial')
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix='bench_trial_') as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        runs: Dict[str, Dict[str, Any]] = {}
        runs['realtime'] = run_trial(benchlib.STACK, 'realtime', args.duration, args.profile,
                                     work / 'realtime')
        if not args.no_baseline:
            base = baseline_stack(benchlib.STACK, work / 'stack_baseline.yaml')
            runs['realtime_baseline'] = run_trial(
                base, 'realtime', args.duration, args.profile, work / 'realtime_baseline',
                env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'))
        runs['lockstep'] = run_trial(benchlib.STACK, 'lockstep', args.duration, args.profile,
                                     work / 'lockstep')
    rt, ls = runs['realtime'], runs['lockstep']
    ticks = int(round(args.duration * TICK_HZ))
    summary: Dict[str, Any] = {
        'benchmark': 'bench_trial', 'duration_s': args.duration, 'profile': args.profile,
        'machine': benchlib.machine('cpus', 'platform', 'load_average_1min_at_end'),
        'runs': runs,
        'acceptance_realtime': {
            'tick_rate_within_0p5_hz': abs(rt.get('tick_rate_hz', 0.0) - TICK_HZ) <= 0.5,
            'deadline_misses_at_most_0p1_percent': rt.get('deadline_miss_fraction', 1.0) <= 1e-3,
            'every_tick_in_the_bag': all(v == ticks for v in
                                         rt.get('ticks_covered', {}).values()) and
            len(rt.get('ticks_covered', {})) == len(TICK_TOPICS),
            'all_exit_0': rt.get('exit_code') == 0,
        },
        'lockstep_speed_up': ratio(ls.get('tick_rate_hz', float('nan')), TICK_HZ),
    }
    if 'realtime_baseline' in runs:
        b = runs['realtime_baseline']
        summary['ratios_shipped_over_baseline'] = {
            'deadline_miss_fraction': ratio(rt.get('deadline_miss_fraction', float('nan')),
                                            b.get('deadline_miss_fraction', float('nan'))),
            'round_trip_p50': ratio(rt.get('round_trip_ms', {}).get('p50', float('nan')),
                                    b.get('round_trip_ms', {}).get('p50', float('nan'))),
            'round_trip_p99': ratio(rt.get('round_trip_ms', {}).get('p99', float('nan')),
                                    b.get('round_trip_ms', {}).get('p99', float('nan'))),
        }
    benchlib.save(summary, args.output)
    return 0


if __name__ == '__main__':
    sys.exit(main())
