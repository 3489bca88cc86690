"""Sweep throughput on Dask: cases per minute with 1 and 2 local workers, overhead per case.

The grid (default config/sweep.yaml, optionally cropped with ``--duration`` and cut to the first
``--max-cases`` cases) runs three times, each timed with ``time.perf_counter`` after untimed
warm-ups (controllers compiled or loaded, one case run in every process):

1. interleaved, case by case: alone in this process through the offline loop
   (:func:`headneck_analysis.sweep_case.run_case` with the cached controller; the loop's own
   time, ``simulate``'s wall time, is "the same case run alone"), then at once the same case
   through a 1-worker LocalCluster (``client.submit(run_case)``, timed from submit to result:
   the case function with its metrics, IMU and sickness model, Dask's scheduling and
   transfers). Interleaving matters on this shared machine: its speed drifts by up to 2x over
   minutes, and a serial pass before the sweeps once made the loops look 40 % slower in the
   workers than they were (interleaved: 3 %);
2. :func:`headneck_analysis.sweep.run_sweep` on that 1-worker cluster, then
3. on a LocalCluster of 2 worker processes (1 thread each), into fresh output directories
   (nothing resumed).

Keys: ``cases_per_minute_1_worker``, ``cases_per_minute_2_workers``, ``speedup_2_workers``
(wall 1 worker / wall 2 workers, runs 2 and 3; target >= 1.8 on 2 cores) and
``overhead_vs_single_run`` (run 1: sum of the round trips / sum of the loops alone - 1, the
per-case cost beyond the loop; target <= 0.10). Also ``worker_loop_vs_alone`` (the loops' own
times inside the worker against alone, run 1) and ``sweep_layer_overhead_1_worker`` (run 2's
wall against the case functions' times inside the worker: what dispatch, storage and
progress add to a real sweep). Prints a JSON summary; the last line printed is the path of the
saved JSON (default bench_results/bench_sweep.json under the repository root).

Usage (from the repository root, in the development shell)::

    python benchmarks/bench_sweep.py [--grid config/sweep.yaml] [--duration S]
                                     [--max-cases N] [--output PATH]
"""

from dataclasses import replace
from pathlib import Path
import tempfile
import time
from typing import Any, Dict, Tuple

import benchlib
from headneck_analysis.sweep import distinct_bodies, local_client, run_sweep, warm_workers
from headneck_analysis.sweep_case import run_case, warm_process
from headneck_analysis.sweep_grid import load_grid

TARGET_SPEEDUP = 1.8
"""The target speedup of 2 workers on 2 cores."""
TARGET_OVERHEAD = 0.10
"""The target per-case overhead against the offline loop alone."""


def _close(client: Any) -> None:
    cluster = client.cluster
    client.close()
    cluster.close()


def _interleaved(cases, client) -> Dict[str, float]:
    """Run 1 (module docstring): sums over ``cases`` of the loop alone here, the round trip
    through ``client`` and the loop's own time inside the worker, s."""
    alone = trip = inside = 0.0
    for c in cases:
        alone += run_case(c).row['sim_wall_s']
        t = time.perf_counter()
        out = client.submit(run_case, c, pure=False).result()
        trip += time.perf_counter() - t
        inside += out.row['sim_wall_s']
    return {'alone': alone, 'round_trip': trip, 'worker_loop': inside}


def _sweep_wall(cases, client) -> Tuple[float, float]:
    """(sweep wall s, sum of the case functions' own s in the workers) of ``cases``."""
    with tempfile.TemporaryDirectory() as tmp:
        res = run_sweep(cases, Path(tmp), client=client, progress=False, prebuild=False)
    if res.failed or res.ran != len(cases):
        raise RuntimeError(f'bench_sweep: failed cases {res.failed}')
    return res.wall_s, sum(r['case_wall_s'] for r in res.rows)


def main() -> None:
    parser = benchlib.parser(__doc__)
    parser.add_argument('--grid', type=Path, default=benchlib.ROOT / 'config' / 'sweep.yaml')
    parser.add_argument('--duration', type=float, help='s: crop every case (default: grid)')
    parser.add_argument('--max-cases', type=int, help='first N cases of the grid')
    benchlib.add_output(parser, 'bench_sweep')
    args = parser.parse_args()
    cases = list(load_grid(args.grid).cases)[:args.max_cases]
    if args.duration is not None:
        cases = [replace(c, duration=args.duration) for c in cases]
    warm_process(distinct_bodies(cases))
    duration = run_case(cases[0]).row['duration_s']           # warm-up
    client = local_client(1)
    try:
        warm_workers(client, cases)              # controllers + one untimed case per worker
        inter = _interleaved(cases, client)
        wall1, case1 = _sweep_wall(cases, client)
    finally:
        _close(client)
    client = local_client(2)
    try:
        warm_workers(client, cases)
        wall2, _ = _sweep_wall(cases, client)
    finally:
        _close(client)
    n = len(cases)
    speedup = wall1 / wall2
    overhead = inter['round_trip'] / inter['alone'] - 1.0
    summary = {
        'benchmark': 'bench_sweep',
        'grid': str(args.grid), 'cases': n, 'duration_s': duration,
        'single_run_s': inter['alone'], 'round_trip_1_worker_s': inter['round_trip'],
        'worker_loop_s': inter['worker_loop'],
        'worker_loop_vs_alone': inter['worker_loop'] / inter['alone'] - 1.0,
        'overhead_vs_single_run': overhead, 'target_overhead': TARGET_OVERHEAD,
        'meets_overhead_target': bool(overhead <= TARGET_OVERHEAD),
        'sweep_wall_1_worker_s': wall1, 'sweep_wall_2_workers_s': wall2,
        'worker_case_s_1_worker': case1,
        'sweep_layer_overhead_1_worker': wall1 / case1 - 1.0,
        'cases_per_minute_1_worker': 60.0 * n / wall1,
        'cases_per_minute_2_workers': 60.0 * n / wall2,
        'speedup_2_workers': speedup, 'target_speedup': TARGET_SPEEDUP,
        'meets_speedup_target': bool(speedup >= TARGET_SPEEDUP),
        'host': benchlib.machine('machine', 'cpus', 'python'),
    }
    benchlib.save(summary, args.output)


if __name__ == '__main__':
    main()
