"""Sickness node: online motion sickness of the head and the trunk (wiring only).

Subscribes to the plant's virtual IMUs ``/headneck/head_imu`` and ``/trunk/imu``
(sensor_msgs/Imu, one per tick, stamp t_k; reliable, 1000 deep: ``SAMPLES_QOS``) and keeps
one :class:`headneck_analysis.sickness_online.OnlineSickness` per IMU: the 6-DoF SVC model, set
IN1, at its published 0.01 s step (every second 5 ms sample, zero-order hold over a lost one:
the model grid of :mod:`headneck_analysis.sickness_online`, the samples the ``sickness`` CLI's
resampling uses too) and the running ISO 2631-1 MSDV_z (Wf filter state kept online).

The subscriptions are raw (serialized bytes: rclpy's deserialization of an Imu, with its
three numpy covariance arrays, cost ~150 us a message here, 9 % of a CPU for the 400 a
second); their callbacks only append the bytes to a bounded buffer per IMU (``buffer_size``
samples; when full the oldest is dropped and counted: the model then holds the sample before
the gap); a steady-clock timer at ``publish_rate`` decodes them
(:func:`headneck_common.messages.imu_from_cdr`, ~3 us), steps both models over every
buffered sample and publishes ``/headneck/sickness`` (diagnostic_msgs/DiagnosticArray,
layout in docs/interfaces.md "Sickness": header.stamp = the model time reached by both, one
status per IMU, ``sickness: head`` and ``sickness: trunk``, with ``msi_percent``,
``msi_max_percent``, ``conflict``, ``msdv_z``, ``vomiting_percent``, ``time_ns``, ``steps``,
``samples``); nothing is published before the first sample. ``/diagnostics`` at
``diagnostics_rate``: samples, rejected and dropped samples, buffer high-water mark, the
timer's compute time and the node's CPU share since start.

Runs off the tick CPU at nice 10 (config/stack.yaml). SIGINT/SIGTERM: the buffered samples
are stepped, the final figures logged, exit 0. Bad parameter: exit 2, one line.
"""

from collections import deque
from functools import partial
import math
import sys
import time
from typing import Deque, Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import ParameterType
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import Imu

from headneck_common.conventions import (
    DIAGNOSTICS_TOPIC, HEAD_IMU_TOPIC, SICKNESS_TOPIC, TRUNK_IMU_TOPIC)
from headneck_common.messages import (
    diagnostic_array, diagnostic_status, imu_from_cdr, level_for, MessageError, ns_to_stamp)
from headneck_common.node import (
    declare_executor, declare_topic, DIAGNOSTICS_QOS, parameter_descriptor, parameter_source,
    ros_init, SAMPLES_QOS, spin)
from headneck_analysis.sickness import SvcScheme
from headneck_analysis.sickness_online import OnlineSettings, OnlineSickness
from headneck_common.startup import StartupStatus
from headneck_common.user_input import one_line

NODE_NAME = 'sickness_node'
CHANNELS: Tuple[str, ...] = ('head', 'trunk')
"""The two IMU streams, in the order of the published statuses."""
EXIT_OK = 0
EXIT_CONFIG = 2
THROTTLE = 1.0
"""s: at most one warning per second for malformed samples."""


class SicknessNode(Node):
    """The sickness node; see the module docstring.

    Raises (when built): ValueError for a bad parameter value (named), rclpy
    ParameterException for a wrong type or out-of-range value.
    """

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.startup = StartupStatus(self)   # 'preparing' until ready (the launcher reads it)
        self._declare()
        settings = OnlineSettings(scheme=SvcScheme(dt=self.dt))
        head = OnlineSickness(settings)                   # the rest initialisation, once
        self.models: Dict[str, OnlineSickness] = {
            'head': head, 'trunk': OnlineSickness(settings, x0=head.x.copy())}
        self.buffers: Dict[str, Deque[bytes]] = {
            k: deque(maxlen=self.buffer_size) for k in CHANNELS}
        self.dropped = {k: 0 for k in CHANNELS}
        self.malformed = {k: 0 for k in CHANNELS}
        self.high_water = {k: 0 for k in CHANNELS}
        self._last_warnings = 0
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._start_ns = self.steady.now().nanoseconds
        self._cpu0 = time.process_time()
        self.compute_ms = math.nan
        """Wall time of the last timer's model steps and publication, ms."""
        self.compute_max_ms = 0.0
        topics = {'head': self.head_imu_topic, 'trunk': self.trunk_imu_topic}
        for key in CHANNELS:
            self.create_subscription(Imu, topics[key], partial(self._on_imu, key),
                                     SAMPLES_QOS, raw=True)
        self.pub_sickness = self.create_publisher(DiagnosticArray, self.sickness_topic,
                                                  DIAGNOSTICS_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        self.create_timer(1.0 / self.publish_rate, self._on_timer, clock=self.steady)
        self.create_timer(1.0 / self.diagnostics_rate, self._on_diagnostics, clock=self.steady)
        self.get_logger().info(
            f'sickness: SVC IN1 at dt {self.dt} s on {self.head_imu_topic} and '
            f'{self.trunk_imu_topic}, publishing {self.sickness_topic} at {self.publish_rate} '
            'Hz')
        self.startup.ready()

    def _declare(self) -> None:
        d, i = ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_INTEGER
        p = self.declare_parameter
        self.executor_kind = declare_executor(self)
        self.publish_rate = p('publish_rate', 2.0, parameter_descriptor(
            'Hz (steady clock): the models are stepped over the buffered samples and '
            'sickness_topic published this often', d, fmin=1.0, fmax=10.0)).value
        self.diagnostics_rate = p('diagnostics_rate', 1.0, parameter_descriptor(
            'Hz (steady clock), /diagnostics rate', d, fmin=0.01, fmax=10.0)).value
        self.dt = p('dt', 0.01, parameter_descriptor(
            's, SVC model step (published: 0.01); a whole number of ns', d, fmin=1e-4,
            fmax=1.0)).value
        self.buffer_size = p('buffer_size', 10000, parameter_descriptor(
            'samples kept per IMU between two timer calls (our choice: 50 s of 200 Hz ticks); '
            'when full the oldest is dropped (counted)', i, imin=10, imax=10_000_000)).value
        self.head_imu_topic = declare_topic(self, 'head_imu_topic', HEAD_IMU_TOPIC)
        self.trunk_imu_topic = declare_topic(self, 'trunk_imu_topic', TRUNK_IMU_TOPIC)
        self.sickness_topic = declare_topic(self, 'sickness_topic', SICKNESS_TOPIC)
        dt_ns = self.dt * 1e9
        if abs(dt_ns - round(dt_ns)) > 1e-3:
            raise ValueError(f'parameter dt: {self.dt} s is not a whole number of ns')

    # -- input (store only) --------------------------------------------------------------------

    def _on_imu(self, key: str, data: bytes) -> None:
        buf = self.buffers[key]
        if len(buf) == buf.maxlen:
            self.dropped[key] += 1     # deque(maxlen) drops the oldest
        buf.append(data)

    # -- model and outputs ---------------------------------------------------------------------

    def step_models(self) -> None:
        """Feed every buffered sample to its model and take the steps they complete."""
        for key in CHANNELS:
            buf, model = self.buffers[key], self.models[key]
            self.high_water[key] = max(self.high_water[key], len(buf))
            while buf:
                try:
                    stamp, f, omega = imu_from_cdr(buf.popleft())
                except MessageError as exc:
                    self.malformed[key] += 1
                    self.get_logger().warn(f'{key}: sample rejected: {exc}',
                                           throttle_duration_sec=THROTTLE)
                    continue
                model.feed(stamp, f, omega)
            model.update()

    def _on_timer(self) -> None:
        start = self.steady.now().nanoseconds
        self.step_models()
        times = [m.time_ns for m in self.models.values() if m.time_ns is not None]
        if times:
            statuses = [self._status(key) for key in CHANNELS]
            self.pub_sickness.publish(diagnostic_array(ns_to_stamp(min(times)), statuses))
        self.compute_ms = (self.steady.now().nanoseconds - start) / 1e6
        self.compute_max_ms = max(self.compute_max_ms, self.compute_ms)

    def _status(self, key: str) -> DiagnosticStatus:
        m = self.models[key]
        values = {'msi_percent': m.msi, 'msi_max_percent': m.msi_max, 'conflict': m.conflict,
                  'msdv_z': m.msdv_z, 'vomiting_percent': m.vomiting_percent}
        text = {k: f'{v:.9g}' for k, v in values.items()}
        text.update(time_ns=str(m.time_ns if m.time_ns is not None else -1),
                    steps=str(m.steps), samples=str(m.samples),
                    held_steps=str(m.held_steps))
        message = 'running' if m.steps else 'waiting for samples'
        return diagnostic_status(f'sickness: {key}', getattr(self, f'{key}_imu_topic'),
                                 DiagnosticStatus.OK, message, text)

    def cpu_share(self) -> float:
        """CPU time of this process since the node was built / wall time (steady), 0..n."""
        wall = (self.steady.now().nanoseconds - self._start_ns) / 1e9
        return (time.process_time() - self._cpu0) / wall if wall > 0 else math.nan

    def _on_diagnostics(self) -> None:
        values: Dict[str, object] = {}
        warnings = 0
        for key in CHANNELS:
            m = self.models[key]
            values.update({f'{key} samples': m.samples, f'{key} steps': m.steps,
                           f'{key} rejected': m.rejected + self.malformed[key],
                           f'{key} dropped': self.dropped[key],
                           f'{key} held_steps': m.held_steps,
                           f'{key} buffer_high_water': self.high_water[key],
                           f'{key} msi_percent': m.msi, f'{key} msdv_z': m.msdv_z})
            warnings += m.rejected + self.malformed[key] + self.dropped[key] + m.held_steps
        values.update({'compute_last_ms': self.compute_ms, 'compute_max_ms': self.compute_max_ms,
                       'cpu_share': self.cpu_share()})
        new, self._last_warnings = warnings - self._last_warnings, warnings
        message = 'running' if any(m.samples for m in self.models.values()) else \
            'waiting for IMU samples'
        status = diagnostic_status(f'{NODE_NAME}: sickness', NODE_NAME, level_for(0, new),
                                   message, values)
        stamp = ns_to_stamp(self.get_clock().now().nanoseconds)
        self.pub_diag.publish(diagnostic_array(stamp, [status]))

    def final_summary(self) -> List[str]:
        """One line per IMU: final and max MSI, MSDV_z, model time (after step_models)."""
        out = []
        for key in CHANNELS:
            m = self.models[key]
            t = m.steps * self.dt
            out.append(f'{key}: MSI {m.msi:.6g} % (max {m.msi_max:.6g} %), MSDV_z '
                       f'{m.msdv_z:.6g} m/s^1.5 over {t:.2f} s ({m.samples} samples, '
                       f'{m.rejected} rejected, {self.dropped[key]} dropped, {m.held_steps} '
                       'steps on a held sample)')
        return out


def main(args: Optional[List[str]] = None) -> None:
    """Run the sickness node; exit 0 (Ctrl-C, SIGTERM) or 2 (bad parameter)."""
    ros_init(NODE_NAME, args)
    node: Optional[SicknessNode] = None
    code = EXIT_OK
    try:
        try:
            node = SicknessNode()
        except (ValueError, ParameterException) as exc:
            rclpy.logging.get_logger(NODE_NAME).error(
                f'configuration error: {one_line(exc)}{parameter_source(args)}')
            code = EXIT_CONFIG
        if node is not None:
            spin(node, node.executor_kind)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.step_models()
            lines = node.final_summary()
            node.destroy_node()   # first: its rosout publisher is gone with the context
            logger = rclpy.logging.get_logger(NODE_NAME)
            for line in lines:
                logger.info(f'final {line}')
        rclpy.try_shutdown()
    if code != EXIT_OK:
        sys.exit(code)


if __name__ == '__main__':
    main()
