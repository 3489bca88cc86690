"""What the launcher watches in /proc (ROS-free): CPU use, memory, the deadline-miss rate.

- :func:`parse_stat` / :func:`read_cpu` / :func:`snapshot`: a process's CPU time (user +
  system, all threads, in clock ticks) from ``/proc/<pid>/stat``; :func:`cpu_shares`: the share
  of one CPU each process used between two snapshots (1.0 = one CPU busy the whole interval).
- :func:`rss_bytes`: resident set size from ``/proc/<pid>/statm``. Neither file takes the
  process's memory-map lock (``/proc/<pid>/maps`` does, see the launcher's shared-memory
  snapshot), so both may be read while the trial runs.
- :class:`WarmStart`: the warm-start decision (tick 0 only once every node is idle).
- :class:`MissRate` and :class:`RateLimiter`: the "machine cannot keep up" warning.

Times are in seconds of a monotonic clock the caller passes in (fake clocks in the tests).
"""

from collections import deque
from dataclasses import dataclass, field
import os
from typing import Deque, Dict, List, Mapping, Optional, Sequence, Tuple

CLK_TCK = os.sysconf('SC_CLK_TCK')
"""Clock ticks per second of /proc/<pid>/stat's utime and stime (sysconf(_SC_CLK_TCK))."""
PAGE_SIZE = os.sysconf('SC_PAGE_SIZE')
"""Bytes per page of /proc/<pid>/statm."""
STAT_UTIME = 13
STAT_STIME = 14
"""0-based field indices of utime and stime in /proc/<pid>/stat (proc(5): fields 14, 15)."""


def parse_stat(text: str) -> Tuple[str, int]:
    """(command name, utime + stime in clock ticks) from the text of /proc/<pid>/stat.

    The name (field 2) is in parentheses and may hold spaces or parentheses itself: split
    after its last ``)``.

    Raises:
        ValueError: not a stat line.
    """
    open_, close = text.find('('), text.rfind(')')
    if open_ < 0 or close < open_:
        raise ValueError(f'not a /proc/<pid>/stat line: {text[:60]!r}')
    rest = text[close + 2:].split()
    # rest[0] is field 3 (state): field i (0-based) is rest[i - 2]
    return text[open_ + 1:close], int(rest[STAT_UTIME - 2]) + int(rest[STAT_STIME - 2])


def read_cpu(pid: int, proc: str = '/proc') -> Optional[Tuple[str, int]]:
    """(name, CPU clock ticks) of process ``pid``, None if it is gone."""
    try:
        with open(f'{proc}/{pid}/stat') as f:
            return parse_stat(f.read())
    except (OSError, ValueError):
        return None


def snapshot(pids: Optional[Sequence[int]] = None,
             proc: str = '/proc') -> Dict[int, Tuple[str, int]]:
    """pid -> (name, CPU clock ticks) of ``pids`` (default: every process in ``proc``)."""
    if pids is None:
        pids = [int(d) for d in os.listdir(proc) if d.isdigit()]
    out = {}
    for pid in pids:
        got = read_cpu(pid, proc)
        if got is not None:
            out[pid] = got
    return out


@dataclass
class Share:
    """CPU a process used over an interval: ``share`` of one CPU (1.0 = 100 %)."""

    pid: int
    name: str
    share: float


def cpu_shares(before: Mapping[int, Tuple[str, int]], after: Mapping[int, Tuple[str, int]],
               seconds: float, clk_tck: int = CLK_TCK) -> List[Share]:
    """Per process in both snapshots: its CPU share over ``seconds``, busiest first."""
    if not seconds > 0:
        return []
    out = [Share(pid, after[pid][0], (after[pid][1] - before[pid][1]) / clk_tck / seconds)
           for pid in after if pid in before]
    return sorted(out, key=lambda s: (-s.share, s.pid))


@dataclass
class CpuShares:
    """Each process's CPU time over a run: :meth:`start` at tick 0, :meth:`sample` during the
    run (the last sample is the end); shares in % of one CPU. ROS-free (times passed in)."""

    clk_tck: int = CLK_TCK
    _t0: Optional[float] = None
    _t1: Optional[float] = None
    _first: Dict[str, int] = field(default_factory=dict)
    _last: Dict[str, int] = field(default_factory=dict)

    def start(self, now: float, ticks: Mapping[str, int]) -> None:
        """Tick 0: ``ticks`` = CPU clock ticks by name, ``now`` monotonic s."""
        self._t0, self._first = now, dict(ticks)

    def sample(self, now: float, ticks: Mapping[str, int]) -> None:
        """A later reading (names that are gone keep their last one)."""
        self._t1 = now
        self._last.update(ticks)

    def shares(self) -> Dict[str, float]:
        """% of one CPU per name over [start, last sample]; empty before two readings."""
        if self._t0 is None or self._t1 is None or self._t1 <= self._t0:
            return {}
        span = (self._t1 - self._t0) * self.clk_tck
        return {k: 100.0 * (self._last[k] - v) / span for k, v in self._first.items()
                if k in self._last}

    def seconds(self) -> float:
        """Length of the measured span, s (0 before two readings)."""
        return 0.0 if self._t0 is None or self._t1 is None else self._t1 - self._t0


def rss_bytes(pid: int, proc: str = '/proc') -> Optional[int]:
    """Resident set size of ``pid`` (bytes), None if it is gone."""
    try:
        with open(f'{proc}/{pid}/statm') as f:
            return int(f.read().split()[1]) * PAGE_SIZE
    except (OSError, ValueError, IndexError):
        return None


# ---------------------------------------------------------------------------------------------
# Warm start
# ---------------------------------------------------------------------------------------------

@dataclass
class WarmStartSettings:
    """When the nodes count as idle (units: s, shares of one CPU).

    Attributes:
        window: length of one CPU-share window.
        tolerance: the start-up burst is over when every node's share changed by at most this
            much between the last two windows (our choice 0.05 = 5 % of a CPU).
        busy: a node using more than this share of a CPU is still busy, however steady
            (a long compile or import is steady at ~100 %; ours 0.9).
        min_wait: never decide before this long (at least two windows).
        timeout: give up waiting after this long (the trial starts anyway, said so).
    """

    window: float = 0.5
    tolerance: float = 0.05
    busy: float = 0.9
    min_wait: float = 1.0
    timeout: float = 10.0


@dataclass
class WarmStart:
    """Decide when tick 0 may come: the CPU share of every node, over consecutive windows of
    ``settings.window``, has stopped changing (within ``tolerance``) and is below ``busy``:
    code loaded, first solves done, discovery's burst over. Feed :meth:`sample` with CPU
    clock ticks per node; it returns True once settled or timed out (see :attr:`settled`,
    :attr:`shares`)."""

    settings: WarmStartSettings
    t_start: float
    clk_tck: int = CLK_TCK
    shares: Dict[str, float] = field(default_factory=dict)
    """The shares of the last complete window (key -> share of one CPU)."""
    previous: Dict[str, float] = field(default_factory=dict)
    settled: bool = False
    timed_out: bool = False
    _mark: Optional[Tuple[float, Dict[str, int]]] = None

    def sample(self, now: float, ticks: Mapping[str, int]) -> bool:
        """One observation (every node's CPU clock ticks at ``now``); True when done."""
        if self.settled or self.timed_out:
            return True
        if self._mark is None:
            self._mark = (now, dict(ticks))
            return False
        t0, base = self._mark
        if now - t0 >= self.settings.window:
            self.previous = self.shares
            self.shares = {k: (ticks[k] - base[k]) / self.clk_tck / (now - t0)
                           for k in ticks if k in base}
            self._mark = (now, dict(ticks))
            if (now - self.t_start >= self.settings.min_wait and self.previous
                    and set(self.previous) == set(self.shares)
                    and all(abs(self.shares[k] - self.previous[k]) <= self.settings.tolerance
                            and self.shares[k] <= self.settings.busy for k in self.shares)):
                self.settled = True
                return True
        if now - self.t_start >= self.settings.timeout:
            self.timed_out = True
            return True
        return False

    def describe(self, now: float) -> str:
        """One line: how long it waited, the outcome and the shares seen."""
        shares = ', '.join(f'{k} {100 * v:.0f} %' for k, v in self.shares.items()) or 'none'
        prev = ', '.join(f'{k} {100 * v:.0f} %' for k, v in self.previous.items())
        how = ('nodes idle' if self.settled else
               f'not settled within {self.settings.timeout:g} s, starting anyway')
        return (f'warm start: {how} after {now - self.t_start:.1f} s; CPU share per node over '
                f'the last {self.settings.window:g} s: {shares}'
                + (f' (window before: {prev})' if prev else ''))


# ---------------------------------------------------------------------------------------------
# The machine cannot keep up
# ---------------------------------------------------------------------------------------------

LOAD_WARN_RATE = 0.05
"""Deadline-miss fraction over the last second above which the launcher warns."""
LOAD_WARN_WINDOW = 1.0
"""s, the miss-rate window (the last second)."""
LOAD_WARN_PERIOD = 5.0
"""s, our choice: at most one load warning this often."""
LOAD_PROBE = 0.5
"""s, our choice: the CPU shares of the load warning are measured over this long after the
miss rate crossed the limit (two /proc snapshots, no sleep)."""
LOAD_WARN_TOP = 3
"""How many of the busiest other processes the load warning names."""


@dataclass
class MissRate:
    """Deadline-miss rate over the last ``window`` s from cumulative counters (the plant's
    /diagnostics ``tick`` and ``deadline_misses``, about 1 Hz)."""

    window: float = 1.0
    samples: Deque[Tuple[float, float, float]] = field(default_factory=deque)

    def add(self, now: float, ticks: float, misses: float) -> None:
        """Cumulative ``ticks`` and ``misses`` at ``now``; a counter that went back (a new
        run) starts over."""
        if self.samples and (ticks < self.samples[-1][1] or misses < self.samples[-1][2]):
            self.samples.clear()
        self.samples.append((now, ticks, misses))
        # keep the newest sample at least `window` older than the newest one, drop the rest
        while len(self.samples) > 2 and now - self.samples[1][0] >= self.window:
            self.samples.popleft()

    def rate(self) -> Optional[Tuple[float, float]]:
        """(misses / ticks, seconds covered) since the oldest kept sample; None before two
        samples or without ticks between them."""
        if len(self.samples) < 2:
            return None
        (t0, k0, m0), (t1, k1, m1) = self.samples[0], self.samples[-1]
        if k1 <= k0:
            return None
        return (m1 - m0) / (k1 - k0), t1 - t0


@dataclass
class RateLimiter:
    """True at most once per ``period`` s."""

    period: float
    last: Optional[float] = None

    def allow(self, now: float) -> bool:
        if self.last is not None and now - self.last < self.period:
            return False
        self.last = now
        return True


def busiest_others(shares: Sequence[Share], ours: Mapping[int, str], count: int = 3,
                   floor: float = 0.01) -> List[Share]:
    """The ``count`` busiest processes of ``shares`` that are not ``ours`` (pid -> key),
    each using at least ``floor`` of a CPU."""
    return [s for s in shares if s.pid not in ours and s.share >= floor][:count]


CMDLINE_CHARS = 48
"""How much of a process's command line the load warning shows (ours)."""


def command_line(pid: int, proc: str = '/proc', limit: int = CMDLINE_CHARS) -> str:
    """The command line of ``pid`` (arguments joined by spaces, at most ``limit`` characters,
    empty if it is gone or a kernel thread)."""
    try:
        with open(f'{proc}/{pid}/cmdline', 'rb') as f:
            raw = f.read()
    except OSError:
        return ''
    text = raw.rstrip(b'\0').replace(b'\0', b' ').decode(errors='replace')
    return text if len(text) <= limit else text[:limit - 3] + '...'


def load_warning(rate: float, seconds: float, t: float, shares: Sequence[Share],
                 ours: Mapping[int, str], count: int = 3,
                 commands: Optional[Mapping[int, str]] = None) -> str:
    """The one-line warning: miss rate, the busiest other processes (name, pid, share, and
    the command line from ``commands`` if given), our nodes' shares."""
    others = busiest_others(shares, ours, count)
    mine = [f'{ours[s.pid]} {100 * s.share:.0f} %' for s in shares if s.pid in ours]
    commands = commands or {}
    text = ', '.join(f'{s.name} (pid {s.pid}'
                     + (f': {commands[s.pid]}' if commands.get(s.pid) else '')
                     + f') {100 * s.share:.0f} %' for s in others)
    return (f'deadline misses {100 * rate:.1f} % over the last {seconds:.1f} s at '
            f't = {t:.1f} s: the machine cannot keep up; busiest other processes (share of '
            f'one CPU): {text or "none above 1 %"}; the trial\'s nodes: {", ".join(mine)}')
