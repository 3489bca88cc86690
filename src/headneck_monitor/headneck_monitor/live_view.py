"""live_view node: the trial's topics served to Foxglove over its WebSocket protocol.

Wiring only; channels, schemas, /tf and the drop-and-count queue are
:mod:`headneck_bag.live_bridge`'s. Like the recorder, the node subscribes raw (CDR bytes, no
deserialization) to each topic of parameter ``topics`` (types: the docs/interfaces.md ones,
else from the graph), and serves them at ``ws://<host>:<port>`` (subprotocol
``foxglove.sdk.v1``) as foxglove_bridge would, plus ``/tf`` from the plant's poses.

Never slowing the tick:

- QoS: best effort (``LIVE_QOS``). A reliable Fast DDS writer blocks in publish() once its
  history is full of samples a reliable reader has not acknowledged (docs/interfaces.md
  "QoS"); a best-effort reader is never waited for, so a starved live view loses samples
  (``message_lost`` events, counted as ``lost``) instead of holding the plant.
- Callbacks only append to a bounded :class:`~headneck_bag.live_bridge.DropQueue` (full: the
  oldest entry is dropped and counted as ``dropped``), and only for topics a client watches
  (or their /tf); a steady-clock timer hands the queue to the SDK every ``forward_period`` s.
  The SDK buffers ``backlog`` messages per client and drops
  that client's oldest when it reads too slowly; a client's going away changes nothing here.
- The launcher (``--live``) runs it at nice 10 on the non-tick CPU (``stack.live``).

/diagnostics (1 Hz, status ``live_view``): per topic ``forwarded``, ``dropped``, ``lost``;
``clients``, ``subscriptions``, ``queued``, ``queue_high_water``, ``tf_sent``, ``tf_errors``.
log_time of each served message = receive time on the node clock (ns).

Exit codes: 0 on SIGINT/SIGTERM, 2 bad parameter or the port cannot be opened.
"""

import threading
from typing import Callable, Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from headneck_bag import bag, live_bridge
from headneck_bag.recorder_parameters import DEFAULT_TOPICS, KNOWN_TYPES, topic_types
from headneck_common.conventions import DIAGNOSTICS_TOPIC
from headneck_common.node import (
    declare_node_parameters, DIAGNOSTICS_QOS, ParameterSpec, run_closing_node)

LIVE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)
"""Best effort: the publishers never wait for the viewer (see the module docstring); depth 50
= 0.25 s of a 200 Hz topic (our choice), volatile (a viewer wants what happens now)."""
STATUS_NAME = 'live_view'

PARAMETERS = (
    ParameterSpec('host', live_bridge.DEFAULT_HOST, 'address the WebSocket server binds to '
                  '(127.0.0.1: this machine only)', 'string'),
    ParameterSpec('port', live_bridge.DEFAULT_PORT, 'TCP port of the WebSocket server (0 = any '
                  'free port)', 'integer', imin=0, imax=live_bridge.MAX_PORT),
    ParameterSpec('topics', list(DEFAULT_TOPICS), 'absolute topic names to serve',
                  'string_array'),
    ParameterSpec('types', [''], 'pkg/msg/Type per topic, or [""]: the docs/interfaces.md type '
                  'for known topics, "" = from the graph once a publisher exists', 'string_array'),
    ParameterSpec('tf', True, 'serve /tf (tf2_msgs/TFMessage) from /trunk/odom and '
                  '/headneck/head_pose', 'bool'),
    ParameterSpec('queue', live_bridge.DEFAULT_QUEUE, 'hand-over queue entries (full: the '
                  'oldest is dropped and counted)', 'integer', imin=1, imax=1_000_000),
    ParameterSpec('backlog', live_bridge.DEFAULT_BACKLOG, 'messages buffered per client before '
                  'its oldest are dropped (SDK)', 'integer', imin=1, imax=1_000_000),
    ParameterSpec('depth', LIVE_QOS.depth, 'subscription queue depth (messages)', 'integer',
                  imin=1, imax=100000),
    ParameterSpec('forward_period', 0.01, 'period of the timer handing the queue to the server '
                  '(s); our choice', 'double', fmin=0.001, fmax=60.0),
    ParameterSpec('diagnostics_period', 1.0, 'period of /diagnostics (s), 1 Hz as the contract '
                  'says', 'double', fmin=0.001, fmax=60.0),
    ParameterSpec('discovery_period', 0.5, 'period of the graph query for topics of unknown '
                  'type (s); our choice', 'double', fmin=0.001, fmax=60.0),
)
"""The live view's read-only parameters (units in the descriptions)."""


class LiveViewNode(Node):
    """Serve the topics of parameter ``topics`` on a Foxglove WebSocket server."""

    def __init__(self) -> None:
        super().__init__('live_view')
        p = declare_node_parameters(self, PARAMETERS)
        self.executor_kind = p['executor_kind']
        topics: List[str] = list(p['topics'])
        types = topic_types(topics, list(p['types']))
        self.queue = live_bridge.DropQueue(p['queue'])
        self.lost: Dict[str, int] = {}
        self.pending: Dict[str, None] = {}
        """Topics whose type is not known yet (discovered from the graph)."""
        self.subs: Dict[str, object] = {}
        self.server = live_bridge.LiveServer(
            [], live_bridge.ServerSettings(host=p['host'], port=p['port'],
                                           backlog=p['backlog']))
        self.tf = p['tf']
        for i, name in enumerate(topics):
            given = types[i] or KNOWN_TYPES.get(name, '')
            if given:
                self._subscribe(name, given)
            else:
                self.pending[name] = None
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                              DIAGNOSTICS_QOS)
        # housekeeping on the steady clock (with sim time the node clock waits for /clock)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p['forward_period'], self._forward, clock=steady)
        self.create_timer(p['diagnostics_period'], self._diagnostics, clock=steady)
        if self.pending:
            self.create_timer(p['discovery_period'], self._discover, clock=steady)
        print(f'[live_view] serving {len(topics)} topics at {self.server.url} '
              f'(Foxglove: Open connection > Foxglove WebSocket)', flush=True)

    def _subscribe(self, name: str, type_name: str) -> None:
        full = bag.full_type(type_name)
        for spec in live_bridge.channels_for(name, full, self.tf):
            self.server.add_channel(spec)
        qos = QoSProfile(history=LIVE_QOS.history, depth=self.get_parameter('depth').value,
                         reliability=LIVE_QOS.reliability, durability=LIVE_QOS.durability)
        self.lost[name] = 0
        events = SubscriptionEventCallbacks(message_lost=self._lost_cb(name))
        self.subs[name] = self.create_subscription(
            bag.message_class(full), name, self._message_cb(name), qos, raw=True,
            event_callbacks=events)

    def _message_cb(self, name: str) -> Callable[[bytes], None]:
        clock = self.get_clock()
        put = self.queue.put
        wanted = self.server.wanted

        def callback(data: bytes) -> None:
            if wanted(name):    # a client watches it (or its /tf): store; the timer forwards
                put(name, clock.now().nanoseconds, data)
        return callback

    def _lost_cb(self, name: str) -> Callable[[object], None]:
        def callback(status) -> None:
            self.lost[name] += int(getattr(status, 'total_count_change', 1))
        return callback

    def _forward(self) -> None:
        log = self.server.log
        for topic, log_ns, data in self.queue.drain():
            log(topic, log_ns, data)

    def _discover(self) -> None:
        for name in list(self.pending):
            infos = self.get_publishers_info_by_topic(name)
            types = sorted({i.topic_type for i in infos})
            if len(types) > 1:
                self.get_logger().error(f'{name}: publishers disagree on type {types}; '
                                        'not served')
                self.pending.pop(name)
            elif types:
                self.pending.pop(name)
                self._subscribe(name, types[0])
                self.get_logger().info(f'{name}: discovered type {types[0]}')

    def _diagnostics(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        values = live_bridge.diagnostic_values(self.server, self.queue, self.lost)
        dropped = self.queue.total_dropped + sum(self.lost.values())
        st = DiagnosticStatus(name=STATUS_NAME, hardware_id=self.server.url,
                              level=DiagnosticStatus.WARN if dropped else DiagnosticStatus.OK,
                              message=(f'{dropped} dropped or lost' if dropped else
                                       f'{self.server.clients()} client(s)'))
        st.values = [KeyValue(key=k, value=v) for k, v in values]
        msg.status = [st]
        self.pub_diag.publish(msg)

    def close(self) -> None:
        """Stop the server (bounded: a stop stuck on a client that never reads must not keep
        the node from exiting before the launcher's SIGKILL); one summary line."""
        stopper = threading.Thread(target=self.server.stop, name='live.stop', daemon=True)
        stopper.start()
        stopper.join(STOP_TIMEOUT)
        if stopper.is_alive():
            print(f'[live_view] the server did not stop within {STOP_TIMEOUT:g} s; exiting '
                  'anyway', flush=True)
        total = sum(s.forwarded for s in self.server.stats.values())
        print(f'[live_view] stopped: {total} messages forwarded, {self.queue.total_dropped} '
              f'dropped, {sum(self.lost.values())} lost, {self.server.clients_seen()} '
              'client(s) seen', flush=True)


STOP_TIMEOUT = 2.0
"""s, our choice: the longest the server's stop may take at shutdown (the launcher sends
SIGTERM, then SIGKILL after its own wait)."""


def main(args: Optional[List[str]] = None) -> None:
    """Entry point ``live_view`` (``--ros-args -p port:=8765 -p topics:=[...]``)."""
    run_closing_node('live_view', LiveViewNode,
                     [((ValueError, ParameterException, bag.BagError), ''),
                      ((RuntimeError,), 'cannot serve: ')],   # the SDK's bind error
                     args)


if __name__ == '__main__':
    main()
