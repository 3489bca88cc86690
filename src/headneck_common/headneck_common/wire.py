"""The tick path's messages as bytes: packed from arrays, read from raw subscriptions.

The per-tick messages between player, plant and MPC have fixed layouts (JOINT_NAMES order,
fixed frame ids, six joints): :class:`headneck_common.cdr.FixedLayout` packs and reads them
without building rclpy message objects. Every reader falls back to rclpy's deserialization and
the ordinary checks (:mod:`headneck_common.messages`) when the bytes have another layout (a
command with another joint order, a perturbation with an empty frame id, a foreign publisher),
so the topics accept what they always accepted. The bytes are the messages
:mod:`headneck_common.messages` builds (tested).
"""

from functools import lru_cache
from typing import Dict, Optional, Tuple

from geometry_msgs.msg import AccelStamped
import numpy as np
from sensor_msgs.msg import Imu
from std_msgs.msg import Header

from headneck_common.cdr import FixedLayout
from headneck_common.conventions import (
    N_Q, N_STATE, STATE_P_BASE, STATE_RPY_BASE, STATE_V_BASE, STATE_W_BASE, WORLD_FRAME)
from headneck_common.messages import (
    joint_state_message, quaternion_from_rpy, rpy_from_quaternion, trunk_odometry_message)

UNIT_QUATERNION_TOLERANCE = 1e-6
"""| |q|^2 - 1 | above this: not an orientation (as messages.trunk_state_from_odometry)."""


@lru_cache(maxsize=None)
def joint_state_layout() -> FixedLayout:
    """sensor_msgs/JointState of the plant: q (rad), qd (rad/s), effort (N m), JOINT_NAMES."""
    z = np.zeros(N_Q)
    return FixedLayout(joint_state_message(0, z, z, z),
                       {'position': 'position', 'velocity': 'velocity', 'effort': 'effort'})


@lru_cache(maxsize=None)
def command_layout() -> FixedLayout:
    """sensor_msgs/JointState of the MPC's command: effort only (N m), JOINT_NAMES."""
    return FixedLayout(joint_state_message(0, None, None, np.zeros(N_Q)), {'effort': 'effort'})


@lru_cache(maxsize=None)
def odometry_layout() -> FixedLayout:
    """nav_msgs/Odometry of the trunk: pose (position 3, orientation 4) and twist (linear 3,
    angular 3), frames world -> trunk, covariances zero."""
    return FixedLayout(trunk_odometry_message(0, np.zeros(N_STATE)),
                       {'pose': 'pose.pose', 'twist': 'twist.twist'})


@lru_cache(maxsize=None)
def accel_layout() -> FixedLayout:
    """geometry_msgs/AccelStamped of the player: frame ``world``, linear then angular."""
    msg = AccelStamped()
    msg.header.frame_id = WORLD_FRAME
    return FixedLayout(msg, {'accel': 'accel'})


@lru_cache(maxsize=None)
def header_layout(frame_id: str) -> FixedLayout:
    """std_msgs/Header with this frame id (the stamp only varies)."""
    return FixedLayout(Header(frame_id=frame_id), {})


@lru_cache(maxsize=None)
def imu_layout(frame_id: str) -> FixedLayout:
    """sensor_msgs/Imu of a virtual IMU in ``frame_id``: orientation, angular velocity,
    linear acceleration (the covariances zero: messages.fill_imu_message)."""
    return FixedLayout(Imu(header=Header(frame_id=frame_id)),
                       {'orientation': 'orientation', 'angular_velocity': 'angular_velocity',
                        'linear_acceleration': 'linear_acceleration'})


def imu_bytes(stamp_ns: int, frame_id: str, f: np.ndarray, omega: np.ndarray,
              quat: np.ndarray) -> bytes:
    """As messages.fill_imu_message (specific force f m/s^2, omega rad/s, quat [x, y, z, w]),
    serialized."""
    return imu_layout(frame_id).pack(stamp_ns, orientation=quat, angular_velocity=omega,
                                     linear_acceleration=f)


def joint_state_bytes(stamp_ns: int, q: np.ndarray, qd: np.ndarray,
                      effort: np.ndarray) -> bytes:
    """As messages.joint_state_message with all three fields, serialized."""
    return joint_state_layout().pack(stamp_ns, position=q, velocity=qd, effort=effort)


def command_bytes(stamp_ns: int, tau: np.ndarray) -> bytes:
    """As messages.joint_state_message(stamp, None, None, tau), serialized."""
    return command_layout().pack(stamp_ns, effort=tau)


def odometry_bytes(stamp_ns: int, x: np.ndarray) -> bytes:
    """As messages.trunk_odometry_message of plant state x (24), serialized."""
    pose = np.empty(7)
    pose[0:3] = x[STATE_P_BASE]
    pose[3:7] = quaternion_from_rpy(x[STATE_RPY_BASE])
    twist = np.concatenate([x[STATE_V_BASE], x[STATE_W_BASE]])
    return odometry_layout().pack(stamp_ns, pose=pose, twist=twist)


def accel_bytes(stamp_ns: int, d: np.ndarray) -> bytes:
    """AccelStamped of perturbation d (6: m/s^2, rad/s^2, world frame), serialized."""
    return accel_layout().pack(stamp_ns, accel=d)


def header_bytes(stamp_ns: int, frame_id: str) -> bytes:
    """std_msgs/Header (stamp, frame id), serialized."""
    return header_layout(frame_id).pack(stamp_ns)


def _finite(*arrays: np.ndarray) -> bool:
    return all(bool(np.isfinite(a).all()) for a in arrays)


def read_joint_state(data: bytes) -> Optional[Tuple[int, Dict[str, np.ndarray]]]:
    """(stamp ns, {'position', 'velocity', 'effort'}) of the plant's layout with finite
    values; None otherwise (deserialize and check the message instead)."""
    got = joint_state_layout().unpack(data)
    return got if got is not None and _finite(*got[1].values()) else None


def read_command(data: bytes) -> Optional[Tuple[int, np.ndarray]]:
    """(stamp ns, effort (6, N m) in JOINT_NAMES order) of the MPC's layout, else None."""
    got = command_layout().unpack(data)
    return None if got is None else (got[0], got[1]['effort'])


def read_accel(data: bytes) -> Optional[Tuple[int, np.ndarray]]:
    """(stamp ns, d (6)) of the player's layout (frame ``world``), else None."""
    got = accel_layout().unpack(data)
    return None if got is None else (got[0], got[1]['accel'])


def read_trunk_state(data: bytes) -> Optional[Tuple[int, np.ndarray]]:
    """(stamp ns, x[12:24]: trunk position, velocity, rpy, angular velocity) of the plant's
    odometry layout with finite values and a unit quaternion; None otherwise (deserialize
    and check the message instead: messages.trunk_state_from_odometry names the problem)."""
    got = odometry_layout().unpack(data)
    if got is None:
        return None
    stamp, v = got
    pose, twist = v['pose'], v['twist']
    quat = pose[3:7]
    if not _finite(pose, twist) or abs(float(quat @ quat) - 1.0) > UNIT_QUATERNION_TOLERANCE:
        return None
    return stamp, np.concatenate([pose[0:3], twist[0:3], rpy_from_quaternion(*quat),
                                  twist[3:6]])
