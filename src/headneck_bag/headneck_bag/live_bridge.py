"""Live view core (ROS-free): ROS 2 topics served over the Foxglove WebSocket protocol.

What a Foxglove client sees is what ``foxglove_bridge`` serves for a ROS 2 graph: one channel
per topic, named as the topic, message encoding ``cdr`` (the bytes as on the DDS wire), schema
name ``pkg/msg/Type``, schema encoding ``ros2msg`` and schema text = the concatenated .msg
definitions as rosbag2 writes them into MCAP (:func:`headneck_bag.bag.message_definition`, the
recorder's), so ``config/foxglove_layout.json`` works the same live and on a bag.

Added for Foxglove's 3D panel: ``/tf`` (``tf2_msgs/msg/TFMessage``) with ``world -> trunk``
from each ``/trunk/odom`` and ``trunk -> head`` from each ``/headneck/head_pose``, built by
:mod:`headneck_bag.live_tf` (whose names are re-exported here). The plant's
``/headneck/markers`` (frame ``trunk``) then move with the trunk in the ``world`` frame.

Pieces:

- :func:`channel_table`: the channels (topic, type, schema) for a topic -> type map.
- :class:`DropQueue`: bounded hand-over from the ROS callbacks to the forwarder; when full
  the OLDEST entry is dropped and counted per topic (a viewer wants the newest data; nothing
  ever waits).
- :class:`LiveServer`: the foxglove-sdk WebSocket server (subprotocol ``foxglove.sdk.v1``)
  with one channel per table entry, forwarding counters and the clients' subscriptions. The
  SDK keeps a per-client backlog (``backlog`` messages); a client that reads too slowly loses
  its oldest queued data messages there (the SDK drops them, it never blocks ``log``), so a
  slow or vanished client changes nothing for the sender.
- :func:`diagnostic_values`: the live view's /diagnostics.

Units: times are integer ns.
"""

from collections import deque
from dataclasses import dataclass, field
import threading
from typing import Callable, Deque, Dict, List, Mapping, Optional, Sequence, Tuple

from headneck_bag import bag
from headneck_bag.live_tf import (  # noqa: F401 (the /tf names, re-exported)
    CdrError, CdrReader, CdrWriter, encode_tf_message, HEAD_FRAME, odometry_transform,
    pose_stamped_transform, TF_ROOT_DEFINITION, TF_TOPIC, TF_TYPE, tf_definition, TfBuilder,
    Transform)
from headneck_common.conventions import HEAD_POSE_TOPIC, ODOM_TOPIC

DEFAULT_HOST = '127.0.0.1'
DEFAULT_PORT = 8765
"""Foxglove's default WebSocket port (what foxglove_bridge and the SDK use)."""
MAX_PORT = 65535
SUBPROTOCOL = 'foxglove.sdk.v1'
"""The WebSocket subprotocol of foxglove-sdk's server (wire format = foxglove.websocket.v1)."""
MESSAGE_ENCODING = 'cdr'
SCHEMA_ENCODING = 'ros2msg'

DEFAULT_QUEUE = 4000
"""Entries of the hand-over queue (our choice: 2 s of the ~2000 messages/s of a trial); the
forwarder drains it every few ms, so it fills only when the bridge gets no CPU."""
SDK_LOG_LEVEL = 'WARNING'
"""Level of foxglove-sdk's log records passed to Python logging (ours: warnings only)."""
DEFAULT_BACKLOG = 1024
"""Messages buffered per client by the SDK before its oldest are dropped (the SDK default;
~0.5 s of a trial's traffic)."""


# ---------------------------------------------------------------------------------------------
# Channels
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ChannelSpec:
    """One served channel: what a client gets in ``advertise``.

    Attributes:
        topic: ROS topic name (absolute).
        type: ``pkg/msg/Type`` (the schema name).
        schema: ros2msg schema text (root definition, then nested ones).
        encoding: message encoding (``cdr``).
        schema_encoding: ``ros2msg``.
    """

    topic: str
    type: str
    schema: str
    encoding: str = MESSAGE_ENCODING
    schema_encoding: str = SCHEMA_ENCODING


def channels_for(topic: str, type_name: str, tf: bool = True,
                 definition: Callable[[str], str] = bag.message_definition
                 ) -> List[ChannelSpec]:
    """The channel of one topic (``pkg/msg/Type`` or ``pkg/Type``), followed by ``/tf`` when
    ``tf`` and the topic is the odometry or head pose one. BagError (naming the type) for a
    type whose definition is not installed."""
    if not topic.startswith('/'):
        raise bag.BagError(f'topic {topic!r}: not an absolute topic name')
    full = bag.full_type(type_name)
    out = [ChannelSpec(topic, full, definition(full))]
    if tf and topic in (ODOM_TOPIC, HEAD_POSE_TOPIC):
        out.append(ChannelSpec(TF_TOPIC, TF_TYPE, tf_definition()))
    return out


def channel_table(types: Mapping[str, str], tf: bool = True,
                  definition: Callable[[str], str] = bag.message_definition
                  ) -> List[ChannelSpec]:
    """The channels for ``types`` (topic -> type), in order, ``/tf`` once after the first
    topic that gives it (see :func:`channels_for`); a recorded ``/tf`` topic wins."""
    out: List[ChannelSpec] = []
    for topic, type_name in types.items():
        for spec in channels_for(topic, type_name, tf and TF_TOPIC not in types, definition):
            if spec.topic not in {c.topic for c in out}:
                out.append(spec)
    return out


# ---------------------------------------------------------------------------------------------
# Drop-and-count hand-over queue
# ---------------------------------------------------------------------------------------------

Entry = Tuple[str, int, bytes]
"""(topic, log time ns, CDR payload)."""


class DropQueue:
    """Bounded FIFO of entries; ``put`` never blocks: when full it drops the oldest entry and
    counts it against that entry's topic. Thread-safe (the ROS callbacks put, a forwarder
    drains)."""

    def __init__(self, capacity: int = DEFAULT_QUEUE) -> None:
        if capacity < 1:
            raise ValueError(f'queue capacity {capacity}: must be >= 1')
        self.capacity = int(capacity)
        self._items: Deque[Entry] = deque()
        self._lock = threading.Lock()
        self.dropped: Dict[str, int] = {}
        """Topic -> entries dropped (oldest-first) because the queue was full."""
        self.high_water = 0
        """Largest length seen (entries)."""

    def put(self, topic: str, log_ns: int, data: bytes) -> bool:
        """Append; False if an older entry had to be dropped to make room."""
        with self._lock:
            room = len(self._items) < self.capacity
            if not room:
                old = self._items.popleft()
                self.dropped[old[0]] = self.dropped.get(old[0], 0) + 1
            self._items.append((topic, log_ns, data))
            self.high_water = max(self.high_water, len(self._items))
        return room

    def drain(self, limit: Optional[int] = None) -> List[Entry]:
        """Remove and return up to ``limit`` (all if None) entries, oldest first."""
        with self._lock:
            n = len(self._items) if limit is None else min(limit, len(self._items))
            return [self._items.popleft() for _ in range(n)]

    def __len__(self) -> int:
        return len(self._items)

    @property
    def total_dropped(self) -> int:
        return sum(self.dropped.values())


# ---------------------------------------------------------------------------------------------
# The server
# ---------------------------------------------------------------------------------------------

@dataclass
class ChannelStats:
    """Per served channel: messages handed to the SDK, and bytes."""

    forwarded: int = 0
    bytes: int = 0


@dataclass
class ServerSettings:
    """Where and how to serve.

    Attributes:
        host: bind address (127.0.0.1: this machine only).
        port: TCP port (0 = any free one; :attr:`LiveServer.port` tells which).
        name: server name shown by the client.
        backlog: messages buffered per client by the SDK before dropping its oldest.
        time: advertise the ``time`` capability (bag play: the server says what time it is).
    """

    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    name: str = 'headneck live_view'
    backlog: int = DEFAULT_BACKLOG
    time: bool = False


class _Listener:
    """foxglove ServerListener: counts the clients' subscriptions (called on SDK threads)."""

    def __init__(self) -> None:
        self.subscriptions: Dict[Tuple[int, int], str] = {}
        self.clients_seen: set = set()
        self.lock = threading.Lock()

    def on_subscribe(self, client, channel) -> None:
        with self.lock:
            self.subscriptions[(client.id, channel.id)] = channel.topic
            self.clients_seen.add(client.id)

    def on_unsubscribe(self, client, channel) -> None:
        with self.lock:
            self.subscriptions.pop((client.id, channel.id), None)


@dataclass
class LiveServer:
    """A running Foxglove WebSocket server serving ``channels``.

    ``log(topic, log_ns, data)`` hands one CDR payload to every subscribed client (and the
    /tf derived from it); it never blocks. Call :meth:`stop` at the end.
    """

    channels: Sequence[ChannelSpec]
    settings: ServerSettings = field(default_factory=ServerSettings)
    tf: TfBuilder = field(default_factory=TfBuilder)

    def __post_init__(self) -> None:
        import foxglove
        from foxglove.websocket import Capability
        self._foxglove = foxglove
        # the SDK's own warnings (e.g. its throttled note on a slow client's dropped
        # messages) through Python logging; only the first call in a process counts
        foxglove.set_log_level(SDK_LOG_LEVEL)
        self._context = foxglove.Context()
        self._listener = _Listener()
        self._channels: Dict[str, object] = {}
        self.stats: Dict[str, ChannelStats] = {}
        self._tf_channel = None
        caps = [Capability.Time] if self.settings.time else []
        self.server = foxglove.start_server(
            name=self.settings.name, host=self.settings.host, port=self.settings.port,
            capabilities=caps, server_listener=self._listener,
            supported_encodings=[MESSAGE_ENCODING], context=self._context,
            message_backlog_size=self.settings.backlog)
        self.port = int(self.server.port)
        for spec in list(self.channels):
            self.add_channel(spec)

    def add_channel(self, spec: ChannelSpec) -> None:
        """Serve one more channel (advertised to connected clients at once); a topic already
        served is left as it is."""
        if spec.topic in self._channels:
            return
        schema = self._foxglove.Schema(name=spec.type, encoding=spec.schema_encoding,
                                       data=spec.schema.encode())
        self._channels[spec.topic] = self._foxglove.Channel(
            spec.topic, schema=schema, message_encoding=spec.encoding, context=self._context)
        self.stats[spec.topic] = ChannelStats()
        if spec.topic == TF_TOPIC:
            self._tf_channel = self._channels[spec.topic]

    def topics(self) -> List[str]:
        """The served topics, in the order they were added."""
        return list(self._channels)

    @property
    def url(self) -> str:
        return f'ws://{self.settings.host}:{self.port}'

    def wanted(self, topic: str) -> bool:
        """True if a client subscribes to ``topic``, or to the /tf it gives (callers skip the
        others' messages: an unwatched topic then costs only its DDS reception)."""
        ch = self._channels.get(topic)
        if ch is None:
            return False
        if ch.has_sinks():
            return True
        return (self._tf_channel is not None and self.tf.wants(topic)
                and self._tf_channel.has_sinks())

    def log(self, topic: str, log_ns: int, data: bytes) -> None:
        """Serve one message of ``topic`` (a table topic; others are ignored) and its /tf."""
        ch = self._channels.get(topic)
        if ch is None:
            return
        ch.log(data, log_time=int(log_ns))
        st = self.stats[topic]
        st.forwarded += 1
        st.bytes += len(data)
        if (self._tf_channel is not None and self.tf.wants(topic)
                and self._tf_channel.has_sinks()):     # decoded only for a /tf subscriber
            tf = self.tf.tf_for(topic, data)
            if tf is not None:
                self._tf_channel.log(tf, log_time=int(log_ns))
                s = self.stats[TF_TOPIC]
                s.forwarded += 1
                s.bytes += len(tf)

    def broadcast_time(self, ns: int) -> None:
        """Tell the clients the current time (``time`` capability; bag play)."""
        self.server.broadcast_time(int(ns))

    def subscriptions(self) -> Dict[str, int]:
        """Topic -> number of client subscriptions now."""
        out: Dict[str, int] = {}
        with self._listener.lock:
            for topic in self._listener.subscriptions.values():
                out[topic] = out.get(topic, 0) + 1
        return out

    def clients(self) -> int:
        """Clients with at least one subscription now."""
        with self._listener.lock:
            return len({c for c, _ in self._listener.subscriptions})

    def clients_seen(self) -> int:
        """Clients that ever subscribed."""
        with self._listener.lock:
            return len(self._listener.clients_seen)

    def stop(self) -> None:
        self.server.stop()
        for ch in self._channels.values():
            ch.close()


def diagnostic_values(server: Optional[LiveServer], queue: DropQueue,
                      lost: Mapping[str, int]) -> List[Tuple[str, str]]:
    """Key/value pairs of the live view's /diagnostics: per topic ``forwarded``, ``dropped``
    (hand-over queue full) and ``lost`` (DDS samples lost before the bridge); ``clients``,
    ``subscriptions``, ``queued``, ``queue_high_water``, ``tf_sent``, ``tf_errors``."""
    out: List[Tuple[str, str]] = []
    topics = list(server.stats) if server is not None else []
    for t in sorted(set(topics) | set(queue.dropped) | set(lost)):
        st = server.stats.get(t) if server is not None else None
        out += [(f'{t} forwarded', str(st.forwarded if st else 0)),
                (f'{t} dropped', str(queue.dropped.get(t, 0))),
                (f'{t} lost', str(lost.get(t, 0)))]
    subs = server.subscriptions() if server is not None else {}
    out += [('clients', str(server.clients() if server is not None else 0)),
            ('subscriptions', str(sum(subs.values()))),
            ('dropped', str(queue.total_dropped)),
            ('lost', str(sum(lost.values()))),
            ('queued', str(len(queue))),
            ('queue_high_water', str(queue.high_water)),
            ('tf_sent', str(server.tf.sent if server is not None else 0)),
            ('tf_errors', str(server.tf.errors if server is not None else 0))]
    return out
