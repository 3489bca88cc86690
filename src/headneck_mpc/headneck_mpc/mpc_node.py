"""MPC node: the head-neck NMPC as a ROS 2 node (wiring only).

The math is in :mod:`headneck_mpc.solver` (:class:`~headneck_mpc.solver.RtiController`); this
file declares parameters, QoS, topics and timing (docs/interfaces.md is the contract).

Subscribes (stamp t_k): ``/headneck/joint_states`` (JointState: q rad, qd rad/s, JOINT_NAMES
order or any order with those names), ``/trunk/odom`` (Odometry: trunk pose in ``world``,
angular velocity in the ``trunk`` frame; rebuilds x[12:24]) and ``/trunk/accel``
(AccelStamped: d, world frame, m/s^2 and rad/s^2; frame_id ``world`` or empty, norms of the
linear and angular parts at most ``max_linear_accel`` / ``max_angular_accel``, as the plant
checks them).

Publishes ``/headneck/torque_cmd`` (JointState, effort only, N m, header.stamp = stamp of the
state answered, frame ``trunk``), ``/diagnostics`` at ``diagnostics_rate`` (steady clock) and,
if ``publish_prediction``, ``/headneck/mpc_prediction`` (trajectory_msgs/JointTrajectory:
predicted q, qd and torques over the horizon, time_from_start = k dt, stamp t_k).

Tick: a state is complete when its joint state and odometry with the same stamp are held. It is
answered once a perturbation is held: in lockstep (``use_sim_time`` true) exactly the sample
with the same stamp; in real time the newest sample not newer than the state and not older
than ``perturbation_max_age``. Subscription callbacks validate (finite, in range, in order) and
store; the callback that completes a state's inputs then runs the tick, which solves, publishes,
then starts the preparation phase (outside the feedback latency): on the thread ``mpc.prepare``
(:mod:`headneck_mpc.background`, parameter ``prepare_thread``), which the next tick waits for
before its feedback, or inline. No guard condition: the EventsExecutor (the default
``executor``) has none, and a direct call saves a wake-up. A
state repeated with an already answered stamp (the lockstep plant re-sends a tick after a lost
message) gets the same command again, without a new solve.

Real time, late states: a state is answered from the plan, without a solve, when a newer
complete state is already held, or when it arrives after its deadline (the node clock is past
its stamp + dt: the plant has applied the previous command for that tick and published the next
state) and the previous answer was a solve. The plan answer is the torque the last solution
planned for that tick (``planned_torque``: the budget-overrun fallback's plan), published with
the state's stamp, counted ``answered_from_plan``. So every state gets a command, a backlog
after a stall costs ~0.1 ms per state instead of a solve each, and at least every second
answer is solved. Without a plan (before the first solve, or beyond the horizon) an older
state is counted ``skipped`` and a late newest one is solved.

Everything expensive (model, code generation, compilation, loading) happens in the
constructor. A bad parameter or settings file: error log and exit code 2.
"""

from collections import OrderedDict
from dataclasses import replace
import math
import sys
from typing import Dict, List, Optional, Tuple

from builtin_interfaces.msg import Duration as DurationMsg
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import ParameterType
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from headneck_plant.codegen import CodegenError
from headneck_plant.conventions import (
    JOINT_NAMES, MAX_ANGULAR_ACCEL, MAX_LINEAR_ACCEL, N_Q, N_STATE, TRUNK_FRAME, WORLD_FRAME)
from headneck_plant.model import BodyConfigError
from headneck_plant.node_common import (
    DATA_QOS, declare_executor, declare_topic, diagnostic_array, diagnostic_status,
    DIAGNOSTICS_QOS, finite_vector, joint_state_arrays, joint_state_message, level_for,
    MessageError, ns_to_stamp, parameter_descriptor, PUBLISHER_QOS, spin, stamp_to_ns,
    trunk_state_from_odometry)
from headneck_plant.resources import config_path
from headneck_mpc.background import PreparationThread
from headneck_mpc.ocp import load_mpc_settings, MpcConfigError, prediction_dynamics
from headneck_mpc.solver import ConvergedController, RtiController, SolverBuildError

NODE_NAME = 'headneck_mpc'
MODES = ('rti', 'converged')
EXIT_CONFIG = 2
DIAG_IDLE_NS = 100_000_000
"""ns, our choice (20 ticks): without an answer for this long the node is idle and publishes
its diagnostics from the timer; otherwise after the next answer, outside the feedback path
(building them takes ~1 ms, which inside the 5 ms round trip cost deadline misses)."""
PREPARE_WAIT = 1.0
"""s, our choice: a preparation (~0.85 ms) not finished after this long means its thread is
stuck; the tick raises (the node exits with an error rather than answer from a half-written
linearization)."""
PREPARE_LATE_MS = 0.1
"""ms, our choice: a tick that waited longer than this for its preparation counts as
``prepare_late`` (normally the preparation ends ~3 ms before the next state)."""
PENDING_KEPT = 50
"""States/perturbations kept while waiting for their partners (ours: 0.25 s of ticks)."""

REALTIME_STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.VOLATILE)
"""Real time, joint states and odometry: 10 ticks (50 ms, our choice: covers the ~19 ms VM
pauses seen here) so that no state is dropped unseen; a state that waited past its deadline
is answered from the plan (see the module docstring), so a backlog costs no solves. (Depth 1
dropped states: no command at all for that tick. Depth 10 with a solve per state let a briefly
slow MPC fall behind by the whole queue: measured 50 ms, every command stale.) Lockstep keeps
DATA_QOS (one state in flight)."""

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
        self._declare()
        cfg = self.config_file or str(config_path('mpc.yaml', 'headneck_mpc'))
        self.settings = load_mpc_settings(cfg)
        self.lockstep = bool(self.get_parameter('use_sim_time').value)
        if self.lockstep:
            # No deadline in lockstep (the plant waits): a slow solve must not change the
            # trajectory, so the feedback time budget is off and runs are reproducible.
            self.settings = replace(self.settings, feedback_budget_ms=math.inf)
        self.dt_ns = int(round(self.settings.dt * 1e9))
        dynamics = prediction_dynamics(self.settings)
        if self.mode == 'rti':
            self.controller = RtiController(self.settings, dynamics)
        else:
            self.controller = ConvergedController(self.settings, dynamics)
        self.preparation = (PreparationThread(self.controller.prepare)
                            if self.prepare_thread and self.mode == 'rti' else None)
        """The preparation thread (None: inline, or mode converged, which prepares nothing)."""
        self.prepare_wait_ms = 0.0
        """Longest wait (ms) of a tick for its preparation to finish (diagnostics)."""
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)

        self._joint: 'OrderedDict[int, np.ndarray]' = OrderedDict()   # stamp -> [q, qd]
        self._trunk: 'OrderedDict[int, np.ndarray]' = OrderedDict()   # stamp -> x[12:24]
        self._accel: 'OrderedDict[int, np.ndarray]' = OrderedDict()   # stamp -> d
        self._last_answered: Optional[Tuple[int, np.ndarray]] = None
        self.counts: Dict[str, int] = {'answered': 0, 'answered_from_plan': 0, 'repeated': 0,
                                       'skipped': 0, 'rejected': 0, 'stale_perturbation': 0,
                                       'prepare_late': 0}
        self._last_solved: Optional[int] = None
        """Stamp (ns) of the last state answered by a solve (make_step); the last answer was
        from the plan when it differs from ``_last_answered``'s."""
        self._reject_loggers: Dict[str, object] = {}
        self._diag_marks = (0, 0)

        self.pub_cmd = self.create_publisher(JointState, self.torque_cmd_topic,
                                             PUBLISHER_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
        self.pub_pred = (self.create_publisher(JointTrajectory, self.prediction_topic,
                                               PREDICTION_QOS)
                         if self.publish_prediction else None)
        state_qos = DATA_QOS if self.lockstep else REALTIME_STATE_QOS
        self.create_subscription(JointState, self.joint_states_topic, self._on_joint_state,
                                 state_qos)
        self.create_subscription(Odometry, self.odom_topic, self._on_odom, state_qos)
        self.create_subscription(AccelStamped, self.perturbation_topic, self._on_accel,
                                 DATA_QOS)
        self._diag_due = False
        self._last_answer_ns = -DIAG_IDLE_NS
        self.create_timer(1.0 / self.diagnostics_rate, self._on_diagnostics_timer,
                          clock=self.steady)
        self.get_logger().info(
            f'mpc {self.mode} ({"lockstep" if self.lockstep else "realtime"}): settings {cfg}, '
            f'body {self.settings.body_file}, N {self.settings.horizon}, dt {self.settings.dt} s')

    # -- parameters ----------------------------------------------------------------------------

    def _declare(self) -> None:
        s, d, b = (ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_DOUBLE,
                   ParameterType.PARAMETER_BOOL)
        p = self.declare_parameter
        self.config_file = p('config_file', '', parameter_descriptor(
            'MPC settings YAML (section mpc:, see config/mpc.yaml); empty = the installed '
            'mpc.yaml of headneck_mpc', s)).value
        self.executor_kind = declare_executor(self)
        self.mode = p('mode', 'rti', parameter_descriptor(
            'rti (real-time iteration, the real-time controller) or converged (SQP to '
            'tolerance each tick; validation only, not real time)', s)).value
        self.perturbation_max_age = p('perturbation_max_age', 0.05, parameter_descriptor(
            's, realtime: a perturbation older than the state by more than this is stale (our '
            'choice: 10 ticks, as the plant)', d, fmin=1e-4, fmax=10.0)).value
        self.max_linear_accel = p('max_linear_accel', MAX_LINEAR_ACCEL, parameter_descriptor(
            'm/s^2, a perturbation with |a| above it is rejected (as the plant: our choice, '
            '5 g)', d, fmin=1e-3, fmax=1e6)).value
        self.max_angular_accel = p('max_angular_accel', MAX_ANGULAR_ACCEL, parameter_descriptor(
            'rad/s^2, a perturbation with |alpha| above it is rejected (as the plant: our '
            'choice)', d, fmin=1e-3, fmax=1e6)).value
        self.diagnostics_rate = p('diagnostics_rate', 1.0, parameter_descriptor(
            'Hz, /diagnostics rate (steady clock)', d, fmin=0.01, fmax=100.0)).value
        self.prepare_thread = p('prepare_thread', True, parameter_descriptor(
            'run the preparation phase on its own thread (OS name mpc.prepare, which the '
            'stack moves to the other CPU) instead of inline after each answer', b)).value
        self.publish_prediction = p('publish_prediction', False, parameter_descriptor(
            'publish the predicted trajectory (JointTrajectory) every tick', b)).value

        def topic(key: str, default: str) -> str:
            return declare_topic(self, key, default)

        self.joint_states_topic = topic('joint_states_topic', '/headneck/joint_states')
        self.odom_topic = topic('odom_topic', '/trunk/odom')
        self.perturbation_topic = topic('perturbation_topic', '/trunk/accel')
        self.torque_cmd_topic = topic('torque_cmd_topic', '/headneck/torque_cmd')
        self.prediction_topic = topic('prediction_topic', '/headneck/mpc_prediction')
        if self.mode not in MODES:
            raise ValueError(f'parameter mode: {self.mode!r} is not one of {", ".join(MODES)}')

    # -- inputs (validate, store, trigger; never compute) -----------------------------------

    def _reject(self, topic: str, reason: str) -> None:
        self.counts['rejected'] += 1
        key = topic
        if key not in self._reject_loggers:
            self._reject_loggers[key] = self.get_logger().get_child(
                topic.strip('/').replace('/', '_'))
        self._reject_loggers[key].warn(f'{topic}: input rejected: {reason}',
                                       throttle_duration_sec=1.0)

    def _stamp_ok(self, topic: str, stamp_ns: int) -> bool:
        if stamp_ns % self.dt_ns != 0:
            self._reject(topic, f'stamp {stamp_ns} ns is not a multiple of dt')
            return False
        if self._last_answered is not None and stamp_ns < self._last_answered[0]:
            self._reject(topic, f'stamp {stamp_ns} ns older than the last answered state')
            return False
        return True

    @staticmethod
    def _store(buf: 'OrderedDict[int, np.ndarray]', stamp_ns: int, value: np.ndarray) -> None:
        buf[stamp_ns] = value
        buf.move_to_end(stamp_ns)
        while len(buf) > PENDING_KEPT:
            buf.popitem(last=False)

    def _on_joint_state(self, msg: JointState) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        try:
            arrays = joint_state_arrays(msg, need='pv')
        except MessageError as exc:
            self._reject(self.joint_states_topic, str(exc))
            return
        if not self._stamp_ok(self.joint_states_topic, stamp):
            return
        xj = np.concatenate([arrays['position'], arrays['velocity']])
        self._store(self._joint, stamp, xj)
        self._trigger_if_ready(stamp)

    def _on_odom(self, msg: Odometry) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        try:
            trunk = trunk_state_from_odometry(msg)
        except MessageError as exc:
            self._reject(self.odom_topic, str(exc))
            return
        if not self._stamp_ok(self.odom_topic, stamp):
            return
        self._store(self._trunk, stamp, trunk)
        self._trigger_if_ready(stamp)

    def _on_accel(self, msg: AccelStamped) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        if msg.header.frame_id not in ('', WORLD_FRAME):
            self._reject(self.perturbation_topic, f'header.frame_id {msg.header.frame_id!r}, '
                         f'expected {WORLD_FRAME!r}')
            return
        a, w = msg.accel.linear, msg.accel.angular
        try:
            d = finite_vector([a.x, a.y, a.z, w.x, w.y, w.z], 6, 'accel')
        except MessageError as exc:
            self._reject(self.perturbation_topic, str(exc))
            return
        for field, part, limit in (('accel.linear', d[:3], self.max_linear_accel),
                                   ('accel.angular', d[3:], self.max_angular_accel)):
            norm = float(np.linalg.norm(part))
            if norm > limit:
                self._reject(self.perturbation_topic,
                             f'{field}: |value| {norm:.6g} > {limit:g} ({part.tolist()})')
                return
        if self._accel and stamp <= next(reversed(self._accel)):
            self._reject(self.perturbation_topic, f'stamp {stamp} ns not newer than the last')
            return
        self._store(self._accel, stamp, d)
        if self._joint:
            self._trigger_if_ready(next(reversed(self._joint)))

    def _trigger_if_ready(self, stamp: int) -> None:
        """Run the tick only when state ``stamp`` can be answered (one tick per state, not
        one per message)."""
        if stamp in self._joint and stamp in self._trunk and (
                self._perturbation_for(stamp, count=False) is not None
                or (self._last_answered is not None and stamp == self._last_answered[0])):
            self._tick()

    # -- the tick -------------------------------------------------------------------------------

    def _perturbation_for(self, stamp: int, count: bool = True) -> Optional[np.ndarray]:
        if self.lockstep:
            return self._accel.get(stamp)
        best = None
        for s in reversed(self._accel):
            if s <= stamp:
                best = s
                break
        if best is None:
            return None
        if stamp - best > self.perturbation_max_age * 1e9:
            if count:
                self.counts['stale_perturbation'] += 1
            return None
        return self._accel[best]

    def _tick(self) -> None:
        complete = [s for s in self._joint if s in self._trunk]
        if not complete:
            return
        if self._last_answered is not None and complete[-1] == self._last_answered[0]:
            # the same state again (lockstep re-send): same answer, no new solve
            stamp, tau = self._last_answered
            self.pub_cmd.publish(joint_state_message(stamp, None, None, tau))
            self.counts['repeated'] += 1
            del self._joint[stamp], self._trunk[stamp]
            return
        if self.lockstep:
            for stamp in complete:
                d = self._perturbation_for(stamp)
                if d is None:
                    return    # wait for exactly this stamp's perturbation
                self._answer(stamp, d)
            return
        newest = complete[-1]
        d = self._perturbation_for(newest)
        if d is None:
            return            # wait for a perturbation (the older states wait too)
        for stamp in complete[:-1]:
            if not self._answer_from_plan(stamp):
                self.counts['skipped'] += 1
                self._drop_through(stamp)
        late = self.get_clock().now().nanoseconds > newest + self.dt_ns
        last_was_solve = (self._last_answered is None
                          or self._last_answered[0] == self._last_solved)
        if late and last_was_solve and self._answer_from_plan(newest):
            return
        self._answer(newest, d)

    def _drop_through(self, stamp: int) -> None:
        """Forget the held states up to ``stamp`` and the perturbations older than the one
        that answered it (the newest not newer than ``stamp``: real time may use it again)."""
        for buf in (self._joint, self._trunk):
            for s in [s for s in buf if s <= stamp]:
                del buf[s]
        older = [s for s in self._accel if s <= stamp]
        for s in older[:-1]:
            del self._accel[s]

    def _answer_from_plan(self, stamp: int) -> bool:
        """Real time: answer state ``stamp`` with the torque the last solution planned for it
        (no solve); False (nothing sent) without a plan for that tick."""
        if self._last_solved is None:
            return False
        self._wait_prepared()   # the plan is the controller's: read it between phases
        tau = self.controller.planned_torque((stamp - self._last_solved) // self.dt_ns)
        if tau is None:
            return False
        self.pub_cmd.publish(joint_state_message(stamp, None, None, tau))
        self._last_answered = (stamp, tau)
        self.counts['answered_from_plan'] += 1
        self._drop_through(stamp)
        return True

    def _wait_prepared(self) -> None:
        """Wait for the preparation thread's current preparation (if any) to finish; a wait
        above PREPARE_LATE_MS is counted ``prepare_late`` (it delays the command and is not
        part of the controller's feedback_ms)."""
        if self.preparation is None or not self.preparation.busy:
            return
        t0 = self.steady.now().nanoseconds
        self.preparation.wait(PREPARE_WAIT)
        waited = (self.steady.now().nanoseconds - t0) / 1e6
        self.prepare_wait_ms = max(self.prepare_wait_ms, waited)
        if waited > PREPARE_LATE_MS:
            self.counts['prepare_late'] += 1

    def _answer(self, stamp: int, d: np.ndarray) -> None:
        x = np.empty(N_STATE)
        x[:2 * N_Q] = self._joint[stamp]
        x[2 * N_Q:] = self._trunk[stamp]
        self._wait_prepared()
        tau = self.controller.make_step(x, d)
        self.pub_cmd.publish(joint_state_message(stamp, None, None, tau))
        if self.preparation is not None:
            self.preparation.submit()
        else:
            self.controller.prepare()
        # last_solution is the plan of this step: the preparation shifts and linearizes the
        # trajectory (w, b) but never touches the plan, so reading it now is safe
        prediction = self._prediction(stamp) if self.pub_pred is not None else None
        self._last_answered = (stamp, tau)
        self._last_solved = stamp
        self.counts['answered'] += 1
        self._drop_through(stamp)
        if prediction is not None:
            self.pub_pred.publish(prediction)
        self._last_answer_ns = self.steady.now().nanoseconds
        if self._diag_due:
            self._diag_due = False
            self._on_diagnostics()

    def _prediction(self, stamp: int) -> JointTrajectory:
        msg = JointTrajectory()
        msg.header.stamp = ns_to_stamp(stamp)
        msg.header.frame_id = TRUNK_FRAME
        msg.joint_names = list(JOINT_NAMES)
        sol = self.controller.last_solution
        if sol is None:
            return msg
        xs, us = sol
        for k, xk in enumerate(xs):
            pt = JointTrajectoryPoint()
            pt.positions = [float(v) for v in xk[:N_Q]]
            pt.velocities = [float(v) for v in xk[N_Q:]]
            if k < len(us):
                pt.effort = [float(v) for v in us[k]]
            sec, nsec = divmod(k * self.dt_ns, 1_000_000_000)
            pt.time_from_start = DurationMsg(sec=int(sec), nanosec=int(nsec))
            msg.points.append(pt)
        return msg

    # -- diagnostics ----------------------------------------------------------------------------

    def _on_diagnostics_timer(self) -> None:
        """Diagnostics are due: published right after the next answer (its preparation done,
        the slack before the next state), or now if no state is being answered."""
        if self.steady.now().nanoseconds - self._last_answer_ns >= DIAG_IDLE_NS:
            self._on_diagnostics()
        else:
            self._diag_due = True

    def _on_diagnostics(self) -> None:
        self._wait_prepared()   # the statistics are the controller's: read them between phases
        st = self.controller.stats
        summary = st.summary()
        fails = st.qp_failures + st.nonfinite + st.budget_overruns
        new_fail = fails - self._diag_marks[0]
        new_rej = self.counts['rejected'] - self._diag_marks[1]
        self._diag_marks = (fails, self.counts['rejected'])
        values = {**summary, **self.counts, 'prepare_wait_max_ms': self.prepare_wait_ms,
                  'status': st.status, 'mode': self.mode,
                  'clock': 'lockstep' if self.lockstep else 'realtime'}
        message = (f'{self.counts["answered"]} answered, status {st.status}, feedback p99 '
                   f'{summary["feedback_ms_p99"]:.3f} ms')
        status = diagnostic_status(f'{NODE_NAME}: controller', NODE_NAME,
                                   level_for(0, int(new_fail > 0 or new_rej > 0)), message,
                                   values)
        self.pub_diag.publish(diagnostic_array(self.get_clock().now().to_msg(), [status]))


def main(args: Optional[List[str]] = None) -> None:
    """Run the MPC node; exit code 0 (Ctrl-C) or 2 (bad configuration)."""
    rclpy.init(args=args)
    node: Optional[MpcNode] = None
    code = 0
    try:
        try:
            node = MpcNode()
        except (ValueError, MpcConfigError, BodyConfigError, FileNotFoundError,
                ParameterException, CodegenError, SolverBuildError) as exc:
            rclpy.logging.get_logger(NODE_NAME).error(f'configuration error: {exc}')
            code = EXIT_CONFIG
        if node is not None:
            spin(node, node.executor_kind)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if node.preparation is not None:
                node.preparation.close()
            node.destroy_node()
        rclpy.try_shutdown()
    if code != 0:
        sys.exit(code)


if __name__ == '__main__':
    main()
