"""When the plant ticks (ROS-free): the real-time start gate, catch-up and lockstep resend.

The plant node asks these classes what to do at each timer callback or input; they take
stamps in integer ns on the grid of multiples of dt and a clock value passed in (the node
passes its ROS clock for stamps and its steady clock for periods), and hold no clock of their
own, so that every decision is tested with a fake clock (test_plant_schedule.py).
"""

from dataclasses import dataclass
import math
from typing import Callable, Optional, Tuple

import numpy as np

CATCH_UP_MAX = 40
"""Ticks, our choice (0.2 s): most ticks one real-time timer callback integrates to catch
up with the wall clock after a stall (~0.2 ms each, so a callback stays < 10 ms); a longer
lag is caught up over the next callbacks. Every caught-up tick is a deadline miss."""

DIAG_IDLE_NS = 100_000_000
"""ns, our choice (20 ticks): without tick activity (an accepted command, an answer) for this
long a node is idle and publishes its diagnostics from their timer; otherwise right after its
next activity, outside the tick's round trip (building them takes ~0.1-1 ms)."""


def grid_ceil(now_ns: int, dt_ns: int) -> int:
    """The first stamp on the grid of multiples of ``dt_ns`` at or after ``now_ns`` (ns)."""
    return -(-int(now_ns) // dt_ns) * dt_ns


def catch_up_steps(now_ns: int, stamp_ns: int, dt_ns: int, k: int,
                   end_tick: Optional[int] = None, most: int = CATCH_UP_MAX) -> int:
    """Real time: the ticks one timer callback at clock time ``now_ns`` integrates when the
    current tick k is stamped ``stamp_ns``: normally 1; after a stall every tick whose time
    has passed, so that t_k keeps following the clock (rcl skips missed timer periods), at
    most ``most`` and never past ``end_tick`` (still at least 1). All in ns and ticks."""
    steps = max(1, min(int((now_ns - stamp_ns) // dt_ns), most))
    if end_tick is not None:
        steps = max(1, min(steps, end_tick - k))
    return steps


def end_tick_of(end_time: float, dt: float) -> Optional[int]:
    """The tick at which a run of ``end_time`` s (ticks of ``dt`` s) ends; None if
    ``end_time`` <= 0 (no end)."""
    return math.ceil(end_time / dt - 1e-9) if end_time > 0.0 else None


def ticks_between(rate: float, dt: float) -> int:
    """Ticks between the messages of an output sent at ``rate`` Hz with ticks of ``dt`` s (at
    least 1); 0 = none (``rate`` <= 0)."""
    return max(1, round(1.0 / (rate * dt))) if rate > 0.0 else 0


def start_ready(lockstep: bool, wait_for_subscribers: int, require_perturbation: bool,
                recorder_ready: bool, command_publishers: int, perturbation_publishers: int,
                joint_subscribers: int, odom_subscribers: int) -> bool:
    """Everything the first tick needs is matched (the DDS endpoint counts, both sides, are
    passed in): a command publisher (and a perturbation publisher if
    ``require_perturbation``) matched by the plant's subscriptions, ``wait_for_subscribers``
    subscribers (in lockstep at least 1) of the joint state and of the odometry, and the
    recorder (``recorder_ready``, True without ``wait_for_recorder``)."""
    need = max(1, wait_for_subscribers) if lockstep else wait_for_subscribers
    return (recorder_ready
            and command_publishers >= 1
            and (not require_perturbation or perturbation_publishers >= 1)
            and joint_subscribers >= need
            and odom_subscribers >= need)


@dataclass
class ResendWatchdog:
    """Lockstep: publish the current tick again after ``period_ns`` without progress (a first
    message lost to discovery would otherwise stall the loop for good).

    Attributes:
        period_ns: ns (steady clock) without progress before a resend.
        last_progress_ns: steady time of the last progress (or resend), ns.
        resends: resends so far.
    """

    period_ns: float
    last_progress_ns: int = 0
    resends: int = 0

    def progress(self, now_ns: int) -> None:
        """The loop advanced (or published tick 0) at steady time ``now_ns``."""
        self.last_progress_ns = now_ns

    def due(self, now_ns: int) -> bool:
        """Whether to publish the current tick again now (counted, and the period restarts)."""
        if now_ns - self.last_progress_ns < self.period_ns:
            return False
        self.resends += 1
        self.last_progress_ns = now_ns
        return True


@dataclass
class DeferredDiagnostics:
    """When a node publishes the diagnostics its timer asks for: at once if the node is idle
    (no activity for ``idle_ns``) or deferral is not wanted, else right after its next
    activity (:meth:`take`), outside the tick's round trip.

    Attributes:
        idle_ns: ns, see DIAG_IDLE_NS.
        last_activity_ns: steady time of the last activity, ns.
        pending: a deferred publication is waiting for the next activity.
    """

    idle_ns: int = DIAG_IDLE_NS
    last_activity_ns: int = -DIAG_IDLE_NS
    pending: bool = False

    def on_timer(self, now_ns: int, may_defer: bool = True) -> bool:
        """The timer fired at steady time ``now_ns``: True = publish now, False = deferred."""
        if not may_defer or now_ns - self.last_activity_ns >= self.idle_ns:
            return True
        self.pending = True
        return False

    def activity(self, now_ns: int) -> bool:
        """Tick activity at steady time ``now_ns``; True if a deferred publication is due now
        (and clears it)."""
        self.last_activity_ns = now_ns
        due, self.pending = self.pending, False
        return due


@dataclass
class StartGate:
    """Real-time start gate (ROS-free): hold x_0 until the first command answering it.

    While waiting, the node publishes x_0 once per period stamped :meth:`waiting_stamp` (the
    current wall-clock tick, so that the MPC pairs it with the player's fresh pre-roll
    perturbation); a valid command whose stamp is one of those waiting stamps (:meth:`answers`)
    is the start signal. Stamps in integer ns on the grid of multiples of ``dt_ns``.

    Attributes:
        dt_ns: tick length, ns.
        first_ns, last_ns: first and last waiting stamp published (None before the first).
        command: (stamp ns, torques N m) of the first command answering x_0, None until then.
    """

    dt_ns: int
    first_ns: Optional[int] = None
    last_ns: Optional[int] = None
    command: Optional[Tuple[int, np.ndarray]] = None
    t0_ns: Optional[int] = None
    """Stamp of tick 0 once the gate has opened (None while closed)."""

    @property
    def closed(self) -> bool:
        """Still holding x_0 (the clock has not started)."""
        return self.t0_ns is None

    def on_timer(self, now_ns: int) -> Tuple[bool, int]:
        """A timer callback at clock time ``now_ns`` while closed: (False, stamp of the x_0
        copy to publish now) until a command has answered, then (True, t0): the gate opens
        with tick 0 at the grid tick of ``now_ns`` (after the last waiting stamp)."""
        if self.command is None:
            return False, self.waiting_stamp(now_ns)
        self.t0_ns = self.grid_stamp(now_ns)
        return True, self.t0_ns

    def route(self, stamp_ns: int) -> str:
        """Where a valid command stamped ``stamp_ns`` goes: 'gate' (closed: :meth:`offer`),
        'ignore' (open, but it answers an x_0 copy: a late answer of the start) or 'loop'
        (a command of the run)."""
        if self.closed:
            return 'gate'
        if self.answers(int(stamp_ns)) is None:
            return 'ignore'
        return 'loop'

    def grid_stamp(self, now_ns: int) -> int:
        """The tick that has begun at wall time ``now_ns`` (floor to the dt grid), strictly
        after the last waiting stamp."""
        stamp = (int(now_ns) // self.dt_ns) * self.dt_ns
        if self.last_ns is not None and stamp <= self.last_ns:
            stamp = self.last_ns + self.dt_ns
        return stamp

    def waiting_stamp(self, now_ns: int) -> int:
        """Stamp of the next x_0 copy (recorded as a waiting stamp)."""
        stamp = self.grid_stamp(now_ns)
        if self.first_ns is None:
            self.first_ns = stamp
        self.last_ns = stamp
        return stamp

    def answers(self, stamp_ns: int) -> Optional[str]:
        """None if ``stamp_ns`` is one of the waiting stamps, else 'stale' (older than the
        first, or nothing published yet) or 'future' (newer than the last)."""
        if self.first_ns is None or stamp_ns < self.first_ns:
            return 'stale'
        if stamp_ns > self.last_ns:
            return 'future'
        return None

    def offer(self, stamp_ns: int, tau: np.ndarray) -> Optional[str]:
        """Keep the first command answering x_0 on time: its stamp is the last or the
        previous waiting stamp (older answers mean the controller is still working off a
        backlog, e.g. its cold start: ignored, not counted). Later commands are ignored (the
        gate is open). Returns the rejection reason or None."""
        reason = self.answers(int(stamp_ns))
        if reason is None and stamp_ns < self.last_ns - self.dt_ns:
            return None
        if reason is None and self.command is None:
            self.command = (int(stamp_ns), np.asarray(tau, dtype=float).copy())
        return reason

    def take(self, stamp_ns: int, tau: np.ndarray, ready: Callable[[], bool],
             check: Callable[[np.ndarray], Tuple[Optional[str], np.ndarray]]) -> Optional[str]:
        """A command routed to the closed gate (:meth:`route` 'gate'): 'not_ready' if
        ``ready()`` (:func:`start_ready`, asked only here) is False (the answer is not
        counted), else the reason ``check`` (the loop's torque check: reason, torques) or
        :meth:`offer` rejects it, None if it was offered."""
        if not ready():
            return 'not_ready'
        reason, arr = check(tau)
        return reason or self.offer(stamp_ns, arr)
