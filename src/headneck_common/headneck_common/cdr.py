"""Fixed-layout CDR messages: the tick path's messages packed and read as bytes.

A message whose strings and sequence lengths are fixed (the joint names, the frame ids, six
joints, one policy size) has the same serialized layout every tick: only its stamp and its
float64 values change. :class:`FixedLayout` serializes a template once with rclpy, finds where
each float64 lies (each value set to a distinct marker, so no alignment rule is re-derived by
hand) and then packs a message by writing the values into a copy of the template (a few us,
against ~80 us for building and serializing the message object here), and reads one from a
raw subscription's bytes without building the Python message.

:meth:`FixedLayout.unpack` returns None when the bytes do not have the template's layout
(another joint order, another frame id, other lengths, big-endian CDR): the caller then
deserializes the message and takes its ordinary path, so a message from any other publisher
is still understood. Packed bytes deserialize to exactly the message the ordinary path would
build (tested against rclpy's serialization).
"""

import struct
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message

from headneck_common.conventions import NS_PER_S

_STAMP = struct.Struct('<iI')
STAMP_OFFSET = 4
"""Byte offset of header.stamp (sec int32, nanosec uint32) in a message that starts with a
std_msgs/Header: right after the 4-byte encapsulation header."""
_MARK_BASE = 1.0e300
"""Marker values: _MARK_BASE * (1 + i * 2**-40), distinct float64s no real value uses."""


def _mark(msg: Any, marks: Dict[str, bytes], prefix: str = '') -> List[str]:
    """Set every float64 of ``msg`` to a distinct marker value (in place), depth first;
    return their paths in field order and record each marker's bytes in ``marks``."""
    paths = []

    def mark(path: str) -> float:
        value = _MARK_BASE * (1.0 + len(marks) * 2.0 ** -40)
        marks[path] = struct.pack('<d', value)
        paths.append(path)
        return value

    for field, kind in msg.get_fields_and_field_types().items():
        value = getattr(msg, field)
        path = f'{prefix}{field}'
        if kind == 'double':
            setattr(msg, field, mark(path))
        elif kind.startswith('sequence<double') or kind.startswith('double['):
            setattr(msg, field, [mark(f'{path}[{i}]') for i in range(len(value))])
        elif '/' in kind and not kind.startswith('sequence<'):
            paths += _mark(value, marks, f'{path}.')
    return paths


_SIZES = {'double': 8, 'int64': 8, 'uint64': 8, 'int32': 4, 'uint32': 4, 'float': 4,
          'int16': 2, 'uint16': 2, 'int8': 1, 'uint8': 1, 'byte': 1, 'char': 1, 'boolean': 1,
          'octet': 1}


class _Padding:
    """The alignment padding of a message's plain CDR (XCDR1: each primitive aligned to its
    size, relative to the payload after the encapsulation header; an empty sequence's data
    is not aligned). rclpy leaves padding bytes (and the slack its serialized size may end
    in) as it finds them in its buffer, so they are excluded from every comparison and zero
    in the template."""

    def __init__(self, msg: Any) -> None:
        self.pos = 0
        self.bytes: List[int] = []
        self._walk(msg)

    def _align(self, n: int) -> None:
        pad = (-self.pos) % n
        self.bytes += range(STAMP_OFFSET + self.pos, STAMP_OFFSET + self.pos + pad)
        self.pos += pad

    def _string(self, text: str) -> None:
        self._align(4)
        self.pos += 4 + len(text.encode()) + 1

    def _walk(self, msg: Any) -> None:
        for field, kind in msg.get_fields_and_field_types().items():
            value = getattr(msg, field)
            if kind in _SIZES:
                self._align(_SIZES[kind])
                self.pos += _SIZES[kind]
            elif kind == 'string':
                self._string(value)
            elif kind.startswith('sequence<') or kind.endswith(']'):
                inner = kind[len('sequence<'):-1] if kind.startswith('sequence<') \
                    else kind[:kind.index('[')]
                if kind.startswith('sequence<'):
                    self._align(4)
                    self.pos += 4
                if inner in _SIZES:
                    if len(value):     # no alignment for an empty sequence's data
                        self._align(_SIZES[inner])
                    self.pos += _SIZES[inner] * len(value)
                elif inner == 'string':
                    for text in value:
                        self._string(text)
                elif '/' in inner:
                    for item in value:
                        self._walk(item)
                else:
                    raise ValueError(f'field {field}: type {kind} not supported')
            elif '/' in kind:
                self._walk(value)
            else:
                raise ValueError(f'field {field}: type {kind} not supported')


class FixedLayout:
    """Pack and read one fixed-layout message type (see the module docstring).

    Args:
        template: a message with the fixed parts (names, frame ids, sequence lengths) as
            every packed message has them; its values are irrelevant.
        slots: name -> path prefix of a run of consecutive float64 fields (e.g.
            ``'position'`` for JointState.position, ``'pose.pose'`` for an Odometry's position
            and orientation, ``'accel'`` for an AccelStamped's linear and angular parts).
        stamped: the message starts with a std_msgs/Header (its stamp is packed and read).

    Raises:
        ValueError: a slot matches no float64 or its values are not consecutive in the
            serialized message.
    """

    def __init__(self, template: Any, slots: Mapping[str, str], stamped: bool = True) -> None:
        self.msg_type = type(template)
        self.stamped = stamped
        marked = deserialize_message(serialize_message(template), self.msg_type)
        marks: Dict[str, bytes] = {}
        leaves = _mark(marked, marks)
        data = serialize_message(marked)
        template_bytes = bytearray(serialize_message(template))
        padding = _Padding(template)
        end = STAMP_OFFSET + padding.pos
        if len(data) != len(template_bytes) or end > len(data):
            raise ValueError(f'{self.msg_type.__name__}: layout not understood')
        padding.bytes += range(end, len(data))   # rclpy's size may end in slack bytes
        for i in padding.bytes:
            template_bytes[i] = 0
        self.template = bytes(template_bytes)
        self.slots: Dict[str, Tuple[int, int]] = {}
        for name, prefix in slots.items():
            paths = [p for p in leaves if p == prefix or p.startswith(prefix + '.')
                     or p.startswith(prefix + '[')]
            if not paths:
                raise ValueError(f'{self.msg_type.__name__}: slot {name!r}: no float64 '
                                 f'under {prefix!r}')
            first = data.index(marks[paths[0]])
            if data[first:first + 8 * len(paths)] != b''.join(marks[p] for p in paths):
                raise ValueError(f'{self.msg_type.__name__}: slot {name!r}: values not '
                                 'consecutive')
            self.slots[name] = (first, len(paths))
        variable = [(STAMP_OFFSET, STAMP_OFFSET + 8)] if stamped else []
        variable += [(o, o + 8 * n) for o, n in self.slots.values()]
        variable += [(i, i + 1) for i in padding.bytes]
        variable.sort()
        self._fixed: List[Tuple[int, int]] = []
        """Byte ranges that every message of this layout has as in the template."""
        start = 0
        for a, b in variable:
            if a > start:
                self._fixed.append((start, a))
            start = max(start, b)
        if start < len(self.template):
            self._fixed.append((start, len(self.template)))

    def pack(self, stamp_ns: int = 0, **values: Sequence[float]) -> bytes:
        """The serialized message with header.stamp = ``stamp_ns`` (ns, >= 0) and the given
        slot values (float64; each slot's full length); slots not given keep the template's
        values."""
        buf = bytearray(self.template)
        if self.stamped:
            sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
            _STAMP.pack_into(buf, STAMP_OFFSET, sec, nanosec)
        for name, v in values.items():
            offset, n = self.slots[name]
            np.frombuffer(buf, dtype='<f8', count=n, offset=offset)[:] = v
        return bytes(buf)

    def unpack(self, data: bytes) -> Optional[Tuple[int, Dict[str, np.ndarray]]]:
        """(stamp ns, slot name -> float64 array copy) of serialized bytes of this layout;
        None if the bytes have another layout (deserialize them instead). The stamp is 0 for
        a layout without a header."""
        tmpl = self.template
        if len(data) != len(tmpl):
            return None
        for a, b in self._fixed:
            if data[a:b] != tmpl[a:b]:
                return None
        stamp = 0
        if self.stamped:
            sec, nanosec = _STAMP.unpack_from(data, STAMP_OFFSET)
            stamp = sec * NS_PER_S + nanosec
        return stamp, {name: np.frombuffer(data, dtype='<f8', count=n, offset=o).copy()
                       for name, (o, n) in self.slots.items()}
