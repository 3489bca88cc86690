"""The plant node as a real process, driven by an in-test rclpy node.

Each test starts ``python -m headneck_plant.plant_node`` in a fresh DDS domain
(headneck_common.testing), waits for matched endpoints (count_publishers/count_subscribers with a
deadline, never a blind sleep) and stops the process in a finally block.
"""

from dataclasses import dataclass, field
import math
from pathlib import Path
import time
from typing import Callable, Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import AccelStamped, PoseStamped, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from visualization_msgs.msg import Marker, MarkerArray
import yaml

from headneck_common.conventions import JOINT_NAMES, N_STATE
from headneck_common.messages import joint_state_message, ns_to_stamp, stamp_to_ns
from headneck_common.node import DATA_QOS, DIAGNOSTICS_QOS
from headneck_common.resources import config_path
from headneck_common.testing import ros_args, ros_test_env, start_node, stop_process
from headneck_plant.dynamics import Dynamics
from headneck_plant.imu import VirtualImu
from headneck_plant.integrator import IntegratorSettings, PlantIntegrator
from headneck_plant.model import default_body_path, load_body

pytestmark = pytest.mark.process

MODULE = 'headneck_plant.plant_node'
DT = 0.005
DT_NS = 5_000_000
MATCH_TIMEOUT = 15.0
PROBE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
# The probe checks every tick arrives: a real-time plant catching up after a stall publishes
# up to CATCH_UP_MAX states at once, so a 10-deep reader queue (DATA_QOS) can overflow while
# this single-threaded test executor is busy. Readers that need every sample keep a deep
# history, as the recorder does (SAMPLES_QOS).
"""s: process start (imports, cached C library) plus DDS discovery; generous for 2 busy cores."""
Q0 = [0.05, 0.01, 0.0, -0.03, 0.0, 0.0]
PD_K = np.array([30.0, 30.0, 3.0, 20.0, 20.0, 2.0])
PD_D = np.array([2.0, 2.0, 0.1, 1.0, 1.0, 0.1])
"""Test PD gains (our choice) that keep the open-loop-unstable pendulum bounded over 0.5 s."""


def pd_torque(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    return -PD_K * q - PD_D * qd


def perturbation(k: int) -> np.ndarray:
    return np.array([0.8 * math.sin(0.05 * k), 0.3 * math.cos(0.07 * k), 0.1,
                     0.2 * math.sin(0.03 * k), -0.1 * math.cos(0.04 * k),
                     0.3 * math.sin(0.02 * k)])


def diag_values(msg: DiagnosticArray) -> Optional[Tuple[int, Dict[str, str]]]:
    for st in msg.status:
        if st.name.startswith('plant_node'):
            return st.level, {kv.key: kv.value for kv in st.values}
    return None


@dataclass
class Probe:
    """The in-test node: publishers of the plant's inputs, recorders of its outputs."""

    node: object
    executor: SingleThreadedExecutor
    context: rclpy.Context
    states: Dict[int, JointState] = field(default_factory=dict)
    odoms: Dict[int, Odometry] = field(default_factory=dict)
    clocks: List[int] = field(default_factory=list)
    diags: List[Tuple[int, Dict[str, str]]] = field(default_factory=list)
    receive_times: List[float] = field(default_factory=list)
    poses: Dict[int, PoseStamped] = field(default_factory=dict)
    twists: Dict[int, TwistStamped] = field(default_factory=dict)
    markers: List[MarkerArray] = field(default_factory=list)
    imus: Dict[str, Dict[int, Imu]] = field(default_factory=lambda: {'head': {}, 'trunk': {}})

    def spin_until(self, done: Callable[[], bool], timeout: float, what: str,
                   proc=None, log: Optional[Path] = None) -> None:
        deadline = time.monotonic() + timeout
        while not done():
            if proc is not None and proc.poll() is not None:
                text = log.read_text() if log is not None else ''
                pytest.fail(f'plant exited ({proc.returncode}) while waiting for {what}:\n{text}')
            if time.monotonic() > deadline:
                text = log.read_text() if log is not None else ''
                pytest.fail(f'timeout ({timeout} s) waiting for {what}; plant log:\n{text}')
            self.executor.spin_once(timeout_sec=0.02)


@pytest.fixture
def env(monkeypatch):
    e = ros_test_env()
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return e


@pytest.fixture
def probe(env):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    node = rclpy.create_node('plant_probe', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    p = Probe(node, executor, context)

    def on_state(msg: JointState) -> None:
        p.states[stamp_to_ns(msg.header.stamp)] = msg
        p.receive_times.append(time.monotonic())

    def on_odom(msg: Odometry) -> None:
        p.odoms[stamp_to_ns(msg.header.stamp)] = msg

    def on_diag(msg: DiagnosticArray) -> None:
        v = diag_values(msg)
        if v is not None:
            p.diags.append(v)

    node.create_subscription(JointState, '/headneck/joint_states', on_state, PROBE_QOS)
    node.create_subscription(Odometry, '/trunk/odom', on_odom, PROBE_QOS)
    node.create_subscription(ClockMsg, '/clock', lambda m: p.clocks.append(
        stamp_to_ns(m.clock)), PROBE_QOS)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, DIAGNOSTICS_QOS)
    node.create_subscription(PoseStamped, '/headneck/head_pose', lambda m: p.poses.__setitem__(
        stamp_to_ns(m.header.stamp), m), PROBE_QOS)
    node.create_subscription(TwistStamped, '/headneck/head_twist',
                             lambda m: p.twists.__setitem__(stamp_to_ns(m.header.stamp), m),
                             PROBE_QOS)
    node.create_subscription(MarkerArray, '/headneck/markers', p.markers.append, PROBE_QOS)
    for key, topic in (('head', '/headneck/head_imu'), ('trunk', '/trunk/imu')):
        node.create_subscription(Imu, topic, lambda m, key=key: p.imus[key].__setitem__(
            stamp_to_ns(m.header.stamp), m), PROBE_QOS)
    p.pub_cmd = node.create_publisher(JointState, '/headneck/torque_cmd', DATA_QOS)
    p.pub_accel = node.create_publisher(AccelStamped, '/trunk/accel', DATA_QOS)
    try:
        yield p
    finally:
        node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)


def command(stamp_ns: int, tau, names=JOINT_NAMES) -> JointState:
    msg = joint_state_message(stamp_ns, None, None, tau)
    msg.name = list(names)
    return msg


def accel(stamp_ns: int, d) -> AccelStamped:
    msg = AccelStamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = 'world'
    (msg.accel.linear.x, msg.accel.linear.y, msg.accel.linear.z,
     msg.accel.angular.x, msg.accel.angular.y, msg.accel.angular.z) = (float(v) for v in d)
    return msg


def weightless_body(tmp_path: Path) -> Path:
    """The default body with gravity 0: at rest it stays at rest without any command."""
    tree = yaml.safe_load(default_body_path().read_text())
    tree['body']['gravity'] = 0.0
    path = tmp_path / 'body_weightless.yaml'
    path.write_text(yaml.safe_dump(tree))
    return path


def start_plant(env, tmp_path: Path, params: dict):
    """The plant node without a motor path (a timing_file without a timing: section: the
    command is the torque of its tick, what these checks compare), unless ``params`` set one."""
    log = tmp_path / 'plant.log'
    if 'timing_file' not in params:
        untimed = tmp_path / 'no_timing.yaml'
        untimed.write_text('mpc: {}\n', encoding='utf-8')
        params = {**params, 'timing_file': str(untimed)}
    proc = start_node(MODULE, ros_args(params), env=env, log=log)
    return proc, log


def wait_matched(probe: Probe, proc, log, lockstep: bool) -> None:
    node = probe.node
    probe.spin_until(
        lambda: (node.count_subscribers('/headneck/torque_cmd') >= 1
                 and node.count_subscribers('/trunk/accel') >= 1
                 and probe.pub_cmd.get_subscription_count() >= 1
                 and node.count_publishers('/headneck/joint_states') >= 1
                 and (not lockstep or node.count_publishers('/clock') >= 1)),
        MATCH_TIMEOUT, 'the plant endpoints to match', proc, log)


def q_qd(msg: JointState) -> Tuple[np.ndarray, np.ndarray]:
    assert list(msg.name) == list(JOINT_NAMES)
    return np.array(msg.position), np.array(msg.velocity)


# -- (a) + (b): lockstep equivalence and rejected input ------------------------------------------


N_TICKS = 100
K_BAD = 40
"""Tick at which bad inputs are injected before the valid ones."""


@pytest.mark.node
def test_lockstep_matches_offline_integrator_and_rejects_bad_input(env, probe, tmp_path):
    # head pose, twist and IMUs at every tick (head_rate, imu_rate: the tick rate) to check
    # each against the offline integrator
    proc, log = start_plant(env, tmp_path, {
        'mode': 'lockstep', 'q0': '[' + ','.join(repr(float(v)) for v in Q0) + ']',
        'end_time': 0.0, 'diagnostics_rate': 5.0, 'head_rate': 200.0, 'imu_rate': 200.0})
    try:
        wait_matched(probe, proc, log, lockstep=True)
        sent_tau: Dict[int, np.ndarray] = {}
        for k in range(N_TICKS + 1):
            t_k = k * DT_NS
            probe.spin_until(lambda: t_k in probe.states, 10.0, f'state {k}', proc, log)
            if k == N_TICKS:
                break
            q, qd = q_qd(probe.states[t_k])
            tau = pd_torque(q, qd)
            if k == K_BAD:
                probe.pub_cmd.publish(command(t_k, [0, math.nan, 0, 0, 0, 0]))   # non_finite
                probe.pub_cmd.publish(command(t_k - 5 * DT_NS, tau + 1.0))       # out_of_order
                probe.pub_cmd.publish(command(t_k, tau, names=JOINT_NAMES[:5]))  # malformed
                probe.pub_accel.publish(accel(t_k, [math.inf, 0, 0, 0, 0, 0]))   # non_finite
                probe.pub_accel.publish(accel(t_k, [60.0, 0, 0, 0, 0, 0]))       # out_of_range
            if k == K_BAD + 1:
                probe.pub_cmd.publish(command(t_k - DT_NS, tau + 2.0))           # stale
                probe.pub_accel.publish(accel(t_k - 3 * DT_NS, np.zeros(6)))     # out_of_order
            probe.pub_accel.publish(accel(t_k, perturbation(k)))
            probe.pub_cmd.publish(command(t_k, tau))
            sent_tau[k] = tau

        probe.spin_until(lambda: all(k * DT_NS in probe.poses and k * DT_NS in probe.twists
                                     for k in range(1, N_TICKS + 1)), 5.0,
                         'head pose and twist of every tick', proc, log)
        # the IMUs of t_k go out once x_{k+1} exists: those of steps 0..N_TICKS - 1 (tick 0's
        # may precede the probe's match)
        probe.spin_until(lambda: all(k * DT_NS in probe.imus[key] for key in ('head', 'trunk')
                                     for k in range(1, N_TICKS)), 5.0,
                         'the head and trunk IMUs of every step', proc, log)
        # Offline reference: the same closed loop with PlantIntegrator (the SX step).
        body = load_body(default_body_path())
        dyn = Dynamics(body)
        integ = PlantIntegrator(dyn, IntegratorSettings(DT, 2))
        imu = VirtualImu(dyn)
        n_head, n_imu, max_diff = 0, 0, 0.0
        x = np.zeros(N_STATE)
        x[0:6] = Q0
        for k in range(N_TICKS + 1):
            q, qd = q_qd(probe.states[k * DT_NS])
            # 1e-12: the contract's round-off bound (online == offline)
            np.testing.assert_allclose(q, x[0:6], rtol=0, atol=1e-12, err_msg=f'q at tick {k}')
            np.testing.assert_allclose(qd, x[6:12], rtol=0, atol=1e-12, err_msg=f'qd {k}')
            max_diff = max(max_diff, float(np.max(np.abs(np.r_[q, qd] - x[0:12]))))
            effort = np.array(probe.states[k * DT_NS].effort)
            expected = sent_tau[k - 1] if k > 0 else np.zeros(6)
            np.testing.assert_array_equal(effort, expected, err_msg=f'effort at tick {k}')
            odom = probe.odoms.get(k * DT_NS)
            if odom is not None:
                p = odom.pose.pose.position
                np.testing.assert_allclose([p.x, p.y, p.z], x[12:15], rtol=0, atol=1e-12)
            pose, twist = probe.poses.get(k * DT_NS), probe.twists.get(k * DT_NS)
            if pose is not None and twist is not None:
                n_head += 1
                kin = dyn.head_kinematics(x)
                pp, po = pose.pose.position, pose.pose.orientation
                tl, ta = twist.twist.linear, twist.twist.angular
                assert pose.header.frame_id == twist.header.frame_id == 'trunk'
                for got, want in (([pp.x, pp.y, pp.z], kin['pos']),
                                  ([po.x, po.y, po.z, po.w], kin['quat']),
                                  ([tl.x, tl.y, tl.z], kin['vel']),
                                  ([ta.x, ta.y, ta.z], kin['omega_rel'])):
                    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
            if k < N_TICKS:
                u_k = pd_torque(x[0:6], x[6:12])
                want = imu.evaluate(x, u_k, perturbation(k))
                for key, frame in (('head', 'head'), ('trunk', 'trunk')):
                    msg = probe.imus[key].get(k * DT_NS)
                    if msg is None:
                        continue
                    n_imu += 1
                    assert msg.header.frame_id == frame
                    a, w, o = msg.linear_acceleration, msg.angular_velocity, msg.orientation
                    for got, name in (([a.x, a.y, a.z], 'f'), ([w.x, w.y, w.z], 'omega'),
                                      ([o.x, o.y, o.z, o.w], 'quat')):
                        # compiled (C) vs SX round-off
                        np.testing.assert_allclose(got, want[f'{key}_{name}'][0], rtol=0,
                                                   atol=1e-9, err_msg=f'{key} {name} {k}')
                    assert not any(msg.linear_acceleration_covariance)   # exact: all zero
                x = integ.step(x, u_k, perturbation(k))
        assert np.max(np.abs(x[12:15])) > 1e-3             # the trunk moved: d was applied
        # Stronger than the contract: the C step is compiled without FMA contraction
        # (plant.COMPILED_CFLAGS) and reproduces the SX step bit for bit. (With 1e-12 alone,
        # 3 instead of 2 RK4 substeps is caught only by a factor 1.7.)
        assert max_diff == 0.0, f'online/offline differ by {max_diff:.3g} (not bit-identical)'
        assert n_head >= N_TICKS                             # all but perhaps tick 0
        assert n_imu >= 2 * (N_TICKS - 1)
        probe.spin_until(lambda: len(probe.markers) >= 5, 5.0, 'markers', proc, log)
        for arr in probe.markers:                            # 30 Hz -> every 7th tick
            assert stamp_to_ns(arr.markers[0].header.stamp) % (7 * DT_NS) == 0
            assert [m.type for m in arr.markers] == [Marker.CYLINDER, Marker.CYLINDER,
                                                     Marker.SPHERE]
            assert all(m.header.frame_id == 'trunk' for m in arr.markers)
            head = arr.markers[2].scale
            np.testing.assert_array_equal([head.x, head.y, head.z],
                                          2 * np.asarray(body.head.semi_axes))
        # /clock t_k for every tick, in order (tick 0 may precede the /clock match: optional)
        probe.spin_until(lambda: N_TICKS * DT_NS in probe.clocks, 5.0, 'the last /clock',
                         proc, log)
        clocks = [c for c in probe.clocks if c > 0]
        assert clocks == [k * DT_NS for k in range(1, N_TICKS + 1)]

        # (b) the rejections are counted by topic and reason (the state was unaffected: above)
        expected_counts = {
            'rejected /headneck/torque_cmd non_finite': '1',
            'rejected /headneck/torque_cmd out_of_order': '1',
            'rejected /headneck/torque_cmd malformed': '1',
            'rejected /headneck/torque_cmd stale': '1',
            'rejected /trunk/accel non_finite': '1',
            'rejected /trunk/accel out_of_range': '1',
            'rejected /trunk/accel out_of_order': '1',
            'rejected_total': '7',
            'deadline_misses': '0',
        }

        def counted() -> bool:
            return any(all(v.get(key) == val for key, val in expected_counts.items())
                       for _, v in probe.diags)
        probe.spin_until(counted, 5.0, f'diagnostics with {expected_counts}', proc, log)
        text = log.read_text()
        for topic, reason in (('/headneck/torque_cmd', 'non_finite'),
                              ('/trunk/accel', 'non_finite')):
            assert f'{topic}: input rejected ({reason})' in text
    finally:
        code = stop_process(proc)
    assert code == 0, log.read_text()


# -- (c) real time ------------------------------------------------------------------------------


RT_WINDOW = 2.0
"""s of wall time over which the real-time tick rate is measured."""
RATE_BOUNDS = (170.0, 215.0)
"""Hz: loose, 200 Hz -15 %/+7.5 %, since 2 cores are shared with other test runs; a timer
that fired on every wakeup of a 1 kHz tick or skipped every other tick would fall outside."""


@pytest.mark.node
@pytest.mark.realtime
def test_realtime_rate_and_deadline_misses(env, probe, tmp_path):
    proc, log = start_plant(env, tmp_path, {
        'mode': 'realtime', 'body_file': str(weightless_body(tmp_path)),
        'diagnostics_rate': 2.0, 'start_gate': False})   # no MPC here: ticks from the start
    try:
        wait_matched(probe, proc, log, lockstep=False)
        probe.spin_until(lambda: len(probe.states) >= 1, 5.0, 'a first state', proc, log)
        n0, t0 = len(probe.receive_times), probe.receive_times[-1]
        probe.spin_until(lambda: probe.receive_times[-1] - t0 >= RT_WINDOW, RT_WINDOW + 5.0,
                         f'{RT_WINDOW} s of states', proc, log)
        n1, t1 = len(probe.receive_times), probe.receive_times[-1]
        rate = (n1 - n0) / (t1 - t0)
        assert RATE_BOUNDS[0] <= rate <= RATE_BOUNDS[1], f'received state rate {rate:.1f} Hz'
        stamps = sorted(probe.states)
        assert np.all(np.diff(stamps) == DT_NS)              # one state per tick, none lost
        assert stamps[0] % DT_NS == 0                          # t0 on the dt grid

        def full_window() -> bool:
            return any(int(v['tick']) >= 200 for _, v in probe.diags)
        probe.spin_until(full_window, 5.0, 'diagnostics after 200 ticks', proc, log)
        level, v = [d for d in probe.diags if int(d[1]['tick']) >= 200][-1]
        # no command ever arrived: every advance (= tick index) is a deadline miss
        assert int(v['deadline_misses']) == int(v['tick'])
        assert level == DiagnosticStatus.WARN
        diag_rate = float(v['tick_rate_hz'])
        assert RATE_BOUNDS[0] <= diag_rate <= RATE_BOUNDS[1], f'diagnostic rate {diag_rate}'
        jitter = [float(v[key]) for key in ('jitter_p50_ms', 'jitter_p99_ms', 'jitter_max_ms')]
        assert jitter == sorted(jitter) and jitter[-1] < 1000.0, jitter   # p50 <= p99 <= max
        assert float(v['period_p50_ms']) == pytest.approx(5.0, abs=1.0)
        q, qd = q_qd(probe.states[stamps[-1]])
        np.testing.assert_array_equal(q, np.zeros(6))          # weightless, no input: at rest
    finally:
        code = stop_process(proc)
    assert code == 0, log.read_text()


# -- (d) limit stop -------------------------------------------------------------------------------


@pytest.mark.node
def test_limit_violation_stops_with_exit_code_1(env, probe, tmp_path):
    tau = np.array([0.0, 0.0, 0.0, 20.0, 0.0, 0.0])
    body = load_body(default_body_path())
    integ = PlantIntegrator(Dynamics(body), IntegratorSettings(DT, 2))
    x, k_fail, joint = np.zeros(N_STATE), None, None
    for k in range(400):                                   # where the offline run leaves limits
        x = integ.step(x, tau, np.zeros(6))
        over = [(n, x[i]) for i, n in enumerate(JOINT_NAMES)
                if not body.limits.q_min[i] <= x[i] <= body.limits.q_max[i]]
        over += [(n, x[6 + i]) for i, n in enumerate(JOINT_NAMES)
                 if abs(x[6 + i]) > body.limits.qd_max[i]]
        if over:
            k_fail, joint = k, over[0][0]
            break
    assert k_fail is not None
    proc, log = start_plant(env, tmp_path, {'mode': 'lockstep', 'end_time': 0.0})
    try:
        wait_matched(probe, proc, log, lockstep=True)
        k = 0
        deadline = time.monotonic() + 20.0
        while proc.poll() is None and time.monotonic() < deadline:
            t_k = k * DT_NS
            if t_k in probe.states:
                probe.pub_accel.publish(accel(t_k, np.zeros(6)))
                probe.pub_cmd.publish(command(t_k, tau))
                k += 1
            probe.executor.spin_once(timeout_sec=0.02)
        code = proc.wait(10.0)
        probe.spin_until(lambda: (any(lv == DiagnosticStatus.ERROR for lv, _ in probe.diags)
                                  and k_fail * DT_NS in probe.states),
                         3.0, f'the ERROR diagnostic and state {k_fail}')
    finally:
        stop_process(proc)
    text = log.read_text()
    assert code == 1, text
    assert 'plant stopped' in text and f'joint {joint}' in text and 'limit' in text, text
    assert max(probe.states) == k_fail * DT_NS               # x_{k_fail} was never published
    err = [v for lv, v in probe.diags if lv == DiagnosticStatus.ERROR][-1]
    assert err['state'] == 'limit_stop' and joint in err['failure']


# -- (e) end_time and bad parameters --------------------------------------------------------------


def test_end_time_exits_0(env, tmp_path):
    """Also loads config/plant.yaml (the shipped parameters file) first; the later -p
    assignments override it (rcl: the last assignment wins)."""
    log = tmp_path / 'plant.log'
    args = ['--ros-args', '--params-file', str(config_path('plant.yaml')),
            *ros_args({'end_time': 0.5, 'body_file': str(weightless_body(tmp_path)),
                       'start_gate': False})[1:]]   # no MPC: tick from the start
    proc = start_node(MODULE, args, env=env, log=log)
    try:
        code = proc.wait(20.0)
    finally:
        stop_process(proc)
    text = log.read_text()
    assert code == 0, text
    assert 'end_time 0.5 s reached: 100 ticks' in text, text
    assert 'plant realtime' in text and 'backend compiled' in text, text


@pytest.mark.parametrize('params, needle', [
    ({'mode': 'sideways'}, 'parameter mode'),
    ({'q0': '[0.1,0.0]'}, 'parameter q0'),
    ({'body_file': '/nonexistent/body.yaml'}, '/nonexistent/body.yaml'),
    ({'q0': '[2.0,0.0,0.0,0.0,0.0,0.0]'}, 'lower_pitch'),
])
def test_bad_configuration_exits_2(env, tmp_path, params, needle):
    proc, log = start_plant(env, tmp_path, params)
    try:
        code = proc.wait(20.0)
    finally:
        stop_process(proc)
    text = log.read_text()
    assert code == 2, text
    assert needle in text, text
