"""In-process real-time set-up of a node (ROS-free): warm-up, gc freeze, mlockall.

Called by :func:`headneck_common.node.run_node` once a node is built; thread priorities and
CPU affinity are set by the launcher (headneck_bringup), not here.
"""

import gc
from typing import Mapping, Optional, Tuple

import numpy as np


def prepare_for_ticks() -> None:
    """Call once the node is built, before spinning: nothing slow on first use inside a tick.

    - Warms numpy's lazily built paths the statistics use: the first ``np.percentile`` of a
      process takes 8 ms here (0.15 ms afterwards), longer than a 5 ms tick.
    - ``gc.freeze()``: every object made at start-up (CasADi functions, compiled code, numpy
      buffers) moves to the permanent generation, so a full cyclic-GC collection inside a
      tick skips them. Measured in the MPC process with its controller built: a
      generation-2 collection 5.5 ms -> 0.0 ms.
    """
    probe = np.linspace(0.0, 1.0, 8)
    np.percentile(probe, [50.0, 99.0])
    np.median(probe)
    np.searchsorted(np.cumsum(probe), 0.5)
    gc.freeze()


MLOCKALL_ENV = 'HEADNECK_MLOCKALL'
"""Environment switch of :func:`realtime_setup`: ``1`` = lock the process's memory (set by
the launcher for the nodes whose stack ``scheduling`` says ``mlockall: true``)."""
MCL_CURRENT = 1
MCL_FUTURE = 2
"""mlockall(2) flags (Linux <asm-generic/mman-common.h>, x86 and arm; not sparc, powerpc,
alpha, whose values differ)."""
CAP_IPC_LOCK = 14
"""Capability bit number of CAP_IPC_LOCK (<linux/capability.h>): mlock beyond RLIMIT_MEMLOCK."""


def has_capability(bit: int, status_text: Optional[str] = None) -> bool:
    """Whether capability ``bit`` is in this process's effective set (``CapEff`` of
    /proc/self/status, or of ``status_text``)."""
    if status_text is None:
        try:
            with open('/proc/self/status') as f:
                status_text = f.read()
        except OSError:
            return False
    for line in status_text.splitlines():
        if line.startswith('CapEff:'):
            return bool(int(line.split()[1], 16) >> bit & 1)
    return False


def memory_lock_refusal(memlock_limit: int, capable: bool) -> Optional[str]:
    """Why mlockall(MCL_CURRENT | MCL_FUTURE) must not be tried (None: it may). With a finite
    RLIMIT_MEMLOCK and no CAP_IPC_LOCK, every allocation past the limit would fail later
    (MCL_FUTURE), so it is not attempted at all."""
    import resource
    if capable or memlock_limit == resource.RLIM_INFINITY:
        return None
    return (f'RLIMIT_MEMLOCK is {memlock_limit // 1024} KiB and the process lacks CAP_IPC_LOCK '
            '(ulimit -l unlimited, or run with the capability)')


def lock_memory() -> Optional[str]:
    """mlockall(MCL_CURRENT | MCL_FUTURE) through libc: no page fault of already touched or
    later mapped memory inside a tick. Returns None on success, else the reason it was not
    done (nothing is raised: the node runs on unlocked)."""
    import ctypes
    import errno
    import os
    import resource
    limit = resource.getrlimit(resource.RLIMIT_MEMLOCK)[0]
    refusal = memory_lock_refusal(limit, has_capability(CAP_IPC_LOCK))
    if refusal is not None:
        return refusal
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        return f'mlockall failed: {errno.errorcode.get(err, err)} ({os.strerror(err)})'
    return None


def realtime_setup(environ: Optional[Mapping[str, str]] = None) -> Tuple[str, ...]:
    """The in-process part of real-time scheduling, switched by the environment (the
    launcher's; thread priorities are set from the launcher, not here): ``MLOCKALL_ENV=1``
    locks the memory (:func:`lock_memory`). Returns one warning line per refusal, naming the
    reason (the caller logs it; the run goes on)."""
    import os
    env = os.environ if environ is None else environ
    if env.get(MLOCKALL_ENV, '') != '1':
        return ()
    reason = lock_memory()
    return () if reason is None else (f'memory not locked ({MLOCKALL_ENV}=1): {reason}',)
