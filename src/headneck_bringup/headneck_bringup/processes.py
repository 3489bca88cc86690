"""The node processes of a trial: start (through :mod:`headneck_bringup.child_exec`),
scheduling (niceness, CPUs, named threads, SCHED_FIFO priorities), stop, log tail and the
Fast DDS shared memory a process has mapped. Linux only (/proc, sched_setaffinity).
"""

from dataclasses import dataclass
import fnmatch
import os
from pathlib import Path
import signal
import subprocess
import sys
from typing import Dict, List, Mapping, Optional, Sequence, Set, Tuple

from headneck_bringup.stack import Scheduling

TERM_WAIT = 3.0
"""s, our choice: a node still running ``shutdown_timeout`` after SIGINT gets this long after
SIGTERM (rclpy's handler shuts the context down, as for SIGINT) before SIGKILL."""
KILL_WAIT = 3.0
"""s, our choice: how long to wait for the kernel to reap a SIGKILLed group."""


@dataclass
class Proc:
    """A started node process and its log file."""

    key: str
    popen: subprocess.Popen
    log: Path
    exited_at: Optional[float] = None
    stopped_by_us: bool = False
    signal_needed: str = ''


def start(key: str, cmd: Sequence[str], env: Mapping[str, str], log_dir: Path) -> Proc:
    """Start ``cmd`` in a session of its own, through :mod:`headneck_bringup.child_exec` (the
    parent-death signal without a ``preexec_fn``), output to ``<log_dir>/<key>.log``."""
    log_dir.mkdir(parents=True, exist_ok=True)
    log = log_dir / f'{key}.log'
    out = open(log, 'wb')
    wrapped = [sys.executable, '-m', 'headneck_bringup.child_exec', str(os.getpid()), *cmd]
    try:
        p = subprocess.Popen(wrapped, env=dict(env), stdout=out, stderr=subprocess.STDOUT,
                             start_new_session=True)
    finally:
        out.close()
    return Proc(key, p, log)


def apply_scheduling(pid: int, sched: Scheduling, allowed: Optional[Set[int]] = None,
                     all_threads: bool = False) -> List[str]:
    """Set niceness and CPU affinity of process ``pid`` (see :class:`Scheduling`; its main
    thread only unless ``all_threads``: Linux applies both per thread, and threads started
    later inherit them). ``allowed``: the CPUs that may be used (default: this thread's).
    Returns warnings (nothing that could not be applied is fatal: the trial runs
    unscheduled)."""
    warnings = []
    tids = _threads(pid) if all_threads else [pid]
    if sched.cpus is not None:
        cpus, warning = _usable_cpus(sched.cpus, allowed)
        if warning:
            warnings.append(f'cpus {warning}')
        if cpus:
            try:
                for tid in tids:
                    os.sched_setaffinity(tid, cpus)
            except OSError as exc:
                warnings.append(f'cpus {cpus}: {exc.strerror}')
    if sched.nice is not None:
        try:
            for tid in tids:
                os.setpriority(os.PRIO_PROCESS, tid, sched.nice)
        except OSError as exc:
            warnings.append(f'nice {sched.nice}: {exc.strerror}')
    return warnings


def _usable_cpus(want: Sequence[int],
                 allowed: Optional[Set[int]]) -> Tuple[List[int], Optional[str]]:
    """The CPUs of ``want`` this process may use (``allowed``, default this thread's
    affinity), and what was dropped (None if nothing)."""
    allowed = os.sched_getaffinity(0) if allowed is None else allowed
    cpus = sorted(set(want) & allowed)
    missing = sorted(set(want) - allowed)
    return cpus, (f'{missing} not available (allowed {sorted(allowed)})' if missing else None)


def _threads(pid: int) -> List[int]:
    """Thread ids of process ``pid`` (empty if it is gone)."""
    try:
        return sorted(int(t) for t in os.listdir(f'/proc/{pid}/task'))
    except OSError:
        return []


def _thread_name(pid: int, tid: int) -> str:
    try:
        return Path(f'/proc/{pid}/task/{tid}/comm').read_text().strip()
    except OSError:
        return ''


NO_SUCH_THREAD = 'no thread of that name'
"""End of the :func:`apply_thread_cpus` warning for a pattern that matches no thread."""


def apply_thread_cpus(pid: int, sched: Scheduling,
                      allowed: Optional[Set[int]] = None) -> Tuple[List[str], List[str]]:
    """Move the threads of ``pid`` whose name matches a :attr:`Scheduling.threads` pattern to
    that pattern's CPUs. Returns (what was done, warnings)."""
    done: List[str] = []
    warnings: List[str] = []
    tids = _threads(pid)
    for pattern, want in sched.threads.items():
        cpus, warning = _usable_cpus(want, allowed)
        if warning:
            warnings.append(f'threads {pattern!r}: cpus {warning}')
        if not cpus:
            continue
        moved = []
        for tid in tids:
            name = _thread_name(pid, tid)
            if name and fnmatch.fnmatchcase(name, pattern):
                try:
                    os.sched_setaffinity(tid, cpus)
                    moved.append(name)
                except OSError as exc:
                    warnings.append(f'thread {name} ({tid}): cpus {cpus}: {exc.strerror}')
        if moved:
            done.append(f'{len(moved)} thread(s) {pattern!r} ({", ".join(sorted(set(moved)))}) '
                        f'on cpus {cpus}')
        else:
            warnings.append(f'threads {pattern!r}: {NO_SUCH_THREAD}')
    return done, warnings


def fifo_refusal(capable: Optional[bool] = None, rtprio: Optional[int] = None) -> str:
    """Why SCHED_FIFO is refused to this process: CAP_SYS_NICE and RLIMIT_RTPRIO (by default
    this process's own)."""
    import resource
    from headneck_common.realtime import has_capability
    if capable is None:
        capable = has_capability(CAP_SYS_NICE)
    if rtprio is None:
        rtprio = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
    if capable:
        return 'refused although CAP_SYS_NICE is held (a container or cgroup without RT time?)'
    return (f'no CAP_SYS_NICE and RLIMIT_RTPRIO {rtprio} (ulimit -r; '
            '/etc/security/limits.conf rtprio)')


CAP_SYS_NICE = 23
"""Capability bit number of CAP_SYS_NICE (<linux/capability.h>)."""


def thread_priority(name: str, sched: Scheduling) -> Optional[int]:
    """The real-time priority a thread of this name gets (:attr:`Scheduling.thread_fifo`,
    the first matching pattern, else :attr:`Scheduling.fifo`; None: leave it)."""
    for pattern, prio in sched.thread_fifo.items():
        if fnmatch.fnmatchcase(name, pattern):
            return prio
    return sched.fifo


def apply_fifo(pid: int, sched: Scheduling) -> Tuple[List[str], List[str]]:
    """Set the real-time priority of every thread of ``pid`` (:func:`thread_priority`:
    1..99 SCHED_FIFO, 0 SCHED_OTHER). Returns (what was done, warnings); a refusal (EPERM)
    stops at the first thread with one warning naming the reason."""
    done: Dict[str, List[str]] = {}
    for tid in _threads(pid):
        name = _thread_name(pid, tid)
        prio = thread_priority(name, sched)
        if prio is None:
            continue
        policy = os.SCHED_FIFO if prio > 0 else os.SCHED_OTHER
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(prio))
        except PermissionError:
            return [], [f'SCHED_FIFO {prio}: not permitted: {fifo_refusal()}']
        except ProcessLookupError:
            continue    # the thread ended meanwhile
        except OSError as exc:
            return [], [f'SCHED_FIFO {prio}: {exc.strerror}']
        label = f'SCHED_FIFO {prio}' if prio > 0 else 'SCHED_OTHER'
        done.setdefault(label, []).append(name)
    out = [f'{label} on {len(names)} thread(s)'
           + (f' ({", ".join(sorted(set(names)))})' if len(set(names)) <= 3 else '')
           for label, names in sorted(done.items())]
    return ['; '.join(out)] if out else [], []


def stop(proc: Proc, timeout: float) -> int:
    """SIGINT (then wait ``timeout`` s), SIGTERM (TERM_WAIT), SIGKILL (KILL_WAIT) the process
    group; return the exit code."""
    for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, TERM_WAIT),
                      (signal.SIGKILL, KILL_WAIT)):
        if proc.popen.poll() is not None:
            break
        proc.stopped_by_us = True
        proc.signal_needed = sig.name
        try:
            os.killpg(proc.popen.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.popen.wait(wait)
        except subprocess.TimeoutExpired:
            continue
    code = proc.popen.wait()
    # the group may hold children of the node; make sure none survives
    try:
        os.killpg(proc.popen.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    return code


def tail(path: Path, lines: int = 8) -> str:
    try:
        text = path.read_text(errors='replace').rstrip().splitlines()
    except OSError:
        return ''
    return '\n'.join('    ' + line for line in text[-lines:])


def shm_mapped(pid: int) -> List[str]:
    """Fast DDS shared-memory files (/dev/shm/fastrtps_*) a live process has mapped.

    /dev/shm is shared by every user of the machine, so a before/after listing cannot tell
    our segments from others'; the process's own memory map can.
    """
    try:
        with open(f'/proc/{pid}/maps') as f:
            return sorted({line.split()[-1] for line in f
                           if '/dev/shm/' in line and 'fastrtps' in line})
    except OSError:
        return []
