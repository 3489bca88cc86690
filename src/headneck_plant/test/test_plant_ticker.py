"""The plant's tick decisions (headneck_plant.ticker.PlantTicker) with a fake clock, a fake
loop and a recording sink: no rclpy, no sleeps, no timing margins."""

from types import SimpleNamespace
from typing import List, Optional, Tuple

import numpy as np
import pytest

from headneck_plant.loop_settings import PlantLimitError
from headneck_plant.schedule import CATCH_UP_MAX, StartGate
from headneck_plant.ticker import EXIT_LIMIT, EXIT_OK, PlantTicker

pytestmark = pytest.mark.unit

DT = 5_000_000
TAU = np.full(6, 0.5)


class FakeLoop:
    """The parts of PlantLoop the ticker uses; tick k is stamped t0 + k dt."""

    def __init__(self, lockstep: bool = False, limit_at: Optional[int] = None) -> None:
        self.settings = SimpleNamespace(dt_ns=DT, lockstep=lockstep,
                                        integrator=SimpleNamespace(dt=DT / 1e9))
        self.t0 = 0
        self.k = 0
        self.limit_at = limit_at
        self.started_with: Optional[Tuple[int, np.ndarray, int]] = None
        self.commands: List[int] = []
        self.rejected: List[str] = []
        self.held = False

    def stamp_ns(self) -> int:
        return self.t0 + self.k * DT

    def rebase(self, t0_ns: int) -> None:
        self.t0 = t0_ns

    def start(self, t0_ns: int, tau, stamp_ns: int) -> None:
        self.t0 = t0_ns
        self.started_with = (t0_ns, np.asarray(tau), stamp_ns)

    def advance(self) -> None:
        if self.limit_at is not None and self.k + 1 >= self.limit_at:
            raise PlantLimitError('q1', 'position', 0.6, 0.5, self.k, np.zeros(24))
        self.k += 1
        self.held = False

    def ready(self) -> bool:
        return self.held

    def check_command(self, tau):
        arr = np.asarray(tau, dtype=float)
        return ('too_large' if np.any(np.abs(arr) > 20.0) else None), arr

    def offer_command(self, stamp_ns: int, tau) -> Optional[str]:
        if stamp_ns != self.stamp_ns():
            return 'stale' if stamp_ns < self.stamp_ns() else 'future'
        self.commands.append(stamp_ns)
        self.held = True
        return None

    def offer_policy(self, policy) -> Optional[str]:
        return None if policy.stamp_ns <= self.stamp_ns() else 'future'

    def reject(self, kind: str, reason: str) -> str:
        self.rejected.append(f'{kind} {reason}')
        return reason


class Sink:
    """Records every call of the ticker's TickSink, in order."""

    def __init__(self, loop: FakeLoop) -> None:
        self.loop = loop
        self.calls: List[Tuple] = []

    def publish_state(self, inputs_only: bool = False) -> None:
        self.calls.append(('state', self.loop.stamp_ns(), inputs_only))

    def publish_start(self, t0_ns: int) -> None:
        self.calls.append(('start', t0_ns))

    def flush_outputs(self) -> None:
        self.calls.append(('flush',))

    def step_done(self) -> None:
        self.calls.append(('step',))

    def publish_diagnostics(self) -> None:
        self.calls.append(('diagnostics',))

    def info(self, text: str) -> None:
        self.calls.append(('info', text))

    def error(self, text: str) -> None:
        self.calls.append(('error', text))

    def finished(self, wall_s: float) -> None:
        self.calls.append(('finished', wall_s))

    def kinds(self) -> List[str]:
        return [c[0] for c in self.calls]


def _ticker(gate: Optional[StartGate] = None, end_tick: Optional[int] = None, **loop_kw):
    loop = FakeLoop(**loop_kw)
    sink = Sink(loop)
    return PlantTicker(loop, sink, gate, end_tick, resend_period_ns=0.5e9), loop, sink


def test_without_a_gate_tick_0_is_the_first_callbacks_grid_tick():
    ticker, loop, sink = _ticker()
    assert ticker.state == 'running' and not ticker.started
    now = 1000 * DT + 17                 # a fake ROS clock, ns
    ticker.realtime_tick(now, steady_ns=0)
    assert ticker.started and loop.t0 == 1001 * DT and loop.k == 0
    assert sink.calls == [('start', 1001 * DT), ('state', 1001 * DT, False)]


def test_a_stall_is_caught_up_tick_by_tick_and_counted_late():
    ticker, loop, sink = _ticker()
    ticker.realtime_tick(0, 0)
    sink.calls.clear()
    ticker.realtime_tick(1 * DT, DT)          # on time: one step
    assert loop.k == 1 and ticker.counters.late_ticks == 0
    assert sink.kinds() == ['flush', 'step', 'state']
    sink.calls.clear()
    ticker.realtime_tick(6 * DT + 3, 6 * DT)  # 5 tick periods passed: 5 steps in one callback
    assert loop.k == 6 and ticker.counters.late_ticks == 4
    assert sink.kinds() == ['flush', 'step', 'state'] * 5
    assert [c[1] for c in sink.calls if c[0] == 'state'] == [k * DT for k in range(2, 7)]
    sink.calls.clear()
    ticker.realtime_tick(1000 * DT, 1000 * DT)  # a long stall: at most CATCH_UP_MAX per call
    assert loop.k == 6 + CATCH_UP_MAX


def test_the_run_ends_at_end_tick_with_diagnostics_and_exit_0():
    ticker, loop, sink = _ticker(end_tick=3)
    ticker.built(steady_ns=1_000_000_000)
    for k in range(4):
        ticker.realtime_tick(k * DT, 1_000_000_000 + 2_000_000_000 + k)
    assert loop.k == 3 and ticker.state == 'finished' and ticker.exit_code == EXIT_OK
    assert ticker.wall_s == pytest.approx(2.0 + 3e-9)
    assert sink.kinds()[-3:] == ['flush', 'finished', 'diagnostics']
    sink.calls.clear()
    ticker.realtime_tick(10 * DT, 0)          # after the end: nothing happens
    assert sink.calls == [] and loop.k == 3


def test_a_catch_up_never_steps_past_end_tick():
    ticker, loop, _ = _ticker(end_tick=4)
    ticker.realtime_tick(0, 0)
    ticker.realtime_tick(50 * DT, 0)
    assert loop.k == 4 and ticker.exit_code == EXIT_OK


def test_a_limit_violation_stops_the_run_with_exit_1():
    ticker, loop, sink = _ticker(limit_at=3)
    ticker.realtime_tick(0, 0)
    ticker.realtime_tick(DT, 0)
    ticker.realtime_tick(10 * DT, 0)          # catching up runs into the limit at step 3
    assert loop.k == 2 and ticker.state == 'limit_stop' and ticker.exit_code == EXIT_LIMIT
    assert ('error', 'plant stopped: joint q1 position 0.6 rad beyond its limit 0.5 rad '
            'after step 2 -> 3') in sink.calls
    assert sink.kinds()[-1] == 'diagnostics'
    assert ticker.counters.late_ticks == 1    # the second step of that callback was late


def test_the_gate_holds_x0_until_a_ready_answer_then_starts_at_the_next_grid_tick():
    gate = StartGate(DT)
    ticker, loop, sink = _ticker(gate=gate)
    assert ticker.state == 'waiting'
    ticker.realtime_tick(100 * DT + 5, 0)     # x_0 copy stamped 100 dt, inputs only
    ticker.realtime_tick(101 * DT + 5, 0)
    assert sink.calls == [('state', 100 * DT, True), ('state', 101 * DT, True)]
    assert not ticker.started
    # an answer before every endpoint is matched: counted, not taken
    assert ticker.offer_command(101 * DT, TAU, ready=lambda: False) == (None, 'gate')
    assert ticker.counters.start_not_ready == 1 and gate.command is None
    # a too-large torque: rejected through the loop's check, counted by the loop
    reason, detail = ticker.offer_command(101 * DT, np.full(6, 30.0), ready=lambda: True)
    assert reason == 'too_large' and 'start gate: stamp' in detail
    assert loop.rejected == ['command too_large']
    # the answer that opens the gate
    assert ticker.offer_command(101 * DT, TAU, ready=lambda: True) == (None, 'gate')
    sink.calls.clear()
    ticker.realtime_tick(102 * DT + 9, 0)
    assert ticker.state == 'running' and ticker.started and gate.t0_ns == 102 * DT
    assert loop.started_with[0] == 102 * DT and loop.started_with[2] == 101 * DT
    np.testing.assert_array_equal(loop.started_with[1], TAU)
    assert sink.kinds() == ['start', 'info', 'state']
    # late answers to x_0 copies are counted and dropped; commands of the run go to the loop
    assert ticker.offer_command(100 * DT, TAU, ready=lambda: True) == (None, 'gate')
    assert ticker.counters.start_answers == 1
    assert ticker.offer_command(102 * DT, TAU, ready=lambda: True) == (None, 'loop')
    assert loop.commands == [102 * DT]
    reason, detail = ticker.offer_command(110 * DT, TAU, ready=lambda: True)
    assert reason == 'future' and f'tick {102 * DT} ns' in detail


def test_policies_are_dropped_while_the_gate_waits():
    gate = StartGate(DT)
    ticker, loop, _ = _ticker(gate=gate)
    policy = SimpleNamespace(stamp_ns=0, dt_ns=DT)
    assert ticker.offer_policy(policy) == (None, 'gate')
    ticker.realtime_tick(0, 0)
    ticker.offer_command(0, TAU, ready=lambda: True)
    ticker.realtime_tick(DT, 0)
    assert ticker.offer_policy(policy) == (None, 'loop')
    reason, detail = ticker.offer_policy(SimpleNamespace(stamp_ns=50 * DT, dt_ns=DT))
    assert reason == 'future' and f'dt {DT} ns' in detail


def test_lockstep_starts_when_ready_advances_on_held_inputs_and_resends():
    ticker, loop, sink = _ticker(lockstep=True)
    assert ticker.state == 'waiting'
    assert ticker.lockstep_watchdog(0, ready=lambda: False) is None
    assert not ticker.started and sink.kinds() == ['flush']
    sink.calls.clear()
    ticker.lockstep_watchdog(1, ready=lambda: True)
    assert ticker.started and ticker.state == 'running'
    assert sink.kinds() == ['flush', 'start', 'info', 'state']
    ticker.lockstep_tick(2)                    # u_0 not held yet: nothing
    assert loop.k == 0
    loop.held = True
    ticker.lockstep_tick(3)
    assert loop.k == 1
    sink.calls.clear()
    assert ticker.lockstep_watchdog(int(0.4e9), lambda: True) is None   # not yet due
    warning = ticker.lockstep_watchdog(int(0.6e9), lambda: True)
    assert warning is not None and 'no u_k/d_k for tick 1 after 0.5 s' in warning
    assert ticker.counters.resends == 1 and sink.calls[-1] == ('state', DT, False)
