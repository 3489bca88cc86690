"""/tf for Foxglove's 3D panel (ROS-free): transforms read from the plant's pose messages
and written as tf2_msgs/msg/TFMessage, all in CDR.

The live view (:mod:`headneck_bag.live_bridge`) serves ``/tf`` beside the recorded topics:
``world -> trunk`` from each ``/trunk/odom`` and ``trunk -> head`` from each
``/headneck/head_pose``. These wheels have no tf2_msgs, so the TFMessage root definition is
here and the message is encoded here.

Pieces:

- :class:`CdrReader` (only what the TF needs: Odometry and PoseStamped poses) and
  :class:`CdrWriter`;
- :class:`Transform`, :func:`encode_tf_message`, :func:`odometry_transform`,
  :func:`pose_stamped_transform`;
- :class:`TfBuilder`: /tf payloads from the plant's poses, undecodable ones counted.

Units: positions m; orientations unit quaternions (x, y, z, w); stamps as
builtin_interfaces/Time halves (s, ns).
"""

from dataclasses import dataclass
import struct
from typing import Iterable, Optional, Sequence, Tuple

from headneck_bag import bag
from headneck_common.conventions import HEAD_POSE_TOPIC, ODOM_TOPIC

TF_TOPIC = '/tf'
TF_TYPE = 'tf2_msgs/msg/TFMessage'
TF_ROOT_DEFINITION = 'geometry_msgs/TransformStamped[] transforms\n'
"""tf2_msgs/msg/TFMessage.msg of ROS 2 Jazzy (its whole text; tf2_msgs has no wheel here)."""
HEAD_FRAME = 'head'
"""Child frame of the head pose transform (headneck_common.conventions.HEAD_FRAME)."""


class CdrError(ValueError):
    """A CDR payload is too short or malformed."""


def tf_definition() -> str:
    """ros2msg schema text of tf2_msgs/msg/TFMessage (nested types from geometry_msgs)."""
    return bag.definition_from_root(TF_TYPE, TF_ROOT_DEFINITION)


# ---------------------------------------------------------------------------------------------
# CDR (XCDR1, as rmw_fastrtps writes it: 4-byte encapsulation header, then the payload with
# every primitive aligned to its size relative to the payload start)
# ---------------------------------------------------------------------------------------------

class CdrReader:
    """Sequential reader of a CDR payload (plain CDR, little or big endian)."""

    def __init__(self, data: bytes) -> None:
        if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
            raise CdrError(f'not a CDR payload (header {bytes(data[:4])!r})')
        self.data = data
        self.pos = 4
        self.end = '<' if data[1] == 1 else '>'

    def _take(self, fmt: str, size: int) -> tuple:
        self.pos += (-(self.pos - 4)) % size
        if self.pos + struct.calcsize(fmt) > len(self.data):
            raise CdrError(f'payload of {len(self.data)} bytes ends at offset {self.pos}')
        out = struct.unpack_from(self.end + fmt, self.data, self.pos)
        self.pos += struct.calcsize(fmt)
        return out

    def int32(self) -> int:
        return self._take('i', 4)[0]

    def uint32(self) -> int:
        return self._take('I', 4)[0]

    def float64s(self, n: int) -> Tuple[float, ...]:
        return self._take(f'{n}d', 8)

    def string(self) -> str:
        n = self.uint32()
        if n == 0 or self.pos + n > len(self.data):
            raise CdrError(f'string of {n} bytes at offset {self.pos} does not fit')
        text = bytes(self.data[self.pos:self.pos + n - 1]).decode('utf-8')
        self.pos += n
        return text

    def header(self) -> Tuple[int, int, str]:
        """std_msgs/Header: (sec, nanosec, frame_id)."""
        return self.int32(), self.uint32(), self.string()


class CdrWriter:
    """Little-endian CDR payload builder (encapsulation CDR_LE)."""

    def __init__(self) -> None:
        self.buf = bytearray(b'\x00\x01\x00\x00')

    def _put(self, fmt: str, size: int, *values) -> None:
        self.buf += b'\x00' * ((-(len(self.buf) - 4)) % size)
        self.buf += struct.pack('<' + fmt, *values)

    def int32(self, v: int) -> None:
        self._put('i', 4, v)

    def uint32(self, v: int) -> None:
        self._put('I', 4, v)

    def float64s(self, values: Sequence[float]) -> None:
        self._put(f'{len(values)}d', 8, *values)

    def string(self, text: str) -> None:
        raw = text.encode('utf-8') + b'\x00'
        self.uint32(len(raw))
        self.buf += raw

    def bytes(self) -> bytes:
        return bytes(self.buf)


@dataclass(frozen=True)
class Transform:
    """A geometry_msgs/TransformStamped: ``child`` expressed in ``parent`` at the stamp.

    Attributes:
        sec, nanosec: stamp (builtin_interfaces/Time halves).
        parent: header.frame_id.
        child: child_frame_id.
        translation: (x, y, z) m, of the child origin in the parent frame.
        rotation: (x, y, z, w) unit quaternion of the child frame in the parent frame.
    """

    sec: int
    nanosec: int
    parent: str
    child: str
    translation: Tuple[float, float, float]
    rotation: Tuple[float, float, float, float]


def encode_tf_message(transforms: Iterable[Transform]) -> bytes:
    """tf2_msgs/msg/TFMessage CDR (little endian) holding ``transforms``."""
    items = list(transforms)
    w = CdrWriter()
    w.uint32(len(items))
    for t in items:
        w.int32(t.sec)
        w.uint32(t.nanosec)
        w.string(t.parent)
        w.string(t.child)
        w.float64s(t.translation)
        w.float64s(t.rotation)
    return w.bytes()


def odometry_transform(data: bytes) -> Transform:
    """nav_msgs/Odometry CDR -> the transform header.frame_id -> child_frame_id (its pose)."""
    r = CdrReader(data)
    sec, nanosec, parent = r.header()
    child = r.string()
    p = r.float64s(3)
    q = r.float64s(4)
    return Transform(sec, nanosec, parent, child, p, q)


def pose_stamped_transform(data: bytes, child: str) -> Transform:
    """geometry_msgs/PoseStamped CDR -> the transform header.frame_id -> ``child``."""
    r = CdrReader(data)
    sec, nanosec, parent = r.header()
    p = r.float64s(3)
    q = r.float64s(4)
    return Transform(sec, nanosec, parent, child, p, q)


@dataclass
class TfBuilder:
    """/tf payloads from the plant's poses: each odometry gives ``world -> trunk`` (its frames
    as published), each head pose ``trunk -> head``. Undecodable payloads are counted in
    ``errors`` (and ``last_error``) and give no /tf."""

    odom_topic: str = ODOM_TOPIC
    head_pose_topic: str = HEAD_POSE_TOPIC
    head_frame: str = HEAD_FRAME
    errors: int = 0
    last_error: str = ''
    sent: int = 0

    def wants(self, topic: str) -> bool:
        return topic in (self.odom_topic, self.head_pose_topic)

    def tf_for(self, topic: str, data: bytes) -> Optional[bytes]:
        """The /tf payload for one message of ``topic`` (None if it gives none)."""
        try:
            if topic == self.odom_topic:
                t = odometry_transform(data)
            elif topic == self.head_pose_topic:
                t = pose_stamped_transform(data, self.head_frame)
            else:
                return None
        except (CdrError, UnicodeDecodeError) as exc:
            self.errors += 1
            self.last_error = f'{topic}: {exc}'
            return None
        self.sent += 1
        return encode_tf_message([t])
