"""Helpers for tests that start nodes as real processes (used by every package's tests).

Each call of :func:`ros_test_env` gives a fresh DDS domain on localhost only, reserved for this
process with a lock file, so concurrent test runs on one machine never share a domain.
"""

from collections import deque
import fcntl
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import tempfile
from typing import Deque, Dict, List, Mapping, Optional, Sequence, Tuple

DOMAIN_IDS = range(1, 102)
"""ROS_DOMAIN_ID values the tests use: 1..101. ROS 2 documents 0..101 as the safe range on
Linux (Fast DDS derives its UDP ports from the domain id; above 101 they can fall into the
ephemeral port range, and 232 is the largest that has ports at all); 0 is the default that
other software on the machine may use."""


LOCK_DIR = Path(tempfile.gettempdir()) / 'headneck-ros-domains'
"""Lock files ``<id>.lock`` by which the test processes of this machine reserve domains."""
HELD_DOMAINS = 8
"""Domains a process keeps reserved: the current test's and the few before it (whose child
processes have ended by then); older reservations are released."""


class DomainCycle:
    """Hands out the ids of DOMAIN_IDS in a cycle that starts at a random offset and skips
    ``own``, the domain the run itself was given (the in-process tests use it). A cycle, not a
    random draw: every id is handed out once before the first comes back, by then long free
    (every test ends its processes). With ``lock_dir``, an id is handed out only if this
    process can take an exclusive ``flock`` on ``<lock_dir>/<id>.lock``, so concurrent test
    runs skip each other's domains (the kernel drops the locks of a process that ends); if a
    whole cycle finds none free, the next id is handed out unreserved rather than waiting."""

    def __init__(self, seed: int, own: Optional[str] = None,
                 lock_dir: Optional[Path] = LOCK_DIR) -> None:
        offset = random.Random(seed).randrange(len(DOMAIN_IDS))
        self.order = [DOMAIN_IDS[(offset + i) % len(DOMAIN_IDS)]
                      for i in range(len(DOMAIN_IDS))]
        self.own = own
        self.lock_dir = lock_dir
        self.taken = 0
        self.held: Deque[Tuple[int, int]] = deque()
        """(domain, lock file descriptor) of the reservations, oldest first."""
        self.kept: List[int] = []
        """Lock file descriptors of :meth:`take_own`'s reservations (never released)."""

    def take(self) -> int:
        """The next domain id (reserved when there is a lock directory)."""
        fallback = None
        for _ in range(len(self.order) + 1):
            domain = self.order[self.taken % len(self.order)]
            self.taken += 1
            if str(domain) == self.own:
                continue
            if fallback is None:
                fallback = domain
            if self.lock_dir is None or self._reserve(domain):
                return domain
        return fallback

    def _reserve(self, domain: int) -> bool:
        """Lock ``domain`` for this process (False if another process holds it)."""
        if any(d == domain for d, _ in self.held):
            return True
        self.lock_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.lock_dir / f'{domain}.lock', os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:      # held by another test process: not free
            os.close(fd)
            return False
        self.held.append((domain, fd))
        while len(self.held) > HELD_DOMAINS:
            os.close(self.held.popleft()[1])      # closing the file releases its lock
        return True

    def take_own(self) -> int:
        """Reserve a domain for the rest of this process's life and make it ``own`` (never
        handed out by :meth:`take`): the domain of a test worker's in-process tests when
        several test processes run side by side (pytest-xdist)."""
        domain = self.take()
        for i, (d, fd) in enumerate(self.held):
            if d == domain:     # out of the rotation: kept until the process ends
                del self.held[i]
                self.kept.append(fd)
                break
        self.own = str(domain)
        return domain


_DOMAINS = DomainCycle(os.getpid() ^ random.getrandbits(32), os.environ.get('ROS_DOMAIN_ID'))


def own_test_domain() -> int:
    """Reserve a domain for this test process's in-process tests, set it as its
    ``ROS_DOMAIN_ID`` (with localhost discovery) and return it: each pytest-xdist worker
    calls this before its first test, so two workers' in-process nodes never meet."""
    domain = _DOMAINS.take_own()
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return domain


def ros_test_env(extra: Optional[Mapping[str, str]] = None) -> Dict[str, str]:
    """Environment for child processes: a fresh ROS_DOMAIN_ID from DOMAIN_IDS (unique until all
    101 have been handed out, then reused in the same order), localhost discovery."""
    domain = _DOMAINS.take()
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    if extra:
        env.update(extra)
    return env


def start_node(module: str, args: Sequence[str] = (), env: Optional[Mapping[str, str]] = None,
               log: Optional[Path] = None) -> subprocess.Popen:
    """Start ``python -m module args`` (a node's main) in its own process group."""
    if log is None:
        return subprocess.Popen([sys.executable, '-m', module, *args],
                                env=dict(env or os.environ), stdout=subprocess.DEVNULL,
                                stderr=subprocess.STDOUT, start_new_session=True)
    with open(log, 'wb') as out:  # the child has its own copy of the handle
        return subprocess.Popen([sys.executable, '-m', module, *args],
                                env=dict(env or os.environ), stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)


def ros_args(params: Mapping[str, object] = (), params_file: Optional[Path] = None,
             remaps: Mapping[str, str] = ()) -> List[str]:
    """Build ``--ros-args -p k:=v ... --params-file f -r a:=b`` for a node process."""
    out = ['--ros-args']
    if params_file is not None:  # first: in rcl the last assignment wins, so -p overrides it
        out += ['--params-file', str(params_file)]
    for k, v in dict(params).items():
        if isinstance(v, bool):
            v = 'true' if v else 'false'
        out += ['-p', f'{k}:={v}']
    for a, b in dict(remaps).items():
        out += ['-r', f'{a}:={b}']
    return out


def stop_process(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT, then SIGTERM, then SIGKILL the process group; return the exit code."""
    for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
        if proc.poll() is not None:
            break
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(wait)
        except subprocess.TimeoutExpired:
            continue
    return proc.wait()
