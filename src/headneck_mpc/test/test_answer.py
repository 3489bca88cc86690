"""Which state the MPC answers (headneck_mpc.answer), with integer-ns stamps; no rclpy."""

import numpy as np
import pytest

from headneck_mpc.answer import (
    Answer, AnswerPlanner, AnswerSettings, policy_stamp, refusal_text)

pytestmark = pytest.mark.unit

DT = 5_000_000
TAU = np.arange(6.0)


def realtime(**kw) -> AnswerPlanner:
    return AnswerPlanner(AnswerSettings(DT, lockstep=False, perturbation_max_age_ns=10 * DT,
                                        **kw))


def lockstep() -> AnswerPlanner:
    return AnswerPlanner(AnswerSettings(DT, lockstep=True))


def state(p: AnswerPlanner, k: int, q0: float = 0.0) -> None:
    xj = np.zeros(12)
    xj[0] = q0 + k
    assert p.offer_joint(k * DT, xj) is None
    assert p.offer_trunk(k * DT, np.full(12, float(k))) is None


def solve(p: AnswerPlanner) -> Answer:
    a = p.take()
    assert a is not None and a.tau is None
    p.answered(a.stamp, TAU + a.stamp / DT)
    return a


def test_realtime_answers_only_the_newest_state_and_counts_the_rest():
    p = realtime()
    p.offer_perturbation(0, np.ones(6))
    state(p, 0)
    assert solve(p).stamp == 0
    for k in (1, 2, 3):                       # three states held before the tick runs
        state(p, k)
    a = solve(p)
    assert a.stamp == 3 * DT and a.x[0] == 3.0 and a.x[12] == 3.0
    np.testing.assert_array_equal(a.d, np.ones(6))
    assert p.take() is None                   # the older ones are gone, not answered later
    assert p.counts['states_dropped'] == 2 and p.counts['answered'] == 2
    state(p, 7)                               # 4..6 never received (1-deep state queue)
    assert solve(p).stamp == 7 * DT
    assert p.counts['states_dropped'] == 5
    assert p.offer_joint(5 * DT, np.zeros(12)) == 'old'


def test_ticks_since_answer_counts_the_states_not_answered():
    p = realtime()
    p.offer_perturbation(0, np.ones(6))
    assert p.ticks_since_answer(4 * DT) == 1          # before the first answer
    state(p, 0)
    solve(p)
    for k in (1, 2, 3):
        state(p, k)
    a = p.take()
    assert a.stamp == 3 * DT and p.ticks_since_answer(a.stamp) == 3
    p.answered(a.stamp, TAU)
    state(p, 4)
    assert p.ticks_since_answer(p.take().stamp) == 1


def test_realtime_pairs_the_newest_perturbation_not_newer_than_the_state():
    p = realtime()
    p.offer_perturbation(2 * DT, np.full(6, 2.0))
    p.offer_perturbation(4 * DT, np.full(6, 4.0))   # sent early, for tick 4
    state(p, 3)
    a = solve(p)
    np.testing.assert_array_equal(a.d, np.full(6, 2.0))
    assert p.counts['perturbation_behind'] == 1     # x_3 answered with d_2: d_3 not there
    state(p, 4)
    np.testing.assert_array_equal(solve(p).d, np.full(6, 4.0))
    assert p.counts['perturbation_behind'] == 1     # x_4 with its own d_4
    assert p.offer_perturbation(4 * DT, np.zeros(6)) == 'not_newer'


def test_realtime_waits_for_a_perturbation_and_counts_a_stale_one_once():
    p = realtime()
    state(p, 20)
    assert p.take() is None                         # none yet: wait
    p.offer_perturbation(5 * DT, np.ones(6))        # 15 ticks older than the state
    assert p.take() is None and p.take() is None
    assert p.counts['stale_perturbation'] == 1
    p.offer_perturbation(20 * DT, np.ones(6))
    assert solve(p).stamp == 20 * DT


def test_lockstep_answers_every_state_in_order_with_its_own_perturbation():
    p = lockstep()
    state(p, 0)
    state(p, 1)
    assert p.take() is None                         # d_0 not there: x_0 waits, x_1 too
    p.offer_perturbation(1 * DT, np.ones(6))
    assert p.take() is None                         # still no d_0 (never another stamp's)
    p2 = lockstep()
    for k in range(3):
        p2.offer_perturbation(k * DT, np.full(6, float(k)))
        state(p2, k)
    got = []
    while (a := p2.take()) is not None:
        np.testing.assert_array_equal(a.d, np.full(6, a.stamp / DT))
        p2.answered(a.stamp, TAU)
        got.append(a.stamp)
    assert got == [0, DT, 2 * DT] and p2.counts['states_dropped'] == 0


def test_a_repeated_state_gets_the_same_answer_without_a_solve():
    p = lockstep()
    p.offer_perturbation(0, np.ones(6))
    state(p, 0)
    solve(p)
    state(p, 0)                                     # the lockstep plant re-sends x_0
    a = p.take()
    assert a.stamp == 0 and a.x is None
    np.testing.assert_array_equal(a.tau, TAU)
    assert p.counts['repeated'] == 1 and p.take() is None


def test_off_grid_stamps_are_refused():
    p = realtime()
    assert p.offer_joint(DT // 2, np.zeros(12)) == 'off_grid'
    assert p.offer_trunk(DT + 1, np.zeros(12)) == 'off_grid'


def test_stall_skips_the_given_ticks_once():
    p = realtime(stall_after=2, stall_ticks=3)
    p.offer_perturbation(0, np.ones(6))
    answered = []
    for k in range(10):
        state(p, k)
        a = p.take()
        if a is not None:
            p.answered(a.stamp, TAU)
            answered.append(a.stamp // DT)
    assert answered == [0, 1, 5, 6, 7, 8, 9]        # ticks 2, 3, 4 stalled, once
    assert p.counts['stalled'] == 3 and p.counts['states_dropped'] == 0


def test_stall_every_repeats_the_stall_by_stamp():
    p = realtime(stall_after=2, stall_ticks=2, stall_every=5)
    answered = []
    for k in range(15):
        p.offer_perturbation(k * DT, np.ones(6))
        state(p, k)
        a = p.take()
        if a is not None:
            p.answered(a.stamp, TAU)
            answered.append(a.stamp // DT)
    assert answered == [0, 1, 4, 5, 6, 9, 10, 11, 14]   # 2-3, 7-8, 12-13 stalled
    assert p.counts['stalled'] == 6


def test_settings_are_checked():
    with pytest.raises(ValueError, match='stall_every'):
        AnswerSettings(DT, lockstep=False, stall_after=0, stall_ticks=5, stall_every=5)
    with pytest.raises(ValueError, match='real-time'):
        AnswerSettings(DT, lockstep=True, stall_after=0, stall_ticks=5)
    with pytest.raises(ValueError, match='dt_ns'):
        AnswerSettings(0, lockstep=False)


def test_a_policy_is_stamped_with_the_state_its_plan_was_solved_for_once():
    assert policy_stamp(10 * DT, 0, DT, -1) == 10 * DT          # solved now
    assert policy_stamp(12 * DT, 2, DT, 9 * DT) == 10 * DT      # a fallback: older plan
    assert policy_stamp(12 * DT, 2, DT, 10 * DT) is None        # that plan went out already


def test_refusal_text_names_the_stamp_and_reason():
    assert refusal_text(None, 5) is None
    assert refusal_text('off_grid', 7) == 'stamp 7 ns is not a multiple of dt'
    assert refusal_text('old', DT) == f'stamp {DT} ns older than the last answered state'
    assert refusal_text('not_newer', DT) == f'stamp {DT} ns not newer than the last'
    assert refusal_text('some_other', DT) is None   # not a refusal: the tick runs
