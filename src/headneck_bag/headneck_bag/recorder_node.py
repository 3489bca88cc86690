"""Recorder node: raw (CDR) subscriptions to the selected topics, written to a rosbag2 MCAP bag.

Wiring only; the bag format lives in :mod:`headneck_bag.bag`, the parameters and known topics
in :mod:`headneck_bag.recorder_parameters`. Subscription callbacks store the
received bytes with their receive time; a timer writes them to the bag, another flushes the open
chunk every ``flush_period`` s (what survives a SIGKILL), a third publishes /diagnostics
(messages, bytes, drops and matched publishers per topic). On SIGINT/SIGTERM the queue is
drained and the bag closed (summary, metadata.yaml) and a one-line summary per topic is printed.

Matching: Fast DDS matches a writer to a reader seconds after both appear in the ROS graph on a
loaded machine, and a volatile reader gets nothing published before. Each subscription counts
its matched publishers (``SubscriptionEventCallbacks(matched=...)`` events, and
``Subscription.get_publisher_count()`` polled by the discovery timer); once every topic of
``ready_topics`` has at least one matched publisher, the node publishes a latched
std_msgs/Header on ``ready_topic`` (stamp = the node clock then, frame_id ``recorder``), once.
The plant's start (``wait_for_recorder``) and the launcher wait for it, so tick 0 of every
per-tick topic is in the bag.

Executor (parameter ``executor``): ``events`` (default) = rclpy's EventsExecutor. Measured on
this 2-core machine in a 45 s real-time trial (py-spy): with the SingleThreadedExecutor the
recorder spent ~80 % of its CPU rebuilding the wait set of its 10 subscriptions and their
event handlers for every message, ~4 ms of CPU per 5 ms tick, i.e. it kept CPU 0 busy. In
rclpy 7.1.6 a raw subscription whose callback takes the message info fails under the
EventsExecutor (SystemError), so with ``events`` the callback takes the bytes only and the
publication-sequence gap count is not kept; ``message_lost`` events are counted with both,
and ``single`` keeps the gap count.

log_time = receive time on the node clock (sim time when use_sim_time is true, as
``ros2 bag record --use-sim-time``), publish_time = the message's leading stamp (header.stamp or
Clock.clock) where it has one, else the receive time. All times in ns.
"""

from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Deque, Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import QoSProfile

from std_msgs.msg import Header

from headneck_bag import bag
from headneck_bag.recorder_parameters import check_parameters, KNOWN_TYPES, PARAMETERS
from headneck_common.conventions import DIAGNOSTICS_TOPIC
from headneck_common.node import (
    declare_node_parameters, DIAGNOSTICS_QOS, run_closing_node, SAMPLES_QOS, START_QOS)


@dataclass
class TopicState:
    """Bookkeeping of one recorded topic (counts are messages, bytes are CDR payload bytes)."""

    name: str
    type: str = ''
    channel: Optional[int] = None
    stamped: bool = False
    received: int = 0
    written: int = 0
    bytes: int = 0
    lost_events: int = 0
    seq_gaps: int = 0
    last_seq: Optional[int] = None
    publishers: int = 0
    matched: int = 0
    first_matched_ns: Optional[int] = None
    subscription: Optional[object] = None
    offered: List[dict] = field(default_factory=list)


def _qos_to_dict(qos) -> dict:
    """rclpy QoSProfile of a publisher endpoint -> rosbag2 v9 offered QoS dict."""
    def name(policy) -> str:
        return policy.name.lower()
    return bag.qos_dict(reliability=name(qos.reliability), durability=name(qos.durability),
                        history=name(qos.history), depth=int(qos.depth))


class RecorderNode(Node):
    """Record the topics of parameter ``topics`` into the bag directory ``output``."""

    def __init__(self) -> None:
        super().__init__('recorder')
        p = check_parameters(declare_node_parameters(self, PARAMETERS))
        self.executor_kind = p['executor_kind']
        self.sequence_gaps = self.executor_kind != 'events'
        """Count publication-sequence gaps (needs the message info: ``single`` only)."""
        self.output: str = p['output']
        topics: List[str] = p['topics']
        types: List[str] = p['types']
        self.ready_topics: List[str] = p['ready_topics']
        self.writer = bag.BagWriter(self.output, chunk_bytes=p['chunk_bytes'],
                                    compression=p['compression'])
        self.depth = p['depth']
        self.topics: Dict[str, TopicState] = {}
        for i, name in enumerate(topics):
            self.topics[name] = TopicState(name)
            given = types[i] or KNOWN_TYPES.get(name, '')
            if given:
                self._subscribe(self.topics[name], bag.full_type(given))
        self.ready_ns: Optional[int] = None
        self._start_ns = Clock(clock_type=ClockType.STEADY_TIME).now().nanoseconds
        self.queue: Deque[Tuple[TopicState, int, bytes]] = deque()
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                              DIAGNOSTICS_QOS)
        self.pub_ready = self.create_publisher(Header, p['ready_topic'], START_QOS)
        # housekeeping on the steady clock: with use_sim_time the node clock stands still
        # until the first /clock, which the plant publishes only once we are matched
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p['write_period'], self._write_pending, clock=steady)
        self.create_timer(p['flush_period'], self._flush, clock=steady)
        self.create_timer(p['diagnostics_period'], self._diagnostics, clock=steady)
        self.create_timer(p['discovery_period'], self._discover, clock=steady)
        self.get_logger().info(f'recording {len(topics)} topics to {self.output} '
                               f'(executor {self.executor_kind})')

    # -- subscriptions ----------------------------------------------------------------------
    def _subscribe(self, st: TopicState, type_name: str) -> None:
        st.type = type_name
        st.stamped = bag.has_leading_stamp(type_name)
        qos = QoSProfile(history=SAMPLES_QOS.history, depth=self.depth,
                         reliability=SAMPLES_QOS.reliability, durability=SAMPLES_QOS.durability)
        events = SubscriptionEventCallbacks(message_lost=self._lost_cb(st),
                                            matched=self._matched_cb(st))
        st.subscription = self.create_subscription(
            bag.message_class(type_name), st.name, self._message_cb(st), qos, raw=True,
            event_callbacks=events)

    def _message_cb(self, st: TopicState) -> Callable[..., None]:
        clock = self.get_clock()
        queue = None

        def callback(data: bytes) -> None:
            nonlocal queue
            if queue is None:
                queue = self.queue
            # store only; the write timer serializes into the bag
            queue.append((st, clock.now().nanoseconds, data))
            st.received += 1

        def callback_with_info(data: bytes, info: dict) -> None:
            callback(data)
            seq = info.get('publication_sequence_number') if isinstance(info, dict) else None
            if st.publishers == 1 and isinstance(seq, int) and seq < (1 << 63):
                if st.last_seq is not None and seq > st.last_seq + 1:
                    st.seq_gaps += seq - st.last_seq - 1
                st.last_seq = seq
        return callback_with_info if self.sequence_gaps else callback

    def _lost_cb(self, st: TopicState) -> Callable[[object], None]:
        def callback(status) -> None:
            st.lost_events += int(getattr(status, 'total_count_change', 1))
        return callback

    def _matched_cb(self, st: TopicState) -> Callable[[object], None]:
        clock = Clock(clock_type=ClockType.STEADY_TIME)

        def callback(status) -> None:
            # store only; the discovery timer decides readiness
            st.matched = int(status.current_count)
            if st.matched > 0 and st.first_matched_ns is None:
                st.first_matched_ns = clock.now().nanoseconds
        return callback

    def _check_ready(self) -> None:
        """Refresh the matched-publisher counts; publish ready_topic once all are matched."""
        now = Clock(clock_type=ClockType.STEADY_TIME).now().nanoseconds
        for st in self.topics.values():
            if st.subscription is not None:
                st.matched = st.subscription.get_publisher_count()
                if st.matched > 0 and st.first_matched_ns is None:
                    st.first_matched_ns = now
        if self.ready_ns is not None:
            return
        if all(self.topics[t].matched > 0 for t in self.ready_topics):
            self.ready_ns = now
            self.pub_ready.publish(Header(stamp=self.get_clock().now().to_msg(),
                                          frame_id='recorder'))
            self.get_logger().info(
                f'ready: {len(self.ready_topics)} topic(s) matched after '
                f'{(now - self._start_ns) / 1e9:.2f} s')

    def _discover(self) -> None:
        self._check_ready()
        for st in self.topics.values():
            infos = self.get_publishers_info_by_topic(st.name)
            st.publishers = len(infos)
            if infos:
                st.offered = [_qos_to_dict(i.qos_profile) for i in infos]
            if st.subscription is None and infos:
                types = sorted({i.topic_type for i in infos})
                if len(types) != 1:
                    self.get_logger().error(f'{st.name}: publishers disagree on type {types}; '
                                            'not recorded')
                    continue
                self._subscribe(st, bag.full_type(types[0]))
                self.get_logger().info(f'{st.name}: discovered type {st.type}')

    # -- writing ----------------------------------------------------------------------------
    def _write_pending(self) -> None:
        w = self.writer
        while self.queue:
            st, recv_ns, data = self.queue.popleft()
            if st.channel is None:
                offered = st.offered or [bag.qos_dict()]
                st.channel = w.add_topic(bag.TopicInfo(st.name, st.type, offered))
            stamp = bag.leading_stamp_ns(data) if st.stamped else None
            w.write(st.channel, data, recv_ns, stamp)
            st.written += 1
            st.bytes += len(data)

    def _flush(self) -> None:
        self._write_pending()
        self.writer.flush()

    def _diagnostics(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        drops = sum(s.lost_events + s.seq_gaps for s in self.topics.values())
        st = DiagnosticStatus(name='recorder', hardware_id=self.output,
                              level=DiagnosticStatus.WARN if drops else DiagnosticStatus.OK,
                              message=f'{drops} dropped' if drops else 'recording')
        values = []
        for s in self.topics.values():
            values += [KeyValue(key=f'{s.name} messages', value=str(s.written)),
                       KeyValue(key=f'{s.name} bytes', value=str(s.bytes)),
                       KeyValue(key=f'{s.name} drops', value=str(s.lost_events + s.seq_gaps)),
                       KeyValue(key=f'{s.name} matched_publishers', value=str(s.matched))]
        values.append(KeyValue(key='queued', value=str(len(self.queue))))
        values.append(KeyValue(key='ready', value=str(self.ready_ns is not None).lower()))
        st.values = values
        msg.status = [st]
        self.pub_diag.publish(msg)

    def close(self) -> None:
        """Drain the queue, close the bag and print one summary line per topic."""
        if self.writer.closed:
            return
        self._write_pending()
        self.writer.close()
        total = 0
        for s in self.topics.values():
            total += s.written
            print(f'[recorder] {s.name}: received {s.received} written {s.written} '
                  f'bytes {s.bytes} drops {s.lost_events + s.seq_gaps}', flush=True)
        print(f'[recorder] closed {self.output}: {total} messages', flush=True)


def main(args: Optional[List[str]] = None) -> None:
    """Entry point (``ros2 run headneck_bag recorder_node --ros-args -p output:=DIR``); exit 2
    on a bad parameter or parameter file (one line on stderr)."""
    run_closing_node('recorder', RecorderNode,
                     [((ValueError, ParameterException, bag.BagError), '')], args)


if __name__ == '__main__':
    main()
