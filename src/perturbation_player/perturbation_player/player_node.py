"""Perturbation player node: publishes the trunk perturbation d_k on /trunk/accel.

geometry_msgs/AccelStamped, frame ``world``: ``accel.linear`` = trunk linear acceleration
(m/s^2), ``accel.angular`` = trunk angular acceleration (rad/s^2), world frame (REP-103),
gravity not included; ``header.stamp`` = t_k.

Modes:
- ``realtime``: a 200 Hz steady (wall) timer; t_k = start time (ROS clock) + k dt; late
  callbacks skip samples (counted), never burst. With ``wait_for_plant`` the profile starts
  only after the plant's start (latched std_msgs/Header on ``plant_start_topic``, stamp = the
  plant's tick 0); until then the player publishes a zero pre-roll (trunk at rest, d = 0) every
  tick, stamped on the dt grid of the ROS clock, so that the MPC can answer the plant's held
  x_0 (its start gate). The profile's sample 0 is then stamped with the first grid tick at or
  after the plant's tick 0 and after the last pre-roll stamp.
- ``lockstep`` (``use_sim_time:=true``): on each /clock t_k, publish d_k (if not yet sent) and
  the next ``lookahead`` samples d_{k+1}.. stamped t_{k+1}.., each exactly once (repeated or
  backwards stamps are dropped and counted). Sending d_{k+1} early takes the player off the
  tick's critical path (plant -> MPC -> plant); the samples depend only on k, so the run stays
  deterministic. The /clock callback is this mode's tick.

All the math is in :mod:`perturbation_player.signals` and the tick decisions in
:mod:`perturbation_player.timing` (driven by the clock values this node passes); the
parameters are in :mod:`perturbation_player.player_parameters`; this file only wires them to
QoS, topics and timers. A bad profile/CSV/bag makes main()
exit with code 2 and a message naming the file and line/field.
"""

from collections import deque
import sys
from typing import Deque, List, Optional, Tuple

from geometry_msgs.msg import AccelStamped
from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Header

from headneck_common.conventions import (
    CLOCK_TOPIC, DIAGNOSTICS_TOPIC, NS_PER_S, PERTURBATION_TOPIC, WORLD_FRAME)
from headneck_common.messages import (
    diagnostic_array, diagnostic_status, level_for, ns_to_stamp, stamp_to_ns)
from headneck_common.wire import accel_bytes
from headneck_common.node import (
    CLOCK_QOS, declare_node_parameters, DIAGNOSTICS_QOS, PUBLISHER_QOS, ros_init, spin,
    START_QOS)
from perturbation_player.player_parameters import check_parameters, PARAMETERS
from perturbation_player.profiles import ProfileError
from perturbation_player.signals import load_source
from perturbation_player.timing import (
    LockstepGate, LockstepSchedule, RealtimeStart, RealtimeTicker, SampleCursor)

POLL_PERIOD = 0.05
"""s, our choice: steady-clock poll for matched subscribers / pending ticks / exit (20 Hz:
coarse enough not to compete with the 200 Hz tick on a loaded CPU)."""

EXIT_GRACE = 0.5
"""s, our choice: keep spinning after the last sample before exiting so it is delivered."""

MAX_PENDING = 1000
"""Our choice: lockstep ticks kept while waiting for subscribers (5 s of 200 Hz)."""


class PlayerNode(Node):
    """The player; raises ProfileError (bad file) or ValueError (bad parameter) when built."""

    def __init__(self, context: Optional[Context] = None) -> None:
        super().__init__('perturbation_player', context=context)
        values = declare_node_parameters(self, PARAMETERS)
        check_parameters(values, self.get_parameter('use_sim_time').value)
        self.profile_spec = values.pop('profile')
        for name, value in values.items():
            setattr(self, name, value)

        self.profile = load_source(
            self.source, self.profile_spec, topic=self.bag_topic,
            rate=self.source_rate or None, n_periods=self.n_periods or None)
        self.dt_ns = int(round(NS_PER_S / self.rate))
        self.cursor = SampleCursor(self.profile.samples(1.0 / self.rate), self.at_end)
        extra = (f', {self.profile.excited_frequencies.size} lines, crest factor '
                 f'{self.profile.crest_factor:.3f}' if self.profile.crest_factor else '')
        self.get_logger().info(
            f'profile {self.profile.name!r} ({self.source}): {self.cursor.n} samples, '
            f'{self.profile.duration:.3f} s at {self.rate:g} Hz, mode {self.mode}{extra}')

        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.pub = self.create_publisher(AccelStamped, PERTURBATION_TOPIC, PUBLISHER_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                              DIAGNOSTICS_QOS)
        self.ticker = RealtimeTicker(self.rate, self.catch_up)
        self.gate = LockstepGate(self.dt_ns, int(round(self.start_time * NS_PER_S)))
        self.schedule = LockstepSchedule(self.lookahead)
        self.rt_start = RealtimeStart(self.dt_ns, self.lead_ticks, self.wait_for_plant)
        self.pending: Deque[Tuple[int, int]] = deque(maxlen=MAX_PENDING)
        self.dropped_pending = 0
        self.started = False
        self.finished_passes = 0
        self.t0_ros_ns = 0
        self.exit_at: Optional[float] = None
        self.done = False
        if self.mode == 'realtime' and self.wait_for_plant:
            self.create_subscription(Header, self.plant_start_topic, self._on_plant_start,
                                     START_QOS)
        if self.mode == 'lockstep':
            self.create_subscription(ClockMsg, CLOCK_TOPIC, self._on_clock, CLOCK_QOS)
        else:
            self.create_timer(1.0 / self.rate, self._on_timer, clock=self.steady)
        self.create_timer(POLL_PERIOD, self._on_poll, clock=self.steady)
        self.create_timer(1.0, self._on_diagnostics, clock=self.steady)

    # ------------------------------------------------------------------ helpers

    def _now(self) -> float:
        return self.steady.now().nanoseconds * 1e-9

    def _ready(self) -> bool:
        return self.pub.get_subscription_count() >= self.wait_for_subscribers

    def _send(self, stamp_ns: int, d) -> None:
        if self.frame_id == WORLD_FRAME:   # the fixed layout (headneck_common.wire)
            self.pub.publish(accel_bytes(stamp_ns, np.asarray(d, dtype=float)))
            return
        msg = AccelStamped()
        msg.header.stamp = ns_to_stamp(stamp_ns)
        msg.header.frame_id = self.frame_id
        (msg.accel.linear.x, msg.accel.linear.y, msg.accel.linear.z,
         msg.accel.angular.x, msg.accel.angular.y, msg.accel.angular.z) = (
            float(v) for v in d)
        self.pub.publish(msg)

    def _publish(self, k: int, stamp_ns: int) -> None:
        self._send(stamp_ns, self.cursor.value(k))
        if self.cursor.finished(k):
            passes = self.cursor.pass_index(k)
            if passes > self.finished_passes:
                self.finished_passes = passes
                self.get_logger().info(
                    f'profile finished ({self.profile.name}, {self.cursor.n} samples, '
                    f'pass {passes}; now {self.at_end})')
                if self.exit_on_end and self.at_end != 'loop' and self.exit_at is None:
                    self.exit_at = self._now() + EXIT_GRACE

    # ------------------------------------------------------------------ realtime

    def _on_plant_start(self, msg: Header) -> None:
        self.rt_start.plant_started(stamp_to_ns(msg.stamp))

    def _on_timer(self) -> None:
        now = self._now()
        if not self.ticker.started:
            if not self._ready():
                return
            ros_now = self.get_clock().now().nanoseconds
            if self.rt_start.prerolling:   # d = 0 on the current grid tick
                self._send(self.rt_start.preroll_stamp(ros_now), (0.0,) * 6)
                return
            tick0, self.t0_ros_ns = self.rt_start.start(ros_now, now)
            self.ticker.start(tick0)
            if self.wait_for_plant:
                self.get_logger().info(
                    f'plant started at {self.rt_start.plant_t0_ns} ns: profile from '
                    f'{self.t0_ros_ns} ns after {self.rt_start.preroll_published} pre-roll '
                    'samples')
            self.started = True
            self.get_logger().info('started (real time)')
        for k in self.ticker.ticks(now):
            self._publish(k, self.t0_ros_ns + k * self.dt_ns)

    # ------------------------------------------------------------------ lockstep

    def _on_clock(self, msg: ClockMsg) -> None:
        stamp_ns = stamp_to_ns(msg.clock)
        result = self.gate.accept(stamp_ns)
        if result.k is None:
            self.get_logger().warn(f'/clock {stamp_ns} ns dropped: {result.reason}',
                                   throttle_duration_sec=1.0)
            return
        if not result.on_grid:
            self.get_logger().warn(
                f'/clock {stamp_ns} ns is not on the {self.rate:g} Hz grid: nearest sample '
                f'{result.k} used', throttle_duration_sec=1.0)
        if not self.started and not self._ready():
            if len(self.pending) == self.pending.maxlen:
                self.dropped_pending += 1
            self.pending.append((result.k, stamp_ns))
            return
        self._flush_pending()
        self._answer_clock(result.k, stamp_ns)

    def _answer_clock(self, k: int, stamp_ns: int) -> None:
        """Publish d_k (unless already sent) and d_{k+1} .. d_{k+lookahead}."""
        for j in self.schedule.samples(k):
            self._publish(j, stamp_ns + (j - k) * self.dt_ns)
            self.ticker.stats.record(0.0, self._now())

    def _flush_pending(self) -> None:
        if not self.started:
            self.started = True
            self.get_logger().info('started (lockstep)')
        while self.pending:
            k, stamp_ns = self.pending.popleft()
            self._answer_clock(k, stamp_ns)

    # ------------------------------------------------------------------ housekeeping

    def _on_poll(self) -> None:
        if self.mode == 'lockstep' and self.pending and self._ready():
            self._flush_pending()
        if self.exit_at is not None and self._now() >= self.exit_at:
            self.done = True

    def _on_diagnostics(self) -> None:
        stats = self.ticker.stats
        rate, jitter_rms, jitter_max = stats.window_report(self._now())
        problems = stats.missed + self.gate.duplicates + self.gate.backwards + \
            self.gate.off_grid + self.dropped_pending
        preroll = self.rt_start.preroll_published
        if not self.started and preroll:
            state = 'pre-roll (d = 0): waiting for the plant start'
        elif not self.started:
            state = f'waiting for {self.wait_for_subscribers} subscriber(s)'
        elif self.finished_passes and self.at_end != 'loop':
            state = 'finished'
        else:
            state = 'playing'
        values = {
            'profile': self.profile.name, 'source': self.source, 'mode': self.mode,
            'samples_published': stats.published, 'profile_samples': self.cursor.n,
            'rate_hz': f'{rate:.2f}', 'jitter_rms_ms': f'{jitter_rms * 1e3:.3f}',
            'jitter_max_ms': f'{jitter_max * 1e3:.3f}', 'missed_ticks': stats.missed,
            'late_ticks': stats.late, 'clock_duplicates': self.gate.duplicates,
            'clock_backwards': self.gate.backwards, 'clock_off_grid': self.gate.off_grid,
            'pending_dropped': self.dropped_pending, 'preroll_published': preroll}
        status = diagnostic_status(f'perturbation_player: {PERTURBATION_TOPIC}',
                                   'perturbation_player', level_for(0, problems), state, values)
        self.diag_pub.publish(diagnostic_array(self.get_clock().now().to_msg(), [status]))


def main(args: Optional[List[str]] = None) -> int:
    """Run the player; return 0 on a normal end, 2 on a bad file or parameter."""
    ros_init('player_node', args)
    node: Optional[PlayerNode] = None
    code = 0
    try:
        try:
            node = PlayerNode()
        except (ProfileError, ValueError, ParameterException) as exc:
            # Reported on stderr and as the exit code (a bad file or parameter).
            print(f'perturbation_player: error: {exc}', file=sys.stderr, flush=True)
            code = 2
        if node is not None:
            spin(node, node.executor_kind, done=lambda: node.done)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
