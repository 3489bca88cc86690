"""What the benchmark scripts share: their command line, the machine description, distribution
summaries, the saved JSON, and running ``launch_trial`` and reading its figures.

Not a benchmark itself. The scripts import it as ``import benchlib``: Python puts the
directory of the script it runs first on ``sys.path``, so ``python benchmarks/bench_x.py``
finds this file beside it.
"""

import argparse
import json
import math
import os
from pathlib import Path
import platform
import statistics
import subprocess
import sys
import threading
import time
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
"""The repository root."""
STACK = ROOT / 'config' / 'stack.yaml'
"""The shipped stack the trial benchmarks run."""
RESULTS = ROOT / 'bench_results'
"""Where the JSON summaries go by default (``<name>.json``)."""
DEFAULT_PROFILE = 'ap_0p3_4p0'
"""The paper's 0.3-4 Hz AP multisine, the benchmarks' default perturbation."""
LAUNCHER_MODULE = 'headneck_bringup.launcher'
"""The module of ``launch_trial``."""
SUMMARY_LINE = '[trial] summary'
"""The first line of the launcher's summary."""

MACHINE_FIELDS: Dict[str, Callable[[], Any]] = {
    'platform': platform.platform,
    'python': platform.python_version,
    'machine': platform.machine,
    'cpus': os.cpu_count,
    'loadavg_1m': lambda: os.getloadavg()[0],
    'load_average_1min_at_end': lambda: os.getloadavg()[0],
}
"""What :func:`machine` can report, by the key each benchmark's JSON has always used."""


# -- command line and results --------------------------------------------------------------------

def parser(doc: str) -> argparse.ArgumentParser:
    """An argument parser described by the first line of a script's docstring."""
    return argparse.ArgumentParser(description=doc.splitlines()[0])


def add_profile(p: argparse.ArgumentParser) -> None:
    """``--profile``: the perturbation profile (default :data:`DEFAULT_PROFILE`)."""
    p.add_argument('--profile', default=DEFAULT_PROFILE, help='perturbation profile')


def add_keep(p: argparse.ArgumentParser) -> None:
    """``--keep``: a directory that keeps the trials' bags (default: a temporary one)."""
    p.add_argument('--keep', type=Path, default=None,
                   help='keep the bags under this directory (default: a temporary one)')


def add_output(p: argparse.ArgumentParser, name: str) -> None:
    """``--output``: the JSON file (default bench_results/<name>.json)."""
    p.add_argument('--output', type=Path, default=RESULTS / f'{name}.json')


def machine(*keys: str) -> Dict[str, Any]:
    """The machine description under ``keys`` (of :data:`MACHINE_FIELDS`), in that order."""
    return {k: MACHINE_FIELDS[k]() for k in keys}


def distribution(values: Sequence[float]) -> Dict[str, float]:
    """p50, p99, max, mean and count of ``values`` (NaN and count 0 when there are none)."""
    arr = np.asarray(values, dtype=float)
    if arr.size == 0:
        return {'p50': math.nan, 'p99': math.nan, 'max': math.nan, 'n': 0}
    return {'p50': float(np.percentile(arr, 50)), 'p99': float(np.percentile(arr, 99)),
            'max': float(arr.max()), 'mean': float(arr.mean()), 'n': int(arr.size)}


HOST_SPEED_N = 1_000_000
HOST_SPEED_REPEAT = 15
"""Repetitions of the reference workload (~40-80 ms each here: ~1 s in all, long enough to
see a slow stretch of a shared host, which a best of 5 in 0.2 s may sit entirely inside)."""


def host_speed() -> Dict[str, Any]:
    """A fixed CPU-bound reference workload timed on this host now (pure Python, one core:
    ``sum(i * i for i in range(HOST_SPEED_N))``, HOST_SPEED_REPEAT times), so figures taken
    on two hosts of one kind can be compared: hosts of one machine kind differ by ~2x, and one
    host's speed varies over minutes. ``python_loop_ms`` is the best repetition (the host's
    speed), ``median_ms`` the median (how it was during that second). Lower is faster."""
    times = []
    for _ in range(HOST_SPEED_REPEAT):
        t = time.perf_counter()
        sum(i * i for i in range(HOST_SPEED_N))
        times.append(time.perf_counter() - t)
    return {'python_loop_ms': round(min(times) * 1e3, 2),
            'median_ms': round(statistics.median(times) * 1e3, 2),
            'workload': f'sum(i * i for i in range({HOST_SPEED_N})), {HOST_SPEED_REPEAT} '
                        f'times, one core'}


def save(summary: Mapping[str, Any], path: Path,
         default: Optional[Callable[[Any], Any]] = None) -> Path:
    """Print ``summary`` as indented JSON (with this host's :func:`host_speed`, measured
    now, unless the benchmark measured it already), write it to ``path`` (directories
    created), then print the path: the last line a benchmark prints."""
    summary = dict(summary)
    summary.setdefault('host_speed', host_speed())
    text = json.dumps(summary, indent=2, default=default)
    print(text)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text + '\n', encoding='utf-8')
    print(path)
    return path


# -- trials through launch_trial -----------------------------------------------------------------

def launcher_command(stack: Path, mode: str, duration: float, bag: Path,
                     profile: Optional[str] = None, progress: bool = False) -> List[str]:
    """``python -m headneck_bringup.launcher`` for one trial of ``stack``."""
    cmd = [sys.executable, '-m', LAUNCHER_MODULE, '--stack', str(stack), '--mode', mode]
    if profile is not None:
        cmd += ['--profile', profile]
    cmd += ['--duration', str(duration), '--bag-dir', str(bag)]
    return cmd if progress else cmd + ['--no-progress']


def print_summary(lines: Sequence[str]) -> None:
    """Print the launcher's summary (from :data:`SUMMARY_LINE` on; all of it if it has none)."""
    first = next((i for i, line in enumerate(lines) if line.startswith(SUMMARY_LINE)), 0)
    print('\n'.join(lines[first:]), flush=True)


def run_launcher(cmd: Sequence[str], env: Optional[Mapping[str, str]] = None
                 ) -> Tuple[subprocess.CompletedProcess, float]:
    """Run a launcher to its end, print its summary; (the finished process, wall time s)."""
    t = time.monotonic()
    proc = subprocess.run(list(cmd), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True, env=None if env is None else dict(env))
    wall = time.monotonic() - t
    print_summary(proc.stdout.splitlines())
    return proc, wall


class Launched:
    """A launcher running in the background; a thread collects its output lines."""

    def __init__(self, cmd: Sequence[str], new_session: bool = False) -> None:
        self.proc = subprocess.Popen(list(cmd), stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True,
                                     start_new_session=new_session)
        self.lines: List[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip('\n'))

    def saw(self, needle: str) -> bool:
        """Whether a line so far contains ``needle``."""
        return any(needle in line for line in list(self.lines))

    def finish(self, timeout: Optional[float] = None) -> int:
        """Wait for the launcher's end and the last of its output; its exit code."""
        code = self.proc.wait(timeout)
        self._reader.join(5.0)
        return code


def child_pid(parent: int, module: str) -> Optional[int]:
    """The pid of the child of ``parent`` whose command line names ``module``, else None."""
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / 'stat').read_text().rsplit(')', 1)[1].split()[1])
            cmd = (entry / 'cmdline').read_bytes()
        except (OSError, ValueError, IndexError):
            continue    # gone meanwhile
        if ppid == parent and module.encode() in cmd:
            return int(entry.name)
    return None


def plant_timing(number: Callable[[str], float]) -> Dict[str, Dict[str, float]]:
    """Whole-run tick jitter and command round trip (ms, p50/p99/max) from the plant's
    diagnostics (``TrialNumbers.plant_number``)."""
    return {'jitter_ms': {'p50': number('run_jitter_p50_ms'), 'p99': number('run_jitter_p99_ms'),
                          'max': number('run_jitter_max_ms')},
            'round_trip_ms': {'p50': number('run_command_latency_p50_ms'),
                              'p99': number('run_command_latency_p99_ms'),
                              'max': number('run_command_latency_max_ms')}}
