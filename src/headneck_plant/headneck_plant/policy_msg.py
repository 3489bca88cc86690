"""The MPC policy as a ROS message: std_msgs/Float64MultiArray on
:data:`headneck_common.conventions.MPC_POLICY_TOPIC` (layout: :mod:`headneck_plant.policy`)."""

import array
from typing import Dict, List, Tuple

import numpy as np
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from headneck_common.cdr import FixedLayout
from headneck_plant.policy import decode_policy, encode_policy, Policy, PolicyError

DIM_OFFSET = '_data_offset'
"""Key entry (not a layout dimension) holding a layout's data_offset."""


def policy_message(policy: Policy) -> Float64MultiArray:
    """The policy as std_msgs/Float64MultiArray (layout: :mod:`headneck_plant.policy`)."""
    dims, offset, data = encode_policy(policy)
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)
                      for label, size, stride in dims]
    msg.layout.data_offset = offset
    values = array.array('d')
    values.frombytes(data.tobytes())   # ~100x faster than assigning the numpy array
    msg.data = values
    return msg


def policy_from_message(msg: Float64MultiArray) -> Policy:
    """Inverse of :func:`policy_message`.

    Raises:
        PolicyError: the layout or the data do not describe a policy (field named).
    """
    dims = [(d.label, int(d.size), int(d.stride)) for d in msg.layout.dim]
    return decode_policy(dims, int(msg.layout.data_offset),
                         np.frombuffer(msg.data, dtype=float))


class PolicyCodec:
    """The policy as serialized bytes (:class:`headneck_common.cdr.FixedLayout` of the
    Float64MultiArray): :meth:`pack` for the publisher, :meth:`read` for a raw subscription.
    A layout is made from the first message of each size (once; a few ms for the default
    25 steps): :meth:`prepare` makes it ahead, at set-up, for a known number of steps.
    Bytes of another layout are deserialized and decoded as :func:`policy_from_message`."""

    def __init__(self) -> None:
        self._layouts: Dict[Tuple[Tuple[str, int, int], ...], FixedLayout] = {}
        self._by_size: Dict[int, List[Tuple[Tuple[Tuple[str, int, int], ...], FixedLayout]]] = {}

    def prepare(self, policy: Policy) -> None:
        """Make the layout of policies with ``policy``'s number of steps now."""
        self._layout(policy)

    def _layout(self, policy: Policy) -> Tuple[FixedLayout, np.ndarray]:
        dims, offset, data = encode_policy(policy)
        key = tuple(dims) + ((DIM_OFFSET, offset, 0),)
        layout = self._layouts.get(key)
        if layout is None:
            layout = FixedLayout(policy_message(policy), {'data': 'data'}, stamped=False)
            self._layouts[key] = layout
            self._by_size.setdefault(len(layout.template), []).append((key, layout))
        return layout, data

    def pack(self, policy: Policy) -> bytes:
        """``policy`` as the serialized Float64MultiArray of :func:`policy_message`."""
        layout, data = self._layout(policy)
        return layout.pack(data=data)

    def read(self, data: bytes) -> Policy:
        """The policy of serialized bytes (a raw subscription's message).

        Raises:
            PolicyError: the bytes are no Float64MultiArray or do not describe a policy.
        """
        for key, layout in self._by_size.get(len(data), ()):
            got = layout.unpack(data)
            if got is not None:
                dims = [d for d in key if d[0] != DIM_OFFSET]
                return decode_policy(dims, key[-1][1], got[1]['data'])
        try:
            msg = deserialize_message(data, Float64MultiArray)
        except Exception as exc:   # rclpy raises its own error types for bad bytes
            raise PolicyError(f'not a serialized Float64MultiArray ({exc})') from None
        policy = policy_from_message(msg)
        self._layout(policy)
        return policy
