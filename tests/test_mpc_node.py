"""The MPC node as a real process answering the real plant process over DDS.

Lockstep: the plant node (mode lockstep, publishes /clock) and the MPC node (use_sim_time) run
as processes in a fresh DDS domain; the test node plays the perturbation player (publishes d_k
stamped t_k for every state). The trajectory must reproduce the offline closed loop
(headneck_mpc.simulate with the same compiled controller and the plant's motor path: both
nodes' default neuromuscular timing) to round-off.
"""

from dataclasses import replace
import math
from pathlib import Path
import time
from typing import Callable, Dict, List

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from headneck_common.conventions import N_STATE
from headneck_common.messages import ns_to_stamp, stamp_to_ns
from headneck_common.node import DATA_QOS, DIAGNOSTICS_QOS, SAMPLES_QOS
from headneck_common.resources import config_path
from headneck_common.testing import ros_args, ros_test_env, start_node, stop_process
from headneck_plant.integrator import IntegratorSettings
from headneck_mpc.mpc_node import PREDICTION_QOS
from headneck_mpc.ocp import load_mpc_settings, prediction_dynamics
from headneck_mpc.simulate import run_closed_loop
from headneck_mpc.timed import make_rti

pytestmark = pytest.mark.process

DT_NS = 5_000_000
N_TICKS = 200
"""1 s of plant time (our choice: long enough for >= 2 diagnostics at 5 Hz wall clock)."""
MATCH_TIMEOUT = 60.0
"""s: two processes start (imports, symbolic model, cached C libraries) and discover each
other on 2 busy cores."""
TICK_TIMEOUT = 10.0
Q0 = [0.05, 0.0, 0.0, -0.05, 0.0, 0.0]


def perturbation(k: int) -> np.ndarray:
    """AP trunk acceleration, 1.5 Hz, 0.8 m/s^2 (our choice, inside the profiles' range)."""
    return np.array([0.8 * math.sin(2 * math.pi * 1.5 * k * 0.005), 0, 0, 0, 0, 0])


@pytest.fixture(scope='module')
def controller_settings():
    return load_mpc_settings(config_path('mpc.yaml', 'headneck_mpc'))


@pytest.fixture(scope='module')
def offline(controller_settings):
    """The same controller in-process (also builds the C cache before the node starts)."""
    dyn = prediction_dynamics(controller_settings)
    return make_rti(replace(controller_settings, feedback_budget_ms=1e9), dyn), dyn


@pytest.fixture
def env(monkeypatch):
    e = ros_test_env()
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return e


class Probe:
    """In-test node: plays the player, records states, commands, diagnostics, predictions."""

    def __init__(self, env) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(env['ROS_DOMAIN_ID']))
        self.node = rclpy.create_node('mpc_probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.states: Dict[int, JointState] = {}
        self.commands: Dict[int, JointState] = {}
        self.diags: List[Dict[str, str]] = []
        self.predictions: List[JointTrajectory] = []
        # every state and command, also when this process falls behind on a loaded host: the
        # recorder's 1000-deep readers (with DATA_QOS's 10 it lost states in CI, and the
        # commands answering them looked like answers to states never published)
        self.node.create_subscription(JointState, '/headneck/joint_states', self._on_state,
                                      SAMPLES_QOS)
        self.node.create_subscription(JointState, '/headneck/torque_cmd', self._on_cmd,
                                      SAMPLES_QOS)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag,
                                      DIAGNOSTICS_QOS)
        self.node.create_subscription(JointTrajectory, '/headneck/mpc_prediction',
                                      self.predictions.append, PREDICTION_QOS)
        self.pub_accel = self.node.create_publisher(AccelStamped, '/trunk/accel', DATA_QOS)

    def _on_state(self, msg: JointState) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        if stamp not in self.states:
            self.states[stamp] = msg
            k = stamp // DT_NS
            # the player: d_k stamped t_k as soon as x_k exists (lockstep protocol)
            out = AccelStamped()
            out.header.stamp = ns_to_stamp(stamp)
            out.header.frame_id = 'world'
            d = perturbation(k)
            (out.accel.linear.x, out.accel.linear.y, out.accel.linear.z, out.accel.angular.x,
             out.accel.angular.y, out.accel.angular.z) = (float(v) for v in d)
            self.pub_accel.publish(out)

    def _on_cmd(self, msg: JointState) -> None:
        self.commands.setdefault(stamp_to_ns(msg.header.stamp), msg)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.startswith('headneck_mpc'):
                self.diags.append({kv.key: kv.value for kv in st.values})

    def spin_until(self, done: Callable[[], bool], timeout: float, what: str, procs) -> None:
        deadline = time.monotonic() + timeout
        while not done():
            for name, (proc, log) in procs.items():
                if proc.poll() is not None and name == 'mpc':
                    pytest.fail(f'{name} exited ({proc.returncode}) waiting for {what}:\n'
                                f'{log.read_text()}')
            if time.monotonic() > deadline:
                logs = '\n'.join(f'--- {n}:\n{lg.read_text()[-3000:]}'
                                 for n, (_, lg) in procs.items())
                pytest.fail(f'timeout ({timeout} s) waiting for {what}\n{logs}')
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)


@pytest.mark.node
def test_mpc_node_answers_the_plant_node_in_lockstep(env, offline, tmp_path: Path):
    rti, dyn = offline
    probe = Probe(env)
    procs = {}
    try:
        q0 = '[' + ','.join(repr(float(v)) for v in Q0) + ']'
        plant_log, mpc_log = tmp_path / 'plant.log', tmp_path / 'mpc.log'
        procs['mpc'] = (start_node('headneck_mpc.mpc_node', ros_args(
            {'use_sim_time': True, 'diagnostics_rate': 5.0, 'publish_prediction': True}),
            env=env, log=mpc_log), mpc_log)
        node = probe.node
        probe.spin_until(lambda: node.count_subscribers('/headneck/joint_states') >= 2
                         and node.count_publishers('/headneck/torque_cmd') >= 1,
                         MATCH_TIMEOUT, 'the MPC node endpoints', procs)
        procs['plant'] = (start_node('headneck_plant.plant_node', ros_args(
            {'mode': 'lockstep', 'q0': q0, 'end_time': N_TICKS * 0.005}), env=env,
            log=plant_log), plant_log)
        last = N_TICKS * DT_NS
        probe.spin_until(lambda: last in probe.states, MATCH_TIMEOUT + N_TICKS * 0.5,
                         f'{N_TICKS} lockstep ticks', procs)
        probe.spin_until(lambda: probe.diags and int(probe.diags[-1]['answered']) >= N_TICKS,
                         5.0, 'MPC diagnostics after the run', procs)
        plant_code = procs['plant'][0].wait(15.0)
        assert plant_code == 0, plant_log.read_text()   # 0 = end_time reached, no limit stop
    finally:
        for proc, _ in procs.values():
            stop_process(proc)
        probe.close()

    # every state 0..N-1 answered, stamped with the state's stamp, effort only
    for k in range(N_TICKS):
        cmd = probe.commands[k * DT_NS]
        assert len(cmd.effort) == 6 and len(cmd.position) == 0 and len(cmd.velocity) == 0
    # the same run offline: same controller, same plant integrator settings (config/plant.yaml)
    x0 = np.zeros(N_STATE)
    x0[:6] = Q0
    rti.reset()
    ref = run_closed_loop(rti, dyn, x0, np.array([perturbation(k) for k in range(N_TICKS)]),
                          integrator=IntegratorSettings(0.005, 2),
                          timing=rti.settings.timing)     # the plant node's default
    q = np.array([probe.states[k * DT_NS].position for k in range(N_TICKS + 1)])
    u = np.array([probe.commands[k * DT_NS].effort for k in range(N_TICKS)])
    # Round-off only: the trunk state crosses the wire as a quaternion (rpy round trip) and the
    # plant node's C step equals the SX step; 1e-9 leaves room for 1e-16 differences amplified
    # through 200 ticks of a stable loop.
    np.testing.assert_allclose(u, ref.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(q, ref.x[:, :6], rtol=0, atol=1e-9)
    assert np.std(q[:, 3]) > 1e-3     # the loop did move (not a trivially constant run)
    diag = probe.diags[-1]
    assert int(diag['answered']) >= N_TICKS
    assert int(diag['fallback_shifted']) == 0 and int(diag['fallback_zero']) == 0
    assert float(diag['feedback_ms_p50']) > 0
    # HPIPM only where a bound would bind: measured on one of the 201 ticks with the default
    # (timed) model, on none with the weights fitted without timing; every other tick answered
    # by the Riccati feedback
    assert int(diag['qp_ticks']) == int(diag['bound_active_ticks']) <= 1
    assert probe.predictions and len(probe.predictions[-1].points) == 26


def test_mpc_node_bad_config_exits_2(env, tmp_path: Path):
    bad = tmp_path / 'mpc_bad.yaml'
    bad.write_text('mpc:\n  horizon: -3\n')
    log = tmp_path / 'mpc.log'
    proc = start_node('headneck_mpc.mpc_node', ros_args({'config_file': str(bad)}), env=env,
                      log=log)
    try:
        code = proc.wait(60.0)
    finally:
        stop_process(proc)
    assert code == 2
    assert 'mpc.horizon' in log.read_text()


@pytest.mark.node
@pytest.mark.realtime
def test_mpc_node_answers_the_realtime_plant(env, offline, tmp_path: Path):
    """Real time: plant on its 200 Hz wall timer, the MPC answers on arrival of each state.

    Wiring only, on purpose: on a shared 2-core machine the MPC node (about 3-4 ms per state
    under load) misses 5 ms deadlines; the plant rejects late commands as stale and holds
    ever older torques, so closed-loop stability in real time is a benchmark question
    (coordinator), not a unit-test assertion (the plant may stop at its limits). Checked
    over the first (up to) 100 commands: every command carries the stamp of a published state,
    in increasing order (the MPC answers the newest state it holds and never an older one after
    a newer: how many states it answers is a timing figure, measured by the benchmarks),
    effort only, no fallback.
    """
    probe = Probe(env)
    procs = {}
    try:
        plant_log, mpc_log = tmp_path / 'plant.log', tmp_path / 'mpc.log'
        procs['mpc'] = (start_node('headneck_mpc.mpc_node', ros_args(
            {'diagnostics_rate': 5.0}), env=env, log=mpc_log), mpc_log)
        node = probe.node
        probe.spin_until(lambda: node.count_subscribers('/headneck/joint_states') >= 2
                         and node.count_publishers('/headneck/torque_cmd') >= 1,
                         MATCH_TIMEOUT, 'the MPC node endpoints', procs)
        procs['plant'] = (start_node('headneck_plant.plant_node', ros_args(
            {'mode': 'realtime', 'end_time': 0.0, 'marker_rate': 0.0}), env=env,
            log=plant_log), plant_log)
        plant = procs['plant'][0]
        # until 100 commands, or the plant stopped at its limits (see the docstring)
        probe.spin_until(lambda: len(probe.commands) >= 100 or plant.poll() is not None,
                         MATCH_TIMEOUT, '100 realtime commands', procs)
        n_cmd = len(probe.commands)
        probe.spin_until(lambda: probe.diags and int(probe.diags[-1]['answered']) >= n_cmd,
                         5.0, 'MPC diagnostics', procs)
    finally:
        for proc, _ in procs.values():
            stop_process(proc)
        probe.close()
    assert len(probe.commands) >= 20, procs['plant'][1].read_text()
    first = min(probe.commands)
    last = sorted(probe.commands)[min(99, len(probe.commands) - 1)]
    stamps = [s for s in sorted(probe.states) if first <= s <= last]
    answered = [s for s in stamps if s in probe.commands]
    assert len(answered) >= 20, (len(answered), len(stamps))
    assert list(probe.commands) == sorted(probe.commands)      # arrival order = stamp order
    # over the first 100 commands (the docstring): the probe's last callbacks race the
    # shutdown, so a final command can arrive before the state it answers is taken (seen once
    # in CI: one extra stamp, the newest)
    window = [c for c in probe.commands if c <= last]
    assert set(window) <= set(probe.states), sorted(set(window) - set(probe.states))
    for msg in probe.commands.values():
        assert len(msg.effort) == 6 and not msg.position and not msg.velocity
    diag = probe.diags[-1]
    assert diag['clock'] == 'realtime'
    # No non-finite solution. Fallbacks are allowed here but each needs a counted cause: a
    # feedback phase over its time budget (host stalls on a loaded 2-core machine, seen in
    # CI) or an infeasible QP after late commands let the state pass a state bound (the
    # controller then relaxes the state bounds by design, solver.py).
    assert int(diag['nonfinite']) == 0, diag
    assert (int(diag['fallback_shifted']) + int(diag['fallback_zero'])
            <= int(diag['budget_overruns']) + int(diag['qp_failures'])), diag
