"""An IMU recording from a rosbag2 bag (MCAP or sqlite3; ROS-free, read with rosbags).

The bag's ``sensor_msgs/msg/Imu`` topic gives time (header stamps), specific force
(``linear_acceleration``, REP-145: gravity included) and angular velocity in the IMU's frame
(REP-103 axes); a speed comes from ``nav_msgs/msg/Odometry`` (``twist.twist.linear.x``, the
child frame's forward speed, REP-105), ``geometry_msgs/msg/TwistStamped`` or
``TwistWithCovarianceStamped``, interpolated to the IMU's stamps. Each topic is chosen
automatically when the bag has exactly one of its kind (``imu_topic`` / ``speed_topic``
otherwise). The mounting is found from the data (a bag's ``/tf_static`` is not read).
"""

from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

import numpy as np

from headneck_vehicle.recording import checked, Recording, VehicleInputError

IMU_TYPE = 'sensor_msgs/msg/Imu'
SPEED_TYPES = ('nav_msgs/msg/Odometry', 'geometry_msgs/msg/TwistStamped',
               'geometry_msgs/msg/TwistWithCovarianceStamped')


def is_bag(path: Union[str, Path]) -> bool:
    """A rosbag2 directory (metadata.yaml) or a .mcap / .db3 file."""
    path = Path(path)
    return (path / 'metadata.yaml').is_file() or path.suffix in ('.mcap', '.db3')


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def _speed_of(msg, msgtype: str) -> float:
    twist = msg.twist.twist if msgtype != 'geometry_msgs/msg/TwistStamped' else msg.twist
    return float(twist.linear.x)


def _choose(kind: str, found: List[str], wanted: Optional[str], option: str,
            path: Path) -> Optional[str]:
    if wanted is not None:
        if wanted not in found:
            raise VehicleInputError(f'{path}: {option} {wanted}: no {kind} topic of that name '
                                    f'(found: {", ".join(found) or "none"})')
        return wanted
    if len(found) > 1:
        raise VehicleInputError(f'{path}: {len(found)} {kind} topics ({", ".join(found)}): '
                                f'choose one with {option}')
    return found[0] if found else None


def read_bag(path: Union[str, Path], imu_topic: Optional[str] = None,
             speed_topic: Optional[str] = None) -> Recording:
    """The checked recording of a bag's Imu topic (module docstring).

    Raises:
        VehicleInputError: the bag cannot be read, has no (or several, unchosen) Imu topics,
            or its samples fail :func:`headneck_vehicle.recording.checked`.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores

    path = Path(path)
    bag = path.parent if path.suffix in ('.mcap', '.db3') else path
    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        reader.open()
    except Exception as exc:   # rosbags' errors have no common base; reported as bad input
        raise VehicleInputError(f'{path}: cannot read the bag ({exc})') from None
    try:
        types: Dict[str, str] = {c.topic: c.msgtype for c in reader.connections}
        imus = sorted(t for t, m in types.items() if m == IMU_TYPE)
        if not imus and imu_topic is None:
            raise VehicleInputError(f'{path}: no {IMU_TYPE} topic (topics: '
                                    f'{", ".join(sorted(types)) or "none"})')
        imu = _choose(IMU_TYPE, imus, imu_topic, '--imu-topic', path)
        speeds = sorted(t for t, m in types.items() if m in SPEED_TYPES)
        speed = _choose('speed (Odometry, Twist)', speeds, speed_topic, '--speed-topic', path)
        stamps: List[int] = []
        rows: List[Tuple[float, ...]] = []
        vel: List[Tuple[int, float]] = []
        chosen = [c for c in reader.connections if c.topic in (imu, speed)]
        for conn, _, raw in reader.messages(connections=chosen):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == imu:
                a, w = msg.linear_acceleration, msg.angular_velocity
                stamps.append(_stamp(msg))
                rows.append((a.x, a.y, a.z, w.x, w.y, w.z))
            else:
                vel.append((_stamp(msg), _speed_of(msg, conn.msgtype)))
    finally:
        reader.close()
    where = f'{path}: topic {imu}'
    if not rows:
        raise VehicleInputError(f'{where}: no messages')
    ns = np.array(stamps, dtype=np.int64)
    order = np.argsort(ns, kind='stable')     # stamps, not arrival order
    ns, data = ns[order], np.array(rows)[order]
    t = (ns - ns[0]) * 1e-9                  # s from the first stamp: ns resolution kept
    v = None
    if vel:
        tv = np.array(sorted(vel))
        v = np.interp(t, (tv[:, 0] - ns[0]) * 1e-9, tv[:, 1])
    bad = np.flatnonzero(~np.isfinite(data).all(axis=1))
    if bad.size:
        raise VehicleInputError(f'{where}: message {int(order[bad[0]])}: not a finite number')
    rec = checked(t, data[:, :3], data[:, 3:], v, str(path),
                  lambda i: f'{where}: message {int(order[i])} (by stamp)')
    rec.t0 = ns[0] * 1e-9
    return rec
