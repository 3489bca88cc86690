"""The MPC policy (headneck_plant.policy): message layout round trip, the follower, and how the
real-time PlantLoop applies it to ticks without a command. No rclpy except the message
round trip at the end (std_msgs)."""

import math

import numpy as np
import pytest

from headneck_plant.dynamics import Dynamics
from headneck_plant.integrator import IntegratorSettings, PlantIntegrator
from headneck_plant.loop_settings import PlantSettings, POLICY_INPUT
from headneck_plant.plant import PlantLoop
from headneck_plant.policy import (
    decode_policy, encode_policy, FIELDS, FRESH, HEADER_SIZE, HELD, make_policy, POLICY,
    PLAN, Policy, PolicyError, PolicyFollower, RECEDING)

pytestmark = pytest.mark.unit

DT_NS = 5_000_000
S = 12
BOUND = 20.0


def plan(stamp_ns: int = 0, steps: int = S, seed: int = 1, scale: float = 1.0,
         gain: float = 1.0) -> Policy:
    """A random but valid policy (u, x, K drawn from a fixed seed; K times ``gain``)."""
    rng = np.random.default_rng(seed)
    return make_policy(stamp_ns, DT_NS, scale * rng.normal(size=(25, 6)),
                       0.01 * rng.normal(size=(26, 12)), gain * rng.normal(size=(25, 6, 12)),
                       [-BOUND] * 6, [BOUND] * 6, steps, rng.normal(size=(25, 6, 9)),
                       rng.normal(size=9))


def _base(dyn: Dynamics, x: np.ndarray) -> np.ndarray:
    """b(x, d = 0), the base input the plant feeds the policy's feedforward."""
    return np.asarray(dyn.base_input(x, np.zeros(6))).ravel()


def test_round_trip_is_exact_and_layout_documented():
    stamp = 1_754_321_987_123_456_789          # a wall-clock stamp: beyond float64's 2^53
    p = plan(stamp)
    dims, offset, data = encode_policy(p)
    assert dims == [('steps', S, S * FIELDS), ('fields', FIELDS, FIELDS)]
    assert offset == HEADER_SIZE == 25 and data.shape == (HEADER_SIZE + S * FIELDS,)
    assert FIELDS == 6 + 12 + 72 + 54
    np.testing.assert_array_equal(data[16:25], p.b_plan)
    assert data[0] * 1_000_000_000 + data[1] == stamp          # exact integer halves
    assert tuple(data[2:4]) == (DT_NS, S)
    row3 = data[HEADER_SIZE + 3 * FIELDS:HEADER_SIZE + 4 * FIELDS]
    np.testing.assert_array_equal(row3[:6], p.u[3])
    np.testing.assert_array_equal(row3[6:18], p.x[3])
    np.testing.assert_array_equal(row3[18:90].reshape(6, 12), p.K[3])
    np.testing.assert_array_equal(row3[90:].reshape(6, 9), p.Kb[3])
    q = decode_policy(dims, offset, data)
    assert (q.stamp_ns, q.dt_ns, q.steps) == (stamp, DT_NS, S)
    for name in ('u', 'x', 'K', 'tau_min', 'tau_max', 'Kb', 'b_plan'):
        np.testing.assert_array_equal(getattr(q, name), getattr(p, name))


def test_make_policy_takes_the_first_steps_and_checks():
    p = plan(steps=10)
    assert p.steps == 10 and p.x.shape == (10, 12) and p.K.shape == (10, 6, 12)
    with pytest.raises(PolicyError, match='steps'):
        plan(steps=26)
    with pytest.raises(PolicyError, match='steps'):
        plan(steps=0)
    rng = np.random.default_rng(0)
    with pytest.raises(PolicyError, match='K: non-finite'):
        make_policy(0, DT_NS, np.zeros((3, 6)), np.zeros((3, 12)),
                    np.full((3, 6, 12), math.nan), [-1] * 6, [1] * 6)
    with pytest.raises(PolicyError, match='x: expected shape'):
        make_policy(0, DT_NS, np.zeros((3, 6)), rng.normal(size=(3, 11)),
                    np.zeros((3, 6, 12)), [-1] * 6, [1] * 6)


@pytest.mark.parametrize('change, field', [
    (lambda d, o, x: ([('steps', S, S * FIELDS)], o, x), 'layout.dim'),
    (lambda d, o, x: ([('fields', FIELDS, FIELDS), ('steps', S, S * FIELDS)], o, x),
     'layout.dim'),
    (lambda d, o, x: (d, 0, x), 'data_offset'),
    (lambda d, o, x: (d, o, x[:-1]), 'data:'),
    (lambda d, o, x: (d, o, np.concatenate([[0.5], x[1:]])), 'stamp_sec'),
    (lambda d, o, x: (d, o, np.concatenate([x[:1], [2e9], x[2:]])), 'stamp_nanosec'),
    (lambda d, o, x: (d, o, np.concatenate([x[:3], [S - 1.0], x[4:]])), 'steps'),
    (lambda d, o, x: (d, o, np.concatenate([x[:20], [math.inf], x[21:]])), 'non-finite'),
])
def test_decode_names_the_bad_field(change, field):
    dims, offset, data = encode_policy(plan())
    with pytest.raises(PolicyError, match=field):
        decode_policy(*change(dims, offset, data))


def test_policy_torque_and_step_index():
    p = plan(stamp_ns=10 * DT_NS)
    xj = np.linspace(-0.02, 0.02, 12)
    np.testing.assert_allclose(p.torque(2, xj),
                               np.clip(p.u[2] + p.K[2] @ (xj - p.x[2]), -BOUND, BOUND))
    assert p.step_index(10 * DT_NS) == 0 and p.step_index(13 * DT_NS) == 3
    assert p.step_index((10 + S - 1) * DT_NS) == S - 1
    assert p.step_index((10 + S) * DT_NS) is None              # beyond the steps
    assert p.step_index(9 * DT_NS) is None                     # before the plan
    assert p.step_index(10 * DT_NS + 1) is None                # off the grid


def test_follower_keeps_the_newest_and_clips():
    f = PolicyFollower(DT_NS, max_torque=5.0)
    assert f.torque(0, np.zeros(12)) is None                   # no policy yet
    p1 = plan(stamp_ns=2 * DT_NS, scale=100.0)                 # torques far beyond 20 N m
    assert f.offer(p1, tick_ns=3 * DT_NS, t0_ns=0) is None
    j, tau = f.torque(3 * DT_NS, np.zeros(12))
    assert j == 1 and np.all(np.abs(tau) <= 5.0) and np.any(np.abs(tau) == 5.0)
    older = plan(stamp_ns=1 * DT_NS, seed=2)
    assert f.offer(older, 3 * DT_NS, 0) == 'out_of_order'
    assert f.offer(plan(stamp_ns=2 * DT_NS, seed=3), 3 * DT_NS, 0) == 'out_of_order'
    assert f.policy is p1
    assert f.offer(plan(stamp_ns=4 * DT_NS), 3 * DT_NS, 0) == 'future'
    assert f.offer(plan(stamp_ns=3 * DT_NS), 3 * DT_NS, 4 * DT_NS) == 'stale'
    other_dt = make_policy(3 * DT_NS, 2 * DT_NS, np.zeros((3, 6)), np.zeros((3, 12)),
                           np.zeros((3, 6, 12)), [-1] * 6, [1] * 6)
    assert f.offer(other_dt, 3 * DT_NS, 0) == 'malformed'
    assert f.policy is p1


# -- the real-time plant loop ------------------------------------------------------------------


def realtime(body, dyn, **kw):
    return PlantLoop(body, PlantSettings(lockstep=False, require_perturbation=False, **kw),
                     dynamics=dyn)


@pytest.mark.parametrize('law', [RECEDING, PLAN])
def test_late_ticks_apply_the_policy_then_hold(body, dyn, law):
    loop = realtime(body, dyn, policy_law=law)
    step = PlantIntegrator(dyn, IntegratorSettings()).step
    tau0 = np.array([0.3, 0.0, 0.0, -0.2, 0.0, 0.0])
    assert loop.offer_command(loop.stamp_ns(), tau0) is None
    loop.advance()                                             # tick 0: fresh
    assert loop.last_source == FRESH
    p = plan(stamp_ns=loop.stamp_ns(0), steps=4, gain=0.01)    # solved for x_0
    assert loop.offer_policy(p) is None
    for k in (1, 2, 3):                                        # no u_k: the policy, j = k
        x_k = loop.x
        loop.advance()
        # the plant's base input of this tick (trunk at rest, d = 0: gravity only)
        expected = p.torque(k if law == PLAN else 0, x_k[:12], _base(dyn, x_k))
        np.testing.assert_array_equal(loop.applied_torque, expected)
        np.testing.assert_array_equal(loop.x, step(x_k, expected, np.zeros(6)))
        assert (loop.last_source, loop.last_policy_step) == (POLICY, k)
    loop.advance()                                             # j = 4 = S: beyond, held
    assert loop.last_source == HELD
    np.testing.assert_array_equal(loop.applied_torque, tau0)
    assert (loop.deadline_misses, loop.policy_ticks, loop.held_ticks) == (4, 3, 1)


def test_a_fresh_command_wins_over_the_policy(body, dyn):
    loop = realtime(body, dyn)
    loop.offer_command(loop.stamp_ns(), np.zeros(6))
    loop.advance()
    assert loop.offer_policy(plan(stamp_ns=loop.stamp_ns(0))) is None
    tau = np.array([0.1, 0.2, 0.0, 0.0, 0.0, -0.1])
    assert loop.offer_command(loop.stamp_ns(), tau) is None    # u_1 on time
    loop.advance()
    assert loop.last_source == FRESH and loop.policy_ticks == 0
    np.testing.assert_array_equal(loop.applied_torque, tau)


def test_the_newest_policy_is_used_and_an_older_one_ignored(body, dyn):
    loop = realtime(body, dyn)
    loop.advance()
    loop.advance()                                             # k = 2
    new, old = plan(stamp_ns=loop.stamp_ns(1), seed=5), plan(stamp_ns=loop.stamp_ns(0), seed=6)
    assert loop.offer_policy(new) is None
    assert loop.offer_policy(old) == 'out_of_order'
    assert loop.rejections[POLICY_INPUT]['out_of_order'] == 1
    x_k = loop.x
    loop.advance()
    np.testing.assert_array_equal(loop.applied_torque, new.torque(0, x_k[:12], _base(dyn, x_k)))
    assert loop.last_policy_step == 1                          # j = 1, the receding law's row 0


def test_policy_torque_is_clipped_to_the_policy_bounds(body, dyn):
    loop = realtime(body, dyn)
    loop.advance()
    big = plan(stamp_ns=loop.stamp_ns(), scale=1000.0)
    assert loop.offer_policy(big) is None
    loop.advance()
    assert np.all(np.abs(loop.applied_torque) <= BOUND)
    assert np.any(np.abs(loop.applied_torque) == BOUND)


def test_start_drops_a_policy_of_the_start_gate(body, dyn):
    loop = realtime(body, dyn)
    loop.rebase(100 * DT_NS)
    assert loop.offer_policy(plan(stamp_ns=100 * DT_NS)) is None
    loop.start(102 * DT_NS, np.zeros(6), 100 * DT_NS)
    assert loop.follower.policy is None
    assert loop.offer_policy(plan(stamp_ns=101 * DT_NS)) == 'stale'   # before t0
    loop.advance()
    assert loop.last_source == HELD


def test_lockstep_never_uses_a_policy(body, dyn):
    loop = PlantLoop(body, PlantSettings(require_perturbation=False), dynamics=dyn)
    loop.offer_command(0, np.zeros(6))
    loop.advance()
    assert loop.offer_policy(plan(stamp_ns=0)) is None
    loop.advance()                                             # no u_1 (only offline)
    assert loop.last_source == HELD and loop.policy_ticks == 0


def test_message_round_trip():
    from headneck_plant.policy_msg import policy_from_message, policy_message
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64MultiArray
    p = plan(stamp_ns=1_754_321_987_000_000_000)
    msg = deserialize_message(serialize_message(policy_message(p)), Float64MultiArray)
    assert [d.label for d in msg.layout.dim] == ['steps', 'fields']
    q = policy_from_message(msg)
    assert q.stamp_ns == p.stamp_ns
    np.testing.assert_array_equal(q.K, p.K)


def test_the_compact_policy_covers_its_steps_with_row_0():
    """rows=1 (the MPC's default policy_rows): one row sent, the 25 steps covered; the
    receding law gives the full policy's torques at every step, the plan law refuses it."""
    from headneck_plant.policy_msg import PolicyCodec
    rng = np.random.default_rng(3)
    u, x = rng.normal(size=(25, 6)), 0.01 * rng.normal(size=(26, 12))
    K, Kb, b = rng.normal(size=(25, 6, 12)), rng.normal(size=(25, 6, 9)), rng.normal(size=9)
    full = make_policy(0, DT_NS, u, x, K, [-BOUND] * 6, [BOUND] * 6, 25, Kb, b)
    compact = make_policy(0, DT_NS, u, x, K, [-BOUND] * 6, [BOUND] * 6, 25, Kb, b, rows=1)
    assert (compact.rows, compact.steps, full.rows, full.steps) == (1, 25, 25, 25)
    dims, offset, data = encode_policy(compact)
    assert dims[0] == ('steps', 1, FIELDS) and data[3] == 25
    assert data.size == HEADER_SIZE + FIELDS     # 169 values: 1.35 kB instead of 29 kB
    codec = PolicyCodec()
    back = codec.read(codec.pack(compact))
    assert (back.rows, back.steps) == (1, 25)
    np.testing.assert_array_equal(back.K, compact.K)
    receding = [PolicyFollower(DT_NS, 100.0, RECEDING) for _ in range(2)]
    for follower, policy in zip(receding, (full, back)):
        assert follower.offer(policy, 0, 0) is None
    xj, bj = 0.02 * rng.normal(size=12), rng.normal(size=9)
    for j in (0, 7, 24):
        a, c = (f.torque(j * DT_NS, xj, bj) for f in receding)
        assert a[0] == c[0] == j
        np.testing.assert_array_equal(a[1], c[1])
    assert receding[1].torque(25 * DT_NS, xj, bj) is None      # beyond its steps
    assert PolicyFollower(DT_NS, 100.0, PLAN).offer(back, 0, 0) == 'malformed'
    with pytest.raises(PolicyError, match='rows'):
        make_policy(0, DT_NS, u, x, K, [-BOUND] * 6, [BOUND] * 6, 10, Kb, b, rows=11)


def test_base_input_feedforward_follows_a_changed_perturbation():
    """u_j(x, b) adds Kb[j] (b - b_plan); b None (or b = b_plan) is the state feedback alone."""
    p = plan(scale=0.1)
    x = p.x[2] + 0.001
    b = p.b_plan + np.linspace(-0.5, 0.5, 9)
    base = p.u[2] + p.K[2] @ (x - p.x[2])
    np.testing.assert_allclose(p.torque(2, x), np.clip(base, -BOUND, BOUND))
    np.testing.assert_allclose(p.torque(2, x, p.b_plan), p.torque(2, x))
    np.testing.assert_allclose(p.torque(2, x, b),
                               np.clip(base + p.Kb[2] @ (b - p.b_plan), -BOUND, BOUND))
    for law, row in ((PLAN, 2), (RECEDING, 0)):
        follower = PolicyFollower(DT_NS, BOUND, law)
        assert follower.offer(p, 0, 0) is None
        j, tau = follower.torque(2 * DT_NS, x, b)
        assert j == 2
        np.testing.assert_array_equal(tau, p.torque(row, x, b))


def test_the_receding_law_is_row_0_at_every_step_and_the_default():
    """receding: u_plan[0] + K[0] (x - x_plan[0]) + Kb[0] (b - b_plan) for every j < S, the
    same steps bound as the plan law; an unknown law is refused."""
    p = plan(stamp_ns=10 * DT_NS, scale=0.1)
    assert PolicyFollower(DT_NS, BOUND).law == RECEDING
    follower = PolicyFollower(DT_NS, BOUND, RECEDING)
    assert follower.offer(p, 10 * DT_NS, 0) is None
    b = p.b_plan + 0.1
    for j in range(S):
        x = p.x[j] + 0.002 * j
        got_j, tau = follower.torque((10 + j) * DT_NS, x, b)
        assert got_j == j
        np.testing.assert_array_equal(tau, p.torque(0, x, b))
    assert follower.torque((10 + S) * DT_NS, p.x[0], b) is None
    with pytest.raises(ValueError, match='policy law'):
        PolicyFollower(DT_NS, BOUND, 'newest')
