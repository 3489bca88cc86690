"""The plant's ticks (ROS-free): what each timer callback and each accepted input does.

:class:`PlantTicker` holds the run's state (waiting, running, finished, limit_stop), the start
gate, the catch-up and the lockstep start and resend, and drives a
:class:`~headneck_plant.plant.PlantLoop` through them. It takes clock values as integer ns
passed in by the caller (``now_ns``: the clock that stamps ticks, ROS time; ``steady_ns``: the
steady clock for periods and statistics) and publishes through a :class:`TickSink` the node
implements, so every decision is tested with a fake clock and a recording sink
(test_plant_ticker.py). The node (plant_node.py) only wires topics, QoS and timers to it.
"""

from typing import Callable, Optional, Protocol, Tuple

import numpy as np

from headneck_plant.loop_settings import COMMAND, PlantLimitError
from headneck_plant.plant import PlantLoop
from headneck_plant.plant_status import NodeCounters
from headneck_plant.policy import Policy
from headneck_plant.schedule import catch_up_steps, grid_ceil, ResendWatchdog, StartGate
from headneck_plant.stats import TickStats

EXIT_OK = 0
"""Exit code after end_time."""
EXIT_LIMIT = 1
"""Exit code after a limit stop."""


class TickSink(Protocol):
    """What the ticker publishes through (the node's publishers and logger)."""

    def publish_state(self, inputs_only: bool = False) -> None:
        """x_k out: joint state and odom (and /clock, pending outputs unless inputs_only)."""

    def publish_start(self, t0_ns: int) -> None:
        """The latched plant start: tick 0 is stamped t0_ns."""

    def flush_outputs(self) -> None:
        """The pending outputs of x_k (head pose, twist, markers, IMUs) go out now."""

    def step_done(self) -> None:
        """The loop advanced one step (the outputs count their decimation)."""

    def publish_diagnostics(self) -> None:
        """The diagnostics go out now."""

    def finished(self, wall_s: float) -> None:
        """The run reached end_tick after ``wall_s`` s of steady time (the end summary)."""

    def info(self, text: str) -> None:
        """Log at info level."""

    def error(self, text: str) -> None:
        """Log at error level."""


class PlantTicker:
    """The plant's tick decisions; see the module docstring.

    Args:
        loop: the plant loop (built, tick 0 at its settings' t0).
        sink: the publishing side.
        gate: the real-time start gate, or None (no gate: tick 0 on the first timer callback).
        end_tick: the tick count that ends the run (None: run until stopped).
        resend_period_ns: lockstep: publish x_k again after this long without progress (ns).
    """

    def __init__(self, loop: PlantLoop, sink: TickSink, gate: Optional[StartGate],
                 end_tick: Optional[int], resend_period_ns: float) -> None:
        self.loop = loop
        self.sink = sink
        self.gate = gate
        self.end_tick = end_tick
        self.lockstep = loop.settings.lockstep
        self.stats = TickStats(loop.settings.integrator.dt)
        self.counters = NodeCounters()
        self.watchdog = ResendWatchdog(resend_period_ns)
        self.started = False
        self.state = 'waiting' if self.lockstep or gate is not None else 'running'
        self.exit_code: Optional[int] = None
        """None while running; EXIT_OK after end_tick, EXIT_LIMIT after a limit stop."""
        self.wall_s = 0.0
        """s of steady time from construction to the end of the run (set at the end)."""
        self._built_steady_ns: Optional[int] = None

    def built(self, steady_ns: int) -> None:
        """The node is built (the wall time of the run counts from here)."""
        self._built_steady_ns = steady_ns

    def _start(self, t0_ns: int) -> None:
        self.state = 'running'
        self.sink.publish_start(t0_ns)

    def offer_command(self, stamp_ns: int, tau: np.ndarray, ready: Callable[[], bool]
                      ) -> Tuple[Optional[str], str]:
        """Route a well-formed command (torques tau, N m, joint order) stamped ``stamp_ns``.

        While the start gate waits, a command answering one of its x_0 copies opens it once
        ``ready()`` (every endpoint of the first tick matched; earlier answers are counted as
        ``start_not_ready``); late answers to x_0 copies are counted and dropped; otherwise
        the loop takes it for its tick. Returns (rejection reason or None, detail): detail is
        the text for the warning of a rejection, ``'gate'`` for a command the gate consumed
        or dropped, ``'loop'`` for one the loop accepted (the round trip then goes on)."""
        gate, loop = self.gate, self.loop
        route = gate.route(stamp_ns) if gate is not None else 'loop'
        if route == 'gate':
            reason = gate.take(stamp_ns, tau, ready, loop.check_command)
            if reason == 'not_ready':
                self.counters.start_not_ready += 1
                return None, 'gate'
            if reason is None:
                return None, 'gate'
            loop.reject(COMMAND, reason)
            return reason, (f'start gate: stamp {stamp_ns} ns (waiting stamps '
                            f'{gate.first_ns}..{gate.last_ns} ns), effort {tau.tolist()}')
        if route == 'ignore':
            self.counters.start_answers += 1   # late answer to an x_0 copy of the gate
            return None, 'gate'
        reason = loop.offer_command(stamp_ns, tau)
        if reason is not None:
            return reason, (f'stamp {stamp_ns} ns (tick {loop.stamp_ns()} ns), effort '
                            f'{tau.tolist()}')
        return None, 'loop'

    def offer_policy(self, policy: Policy) -> Tuple[Optional[str], str]:
        """A well-formed MPC policy: dropped while the start gate waits (it answers an x_0
        copy; the loop drops such policies at the start too), else offered to the loop.
        Returns (rejection reason or None, the text for the warning). The node counts
        every policy received (``counters.policies``), malformed ones too."""
        if self.gate is not None and self.gate.closed:
            return None, 'gate'
        reason = self.loop.offer_policy(policy)
        if reason is None:
            return None, 'loop'
        return reason, (f'stamp {policy.stamp_ns} ns (tick {self.loop.stamp_ns()} ns), dt '
                        f'{policy.dt_ns} ns')

    def realtime_tick(self, now_ns: int, steady_ns: int) -> None:
        """A real-time timer callback at ROS time ``now_ns`` (steady ``steady_ns``): while the
        gate is closed, an x_0 copy (or the gate opens and tick 0 starts); running: every tick
        whose time has passed (catch-up, at most schedule.CATCH_UP_MAX), then x_k out."""
        if self.exit_code is not None:
            return
        gate = self.gate
        if gate is not None and gate.closed:
            opened, stamp = gate.on_timer(now_ns)
            if not opened:
                self.loop.rebase(stamp)
                self.sink.publish_state(inputs_only=True)
                return
            self.loop.start(stamp, gate.command[1], gate.command[0])
            self._start(stamp)
            self.sink.info(
                f'start gate open: first command (stamp {gate.command[0]} ns) after '
                f'{(stamp - gate.first_ns) / 1e9:.3f} s of x_0; tick 0 at {stamp} ns')
        if self.started:
            steps = catch_up_steps(now_ns, self.loop.stamp_ns(), self.loop.settings.dt_ns,
                                   self.loop.k, self.end_tick)
            self.stats.record(steady_ns, steps)
            for i in range(steps):
                self.counters.late_ticks += 1 if i else 0
                if not self.advance():
                    return
                if i + 1 < steps:
                    self.sink.publish_state()
        else:
            self.stats.record(steady_ns)
        if not self.started and gate is None:
            # tick 0 on the first callback: the node's t0 predates its build and timer
            self.loop.rebase(grid_ceil(now_ns, self.loop.settings.dt_ns))
            self._start(self.loop.stamp_ns())
        self.started = True
        self.sink.publish_state()
        self.check_end(steady_ns)

    def lockstep_tick(self, steady_ns: int) -> None:
        """Lockstep: advance if u_k and d_k are held (after an input was stored)."""
        if self.exit_code is not None or not self.started or not self.loop.ready():
            return
        if not self.advance():
            return
        self.stats.record(steady_ns)
        self.watchdog.progress(steady_ns)
        self.sink.publish_state()
        self.check_end(steady_ns)

    def lockstep_watchdog(self, steady_ns: int, ready: Callable[[], bool]) -> Optional[str]:
        """Lockstep watchdog callback: start once ``ready()`` (every input matched), else
        publish x_k again after the resend period without progress. Returns the warning to
        log (throttled by the caller), or None."""
        if self.exit_code is not None:
            return None
        self.sink.flush_outputs()   # no u_k yet: the outputs of x_k go out now
        if not self.started:
            if ready():
                self.started = True
                self._start(self.loop.stamp_ns())
                self.sink.info('lockstep: inputs matched, publishing tick 0')
                self.stats.record(steady_ns)
                self.watchdog.progress(steady_ns)
                self.sink.publish_state()
            return None
        if not self.watchdog.due(steady_ns):
            return None
        self.counters.resends = self.watchdog.resends
        self.sink.publish_state()
        return (f'lockstep: no u_k/d_k for tick {self.loop.k} after '
                f'{self.watchdog.period_ns / 1e9:g} s, publishing it again')

    def advance(self) -> bool:
        """One step; on a limit violation stop the run (error, diagnostics, EXIT_LIMIT)."""
        self.sink.flush_outputs()
        try:
            self.loop.advance()
            self.sink.step_done()
        except PlantLimitError as exc:
            self.state = 'limit_stop'
            self.sink.error(f'plant stopped: {exc}')
            self.sink.publish_diagnostics()
            self.exit_code = EXIT_LIMIT
            return False
        return True

    def check_end(self, steady_ns: int) -> bool:
        """At end_tick: finished (outputs flushed, diagnostics out, EXIT_OK); True then."""
        if self.end_tick is None or self.loop.k < self.end_tick:
            return False
        self.state = 'finished'
        self.sink.flush_outputs()
        if self._built_steady_ns is not None:
            self.wall_s = (steady_ns - self._built_steady_ns) / 1e9
        self.sink.finished(self.wall_s)
        self.sink.publish_diagnostics()
        self.exit_code = EXIT_OK
        return True
