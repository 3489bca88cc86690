"""Sickness figures' cost: a 30-minute 100 Hz head IMU record through the SVC model and MSDV.

Input: 180000 samples of a synthetic head motion (fore-aft, lateral and vertical sines plus
three angular-velocity sines, sizes of a car ride). Timed with ``time.perf_counter`` after one
untimed warm-up run (compiles or loads the generated C of the SVC chunks), ``--repeats`` times:

- ``svc_s``: :func:`headneck_analysis.sickness.simulate_svc` (two-step start included);
- ``msdv_s``: :func:`headneck_analysis.sickness.msdv` of f_z - 9.81 (Wf filter + integral);
- ``total_s``: both (target: <= 1 s).

``online_node_cpu_share``: the sickness node's CPU share (CPU time / wall time, 1.0 = one
whole CPU) during a real-time trial of ``--online-seconds`` s through ``launch_trial`` with the
shipped config/stack.yaml (recording into a temporary directory): utime + stime of the node's
process (/proc/<pid>/stat, every thread) read when the launcher reports the start permit
(tick 0) and again ``--online-seconds`` - 0.5 s later, before the trial ends; the node's final
log lines (MSI, MSDV_z of head and trunk) are kept as ``online_node_final``. ``null`` with
``--online-seconds 0``.

Prints a JSON summary; the last line printed is the path of the saved JSON (default
bench_results/bench_sickness.json under the repository root).

Usage (from the repository root, in the development shell)::

    python benchmarks/bench_sickness.py [--minutes 30] [--repeats 3] [--online-seconds 60]
        [--output PATH]
"""

import os
from pathlib import Path
import tempfile
import time
from typing import Dict

import numpy as np

import benchlib
from headneck_analysis import sickness as sk
from headneck_bringup import proc_watch

TARGET_S = 1.0
"""The target for a 30-min record, s."""


def _record(n: int, dt: float):
    t = np.arange(n) * dt
    f = np.column_stack([1.5 * np.sin(2 * np.pi * 0.2 * t), 1.0 * np.sin(2 * np.pi * 0.13 * t),
                         9.81 + 0.8 * np.sin(2 * np.pi * 0.3 * t)])
    om = np.column_stack([0.1 * np.sin(2 * np.pi * 0.3 * t), 0.15 * np.sin(2 * np.pi * 0.2 * t),
                          0.2 * np.sin(2 * np.pi * 0.1 * t)])
    return f, om


NODE_MODULE = 'headneck_monitor.sickness_node'
START_LINE = 'start permit sent'
"""The launcher's line at tick 0 (headneck_bringup.trial)."""
END_MARGIN = 0.5
"""s, our choice: the second reading comes this long before the trial's end (the node is still
running and not yet stepping its final samples)."""
STARTUP_TIMEOUT = 120.0
"""s: node start-up, graph match and warm start (first run may compile)."""


def online_cpu_share(seconds: float) -> Dict[str, object]:
    """The sickness node's CPU share in a real-time trial of ``seconds`` s (module doc)."""
    with tempfile.TemporaryDirectory() as tmp:
        bag_dir = Path(tmp) / 'bag'
        launch = benchlib.Launched(benchlib.launcher_command(
            benchlib.STACK, 'realtime', seconds, bag_dir), new_session=True)
        proc = launch.proc
        pid, first = None, None
        deadline = time.monotonic() + STARTUP_TIMEOUT
        while first is None and proc.poll() is None and time.monotonic() < deadline:
            pid = pid or benchlib.child_pid(proc.pid, NODE_MODULE)
            if pid is not None and launch.saw(START_LINE):
                first = (time.monotonic(), proc_watch.read_cpu(pid))
            time.sleep(0.02)
        second = None
        if first is not None and first[1] is not None:
            time.sleep(max(0.0, seconds - END_MARGIN))
            second = (time.monotonic(), proc_watch.read_cpu(pid))
        code = launch.finish(seconds + STARTUP_TIMEOUT)
        log = Path(f'{bag_dir}_logs') / 'sickness.log'
        final = ([ln for ln in log.read_text().splitlines() if 'final ' in ln]
                 if log.is_file() else [])
    if first is None or second is None or first[1] is None or second[1] is None:
        raise SystemExit('bench_sickness: the trial did not run (launcher output):\n'
                         + '\n'.join(launch.lines[-30:]))
    hz = os.sysconf('SC_CLK_TCK')
    share = (second[1][1] - first[1][1]) / hz / (second[0] - first[0])
    return {'online_node_cpu_share': share, 'online_seconds': seconds,
            'online_window_s': second[0] - first[0], 'online_launcher_exit': code,
            'online_node_final': final}


def main() -> None:
    parser = benchlib.parser(__doc__)
    parser.add_argument('--minutes', type=float, default=30.0)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--online-seconds', type=float, default=20.0,
                        help='real-time trial length for the node CPU share, s (0: skip)')
    benchlib.add_output(parser, 'bench_sickness')
    args = parser.parse_args()
    dt = sk.DEFAULT_DT
    n = int(round(args.minutes * 60 / dt))
    f, om = _record(n, dt)
    sk.simulate_svc(f[:1000], om[:1000])   # warm-up: compile/load the generated C
    svc, msd, total = [], [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        res = sk.simulate_svc(f, om)
        t1 = time.perf_counter()
        m = sk.msdv(f[:, 2] - sk.SVC_G_NORM, 1.0 / dt)
        t2 = time.perf_counter()
        svc.append(t1 - t0)
        msd.append(t2 - t1)
        total.append(t2 - t0)
    summary = {
        'benchmark': 'bench_sickness',
        'samples': n, 'dt_s': dt, 'minutes': args.minutes, 'repeats': args.repeats,
        'svc_s_median': float(np.median(svc)), 'msdv_s_median': float(np.median(msd)),
        'total_s_median': float(np.median(total)), 'total_s_max': float(np.max(total)),
        'target_s': TARGET_S, 'meets_target': bool(np.median(total) <= TARGET_S),
        'svc_backend': type(sk.svc_chunk_runner()).__name__,
        'msi_final_percent': float(res.msi[-1]), 'msdv_z': m,
        'online_node_cpu_share': None,
        'host': benchlib.machine('machine', 'cpus', 'python'),
    }
    if args.online_seconds > 0:
        summary.update(online_cpu_share(args.online_seconds))
    benchlib.save(summary, args.output)


if __name__ == '__main__':
    main()
