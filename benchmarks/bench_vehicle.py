"""vehicle import: the time of a 30-minute drive and the mount found over random mountings.

Synthetic drives of :mod:`headneck_vehicle.synthetic` (a known truth: a device mounted in a
known orientation, a gyro bias of 0.01 rad/s, noise about twice a phone's, a lever arm of
0.94 m to the seat):

- ``import_30min``: ``vehicle import`` (the CLI's whole work in this process: read and check
  the CSV, find the mount, gyro bias, gravity, lever arm, anti-alias and 200 Hz, write the
  trunk CSV, its JSON and figure) of a ``--minutes`` drive at ``--rate`` Hz, timed with
  ``time.perf_counter``; the drive's duration over that time is the import's speed-up;
- ``ride``: ``vehicle run`` of a ``--ride-minutes`` drive (import, the offline closed loop of
  the occupant, IMUs, motion sickness, report), timed; its speed-up over the drive;
- ``mounts``: the angle (deg) between the mount found and the truth over ``--mountings``
  uniformly random device orientations (scipy's ``Rotation.random``, seed 0) of a 2-minute
  drive at 50 Hz with a speed column, and over ``--mountings-no-speed`` without one; the
  confidence each reported.

Prints a JSON summary; the last line printed is the path of the saved JSON (default
bench_results/bench_vehicle.json under the repository root).

Usage (from the repository root, in the development shell; ~3 min with the defaults)::

    python benchmarks/bench_vehicle.py [--minutes 30] [--rate 100] [--ride-minutes 5]
        [--mountings 100] [--mountings-no-speed 20] [--output PATH]
"""

from collections import Counter
import contextlib
import io
from pathlib import Path
import tempfile
import time
from typing import Any, Dict

import numpy as np
from scipy.spatial.transform import Rotation

import benchlib
from headneck_vehicle.cli import main as vehicle
from headneck_vehicle.mount import estimate_mount, matrix_rpy, rotation_angle_deg
from headneck_vehicle.recording import read_csv
from headneck_vehicle.synthetic import device_csv
from headneck_vehicle.trunk import uniform


def import_time(work: Path, minutes: float, rate: float) -> Dict[str, Any]:
    """The import of a ``minutes`` drive at ``rate`` Hz, timed."""
    csv = work / 'drive.csv'
    device_csv(csv, rate, [4.0, -12.0, 60.0], seconds=minutes * 60.0)
    out = work / 'trunk.csv'
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        code = vehicle(['import', str(csv), '-o', str(out)])
    seconds = time.perf_counter() - t0
    return {'exit_code': code, 'drive_s': minutes * 60.0, 'rate_hz': rate,
            'input_mb': round(csv.stat().st_size / 1e6, 1), 'import_s': round(seconds, 2),
            'speed_up': round(minutes * 60.0 / seconds, 1)}


def ride_time(work: Path, minutes: float) -> Dict[str, Any]:
    """``vehicle run`` of a ``minutes`` drive at 50 Hz, timed."""
    csv = work / 'ride.csv'
    device_csv(csv, 50.0, [0.0, 5.0, 20.0], seconds=minutes * 60.0)
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        code = vehicle(['run', str(csv), '--out', str(work / 'ride')])
    seconds = time.perf_counter() - t0
    return {'exit_code': code, 'drive_s': minutes * 60.0, 'run_s': round(seconds, 2),
            'speed_up': round(minutes * 60.0 / seconds, 2)}


def mount_errors(work: Path, n: int, speed: bool) -> Dict[str, Any]:
    """Mount errors (deg) over ``n`` random device orientations."""
    errors, confidence = [], Counter()
    rotations = Rotation.random(n, random_state=0 if speed else 1)
    for i, rot in enumerate(rotations):
        truth = rot.as_matrix()                           # device -> vehicle
        rpy = np.degrees(matrix_rpy(truth))
        csv = work / 'm.csv'
        device_csv(csv, 50.0, rpy, speed=speed, seed=i)
        rec = read_csv(csv)
        _, f, w, v = uniform(rec)
        found = estimate_mount(f, w, rec.rate, v)
        errors.append(rotation_angle_deg(found.r, truth))
        confidence[found.confidence] += 1
    arr = np.array(errors)
    return {'n': n, 'speed': speed, 'error_deg_p50': round(float(np.median(arr)), 3),
            'error_deg_p95': round(float(np.percentile(arr, 95)), 3),
            'error_deg_max': round(float(arr.max()), 3),
            'within_2_deg': int((arr < 2.0).sum()), 'confidence': dict(confidence)}


def main() -> None:
    p = benchlib.parser(__doc__)
    p.add_argument('--minutes', type=float, default=30.0)
    p.add_argument('--rate', type=float, default=100.0)
    p.add_argument('--ride-minutes', type=float, default=5.0)
    p.add_argument('--mountings', type=int, default=100)
    p.add_argument('--mountings-no-speed', type=int, default=20)
    benchlib.add_output(p, 'bench_vehicle')
    args = p.parse_args()
    speed = benchlib.host_speed()
    with tempfile.TemporaryDirectory(prefix='bench_vehicle_') as tmp:
        work = Path(tmp)
        summary = {
            'benchmark': 'bench_vehicle', 'host_speed': speed,
            'import_30min': import_time(work, args.minutes, args.rate),
            'ride': ride_time(work, args.ride_minutes),
            'mounts': [mount_errors(work, args.mountings, True),
                       mount_errors(work, args.mountings_no_speed, False)],
            'machine': benchlib.machine('cpus', 'platform'),
        }
    summary['targets'] = {
        'import_at_least_10x_faster_than_the_drive': summary['import_30min']['speed_up'] >= 10,
        'run_at_least_10x_faster_than_the_drive': summary['ride']['speed_up'] >= 10,
        'mount_within_2_deg_with_speed':
            summary['mounts'][0]['within_2_deg'] == summary['mounts'][0]['n']}
    benchlib.save(summary, args.output)


if __name__ == '__main__':
    main()
