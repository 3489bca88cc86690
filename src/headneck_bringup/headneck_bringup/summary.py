"""What the launcher prints about a trial: the progress bar, the numbers of the nodes'
/diagnostics and the end-of-trial summary (node exit codes, ticks and deadline misses,
messages per topic in the bag, lockstep speed-up, resident memory, Fast DDS shared memory),
which also decides the exit code.
"""

import math
import os
from pathlib import Path
import signal
import subprocess
import sys
from typing import Dict, List, Mapping, Optional

from headneck_bag import bag, trial_summary
from headneck_bringup.proc_watch import LOAD_WARN_RATE, LOAD_WARN_WINDOW
from headneck_bringup.processes import tail

EXIT_OK = 0
EXIT_NODE_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_NOT_KEPT_UP = 3
"""The trial ran to its end but missed more deadlines than the stack's max_deadline_misses."""
EXIT_INTERRUPTED = 130
"""Exit codes: 130 = 128 + SIGINT, the shell convention for Ctrl-C."""


def progress_line(label: str, t: float, total: float, width: int = 30,
                  note: str = '') -> str:
    """``label  1.20/3.00 s [#########.....]  40%  note`` (t, total in s)."""
    frac = 0.0 if total <= 0 else min(max(t / total, 0.0), 1.0)
    filled = int(round(frac * width))
    return (f'{label} {t:7.2f}/{total:.2f} s [{"#" * filled}{"." * (width - filled)}] '
            f'{100 * frac:3.0f}%  {note}')


def diagnostic_numbers(values: Mapping[str, str]) -> Dict[str, float]:
    """Numeric values of a DiagnosticStatus (key -> float), non-numbers skipped."""
    out = {}
    for k, v in values.items():
        try:
            out[k] = float(v)
        except (TypeError, ValueError):
            continue
    return out


def plant_speed_up(numbers: Mapping[str, float]) -> Optional[float]:
    """Sim time per wall time of a plant's run: its whole-run tick rate x dt (dt =
    plant_time_s / tick, from its diagnostics); None if they are missing."""
    rate, t, k = (numbers.get(key) for key in ('run_tick_rate_hz', 'plant_time_s', 'tick'))
    if rate is None or not t or not k or not math.isfinite(rate):
        return None
    return rate * t / k


def pick(numbers: Mapping[str, float], *words: str) -> Optional[float]:
    """The first value whose key contains every word (case-insensitive), or None."""
    for k, v in numbers.items():
        if all(w in k.lower() for w in words):
            return v
    return None


def print_summary(trial, code: int, t_run: Optional[float], t_end: float) -> int:
    """Print the end-of-trial summary of ``trial`` (a :class:`headneck_bringup.trial.Trial`
    after its run: ``t_run``, ``t_end`` monotonic s of the start permit and of the end);
    return the exit code (``code``, or EXIT_NODE_FAILED if a failure was noted)."""
    print('[trial] summary', flush=True)
    for key, p in trial.procs.items():
        rc = p.popen.returncode
        how = f' (needed {p.signal_needed})' if p.signal_needed not in ('', 'SIGINT') else ''
        print(f'  node {key:<9} exit {rc}{how}')
        if rc not in (0, None) and not (p.stopped_by_us and rc == -signal.SIGINT):
            if not any(f.startswith(key) for f in trial.failures):
                trial.failures.append(f'{key} exited with code {rc}')
            print(tail(p.log))
    if t_run is not None and not trial.finished_before_match:
        wall = t_end - t_run
        sim = trial.sim_ns / 1e9 if trial.sim_ns is not None else None
        # since this process saw the match, which may come after the plant started: the
        # speed-up below comes from the plant's own tick rate instead
        print(f'  wall time {wall:.2f} s'
              + (f', sim time {sim:.3f} s' if trial.plan.mode == 'lockstep' and sim else ''))
    for name, numbers in sorted(trial.diag.items()):
        misses = pick(numbers, 'deadline')
        if misses is None:
            continue  # only the plant counts deadline misses
        ticks = pick(numbers, 'tick')
        print(f'  {name}: ticks {ticks if ticks is not None else "?"} '
              f'deadline misses {misses:g} (last /diagnostics)')
    numbers = (bag_numbers(trial.plan.bag_dir, trial.failures)
               if trial.plan.bag_dir is not None else None)
    if trial.plan.mode == 'lockstep':
        # the plant's last diagnostics: from the bag, else as received here
        plant = (diagnostic_numbers(numbers.plant) if numbers is not None else
                 next((v for v in trial.diag.values() if pick(v, 'deadline') is not None),
                      {}))
        speed = plant_speed_up(plant)
        if speed is not None:
            print(f'  speed-up x{speed:.2f} (the plant\'s whole-run tick rate x dt, from '
                  'its diagnostics)')
    if trial.rss_start:
        mb = 1.0 / (1 << 20)
        print('  resident memory (MB) at tick 0 -> at the end: ' + ', '.join(
            f'{k} {trial.rss_start[k] * mb:.1f} -> {trial.rss_end[k] * mb:.1f}'
            if trial.rss_start.get(k) and trial.rss_end.get(k) else f'{k} ?'
            for k in trial.rss_start))
    shares = trial.cpu.shares()
    if shares:
        print(f'  CPU over the run ({trial.cpu.seconds():.0f} s, % of one CPU): '
              + ', '.join(f'{k} {v:.0f}' for k, v in shares.items())
              + f'; sum {sum(shares.values()):.0f} %')
    if trial.plan.mode == 'realtime' and code == EXIT_OK and not trial.failures:
        plant = (diagnostic_numbers(numbers.plant) if numbers is not None and numbers.plant
                 else next((v for v in trial.diag.values() if pick(v, 'deadline') is not None),
                           {}))
        code = kept_up(plant, trial.plan.stack.max_deadline_misses)
    if trial.load_warnings:
        print(f'  load warnings: {trial.load_warnings} (deadline misses > '
              f'{100 * LOAD_WARN_RATE:g} % over {LOAD_WARN_WINDOW:g} s)')
    if trial.shm:
        shm_report(trial.shm)
    for f in trial.failures:
        print(f'[trial] FAILED: {f}', flush=True)
    if trial.failures and code == EXIT_OK:
        code = EXIT_NODE_FAILED
    print(f'[trial] exit {code}', flush=True)
    return code


def kept_up(plant: Mapping[str, float], limit: float) -> int:
    """EXIT_OK if the plant's deadline misses (its diagnostics ``deadline_misses`` of
    ``tick``) are at most ``limit`` (a fraction), else EXIT_NOT_KEPT_UP with a line saying
    so: the bag then shows the policy follower more than the model."""
    misses, ticks = plant.get('deadline_misses'), plant.get('tick')
    if misses is None or not ticks:
        return EXIT_OK
    if misses / ticks <= limit:
        return EXIT_OK
    print(f'[trial] DID NOT KEEP UP: deadline misses {misses:.0f} of {ticks:.0f} ticks '
          f'({100 * misses / ticks:.2f} % > {100 * limit:g} %): the machine was too busy for '
          'this trial; its bag shows the policy follower, not only the model (exit '
          f'{EXIT_NOT_KEPT_UP})', flush=True)
    return EXIT_NOT_KEPT_UP


def shm_report(shm: Mapping[str, List[str]]) -> None:
    """Segments our processes mapped that are still there: clean those of dead owners.

    ``fastdds shm clean`` removes only segments whose owners are dead (Fast DDS checks
    the owner's lock), so a live participant of another user is never touched.
    """
    ours = sorted({seg for segs in shm.values() for seg in segs})
    left = [seg for seg in ours if os.path.exists(seg)]
    cleaned = 0
    if left:
        tool = Path(sys.executable).parent / 'fastdds'
        if tool.is_file():
            subprocess.run([str(tool), 'shm', 'clean'], capture_output=True, timeout=30,
                           check=False)
        still = [seg for seg in left if os.path.exists(seg)]
        cleaned, left = len(left) - len(still), still
    # Every node of the trial has exited, so a data segment (one per participant) that is
    # still there is stale. Port segments (fastrtps_port<N>) are shared by all
    # participants on the machine (e.g. the caller's own) and stay while one lives.
    stale = [seg for seg in left if not os.path.basename(seg).startswith('fastrtps_port')]
    in_use = [seg for seg in left if seg not in stale]
    print(f'  shared memory: {len(ours)} Fast DDS segment(s) used by the nodes, {cleaned} '
          f'stale cleaned, {len(stale)} stale left'
          + (f' {stale}' if stale else '')
          + f', {len(in_use)} shared port segment(s) in use by live processes'
          + (f' {in_use}' if in_use else ''))


def bag_numbers(d: Path, failures: List[str]) -> Optional[trial_summary.TrialNumbers]:
    """Print the bag's topics and the trial's numbers read from it (repairing a bag without
    metadata first); a bag that cannot be read adds to ``failures`` and gives None."""
    try:
        if not (d / bag.METADATA_FILE).is_file():
            print(f'  bag {d}: no metadata.yaml (recorder killed?): repairing')
            bag.repair_bag(d)
        s = bag.bag_summary(d)
    except bag.BagError as exc:
        failures.append(f'bag: {exc}')
        return None
    print(f'  bag {d}: {s["messages"]} messages, {s["duration_ns"] / 1e9:.2f} s')
    for name, type_name, count in s['topics']:
        print(f'    {name:<26} {count:>7}  {type_name}')
    try:
        numbers = trial_summary.read_trial(d)
    except Exception as exc:  # noqa: BLE001 - any reader failure is reported, not fatal
        failures.append(f'bag: cannot read {d}: {type(exc).__name__}: {exc}')
        return None
    for line in numbers.lines():
        print(line)
    return numbers
