"""MPC node: the head-neck NMPC as a ROS 2 node (wiring only).

The math is in :mod:`headneck_mpc.solver` (:class:`~headneck_mpc.solver.RtiController`; with
neuromuscular timing :mod:`headneck_mpc.timed`), the
tick decisions in :mod:`headneck_mpc.answer` and :mod:`headneck_mpc.background`, the
parameters in :mod:`headneck_mpc.mpc_parameters`; this file wires them to QoS, topics and
timers. Topics and stamps: docs/interfaces.md; the tick, the policy, stops and stall
injection: docs/nodes.md.
"""

from dataclasses import replace
import math
from pathlib import Path
import sys
from typing import Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from headneck_common.conventions import (
    DIAGNOSTICS_TOPIC, N_BASE_INPUT, N_JOINT_STATE, N_Q, NS_PER_S)
from headneck_common.messages import (
    diagnostic_array, diagnostic_status, joint_state_arrays, level_for,
    MessageError, stamp_to_ns, trunk_state_from_odometry)
from headneck_common.node import (
    DATA_QOS, declare_node_parameters, DIAGNOSTICS_QOS, POLICY_QOS, PUBLISHER_QOS, run_node,
    ThrottledWarnings)
from headneck_common.resources import config_path
from headneck_common.startup import StartupStatus
from headneck_common.wire import (
    command_bytes, read_accel, read_joint_state, read_trunk_state)
from headneck_plant.codegen import CodegenError
from headneck_plant.model import BodyConfigError
from headneck_plant.policy import make_policy, Policy
from headneck_plant.policy_msg import PolicyCodec
from headneck_plant.schedule import DeferredDiagnostics
from headneck_mpc.answer import (
    Answer, AnswerPlanner, AnswerSettings, policy_stamp, refusal_text)
from headneck_mpc.background import PreparationThread, PrepareWaits
from headneck_mpc.body_scaling import settings_for_body
from headneck_mpc.controller_stats import DiagnosticReport
from headneck_mpc.converged import ConvergedController
from headneck_mpc.mpc_messages import (
    check_perturbation, perturbation_from_message, prediction_message)
from headneck_mpc.mpc_parameters import (
    check_parameters, check_policy_steps, PARAMETERS, TOPICS)
from headneck_mpc.ocp import load_mpc_settings, MpcConfigError, prediction_dynamics
from headneck_mpc.qp_codegen import SolverBuildError
from headneck_mpc.timed import make_rti, TimedController

NODE_NAME = 'headneck_mpc'
EXIT_FAILED = 1
PREPARE_WAIT = 1.0
"""s, our choice: a preparation (~0.85 ms) not finished after this long means its thread is
stuck; the tick raises (the node exits with an error rather than answer from a half-written
linearization)."""

REALTIME_STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.VOLATILE)
"""Real time, joint states and odometry: only the newest sample is kept, so after a slow tick
the node takes the newest state, not a backlog (with depth 10 a briefly slow MPC fell behind
by the whole queue: commands 12-48 ms after their state). The ticks it skips are
counted (``states_dropped``, from the stamps) and covered by the plant's policy follower.
Lockstep keeps DATA_QOS (every state answered)."""

PREDICTION_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                            reliability=ReliabilityPolicy.BEST_EFFORT,
                            durability=DurabilityPolicy.VOLATILE)
"""Predicted trajectory: for plots only, only the newest matters, never slows the tick."""


class MpcNode(Node):
    """The MPC node; see the module docstring.

    Raises (when built): ValueError for a bad parameter (named), MpcConfigError for a bad
    settings file, BodyConfigError for a bad body file, ParameterException for a wrong type.
    """

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.startup = StartupStatus(self)   # 'preparing' until ready (the launcher reads it)
        self._declare()
        cfg = self.config_file or str(config_path('mpc.yaml', 'headneck_mpc'))
        self.settings = load_mpc_settings(cfg)
        self.settings_file = str(Path(cfg).resolve())
        """The settings file, in the diagnostics (``settings_file``): a report of the bag
        runs its offline reference with it."""
        self.lockstep = bool(self.get_parameter('use_sim_time').value)
        if self.lockstep:
            # No deadline in lockstep (the plant waits): a slow solve must not change the
            # trajectory, so the feedback time budget is off and runs are reproducible.
            self.settings = replace(self.settings, feedback_budget_ms=math.inf)
        self.dt_ns = int(round(self.settings.dt * NS_PER_S))
        dynamics = prediction_dynamics(self.settings)
        self.settings = settings_for_body(self.settings, dynamics.body)
        if self.mode == 'rti':
            self.controller = make_rti(self.settings, dynamics)
        else:
            self.controller = ConvergedController(self.settings, dynamics)
        self._timed = isinstance(self.controller, TimedController)
        self._plan_offset_ns = self.controller.plan_offset_ticks * self.dt_ns if self._timed else 0
        """The plan starts n_m ticks after the state answered (the motor delay)."""
        self.preparation = (PreparationThread(self.controller.prepare)
                            if self.prepare_thread and self.mode == 'rti' else None)
        """The preparation thread (None: inline, or mode converged, which prepares nothing)."""
        self.waits = PrepareWaits()
        """How long ticks waited for their preparation (diagnostics)."""
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)

        self.policy_steps = check_policy_steps(self.policy_steps, self.settings.horizon)
        if self.policy_rows > self.policy_steps:
            raise ValueError(f'parameter policy_rows: {self.policy_rows} > policy_steps '
                             f'{self.policy_steps}')
        self.planner = AnswerPlanner(AnswerSettings(
            self.dt_ns, self.lockstep, int(round(self.perturbation_max_age * NS_PER_S)),
            self.stall_at_tick, self.stall_ticks, self.stall_every))
        self.counts: Dict[str, int] = {'rejected': 0, 'prepare_late': 0, 'policies': 0}
        self.exit_code: Optional[int] = None
        """None while running; EXIT_FAILED once a preparation failed (the node stops)."""
        self.failure: Optional[str] = None
        """Why the node stopped (None while running)."""
        self._warnings = ThrottledWarnings(self.get_logger())
        self.report = DiagnosticReport()

        self.pub_cmd = self.create_publisher(JointState, self.torque_cmd_topic,
                                             PUBLISHER_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                              DIAGNOSTICS_QOS)
        self.pub_pred = (self.create_publisher(JointTrajectory, self.prediction_topic,
                                               PREDICTION_QOS)
                         if self.publish_prediction else None)
        self.pub_policy = (self.create_publisher(Float64MultiArray, self.policy_topic,
                                                 POLICY_QOS)
                           if self.publish_policy and not self.lockstep else None)
        """Real time only (lockstep never uses a policy)."""
        self._policy_stamp = -1
        """Stamp (ns) of the last policy published (a fallback step keeps the older plan)."""
        self.policy_codec = PolicyCodec()
        if self.pub_policy is not None:   # its layout made now, not in the first tick
            n = self.settings.horizon
            lo, hi = self.settings.torque_bounds()
            self.policy_codec.prepare(make_policy(
                0, self.dt_ns, np.zeros((n, N_Q)), np.zeros((n + 1, N_JOINT_STATE)),
                np.zeros((n, N_Q, N_JOINT_STATE)), lo, hi, self.policy_steps,
                np.zeros((n, N_Q, N_BASE_INPUT)), np.zeros(N_BASE_INPUT), self.policy_rows))
        state_qos = DATA_QOS if self.lockstep else REALTIME_STATE_QOS
        # raw: the tick path's messages are read from their bytes (headneck_common.wire),
        # other layouts deserialized and checked as ever
        self.create_subscription(JointState, self.joint_states_topic,
                                 self._on_joint_state_bytes, state_qos, raw=True)
        self.create_subscription(Odometry, self.odom_topic, self._on_odom_bytes, state_qos,
                                 raw=True)
        self.create_subscription(AccelStamped, self.perturbation_topic, self._on_accel_bytes,
                                 DATA_QOS, raw=True)
        self.diag = DeferredDiagnostics()
        self.create_timer(1.0 / self.diagnostics_rate, self._on_diagnostics_timer,
                          clock=self.steady)
        self.get_logger().info(
            f'mpc {self.mode} ({"lockstep" if self.lockstep else "realtime"}): settings {cfg}, '
            f'body {self.settings.body_file}, N {self.settings.horizon}, dt {self.settings.dt} s'
            + (f', stall of {self.stall_ticks} ticks after {self.stall_at_tick} answers'
               + (f', again every {self.stall_every} ticks' if self.stall_every else '')
               if self.stall_ticks and self.stall_at_tick >= 0 else ''))
        self.startup.ready()

    def _declare(self) -> None:
        """Parameters (headneck_mpc.mpc_parameters) as attributes of the same names."""
        values = declare_node_parameters(self, PARAMETERS, TOPICS)
        check_parameters(values)
        for name, value in values.items():
            setattr(self, name, value)

    # -- inputs (validate, store, trigger; never compute) -----------------------------------

    def _reject(self, topic: str, reason: str) -> None:
        self.counts['rejected'] += 1
        self._warnings.warn(topic.strip('/').replace('/', '_'),
                            f'{topic}: input rejected: {reason}')

    def _offered(self, topic: str, stamp: int, reason: Optional[str]) -> None:
        """After offering an input to the planner: warn about a refusal, else run the tick."""
        text = refusal_text(reason, stamp)
        if text is not None:
            self._reject(topic, text)
        else:
            self._tick()

    def _on_joint_state_bytes(self, data: bytes) -> None:
        got = read_joint_state(data)
        if got is None:
            self._on_joint_state(deserialize_message(data, JointState))
            return
        stamp, arrays = got
        xj = np.concatenate([arrays['position'], arrays['velocity']])
        self._offered(self.joint_states_topic, stamp, self.planner.offer_joint(stamp, xj))

    def _on_odom_bytes(self, data: bytes) -> None:
        got = read_trunk_state(data)
        if got is None:
            self._on_odom(deserialize_message(data, Odometry))
            return
        stamp, trunk = got
        self._offered(self.odom_topic, stamp, self.planner.offer_trunk(stamp, trunk))

    def _on_accel_bytes(self, data: bytes) -> None:
        got = read_accel(data)
        if got is None:
            self._on_accel(deserialize_message(data, AccelStamped))
            return
        stamp, d = got
        try:
            check_perturbation(d, self.max_linear_accel, self.max_angular_accel)
        except MessageError as exc:
            self._reject(self.perturbation_topic, str(exc))
            return
        self._offered(self.perturbation_topic, stamp, self.planner.offer_perturbation(stamp, d))

    def _on_joint_state(self, msg: JointState) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        try:
            arrays = joint_state_arrays(msg, need='pv')
        except MessageError as exc:
            self._reject(self.joint_states_topic, str(exc))
            return
        xj = np.concatenate([arrays['position'], arrays['velocity']])
        self._offered(self.joint_states_topic, stamp, self.planner.offer_joint(stamp, xj))

    def _on_odom(self, msg: Odometry) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        try:
            trunk = trunk_state_from_odometry(msg)
        except MessageError as exc:
            self._reject(self.odom_topic, str(exc))
            return
        self._offered(self.odom_topic, stamp, self.planner.offer_trunk(stamp, trunk))

    def _on_accel(self, msg: AccelStamped) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        try:
            d = perturbation_from_message(msg, self.max_linear_accel, self.max_angular_accel)
        except MessageError as exc:
            self._reject(self.perturbation_topic, str(exc))
            return
        self._offered(self.perturbation_topic, stamp, self.planner.offer_perturbation(stamp, d))

    # -- the tick -------------------------------------------------------------------------------

    def _tick(self) -> None:
        """Answer what the planner says (lockstep: possibly several states in a row)."""
        while self.exit_code is None:
            answer = self.planner.take()
            if answer is None:
                return
            if answer.tau is not None:   # the same state again: the same answer
                self.pub_cmd.publish(command_bytes(answer.stamp, answer.tau))
            else:
                self._answer(answer)

    def _stop(self, what: str, exc: BaseException) -> None:
        """A preparation failed: stop answering (exit 1) with an error naming the cause."""
        self.failure = f'{what}: {type(exc).__name__}: {exc}'
        self.get_logger().error(f'stopping, no further commands: {self.failure}')
        self.exit_code = EXIT_FAILED

    def _wait_prepared(self) -> bool:
        """Wait for the preparation of the previous answer to finish; False (and the node
        stopped) if it failed or hangs: its error is sticky, so it is checked even when the
        thread is idle (a failed preparation leaves it idle, the linearization half-written).
        A late wait (PrepareWaits) is counted ``prepare_late`` (it delays the command and is
        not part of the controller's feedback_ms)."""
        if self.preparation is None:
            return True
        busy = self.preparation.busy
        t0 = self.steady.now().nanoseconds
        try:
            self.preparation.wait(PREPARE_WAIT)
        except Exception as exc:   # any preparation error: reported, and the node stops
            self._stop('preparation failed', exc)
            return False
        if self.waits.record(busy, self.steady.now().nanoseconds - t0):
            self.counts['prepare_late'] += 1
        return True

    def _answer(self, answer: Answer) -> None:
        stamp = answer.stamp
        if not self._wait_prepared():
            return
        if self._timed:      # its senses and efference copy cover the ticks not answered
            tau = self.controller.make_step(answer.x, answer.d,
                                            ticks=self.planner.ticks_since_answer(stamp))
        else:
            tau = self.controller.make_step(answer.x, answer.d)
        self.pub_cmd.publish(command_bytes(stamp, tau))
        self.planner.answered(stamp, tau)
        # read before the next preparation starts (it rewrites the trajectory); copies
        policy = self.controller.policy() if self.pub_policy is not None else None
        # last_solution is the plan of this step: the preparation shifts and linearizes the
        # trajectory (w, b) but never touches the plan, so reading it later is safe
        try:
            if self.preparation is not None:
                self.preparation.submit()
            else:
                self.controller.prepare()
        except Exception as exc:   # inline error, or a sticky one: reported, the node stops
            self._stop('preparation failed', exc)
            return
        solved = (policy_stamp(stamp, policy.age, self.dt_ns, self._policy_stamp)
                  if policy is not None else None)
        if solved is not None:
            self._publish_policy(solved, policy)
        if self.pub_pred is not None:
            self.pub_pred.publish(prediction_message(stamp + self._plan_offset_ns, self.dt_ns,
                                                     self.controller.last_solution))
        if self.diag.activity(self.steady.now().nanoseconds):
            self._on_diagnostics()

    def _policy_of(self, stamp: int, policy) -> Policy:
        """The policy message's contents of the controller's policy (solver.Policy)."""
        lo, hi = self.settings.torque_bounds()
        return make_policy(stamp, self.dt_ns, policy.u, policy.x, policy.K, lo, hi,
                           self.policy_steps, policy.Kb, policy.b_plan, self.policy_rows)

    def _publish_policy(self, stamp: int, policy) -> None:
        """Publish the controller's policy (solver.Policy) for the state stamped ``stamp``."""
        self.pub_policy.publish(self.policy_codec.pack(self._policy_of(stamp, policy)))
        self.counts['policies'] += 1
        self._policy_stamp = stamp

    # -- diagnostics ----------------------------------------------------------------------------

    def _on_diagnostics_timer(self) -> None:
        """Diagnostics are due: published right after the next answer (its preparation done,
        the slack before the next state), or now if no state is being answered."""
        if self.diag.on_timer(self.steady.now().nanoseconds):
            self._on_diagnostics()

    def _on_diagnostics(self) -> None:
        if not self._wait_prepared():   # the statistics are read between phases
            return
        values, message, warn = self.report.report(
            self.controller.stats, self.planner.counts, self.counts, self.waits.longest_ms,
            self.mode, self.lockstep)
        values = {**values, 'settings_file': self.settings_file}
        status = diagnostic_status(f'{NODE_NAME}: controller', NODE_NAME,
                                   level_for(0, int(warn)), message, values)
        self.pub_diag.publish(diagnostic_array(self.get_clock().now().to_msg(), [status]))

    def close(self) -> None:
        """Stop the preparation thread (main() calls this before destroying the node)."""
        if self.preparation is not None:
            self.preparation.close()


def main(args: Optional[List[str]] = None) -> None:
    """Run the MPC node; exit code 0 (Ctrl-C), 1 (a preparation failed) or 2 (bad
    configuration)."""
    code = run_node(MpcNode, NODE_NAME, (ValueError, MpcConfigError, BodyConfigError,
                                         FileNotFoundError, ParameterException, CodegenError,
                                         SolverBuildError),
                    args, close=lambda node: node.close())
    if code != 0:
        sys.exit(code)


if __name__ == '__main__':
    main()
