"""Tests of the ROS-free plant loop (headneck_plant.plant); no rclpy."""

from dataclasses import replace
import math

import numpy as np
import pytest

from headneck_common.conventions import JOINT_NAMES, N_STATE
from headneck_plant.imu import IMU_OUTPUTS, VirtualImu
from headneck_plant.integrator import IntegratorSettings, PlantIntegrator
from headneck_plant.model import Limits
from headneck_plant.markers import quaternion_to_matrix
from headneck_plant.loop_settings import (
    COMMAND, INPUT_KINDS, PERTURBATION, PlantLimitError, PlantSettings, REJECT_REASONS,
    reorder_joints)
from headneck_plant.plant import PlantLoop
from headneck_plant.policy import FRESH

pytestmark = pytest.mark.unit

DT_NS = 5_000_000
PD_K = np.array([30.0, 30.0, 3.0, 20.0, 20.0, 2.0])
PD_D = np.array([2.0, 2.0, 0.1, 1.0, 1.0, 0.1])


def lockstep(body, dyn, **kw):
    return PlantLoop(body, PlantSettings(**kw), dynamics=dyn)


def realtime(body, dyn, **kw):
    return PlantLoop(body, PlantSettings(lockstep=False, **kw), dynamics=dyn)


def x0_tilted():
    x = np.zeros(N_STATE)
    x[0], x[3], x[1] = 0.05, -0.03, 0.01
    return x


def pd_torque(x):
    """A PD law that keeps the open-loop-unstable pendulum bounded (test gains, our choice;
    small yaw gains because the yaw inertia is small and the law is held over 5 ms)."""
    return -PD_K * x[0:6] - PD_D * x[6:12]


def perturbation(k):
    return np.array([0.8 * math.sin(0.05 * k), 0.3 * math.cos(0.07 * k), 0.1,
                     0.2 * math.sin(0.03 * k), -0.1 * math.cos(0.04 * k),
                     0.3 * math.sin(0.02 * k)])


def only(counts, kind, reason):
    """All counters zero except rejections[kind][reason] (returned)."""
    for kk in INPUT_KINDS:
        for r in REJECT_REASONS:
            if (kk, r) != (kind, reason):
                assert counts[kk][r] == 0, (kk, r)
    return counts[kind][reason]


# -- validation ----------------------------------------------------------------------------


@pytest.mark.parametrize('tau, reason', [
    ([0.0] * 5, 'malformed'),
    ([0.0] * 7, 'malformed'),
    ([0.0, math.nan, 0, 0, 0, 0], 'non_finite'),
    ([0.0, 0, 0, 0, 0, -math.inf], 'non_finite'),
    ([0.0, 0, 100.001, 0, 0, 0], 'out_of_range'),
    ([0.0, 0, 0, -150.0, 0, 0], 'out_of_range'),
])
def test_command_rejected_by_value(body, dyn, tau, reason):
    loop = lockstep(body, dyn)
    assert loop.offer_command(0, tau) == reason
    assert only(loop.rejections, COMMAND, reason) == 1
    assert not loop.ready()


def test_command_at_the_torque_limit_is_accepted(body, dyn):
    loop = lockstep(body, dyn, max_torque=20.0)
    assert loop.offer_command(0, [20.0, -20.0, 0, 0, 0, 0]) is None
    assert loop.offer_command(0, [20.0 + 1e-9, 0, 0, 0, 0, 0]) == 'out_of_range'


@pytest.mark.parametrize('d, reason', [
    ([0.0] * 3, 'malformed'),
    ([math.nan, 0, 0, 0, 0, 0], 'non_finite'),
    ([0, 0, 0, 0, math.inf, 0], 'non_finite'),
    ([40.0, 40.0, 0, 0, 0, 0], 'out_of_range'),      # |a| = 56.6 > 50 though each < 50
    ([0, 0, 0, 0, 0, -100.5], 'out_of_range'),       # |alpha| > 100
])
def test_perturbation_rejected_by_value(body, dyn, d, reason):
    loop = lockstep(body, dyn)
    assert loop.offer_perturbation(0, d) == reason
    assert only(loop.rejections, PERTURBATION, reason) == 1


def advance_to(loop, k, tau=np.zeros(6), with_d=True):
    while loop.k < k:
        t = loop.stamp_ns()
        assert loop.offer_command(t, tau) is None
        if with_d:
            assert loop.offer_perturbation(t, np.zeros(6)) is None
        loop.advance()


def test_stale_out_of_order_future_commands(body, dyn):
    loop = lockstep(body, dyn)
    advance_to(loop, 3)                                   # last accepted stamp: t_2
    assert loop.offer_command(2 * DT_NS, np.zeros(6)) == 'stale'        # == last, < t_3
    assert loop.offer_command(1 * DT_NS, np.zeros(6)) == 'out_of_order'  # < last accepted
    assert loop.offer_command(4 * DT_NS, np.zeros(6)) == 'future'
    counts = loop.rejections[COMMAND]
    assert (counts['stale'], counts['out_of_order'], counts['future']) == (1, 1, 1)
    assert not loop.ready()
    assert loop.offer_command(3 * DT_NS, np.ones(6)) is None
    assert loop.offer_command(3 * DT_NS, 2 * np.ones(6)) is None        # same stamp replaces
    assert loop.offer_command(2 * DT_NS, np.zeros(6)) == 'out_of_order'
    assert loop.offer_perturbation(3 * DT_NS, np.zeros(6)) is None
    assert loop.ready() and loop.ready(3) and not loop.ready(4)
    loop.advance()
    np.testing.assert_array_equal(loop.applied_torque, 2 * np.ones(6))
    assert loop.deadline_misses == 0


def test_stale_out_of_order_future_perturbations_lockstep(body, dyn):
    loop = lockstep(body, dyn)
    advance_to(loop, 3)
    assert loop.offer_perturbation(2 * DT_NS, np.zeros(6)) == 'stale'
    assert loop.offer_perturbation(DT_NS, np.zeros(6)) == 'out_of_order'
    assert loop.offer_perturbation(4 * DT_NS, np.zeros(6)) == 'future'
    counts = loop.rejections[PERTURBATION]
    assert (counts['stale'], counts['out_of_order'], counts['future']) == (1, 1, 1)
    assert sum(loop.rejections[COMMAND].values()) == 0


def test_realtime_perturbation_age_window(body, dyn):
    """Real time: the player's own timer may be ahead (accepted) or up to max_age behind."""
    loop = realtime(body, dyn, t0_ns=10 * DT_NS, perturbation_max_age=0.02)  # 4 ticks
    advance_to(loop, 5)                                   # t_k = 15 dt
    assert loop.offer_perturbation(16 * DT_NS, np.zeros(6)) is None      # future ok
    assert loop.offer_perturbation(15 * DT_NS, np.zeros(6)) == 'out_of_order'
    loop2 = realtime(body, dyn, t0_ns=10 * DT_NS, perturbation_max_age=0.02)
    advance_to(loop2, 5, with_d=False)
    assert loop2.offer_perturbation(11 * DT_NS - 1, np.zeros(6)) == 'stale'  # older than 4 dt
    assert loop2.offer_perturbation(11 * DT_NS, np.zeros(6)) is None
    assert loop2.offer_command(16 * DT_NS, np.zeros(6)) == 'future'     # commands stay strict


def test_realtime_lookahead_keeps_early_perturbations_for_their_tick(body, dyn):
    """Real time with a lookahead (the player sends d_k early): the step x_k -> x_{k+1}
    uses d_k even when d_{k+1} is already in; beyond the lookahead is 'future'."""
    loop = realtime(body, dyn, t0_ns=10 * DT_NS, perturbation_lookahead=2)
    advance_to(loop, 5)                                   # t_k = 15 dt
    a, b = np.full(6, 0.1), np.full(6, 0.2)
    assert loop.offer_perturbation(15 * DT_NS, a) is None
    assert loop.offer_perturbation(16 * DT_NS, b) is None         # early: kept for t_16
    assert loop.offer_perturbation(18 * DT_NS, b) == 'future'     # > t_k + 2 dt
    assert loop.offer_command(15 * DT_NS, np.zeros(6)) is None
    loop.advance()
    np.testing.assert_array_equal(loop.applied_perturbation, a)
    loop.advance()                                        # nothing new: d_16 came early
    np.testing.assert_array_equal(loop.applied_perturbation, b)
    assert loop.perturbation_misses == 0


def test_rejected_input_is_never_integrated(body, dyn):
    loop = lockstep(body, dyn)
    assert loop.offer_command(0, np.full(6, 1.0)) is None
    assert loop.offer_command(0, [math.nan] * 6) == 'non_finite'
    assert loop.offer_command(0, np.full(6, 500.0)) == 'out_of_range'
    assert loop.offer_perturbation(0, np.zeros(6)) is None
    assert loop.offer_perturbation(0, [1e3, 0, 0, 0, 0, 0]) == 'out_of_range'
    x1 = loop.advance()
    ref = PlantIntegrator(dyn, IntegratorSettings()).step(np.zeros(N_STATE), np.ones(6),
                                                          np.zeros(6))
    np.testing.assert_array_equal(x1, ref)


def test_settings_and_x0_errors_name_the_field(body, dyn):
    with pytest.raises(ValueError, match='max_torque'):
        PlantSettings(max_torque=-1.0)
    with pytest.raises(ValueError, match='backend'):
        PlantSettings(backend='fortran')
    with pytest.raises(ValueError, match='dt'):
        PlantSettings(integrator=IntegratorSettings(dt=1e-10 / 3))
    x = np.zeros(N_STATE)
    x[4] = 1.0                                            # upper_roll limit 0.9
    with pytest.raises(ValueError, match='upper_roll'):
        PlantLoop(body, PlantSettings(), x0=x, dynamics=dyn)
    x[4] = math.nan
    with pytest.raises(ValueError, match='non-finite'):
        PlantLoop(body, PlantSettings(), x0=x, dynamics=dyn)
    with pytest.raises(ValueError, match='x0: expected 24'):
        PlantLoop(body, PlantSettings(), x0=np.zeros(12), dynamics=dyn)


def test_reorder_joints():
    names = list(reversed(JOINT_NAMES))
    np.testing.assert_array_equal(reorder_joints(names, [6, 5, 4, 3, 2, 1]), [1, 2, 3, 4, 5, 6])
    with pytest.raises(ValueError, match='expected joints'):
        reorder_joints(['a'] * 6, [0] * 6)
    with pytest.raises(ValueError, match='values'):
        reorder_joints(JOINT_NAMES, [0] * 5)


# -- lockstep readiness and deadline misses ---------------------------------------------------


def test_ready_needs_both_inputs_unless_perturbation_not_required(body, dyn):
    loop = lockstep(body, dyn)
    assert not loop.ready()
    loop.offer_command(0, np.zeros(6))
    assert not loop.ready()
    loop.offer_perturbation(0, np.zeros(6))
    assert loop.ready()
    loop2 = lockstep(body, dyn, require_perturbation=False)
    loop2.offer_command(0, np.zeros(6))
    assert loop2.ready()
    loop2.advance()
    assert (loop2.deadline_misses, loop2.perturbation_misses) == (0, 0)


def test_realtime_deadline_misses_hold_the_last_command(body, dyn):
    loop = realtime(body, dyn, require_perturbation=False)
    for _ in range(4):                                    # no command ever: zeros, all missed
        loop.advance()
        np.testing.assert_array_equal(loop.applied_torque, np.zeros(6))
    assert loop.deadline_misses == 4
    tau = np.array([0.5, -0.2, 0.1, 0.3, 0.0, -0.1])
    assert loop.offer_command(loop.stamp_ns(), tau) is None
    loop.advance()                                        # on time
    assert loop.deadline_misses == 4
    x_before = loop.x
    loop.advance()                                        # u_5 missing: u_4 held, a miss
    assert loop.deadline_misses == 5
    np.testing.assert_array_equal(loop.applied_torque, tau)
    ref = PlantIntegrator(dyn, IntegratorSettings()).step(x_before, tau, np.zeros(6))
    np.testing.assert_array_equal(loop.x, ref)
    assert loop.perturbation_misses == 0


def test_realtime_late_command_is_held_within_command_max_age(body, dyn):
    # command_max_age 2 ticks (the default): at tick k, answers to x_{k-1} and x_{k-2} that
    # arrive late are held (the newest command that arrived), older ones are stale; every
    # advance without u_k counts a deadline miss
    assert PlantSettings().command_max_age == pytest.approx(2 * DT_NS / 1e9)
    loop = realtime(body, dyn, require_perturbation=False)
    for _ in range(3):
        loop.advance()                                    # no command yet: 3 misses
    tau = np.array([0.4, 0.0, 0.0, 0.2, 0.0, 0.0])
    assert loop.offer_command(loop.stamp_ns(0), tau) == 'stale'      # 3 ticks old
    assert loop.offer_command(loop.stamp_ns(1), tau) is None         # 2 ticks old: held
    assert loop.offer_command(loop.stamp_ns(2), 2 * tau) is None     # 1 tick old: newer
    assert loop.offer_command(loop.stamp_ns(1), tau) == 'out_of_order'
    x_before = loop.x
    loop.advance()                                        # no u_3: u_2 applied, a miss
    assert loop.deadline_misses == 4
    np.testing.assert_array_equal(loop.applied_torque, 2 * tau)
    ref = PlantIntegrator(dyn, IntegratorSettings()).step(x_before, 2 * tau, np.zeros(6))
    np.testing.assert_array_equal(loop.x, ref)
    assert loop.offer_command(loop.stamp_ns(), -tau) is None         # u_4 on time
    loop.advance()
    assert loop.deadline_misses == 4
    np.testing.assert_array_equal(loop.applied_torque, -tau)
    strict = realtime(body, dyn, require_perturbation=False, command_max_age=0.0)
    strict.advance()
    assert strict.offer_command(strict.stamp_ns(0), tau) == 'stale'
    assert strict.rejections[COMMAND]['stale'] == 1


def test_realtime_perturbation_misses_when_required(body, dyn):
    loop = realtime(body, dyn, perturbation_max_age=0.01)     # 2 ticks
    loop.advance()                                            # none yet
    loop.offer_perturbation(loop.stamp_ns(), np.ones(6))
    loop.advance()
    loop.advance()
    assert loop.perturbation_misses == 1
    loop.advance()                                            # d from t_1, now t_3: 2 dt old
    assert loop.perturbation_misses == 1
    loop.advance()                                            # 3 dt old: a miss, still held
    assert loop.perturbation_misses == 2
    np.testing.assert_array_equal(loop.applied_perturbation, np.ones(6))


def test_lockstep_advance_without_inputs_counts_misses(body, dyn):
    loop = lockstep(body, dyn)
    loop.advance()
    assert (loop.deadline_misses, loop.perturbation_misses) == (1, 1)


# -- limits ------------------------------------------------------------------------------------


def test_limit_stop_names_joint_value_and_limit(body, dyn):
    loop = lockstep(body, dyn)
    tau = np.array([0.0, 0.0, 0.0, 20.0, 0.0, 0.0])      # upper pitch pushed forward
    ref = PlantIntegrator(dyn, IntegratorSettings())
    x = np.zeros(N_STATE)
    with pytest.raises(PlantLimitError) as info:
        for _ in range(1000):
            t = loop.stamp_ns()
            loop.offer_command(t, tau)
            loop.offer_perturbation(t, np.zeros(6))
            x_prev = loop.x
            np.testing.assert_array_equal(x_prev, x)
            loop.advance()
            x = ref.step(x, tau, np.zeros(6))
    err = info.value
    x_next = ref.step(x_prev, tau, np.zeros(6))
    q_max, qd_max = body.limits.q_max, body.limits.qd_max
    violated = [(n, 'position', x_next[i], q_max[i]) for i, n in enumerate(JOINT_NAMES)
                if abs(x_next[i]) > q_max[i]]
    violated += [(n, 'velocity', x_next[6 + i], qd_max[i]) for i, n in enumerate(JOINT_NAMES)
                 if abs(x_next[6 + i]) > qd_max[i]]
    assert len(violated) >= 1
    name, quantity, value, limit = violated[0]
    assert (err.name, err.quantity, err.value, abs(err.limit)) == (name, quantity, value, limit)
    assert name in str(err) and f'{limit:.6g}' in str(err)
    assert err.k == loop.k
    np.testing.assert_array_equal(loop.x, x_prev)         # state kept at x_k
    assert loop.failure is err and not loop.ready()
    with pytest.raises(PlantLimitError):
        loop.advance()


def test_counters_count_the_steps_made_up_to_a_limit_stop(body, dyn):
    """Real time, a command on some ticks, none on others, until the head leaves its limits:
    the refused step counts nowhere, so k = fresh + misses and misses = policy + held
    (the trial test checks the bag's tick sources against these; seen in CI: a limit stop on
    a missed tick counted one miss more than the steps made)."""
    loop = realtime(body, dyn, require_perturbation=False)
    loop.start(0, np.zeros(6))
    tau = np.array([0.0, 0.0, 0.0, 0.05, 0.0, 0.0])      # upper pitch pushed forward a little
    fresh = 0
    with pytest.raises(PlantLimitError):                   # the upper pitch limit, at k = 42
        for _ in range(1000):
            if loop.k < 30 and loop.k % 3 == 0:            # every third of the first ticks
                assert loop.offer_command(loop.stamp_ns(), tau) is None
            loop.advance()
            fresh += loop.last_source == FRESH
    assert loop.k > 30            # the refused step was a missed one (the case seen in CI)
    assert fresh == 10 and loop.k == fresh + loop.deadline_misses
    assert loop.deadline_misses == loop.policy_ticks + loop.held_ticks


def test_velocity_limit(body, dyn):
    slow = replace(body, limits=Limits(body.limits.q_min, body.limits.q_max, (0.5,) * 6))
    loop = PlantLoop(slow, PlantSettings(require_perturbation=False), dynamics=dyn)
    with pytest.raises(PlantLimitError) as info:
        for _ in range(200):
            loop.offer_command(loop.stamp_ns(), [0, 0, 5.0, 0, 0, 0])
            loop.advance()
    assert info.value.quantity == 'velocity'
    assert 'velocity' in str(info.value) and '0.5' in str(info.value)


def test_non_finite_state_stops(body, dyn):
    loop = lockstep(body, dyn, max_torque=1e308, require_perturbation=False)
    loop.offer_command(0, [1e300, 0, 0, 0, 0, 0])          # accepted (finite), overflows
    with pytest.raises(PlantLimitError) as info:
        loop.advance()
    assert info.value.quantity == 'state' and 'non-finite' in str(info.value)
    assert loop.k == 0


# -- equivalence with PlantIntegrator.step (ZOH) -------------------------------------------------


@pytest.mark.parametrize('backend, atol', [
    ('casadi', 0.0),      # the same SX function on the same VM: bit-identical
    ('compiled', 0.0),    # C compiled without FMA contraction (plant.COMPILED_CFLAGS)
])
def test_zoh_equivalence_with_plant_integrator(body, dyn, backend, atol):
    """Closed loop (PD on each run's own state) vs the offline PlantIntegrator loop.

    Exact equality is required: the ZOH step must be the offline simulator's step. (Closed
    loop rather than a torque replay so that a 1-ulp difference would not be hidden by, nor
    blow up through, the open-loop instability: ~8x per 25 ticks.)
    """
    settings = PlantSettings(integrator=IntegratorSettings(0.005, 2), backend=backend)
    loop = PlantLoop(body, settings, x0=x0_tilted(), dynamics=dyn)
    ref = PlantIntegrator(dyn, settings.integrator)
    x = x0_tilted()
    for k in range(200):
        tau, d = pd_torque(loop.x), perturbation(k)
        assert loop.offer_command(loop.stamp_ns(), tau) is None
        assert loop.offer_perturbation(loop.stamp_ns(), d) is None
        assert loop.ready()
        loop.advance()
        x = ref.step(x, pd_torque(x), d)
        np.testing.assert_allclose(loop.x, x, rtol=0, atol=atol)
        q, qd, effort = loop.joint_state()
        np.testing.assert_array_equal(effort, tau)        # the torque of the tick just ended
    assert loop.k == 200 and loop.stamp_ns() == 200 * DT_NS
    assert abs(loop.time - 1.0) < 1e-12
    assert np.max(np.abs(x[12:15])) > 1e-3                # the trunk really moved
    assert np.max(np.abs(x[0:6] - x0_tilted()[0:6])) > 1e-2   # and so did the joints
    assert loop.deadline_misses == 0 and loop.perturbation_misses == 0


# -- outputs -----------------------------------------------------------------------------------


def test_outputs_match_dynamics(body, dyn):
    loop = PlantLoop(body, PlantSettings(), x0=x0_tilted(), dynamics=dyn)
    q, qd, effort = loop.joint_state()
    np.testing.assert_array_equal(effort, np.zeros(6))    # k = 0: zeros by contract
    np.testing.assert_array_equal(q, x0_tilted()[0:6])
    for k in range(5):
        loop.offer_command(loop.stamp_ns(), pd_torque(loop.x))
        loop.offer_perturbation(loop.stamp_ns(), perturbation(k))
        loop.advance()
    kin = dyn.head_kinematics(loop.x)
    head = loop.head()
    np.testing.assert_allclose(head.position, kin['pos'], atol=1e-15)
    np.testing.assert_allclose(head.orientation, kin['quat'], atol=1e-15)
    np.testing.assert_allclose(head.velocity, kin['vel'], atol=1e-15)
    np.testing.assert_allclose(head.angular_velocity, kin['omega_rel'], atol=1e-15)
    link1, link2, sphere = loop.markers()
    joint2 = np.asarray(dyn.points(loop.x[0:6])[0]).ravel()
    # cylinder 1: centred on the rod, local z along joint 1 -> joint 2, length L1
    np.testing.assert_allclose(link1.position, 0.5 * joint2, atol=1e-15)
    np.testing.assert_allclose(quaternion_to_matrix(link1.orientation)[:, 2],
                               joint2 / np.linalg.norm(joint2), atol=1e-12)
    assert link1.scale[2] == pytest.approx(np.linalg.norm(joint2), abs=1e-12)
    rot2 = quaternion_to_matrix(kin['quat'])
    np.testing.assert_allclose(quaternion_to_matrix(link2.orientation)[:, 2], rot2[:, 2],
                               atol=1e-12)
    # the head sphere sits at the head CoM (= link-2 CoM: the default upper rod is massless)
    assert body.rod2.mass == 0.0
    np.testing.assert_allclose(sphere.position, kin['pos'], atol=1e-12)
    np.testing.assert_array_equal(sphere.scale, 2 * np.asarray(body.head.semi_axes))
    assert (link1.kind, link2.kind, sphere.kind) == ('cylinder', 'cylinder', 'sphere')


@pytest.mark.parametrize('backend', ['casadi', 'compiled'])
def test_imu_of_each_step_is_the_virtual_imu_of_its_state_torque_and_perturbation(
        body, dyn, backend):
    """PlantLoop.imu after x_k -> x_{k+1} = VirtualImu(x_k, u_k, d_k): the readings at t_k
    from the accelerations the step started from (1e-12: compiled vs SX round-off)."""
    loop = PlantLoop(body, PlantSettings(backend=backend, imu=True), x0=x0_tilted(),
                     dynamics=dyn)
    imu = VirtualImu(dyn)
    assert loop.imu() is None                             # no step yet
    for k in range(20):
        x, tau, d = loop.x, pd_torque(loop.x), perturbation(k)
        loop.offer_command(loop.stamp_ns(), tau)
        loop.offer_perturbation(loop.stamp_ns(), d)
        loop.advance()
        got = loop.imu()
        want = imu.evaluate(x, tau, d)
        for name in IMU_OUTPUTS:
            np.testing.assert_allclose(got[name], want[name][0], rtol=0, atol=1e-12,
                                       err_msg=f'{name} at tick {k}')
    # not the state after the step: the head accelerates, so its reading differs
    after = imu.evaluate(loop.x, pd_torque(loop.x), perturbation(20))['head_f'][0]
    assert np.max(np.abs(after - loop.imu()['head_f'])) > 1e-6


def test_imu_at_rest_reads_plus_g_up(body, dyn):
    """Upright, at rest, joints held (inverse-dynamics torque): both IMUs read (0, 0, +g),
    zero angular velocity, identity orientation."""
    loop = PlantLoop(body, PlantSettings(imu=True, backend='compiled'), dynamics=dyn)
    b = np.asarray(dyn.base_input(np.zeros(N_STATE), np.zeros(6))).ravel()
    hold = np.asarray(dyn.inverse(np.zeros(6), np.zeros(6), np.zeros(6), b)).ravel()
    for _ in range(3):
        loop.offer_command(loop.stamp_ns(), hold)
        loop.offer_perturbation(loop.stamp_ns(), np.zeros(6))
        loop.advance()
        out = loop.imu()
        for key in ('head', 'trunk'):
            np.testing.assert_allclose(out[f'{key}_f'], [0.0, 0.0, body.gravity], atol=1e-9)
            np.testing.assert_allclose(out[f'{key}_omega'], 0.0, atol=1e-9)
            np.testing.assert_allclose(out[f'{key}_quat'], [0.0, 0.0, 0.0, 1.0], atol=1e-9)
    assert body.gravity == pytest.approx(9.81)
    assert PlantLoop(body, PlantSettings(), dynamics=dyn).imu() is None   # imu off: None
