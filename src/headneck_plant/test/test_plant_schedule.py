"""When the plant ticks (headneck_plant.schedule): start gate, catch-up, resend, deferred
diagnostics; stamps in integer ns and a fake clock value passed in, no rclpy, no sleeps."""

from types import SimpleNamespace

import numpy as np
import pytest

from headneck_plant.plant_status import NewWarnings
from headneck_plant.schedule import (
    CATCH_UP_MAX, catch_up_steps, DeferredDiagnostics, DIAG_IDLE_NS, end_tick_of, grid_ceil,
    ticks_between, ResendWatchdog, start_ready, StartGate)

pytestmark = pytest.mark.unit

DT = 5_000_000
TAU = np.arange(6.0)


def test_grid_ceil_rounds_up_to_the_tick_grid():
    assert grid_ceil(0, DT) == 0
    assert grid_ceil(1, DT) == DT
    assert grid_ceil(DT, DT) == DT
    assert grid_ceil(7 * DT + 3, DT) == 8 * DT


def test_the_start_gate_holds_x0_on_fresh_stamps_until_a_command_answers():
    gate = StartGate(DT)
    assert gate.closed and gate.answers(0) == 'stale'          # nothing published yet
    clock = 100 * DT + 1_234                                    # a fake ROS clock, ns
    stamps = []
    for _ in range(3):
        opened, stamp = gate.on_timer(clock)
        assert not opened
        stamps.append(stamp)
        clock += DT
    assert stamps == [100 * DT, 101 * DT, 102 * DT]             # floor to the grid
    # a late timer callback (same grid tick again) still gets a new, later stamp
    opened, stamp = gate.on_timer(clock - DT)
    assert (opened, stamp) == (False, 103 * DT)
    assert gate.answers(99 * DT) == 'stale' and gate.answers(104 * DT) == 'future'
    assert gate.route(103 * DT) == 'gate'


def test_the_start_gate_keeps_the_first_on_time_answer_and_opens_at_the_next_tick():
    gate = StartGate(DT)
    for k in range(4):
        gate.on_timer((10 + k) * DT)                            # waiting stamps 10..13
    assert gate.offer(11 * DT, TAU) is None and gate.command is None   # backlog: ignored
    assert gate.offer(14 * DT, TAU) == 'future'
    assert gate.offer(12 * DT, TAU) is None                     # the previous stamp: on time
    assert gate.offer(13 * DT, 2 * TAU) is None                 # later answers: not kept
    assert gate.command[0] == 12 * DT
    np.testing.assert_array_equal(gate.command[1], TAU)
    opened, t0 = gate.on_timer(14 * DT + 10)
    assert opened and t0 == 14 * DT and not gate.closed and gate.t0_ns == t0
    # open: a late answer to an x_0 copy is ignored, a command of the run goes to the loop
    assert gate.route(12 * DT) == 'ignore' and gate.route(10 * DT) == 'ignore'
    assert gate.route(14 * DT) == 'loop' and gate.route(9 * DT) == 'loop'


def test_catch_up_integrates_the_ticks_whose_time_has_passed_up_to_the_limit():
    stamp = 1_000 * DT
    assert catch_up_steps(stamp, stamp, DT, 0) == 1             # on time (or early): one
    assert catch_up_steps(stamp - DT, stamp, DT, 0) == 1
    assert catch_up_steps(stamp + DT - 1, stamp, DT, 0) == 1
    assert catch_up_steps(stamp + 3 * DT, stamp, DT, 0) == 3    # a 15 ms stall
    assert catch_up_steps(stamp + 1_000 * DT, stamp, DT, 0) == CATCH_UP_MAX
    assert catch_up_steps(stamp + 10 * DT, stamp, DT, 95, end_tick=100) == 5
    assert catch_up_steps(stamp + 10 * DT, stamp, DT, 100, end_tick=100) == 1


def test_the_resend_watchdog_fires_once_per_period_without_progress():
    dog = ResendWatchdog(1.0e9)
    dog.progress(5_000_000_000)
    assert not dog.due(5_999_999_999)
    assert dog.due(6_000_000_000) and dog.resends == 1
    assert not dog.due(6_500_000_000)                          # the period restarted
    dog.progress(6_900_000_000)
    assert not dog.due(7_500_000_000)
    assert dog.due(7_900_000_000) and dog.resends == 2


def test_diagnostics_wait_for_the_next_activity_unless_idle():
    diag = DeferredDiagnostics()
    assert diag.on_timer(0)                                     # never active: idle, now
    assert not diag.activity(10)
    assert not diag.on_timer(10 + DIAG_IDLE_NS - 1)             # busy: deferred
    assert diag.pending
    assert diag.activity(10 + DIAG_IDLE_NS) and not diag.pending   # published after it
    assert not diag.activity(20 + DIAG_IDLE_NS)
    assert diag.on_timer(20 + 2 * DIAG_IDLE_NS)                 # idle again: now
    assert diag.on_timer(21 + 2 * DIAG_IDLE_NS, may_defer=False)   # e.g. lockstep: now
    assert not diag.pending


@pytest.mark.parametrize('stamp,reason', [(0, 'stale'), (30 * DT, 'future')])
def test_the_start_gate_refuses_stamps_outside_its_copies(stamp, reason):
    gate = StartGate(DT)
    gate.on_timer(10 * DT)
    gate.on_timer(11 * DT)
    assert gate.offer(stamp, TAU) == reason and gate.command is None


def test_end_tick_and_marker_period():
    assert end_tick_of(0.0, 0.005) is None
    assert end_tick_of(1.0, 0.005) == 200          # no float ceiling to 201
    assert end_tick_of(1.0025, 0.005) == 201
    assert ticks_between(0.0, 0.005) == 0
    assert ticks_between(30.0, 0.005) == 7          # round(6.67)
    assert ticks_between(1000.0, 0.005) == 1        # at least every tick


def test_start_ready_needs_every_endpoint_matched():
    ok = dict(lockstep=False, wait_for_subscribers=0, require_perturbation=True,
              recorder_ready=True, command_publishers=1, perturbation_publishers=1,
              joint_subscribers=0, odom_subscribers=0)
    assert start_ready(**ok)
    for key, value in (('recorder_ready', False), ('command_publishers', 0),
                       ('perturbation_publishers', 0)):
        assert not start_ready(**{**ok, key: value}), key
    assert start_ready(**{**ok, 'require_perturbation': False, 'perturbation_publishers': 0})
    assert not start_ready(**{**ok, 'lockstep': True})                 # lockstep: >= 1
    assert start_ready(**{**ok, 'lockstep': True, 'joint_subscribers': 1,
                          'odom_subscribers': 1})
    two = {**ok, 'wait_for_subscribers': 2, 'joint_subscribers': 2, 'odom_subscribers': 1}
    assert not start_ready(**two)
    assert start_ready(**{**two, 'odom_subscribers': 2})


def test_gate_take_asks_ready_then_check_then_offer():
    gate = StartGate(DT)
    asked = []
    gate.on_timer(10 * DT)
    gate.on_timer(11 * DT)                       # waiting stamps 10 dt, 11 dt

    def ready():
        asked.append(1)
        return len(asked) > 1

    def check(tau):
        return ('non_finite' if not np.all(np.isfinite(tau)) else None), np.asarray(tau)

    assert gate.take(11 * DT, TAU, ready, check) == 'not_ready' and gate.command is None
    assert gate.take(11 * DT, TAU * np.nan, ready, check) == 'non_finite'
    assert gate.take(12 * DT, TAU, ready, check) == 'future'
    assert gate.take(11 * DT, TAU, ready, check) is None
    assert gate.command[0] == 11 * DT and np.array_equal(gate.command[1], TAU)
    assert len(asked) == 4


def test_new_warnings_counts_misses_and_rejections_since_the_last_report():
    loop = SimpleNamespace(deadline_misses=2, perturbation_misses=1,
                           rejections={'command': {'stale': 1}, 'perturbation': {'future': 0}})
    new = NewWarnings()
    assert new.since_last(loop) == 4
    assert new.since_last(loop) == 0
    loop.perturbation_misses = 3
    loop.rejections['perturbation']['future'] = 2
    assert new.since_last(loop) == 4
