"""Plant node: the head-neck double inverted pendulum as a ROS 2 node (wiring only).

The math is in :mod:`headneck_plant.plant` (:class:`~headneck_plant.plant.PlantLoop`), the
tick decisions (start gate, command routing, catch-up, resend, end, limit stop) in
:class:`headneck_plant.ticker.PlantTicker` over :mod:`headneck_plant.schedule`, the
parameters in :mod:`headneck_plant.plant_parameters`, the status in
:mod:`headneck_plant.plant_status`; this file wires them to QoS, topics and timers.
Topics and stamps: docs/interfaces.md; modes, start gate, lockstep, exits: docs/nodes.md.
"""

from dataclasses import replace
import sys
from typing import Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header

from headneck_common.conventions import (
    CLOCK_TOPIC, DIAGNOSTICS_TOPIC, N_Q, N_STATE, NS_PER_S, TRUNK_FRAME, WORLD_FRAME)
from headneck_common.messages import (
    diagnostic_array, diagnostic_status, level_for, ns_to_stamp, stamp_to_ns)
from headneck_common.node import (
    DATA_QOS, declare_node_parameters, DIAGNOSTICS_QOS, POLICY_QOS, PUBLISHER_QOS, run_node,
    START_QOS, ThrottledWarnings)
from headneck_common.resources import config_path
from headneck_common.startup import StartupStatus
from headneck_common.wire import joint_state_bytes, odometry_bytes, read_accel, read_command
from headneck_plant.codegen import CodegenError
from headneck_plant.model import BodyConfigError, load_body
from headneck_plant.neuromuscular import TimingConfigError
from headneck_plant.loop_settings import COMMAND, PERTURBATION, POLICY_INPUT, reorder_joints
from headneck_plant.plant import PlantLoop
from headneck_plant.plant_messages import OutputRates, PlantOutputs
from headneck_plant.plant_parameters import (
    check_parameters, DEFAULT_BODY, PARAMETERS, plant_settings, TOPICS)
from headneck_plant.plant_status import end_summary, NewWarnings, status_message, status_values
from headneck_plant.policy import PolicyError
from headneck_plant.policy_msg import PolicyCodec
from headneck_plant.schedule import (
    DeferredDiagnostics, end_tick_of, grid_ceil, ticks_between, start_ready, StartGate)
from headneck_plant.stats import LatencyStats
from headneck_plant.ticker import EXIT_OK, PlantTicker

NODE_NAME = 'plant_node'

WATCHDOG_PERIOD = 0.05
"""s, our choice: lockstep start/resend check period (steady clock)."""
FLUSH_TIMEOUT = 2.0
"""s, our choice: at exit, wait at most this long for reliable subscribers to ack the last
diagnostics and state."""
THROTTLE = 1.0
"""s: at most one warning per second per call site for rejected input."""


class PlantNode(Node):
    """The plant node; see the module docstring. Implements the ticker's
    :class:`~headneck_plant.ticker.TickSink`.

    Raises (when built): ValueError for a bad parameter value (named), BodyConfigError for a
    bad body file, rclpy ParameterException for a wrong type or out-of-range value.
    """

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.startup = StartupStatus(self)   # 'preparing' until ready (the launcher reads it)
        values = declare_node_parameters(self, PARAMETERS, TOPICS)
        check_parameters(values)
        values['q0'] = list(values['q0'])
        for name, value in values.items():   # parameters as attributes of the same names
            setattr(self, name, value)
        self._warnings = ThrottledWarnings(self.get_logger(), THROTTLE)
        body_file = self.body_file or str(config_path(DEFAULT_BODY))
        body = load_body(body_file)
        x0 = np.zeros(N_STATE)
        x0[0:N_Q] = self.q0
        self.lockstep = self.mode == 'lockstep'
        dt_ns = int(round(self.dt * NS_PER_S))
        t0_ns = 0 if self.lockstep else grid_ceil(self.get_clock().now().nanoseconds, dt_ns)
        settings = plant_settings(values, t0_ns)
        try:
            self.loop = PlantLoop(body, settings, x0=x0)
        except CodegenError as exc:
            if self.backend != 'auto':
                raise
            self.get_logger().warn(f'backend auto: compiling failed, using casadi ({exc})')
            self.loop = PlantLoop(body, replace(settings, backend='casadi'), x0=x0)
        gate = StartGate(dt_ns) if not self.lockstep and self.start_gate else None
        self.ticker = PlantTicker(self.loop, self, gate, end_tick_of(self.end_time, self.dt),
                                  self.lockstep_resend_period * NS_PER_S)

        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.latency = LatencyStats()
        pub = PUBLISHER_QOS
        self.pub_joint = self.create_publisher(JointState, self.joint_states_topic, pub)
        self.pub_odom = self.create_publisher(Odometry, self.odom_topic, pub)
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                              DIAGNOSTICS_QOS)
        self.pub_clock = (self.create_publisher(ClockMsg, CLOCK_TOPIC, PUBLISHER_QOS)
                          if self.lockstep else None)
        self.pub_start = self.create_publisher(Header, self.plant_start_topic, START_QOS)
        self.outputs = PlantOutputs(
            self, self.loop, OutputRates(ticks_between(self.marker_rate, self.dt),
                                         ticks_between(self.head_rate, self.dt),
                                         ticks_between(self.imu_rate, self.dt)),
            {'status': self.tick_status_topic, 'pose': self.head_pose_topic,
             'twist': self.head_twist_topic, 'markers': self.markers_topic,
             'head_imu': self.head_imu_topic, 'trunk_imu': self.trunk_imu_topic}, self.imu,
            self.tick_status_every)
        # raw: the tick path's messages are read from their bytes (headneck_common.wire),
        # other layouts deserialized and checked as ever
        self.sub_cmd = self.create_subscription(JointState, self.torque_cmd_topic,
                                                self._on_command_bytes, DATA_QOS, raw=True)
        self.sub_accel = self.create_subscription(AccelStamped, self.perturbation_topic,
                                                  self._on_perturbation_bytes, DATA_QOS,
                                                  raw=True)
        self.policy_codec = PolicyCodec()
        if not self.lockstep:   # lockstep never uses a policy
            self.create_subscription(Float64MultiArray, self.policy_topic, self._on_policy,
                                     POLICY_QOS, raw=True)
        self.recorder_ready = not self.wait_for_recorder
        if self.wait_for_recorder:
            self.create_subscription(Header, self.recorder_ready_topic, self._on_recorder_ready,
                                     START_QOS)
        self.new_warnings = NewWarnings()
        self.ticker.built(self.steady.now().nanoseconds)
        if self.lockstep:
            self.create_timer(WATCHDOG_PERIOD, self._on_watchdog, clock=self.steady)
        else:
            self._timer = self.create_timer(self.dt, self._on_realtime_tick, clock=self.steady)
        self.diag = DeferredDiagnostics()
        self.create_timer(1.0 / self.diagnostics_rate, self._on_diagnostics_timer,
                          clock=self.steady)
        self.get_logger().info(
            f'plant {self.mode}: body {body_file}, dt {self.dt} s x {self.substeps} RK4 '
            f'substeps, backend {self.loop.settings.backend}, end_time '
            f'{self.end_time if self.ticker.end_tick is not None else "none"} s, '
            f'q0 {list(self.q0)}, timing '
            f'{self.loop.settings.timing.as_dict() if self.loop.motor else "none"}')
        self.startup.ready()

    @property
    def exit_code(self) -> Optional[int]:   # None while running, then EXIT_OK or EXIT_LIMIT
        return self.ticker.exit_code

    # -- inputs (validate, store, trigger; never compute) -----------------------------------

    def _rejected(self, kind: str, topic: str, reason: str, detail: str) -> None:
        """A once-per-second warning per input kind and reason."""
        self._warnings.warn(f'{kind}_{reason}', f'{topic}: input rejected ({reason}): {detail}')

    def _on_command_bytes(self, data: bytes) -> None:
        got = read_command(data)
        if got is None:
            self._on_command(deserialize_message(data, JointState))
        else:
            self._command(*got)

    def _on_command(self, msg: JointState) -> None:
        try:
            tau = reorder_joints(msg.name, msg.effort)
        except ValueError as exc:
            self.loop.reject(COMMAND, 'malformed')
            self._rejected(COMMAND, self.torque_cmd_topic, 'malformed', f'name/effort: {exc}')
            return
        self._command(stamp_to_ns(msg.header.stamp), tau)

    def _command(self, stamp: int, tau: np.ndarray) -> None:
        reason, detail = self.ticker.offer_command(stamp, tau, self._start_ready)
        if reason is not None:
            self._rejected(COMMAND, self.torque_cmd_topic, reason, detail)
        if reason is not None or detail == 'gate':
            return
        now = self.steady.now().nanoseconds
        self.latency.answered(stamp, now)
        diagnostics_due = self.diag.activity(now)
        if self.lockstep:
            # x_{k+1} (the MPC's and the player's next input) goes out before the outputs
            # of x_k, which are built first (they describe x_k): off the serial path
            pending = self.outputs.collect()
            self.ticker.lockstep_tick(now)
            self.outputs.publish(pending)
            return
        self.outputs.flush()
        if diagnostics_due:
            self.publish_diagnostics()

    def _on_policy(self, data: bytes) -> None:
        self.ticker.counters.policies += 1
        try:
            policy = self.policy_codec.read(data)
        except PolicyError as exc:
            self.loop.reject(POLICY_INPUT, 'malformed')
            self._rejected(POLICY_INPUT, self.policy_topic, 'malformed', str(exc))
            return
        reason, detail = self.ticker.offer_policy(policy)
        if reason is not None:
            self._rejected(POLICY_INPUT, self.policy_topic, reason, detail)

    def _on_recorder_ready(self, msg: Header) -> None:
        if not self.recorder_ready:
            self.recorder_ready = True
            self.get_logger().info(f'{self.recorder_ready_topic}: the recorder is matched')

    def _start_ready(self) -> bool:
        """Everything the first tick needs is matched (schedule.start_ready, DDS counts)."""
        return start_ready(
            self.lockstep, self.wait_for_subscribers, self.require_perturbation,
            self.recorder_ready, self.sub_cmd.get_publisher_count(),
            self.sub_accel.get_publisher_count(), self.pub_joint.get_subscription_count(),
            self.pub_odom.get_subscription_count())

    def _on_perturbation_bytes(self, data: bytes) -> None:
        got = read_accel(data)
        if got is None:
            self._on_perturbation(deserialize_message(data, AccelStamped))
        else:
            self._perturbation(got[0], tuple(got[1].tolist()))

    def _on_perturbation(self, msg: AccelStamped) -> None:
        if msg.header.frame_id not in ('', WORLD_FRAME):
            self.loop.reject(PERTURBATION, 'malformed')
            self._rejected(PERTURBATION, self.perturbation_topic, 'malformed',
                           f'header.frame_id {msg.header.frame_id!r}, expected {WORLD_FRAME!r}')
            return
        lin, ang = msg.accel.linear, msg.accel.angular
        self._perturbation(stamp_to_ns(msg.header.stamp),
                           (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z))

    def _perturbation(self, stamp: int, d: Tuple[float, ...]) -> None:
        reason = self.loop.offer_perturbation(stamp, d)
        if reason is not None:
            self._rejected(PERTURBATION, self.perturbation_topic, reason,
                           f'stamp {stamp} ns (tick {self.loop.stamp_ns()} ns), accel {list(d)}')
        elif self.lockstep:
            self.ticker.lockstep_tick(self.steady.now().nanoseconds)

    # -- timers (the ticker decides) -------------------------------------------------------------

    def _on_realtime_tick(self) -> None:
        self.ticker.realtime_tick(self.get_clock().now().nanoseconds,
                                  self.steady.now().nanoseconds)

    def _on_watchdog(self) -> None:
        warning = self.ticker.lockstep_watchdog(self.steady.now().nanoseconds, self._start_ready)
        if warning is not None:
            self.get_logger().warn(warning, throttle_duration_sec=5.0)

    def _on_diagnostics_timer(self) -> None:
        """Diagnostics are due. Real time, running: published right after the next accepted
        command (the plant then idles until its next tick), else now."""
        if self.diag.on_timer(self.steady.now().nanoseconds,
                              may_defer=not self.lockstep and self.ticker.state == 'running'):
            self.publish_diagnostics()

    # -- outputs (the ticker's TickSink) ---------------------------------------------------------

    def publish_state(self, inputs_only: bool = False) -> None:
        """Publish x_k: the MPC's inputs now (joint state, odom: the critical path) and, in
        lockstep, /clock; head pose/twist and markers become pending (PlantOutputs.flush:
        sent once u_k is in, off the command round trip, else before the next step (real
        time) or by the lockstep watchdog, whichever comes first); ``inputs_only``: joint
        state and odom only (the start gate's x_0 copies)."""
        stamp_ns = self.loop.stamp_ns()
        q, qd, effort = self.loop.joint_state()
        if not inputs_only:
            self.latency.sent(stamp_ns, self.steady.now().nanoseconds)
        self.pub_joint.publish(joint_state_bytes(stamp_ns, q, qd, effort))
        self.pub_odom.publish(odometry_bytes(stamp_ns, self.loop.x))
        if inputs_only:
            return
        if self.pub_clock is not None:
            self.pub_clock.publish(ClockMsg(clock=ns_to_stamp(stamp_ns)))
        self.outputs.state_published()

    def publish_start(self, t0_ns: int) -> None:
        self.pub_start.publish(Header(stamp=ns_to_stamp(t0_ns), frame_id=TRUNK_FRAME))

    def flush_outputs(self) -> None:
        self.outputs.flush()

    def step_done(self) -> None:
        self.outputs.step_done()

    def info(self, text: str) -> None:
        self.get_logger().info(text)

    def error(self, text: str) -> None:
        self.get_logger().error(text)

    def finished(self, wall_s: float) -> None:
        self.get_logger().info(end_summary(self.loop, self.end_time, wall_s, self._topics()))

    def _topics(self) -> Dict[str, str]:
        return {COMMAND: self.torque_cmd_topic, PERTURBATION: self.perturbation_topic,
                POLICY_INPUT: self.policy_topic}

    def publish_diagnostics(self) -> None:
        ticker = self.ticker
        values = status_values(
            self.loop, self.mode, ticker.state,
            ticker.stats.summary(self.steady.now().nanoseconds), ticker.stats.run_summary(),
            self.latency.summary(), ticker.counters, self.recorder_ready, self._topics(),
            self.outputs.imu_cost if self.imu else None)
        status = diagnostic_status(
            f'{NODE_NAME}: plant', NODE_NAME,
            level_for(int(self.loop.failure is not None), self.new_warnings.since_last(self.loop)),
            status_message(self.loop, ticker.state, self.lockstep, self.end_time), values)
        self.pub_diag.publish(diagnostic_array(ns_to_stamp(self.loop.stamp_ns()), [status]))

    def flush(self, timeout: float = FLUSH_TIMEOUT) -> None:
        """Wait (bounded) until reliable subscribers acknowledged the last messages; main()
        calls this after the run, outside every callback."""
        for pub in (self.pub_diag, self.pub_joint):
            pub.wait_for_all_acked(Duration(seconds=timeout))


def main(args: Optional[List[str]] = None) -> None:
    """Run the plant node; exit code 0 (end_time or Ctrl-C), 1 (limit stop), 2 (bad config)."""
    code = run_node(PlantNode, NODE_NAME, (ValueError, BodyConfigError, FileNotFoundError,
                                           ParameterException, CodegenError,
                                           TimingConfigError),
                    args, on_exit=lambda node: node.flush())
    if code != EXIT_OK:
        sys.exit(code)


if __name__ == '__main__':
    main()
