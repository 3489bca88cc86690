"""ROS helpers shared by every node: QoS profiles, parameter descriptors, the executor and
main loop.

Message packing is in :mod:`headneck_common.messages`, the in-process real-time set-up in
:mod:`headneck_common.realtime`; both are re-exported here for the nodes. No dynamics.
"""

from dataclasses import dataclass
import signal
import sys
import threading
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import rclpy
from rcl_interfaces.msg import (
    FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType)
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from headneck_common.realtime import prepare_for_ticks, realtime_setup
from headneck_common.user_input import EXIT_BAD_INPUT, load_yaml, one_line, UserInputError

DATA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
"""Per-tick data (states, commands, perturbations): a lost sample is a wrong trial, so reliable;
depth 10 = 50 ms of slack for a slow subscriber; volatile because stale ticks are useless."""

PUBLISHER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
"""Writers of per-tick data and /clock: as DATA_QOS, but a 1000-sample (5 s) writer history.
A reliable Fast DDS writer whose history is full of samples some reader has not acknowledged
yet blocks in publish() (up to its max_blocking_time, 100 ms, per sample). Readers acknowledge
when the writer's heartbeat asks (Fast DDS default every 3 s; config/fastdds_profiles.xml
makes it 100 ms for a trial's nodes), so with depth 10 the plant's publish stalled twice for
335 ms in a real-time trial and the head fell. Readers keep their own depth (the MPC's
real-time state queue is 10 deep)."""

POLICY_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
"""The MPC's policy (writer and reader): only the newest matters and a lost one costs little
(the plant keeps the previous, still valid for its remaining steps); best effort and depth 1,
so publishing it never blocks and no writer history of 29 KB samples (25 steps) builds up.
Not recorded (the recorder's readers are reliable); the bag's /headneck/tick_status shows
which ticks applied it."""

CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
"""/clock in lockstep: every tick must arrive (reliable), as the nodes advance on it."""

START_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Plant start (one message): latched (transient local) so that a late or just-matched
subscriber still gets it (no dependence on the first sample after matching surviving)."""

DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
"""1 Hz status: reliable like the ROS diagnostics aggregator expects; depth 10 = 10 s."""

SAMPLES_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
"""Readers that must see every sample of a per-tick topic while running at low priority off
the tick CPU (the recorder's subscriptions, whose depth is its ``depth`` parameter, and the
sickness node's IMU readers): reliable so nothing is lost, 1000 deep (5 s of 200 Hz ticks of
slack for a write timer, our choice), volatile like the writers (PUBLISHER_QOS)."""


def parameter_descriptor(description: str, ptype: int, read_only: bool = True,
                         fmin: Optional[float] = None, fmax: Optional[float] = None,
                         imin: Optional[int] = None, imax: Optional[int] = None
                         ) -> ParameterDescriptor:
    """A ParameterDescriptor with type, description, read-only flag and optional range."""
    desc = ParameterDescriptor(description=description, type=ptype, read_only=read_only)
    if fmin is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=fmin, to_value=fmax,
                                                        step=0.0)]
    if imin is not None:
        desc.integer_range = [IntegerRange(from_value=imin, to_value=imax, step=1)]
    return desc


PARAMETER_KINDS: Dict[str, int] = {
    'string': ParameterType.PARAMETER_STRING, 'double': ParameterType.PARAMETER_DOUBLE,
    'integer': ParameterType.PARAMETER_INTEGER, 'bool': ParameterType.PARAMETER_BOOL,
    'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
    'string_array': ParameterType.PARAMETER_STRING_ARRAY}
"""``ParameterSpec.kind`` -> rcl_interfaces ParameterType."""


@dataclass(frozen=True)
class ParameterSpec:
    """A read-only node parameter: name, default, description (with its unit and where the
    value comes from), kind (a key of PARAMETER_KINDS) and optional range (fmin..fmax for
    doubles, imin..imax for integers)."""

    name: str
    default: Any
    description: str
    kind: str
    fmin: Optional[float] = None
    fmax: Optional[float] = None
    imin: Optional[int] = None
    imax: Optional[int] = None


def declare_parameters(node, specs: Sequence[ParameterSpec]) -> Dict[str, Any]:
    """Declare every parameter of ``specs`` on ``node``, in order; their values by name."""
    return {spec.name: node.declare_parameter(spec.name, spec.default, parameter_descriptor(
        spec.description, PARAMETER_KINDS[spec.kind], fmin=spec.fmin, fmax=spec.fmax,
        imin=spec.imin, imax=spec.imax)).value for spec in specs}


EXECUTORS = ('events', 'single')
"""Executor kinds of the ``executor`` parameter. ``events``: rclpy.experimental.EventsExecutor
(rclpy >= 7.1 on Jazzy; a C++ event queue, no wait-set rebuild per callback); measured on the
2-core machine, 15 s real-time trial with recording: deadline misses 23.6 % with
SingleThreadedExecutor, 0.2 % with it (docs/performance.md). It supports timers and
subscriptions but not guard conditions, so no node here uses guard conditions. ``single``:
SingleThreadedExecutor, the fallback."""


def declare_executor(node) -> str:
    """Declare the read-only ``executor`` parameter (one of EXECUTORS, default events)."""
    kind = node.declare_parameter('executor', EXECUTORS[0], parameter_descriptor(
        'executor spinning this node: events (rclpy.experimental.EventsExecutor, low '
        'per-callback overhead) | single (SingleThreadedExecutor)',
        ParameterType.PARAMETER_STRING)).value
    if kind not in EXECUTORS:
        raise ValueError(f'parameter executor: {kind!r}, expected one of {EXECUTORS}')
    return kind


def make_executor(kind: str) -> Executor:
    """An executor of kind ``kind`` (see EXECUTORS) on the default context."""
    if kind == 'events':
        return EventsExecutor()
    return SingleThreadedExecutor()


SPIN_TIMEOUT = 0.1
"""s, our choice: executor spin_once timeout in :func:`spin` (only bounds how fast Ctrl-C or
``done`` is noticed)."""


def params_files(args: Optional[Sequence[str]] = None) -> List[str]:
    """The ``--params-file`` paths of a node's command line (``args``, default sys.argv)."""
    argv = list(sys.argv if args is None else args)
    return [argv[i + 1] for i in range(len(argv) - 1) if argv[i] == '--params-file']


def parameter_source(args: Optional[Sequence[str]] = None) -> str:
    """`` (parameter file(s) A, B)`` for a configuration error message, '' without files."""
    files = params_files(args)
    return f' (parameter file {", ".join(files)})' if files else ''


def ros_init(prog: str, args: Optional[List[str]] = None) -> None:
    """``rclpy.init(args=args)`` of node ``prog`` with the stop signals handled here
    (:func:`_on_stop_signal`), after checking that each ``--params-file``
    is readable YAML holding a mapping: rcl's own parse error is a traceback (and a scalar file
    is silently ignored); this is exit 2
    (:data:`~headneck_common.user_input.EXIT_BAD_INPUT`) with one line on stderr naming the
    file and the line."""
    for path in params_files(args):
        try:
            if not isinstance(load_yaml(path), dict):    # rcl ignores a scalar file
                raise UserInputError(f'{path}: expected a mapping of node names to '
                                     '"ros__parameters"')
        except UserInputError as exc:
            print(f'{prog}: {one_line(exc)}', file=sys.stderr, flush=True)
            raise SystemExit(EXIT_BAD_INPUT) from None
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    _STOP.clear()
    _SPINNING.clear()
    for signum in STOP_SIGNALS:
        signal.signal(signum, _on_stop_signal)


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""Signals that end a node's run (:func:`ros_init` installs :func:`_on_stop_signal`)."""
_STOP = threading.Event()
_SPINNING = threading.Event()


def _on_stop_signal(signum: int, frame) -> None:
    """The first SIGINT or SIGTERM: ask the spin loop to end (:func:`stop_requested`); rclpy
    keeps running until the node is destroyed. A second one takes the default action
    (KeyboardInterrupt, or the end of the process). Before the node spins (while it is built)
    the first one raises KeyboardInterrupt at once, as Python's default handler does.

    Why not rclpy's own handler: it shuts the context down from the signal while the
    EventsExecutor goes on running the callbacks it has queued, which then publish into the
    invalid context (``RCLError: publisher's context is invalid``) or fail inside the executor
    (``RuntimeError: Unable to convert call argument '0'``): a node stopped with SIGINT exited
    with code 1 and a traceback (10 of 25 stops of a 1 kHz subscriber that publishes in its
    callback, 0 of 25 with this handler; test_stop_signal.py)."""
    _STOP.set()
    signal.signal(signum, signal.default_int_handler if signum == signal.SIGINT
                  else signal.SIG_DFL)
    if not _SPINNING.is_set():
        raise KeyboardInterrupt   # still building the node: stop now (run_node catches it)


def stop_requested() -> bool:
    """A stop signal arrived since :func:`ros_init` (the spin loops end at the next turn)."""
    return _STOP.is_set()


def spin(node, kind: str, done: Callable[[], bool] = lambda: False) -> None:
    """The nodes' main loop: :func:`prepare_for_ticks` and :func:`realtime_setup`, then spin
    ``node`` on one executor of ``kind`` (kept for the whole run) until rclpy shuts down, a
    stop signal arrives (:func:`stop_requested`) or ``done()`` is true."""
    prepare_for_ticks()
    for line in realtime_setup():
        node.get_logger().warning(line)
    executor = make_executor(kind)
    executor.add_node(node)
    _SPINNING.set()
    while rclpy.ok() and not stop_requested() and not done():
        executor.spin_once(timeout_sec=SPIN_TIMEOUT)


class ThrottledWarnings:
    """Warnings of a node, each key at most once per ``period`` s: one child logger per key,
    since rclpy throttles per logger object and call site (one logger would let one key's
    warnings hide another's)."""

    def __init__(self, logger, period: float = 1.0) -> None:
        self.logger = logger
        self.period = period
        self._loggers: Dict[str, Any] = {}

    def warn(self, key: str, text: str) -> None:
        """Warn ``text`` under ``key`` (a logger name: letters, digits, underscores)."""
        if key not in self._loggers:
            self._loggers[key] = self.logger.get_child(key)
        self._loggers[key].warn(text, throttle_duration_sec=self.period)


EXIT_CONFIG = 2
"""Exit code of a node whose parameters or files are bad (run_node)."""


def declare_node_parameters(node, specs: Sequence[ParameterSpec],
                            topics: Sequence[Tuple[str, str]] = ()) -> Dict[str, Any]:
    """A node's parameters: ``specs`` (:func:`declare_parameters`), the ``executor``
    parameter (:func:`declare_executor`, value under ``executor_kind``) and the topic
    parameters ``topics`` ((parameter, default topic) pairs, :func:`declare_topic`); values
    by name."""
    values = declare_parameters(node, specs)
    values['executor_kind'] = declare_executor(node)
    values.update((key, declare_topic(node, key, default)) for key, default in topics)
    return values


def run_node(make_node: Callable[[], Any], name: str, config_errors: Tuple[type, ...],
             args: Optional[Sequence[str]] = None, on_exit: Optional[Callable[[Any], None]] = None,
             close: Optional[Callable[[Any], None]] = None) -> int:
    """The main() of a node with ``executor_kind`` and ``exit_code`` (None while running):
    rclpy.init, build it (an exception of ``config_errors``: an error log naming the cause
    and EXIT_CONFIG), :func:`spin` until its ``exit_code`` is set (then ``on_exit(node)``),
    and on the way out (also Ctrl-C) ``close(node)``, destroy it and shut rclpy down.
    Returns the exit code (0 after Ctrl-C); a parameter file that is not readable YAML: exit
    2 before rclpy starts (:func:`ros_init`)."""
    ros_init(name, None if args is None else list(args))
    node = None
    code = 0
    try:
        try:
            node = make_node()
        except config_errors as exc:
            # Reported as an error log and as the exit code (a bad parameter or file).
            rclpy.logging.get_logger(name).error(f'configuration error: {exc}')
            code = EXIT_CONFIG
        if node is not None:
            spin(node, node.executor_kind, done=lambda: node.exit_code is not None)
            if node.exit_code is not None:
                code = node.exit_code
                if on_exit is not None:
                    on_exit(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if close is not None:
                close(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def run_closing_node(prog: str, make_node: Callable[[], Any],
                     errors: Sequence[Tuple[Tuple[type, ...], str]],
                     args: Optional[List[str]] = None) -> None:
    """The main() of a node with ``executor_kind`` and ``close()`` (the recorder, the live
    view): :func:`ros_init` (a bad parameter file: exit 2), build it, :func:`spin` until
    Ctrl-C or shutdown, then ``close()``, destroy it and shut rclpy down. An exception in
    ``errors`` (pairs of exception types and a message prefix) prints ``[prog] error:
    <prefix><one line><parameter file>`` on stderr and exits 2."""
    ros_init(prog, args)
    node = None
    code = 0
    try:
        node = make_node()
        spin(node, node.executor_kind)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except tuple(t for types, _ in errors for t in types) as exc:
        prefix = next(text for types, text in errors if isinstance(exc, types))
        print(f'[{prog}] error: {prefix}{one_line(exc)}{parameter_source(args)}',
              file=sys.stderr, flush=True)
        code = EXIT_BAD_INPUT
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    if code:
        sys.exit(code)


def declare_topic(node, key: str, default: str) -> str:
    """Declare the read-only string parameter ``key`` holding a topic name; reject empty."""
    name = node.declare_parameter(key, default, parameter_descriptor(
        f'topic name (default {default})', ParameterType.PARAMETER_STRING)).value
    if not name:
        raise ValueError(f'parameter {key}: empty topic name')
    return name
