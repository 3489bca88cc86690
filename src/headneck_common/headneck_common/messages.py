"""Message packing shared by the nodes: stamps, joint states, odometry, IMU, diagnostics.

Conversions between the workspace's arrays (units and frames of
:mod:`headneck_common.conventions`: rad, rad/s, m, m/s, N m, world and trunk frames) and
ROS messages, and the raw-CDR IMU decoder of the live paths; no dynamics, no node. The policy
message (MPC -> plant) is packed in :mod:`headneck_plant.policy_msg`, next to its layout.
"""

import array
import math
import struct
from typing import Dict, Mapping, Optional, Sequence, Tuple

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
import numpy as np
from sensor_msgs.msg import Imu, JointState

from headneck_common.conventions import (
    JOINT_NAMES, N_Q, NS_PER_S, STATE_P_BASE, STATE_RPY_BASE, STATE_V_BASE, STATE_W_BASE,
    TRUNK_FRAME, WORLD_FRAME)


def stamp_to_ns(stamp: Time) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    """Integer nanoseconds (>= 0) -> builtin_interfaces/Time."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


class MessageError(ValueError):
    """A received message is malformed or out of range; the text says which field."""


def finite_vector(values: Sequence[float], n: int, field: str,
                  limit: Optional[float] = None) -> np.ndarray:
    """Validate a vector: length n, all finite, optionally |v| <= limit; return float array."""
    arr = np.asarray(values, dtype=float)
    if arr.shape != (n,):
        raise MessageError(f'{field}: expected {n} values, got {arr.size}')
    if not np.all(np.isfinite(arr)):
        raise MessageError(f'{field}: non-finite value {arr.tolist()}')
    if limit is not None and np.any(np.abs(arr) > limit):
        raise MessageError(f'{field}: |value| > {limit}: {arr.tolist()}')
    return arr


def joint_state_message(stamp_ns: int, q: Optional[np.ndarray], qd: Optional[np.ndarray],
                        effort: Optional[np.ndarray]) -> JointState:
    """JointState in JOINT_NAMES order (rad, rad/s, N m); omitted fields stay empty."""
    msg = JointState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = TRUNK_FRAME
    msg.name = list(JOINT_NAMES)
    # array('d') takes the generated setters' fast path (no per-element type and range check
    # in Python): 24 instead of 39 us per message, measured; same message (test_node)
    for field_name, values in (('position', q), ('velocity', qd), ('effort', effort)):
        if values is not None:
            arr = array.array('d')
            arr.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
            setattr(msg, field_name, arr)
    return msg


def fill_imu_message(msg: Imu, stamp_ns: int, f: Sequence[float], omega: Sequence[float],
                     quat: Sequence[float]) -> Imu:
    """Write one reading into ``msg`` (reused: no allocation per tick; frame_id is the
    caller's): linear_acceleration = specific force f (m/s^2), angular_velocity = omega
    (rad/s), orientation = quat [x, y, z, w]. The covariances stay all zero: the simulated
    readings are exact (noise-free); sensor_msgs/Imu reads all-zero as "unknown", and none
    is -1 (REP-145: -1 in element 0 = the field is not provided; all three are)."""
    msg.header.stamp = ns_to_stamp(stamp_ns)
    a, w, o = msg.linear_acceleration, msg.angular_velocity, msg.orientation
    a.x, a.y, a.z = float(f[0]), float(f[1]), float(f[2])
    w.x, w.y, w.z = float(omega[0]), float(omega[1]), float(omega[2])
    o.x, o.y, o.z, o.w = float(quat[0]), float(quat[1]), float(quat[2]), float(quat[3])
    return msg


CDR_LE = b'\x00\x01'
"""Encapsulation identifier of little-endian plain CDR (the first 2 of 4 header bytes)."""
_IMU_DOUBLES = struct.Struct('<4d9d3d9d3d')
"""sensor_msgs/Imu after its header: orientation (4), covariance (9), angular_velocity (3),
covariance (9), linear_acceleration (3), float64 each."""


def imu_from_cdr(data: bytes) -> Tuple[int, Tuple[float, ...], Tuple[float, ...]]:
    """(stamp ns, specific force (3) m/s^2, angular velocity (3) rad/s) of a serialized
    sensor_msgs/Imu (a raw subscription's bytes). ~3 us instead of ~150 us for
    rclpy's deserialization here (which builds three numpy covariance arrays). Layout (plain
    CDR, little endian, alignment relative to the payload after the 4-byte encapsulation
    header): stamp sec int32, nanosec uint32, frame_id uint32 length (with the NUL) and
    bytes, then the 28 float64 of :data:`_IMU_DOUBLES` aligned to 8.

    Raises:
        MessageError: not little-endian CDR, or too short.
    """
    if data[0:2] != CDR_LE:
        raise MessageError(f'Imu: not little-endian CDR (encapsulation {bytes(data[0:2])!r})')
    try:
        sec, nanosec, length = struct.unpack_from('<iII', data, 4)
        start = (12 + length + 7) // 8 * 8 + 4
        v = _IMU_DOUBLES.unpack_from(data, start)
    except struct.error as exc:
        raise MessageError(f'Imu: {len(data)} bytes, too short ({exc})') from exc
    return sec * NS_PER_S + nanosec, v[25:28], v[13:16]


def _reorder(msg: JointState) -> Optional[Tuple[int, ...]]:
    """Index map from JOINT_NAMES to the message's name order (None: already in order)."""
    names = list(msg.name)
    if names == list(JOINT_NAMES):
        return None
    if sorted(names) != sorted(JOINT_NAMES):
        raise MessageError(f'name: expected joints {list(JOINT_NAMES)}, got {names}')
    return tuple(names.index(n) for n in JOINT_NAMES)


def joint_state_arrays(msg: JointState, need: str = 'pv',
                       limits: Mapping[str, float] = ()) -> Dict[str, np.ndarray]:
    """Validated arrays from a JointState, reordered to JOINT_NAMES.

    Args:
        msg: the message.
        need: which fields must be present: letters of 'p' (position), 'v' (velocity),
            'e' (effort).
        limits: optional absolute limits per field name ('position', 'velocity', 'effort').

    Raises:
        MessageError: wrong joint names, wrong length, non-finite or out-of-range values.
    """
    order = _reorder(msg)
    out: Dict[str, np.ndarray] = {}
    limits = dict(limits)
    for letter, field in (('p', 'position'), ('v', 'velocity'), ('e', 'effort')):
        raw = getattr(msg, field)
        if letter not in need and len(raw) == 0:
            continue
        arr = finite_vector(raw, N_Q, field, limits.get(field))
        out[field] = arr if order is None else arr[list(order)]
    return out


def quaternion_from_rpy(rpy: Sequence[float]) -> Tuple[float, float, float, float]:
    """[x, y, z, w] of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (0.5 * float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y),
                              math.sin(y))
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def rpy_from_quaternion(qx: float, qy: float, qz: float, qw: float) -> np.ndarray:
    """Inverse of :func:`quaternion_from_rpy` (pitch in [-pi/2, pi/2])."""
    roll = math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (qw * qy - qz * qx))))
    yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    return np.array([roll, pitch, yaw])


def trunk_odometry_message(stamp_ns: int, x: np.ndarray) -> Odometry:
    """Trunk pose and twist of plant state x (24) as Odometry (see docs/interfaces.md)."""
    msg = Odometry()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = WORLD_FRAME
    msg.child_frame_id = TRUNK_FRAME
    p, v, w = x[STATE_P_BASE], x[STATE_V_BASE], x[STATE_W_BASE]
    pose = msg.pose.pose
    pose.position.x, pose.position.y, pose.position.z = (float(c) for c in p)
    o = pose.orientation
    o.x, o.y, o.z, o.w = quaternion_from_rpy(x[STATE_RPY_BASE])
    tw = msg.twist.twist
    tw.linear.x, tw.linear.y, tw.linear.z = (float(c) for c in v)
    tw.angular.x, tw.angular.y, tw.angular.z = (float(c) for c in w)
    return msg


def trunk_state_from_odometry(msg: Odometry) -> np.ndarray:
    """x[12:24] (trunk position, velocity, rpy, angular velocity) from an Odometry message.

    Raises:
        MessageError: non-finite values or a quaternion that is not of unit norm.
    """
    pose, tw = msg.pose.pose, msg.twist.twist
    p = finite_vector([pose.position.x, pose.position.y, pose.position.z], 3, 'pose.position')
    qv = finite_vector([pose.orientation.x, pose.orientation.y, pose.orientation.z,
                        pose.orientation.w], 4, 'pose.orientation')
    if abs(float(np.dot(qv, qv)) - 1.0) > 1e-6:
        raise MessageError(f'pose.orientation: not a unit quaternion {qv.tolist()}')
    v = finite_vector([tw.linear.x, tw.linear.y, tw.linear.z], 3, 'twist.linear')
    w = finite_vector([tw.angular.x, tw.angular.y, tw.angular.z], 3, 'twist.angular')
    return np.concatenate([p, v, rpy_from_quaternion(*qv), w])


def diagnostic_array(stamp: Time, statuses: Sequence[DiagnosticStatus]) -> DiagnosticArray:
    """Wrap statuses into a DiagnosticArray with the given stamp."""
    arr = DiagnosticArray()
    arr.header.stamp = stamp
    arr.status = list(statuses)
    return arr


def diagnostic_status(name: str, hardware_id: str, level: bytes, message: str,
                      values: Mapping[str, object]) -> DiagnosticStatus:
    """One DiagnosticStatus; values are formatted with str() (floats with 6 significant)."""
    st = DiagnosticStatus()
    st.name = name
    st.hardware_id = hardware_id
    st.level = level
    st.message = message
    st.values = [KeyValue(key=k, value=(f'{v:.6g}' if isinstance(v, float) else str(v)))
                 for k, v in values.items()]
    return st


def level_for(errors: int, warnings: int) -> bytes:
    """DiagnosticStatus level: ERROR if errors, WARN if warnings, else OK."""
    if errors:
        return DiagnosticStatus.ERROR
    if warnings:
        return DiagnosticStatus.WARN
    return DiagnosticStatus.OK
