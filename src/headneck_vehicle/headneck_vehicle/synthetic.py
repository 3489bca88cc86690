"""A synthetic drive with a known truth, as a device would record it (ROS-free): for tests
and benchmarks of the import (mount, gravity, lever arm, rates)."""

import math
from pathlib import Path
from typing import Sequence, Tuple

import numpy as np

from headneck_vehicle.mount import rpy_matrix
from headneck_vehicle.recording import G

HEADER = 't,ax,ay,az,wx,wy,wz,speed'
"""The IMU CSV columns written by :func:`device_csv`."""

SEAT = np.array([-0.8, 0.4, 0.3])
"""m, seat point from the IMU (ours: an IMU ahead of and below the driver)."""


MIN_SECONDS = 40.0
"""s: the shortest drive (6 s at rest, 10 s speeding up, 12 s braking, 8 s at rest)."""


def drive(rate: float, seconds: float = 120.0, grade: float = 0.0
          ) -> Tuple[np.ndarray, ...]:
    """A drive with a known truth: at rest 6 s, speed up to ~14 m/s, left and right turns,
    braking to a stop, at rest again; level or on a constant ``grade`` (rad, nose up).

    Returns (t, f_vehicle at the IMU, w_vehicle, speed, a_seat truth), vehicle frame,
    specific force with gravity (REP-145), at ``rate``."""
    if seconds < MIN_SECONDS:
        raise ValueError(f'a drive of {seconds} s: at least {MIN_SECONDS} s (rest, speed-up, '
                         'stop)')
    t = np.arange(int(seconds * rate)) / rate
    ramp = np.clip((t - 6.0) / 10.0, 0, 1) - np.clip((t - (seconds - 20.0)) / 12.0, 0, 1)
    moving = 3 * ramp ** 2 - 2 * ramp ** 3                     # smooth start and stop
    speed = moving * (14.0 + 1.5 * np.sin(2 * np.pi * 0.05 * t))
    yaw_rate = 0.25 * np.sin(2 * np.pi * 0.07 * t) * moving
    pitch_rate = 0.02 * np.sin(2 * np.pi * 0.5 * t) * moving   # body pitch on the road
    dv = np.gradient(speed, t)
    w = np.column_stack([np.zeros_like(t), pitch_rate, yaw_rate])
    a = np.column_stack([dv, speed * yaw_rate, np.zeros_like(t)])
    g_vehicle = G * np.array([math.sin(grade), 0.0, math.cos(grade)])   # reaction to gravity
    f = a + g_vehicle
    alpha = np.gradient(w, t, axis=0)
    seat = a + np.cross(alpha, SEAT) + np.cross(w, np.cross(w, SEAT))
    seat_f = seat + g_vehicle
    return t, f, w, speed, seat_f


ACCEL_NOISE = 3e-3
GYRO_NOISE = 3e-4
"""White noise densities, m/s^2/sqrt(Hz) and rad/s/sqrt(Hz): about twice a phone's IMU
(~1.5e-3 and ~1.2e-4)."""


def device_csv(path: Path, rate: float, mount_rpy_deg: Sequence[float], noise: float = 1.0,
               bias: float = 0.01, grade: float = 0.0, speed: bool = True,
               seed: int = 1, seconds: float = 120.0) -> np.ndarray:
    """Write the drive (``seconds`` long) as a device mounted at ``mount_rpy_deg`` would record
    it (``noise`` times the noise densities above, a gyro bias in rad/s); returns the seat's
    specific force truth."""
    t, f, w, v, seat_f = drive(rate, seconds, grade)
    r = rpy_matrix(*np.radians(mount_rpy_deg))       # device -> vehicle
    rng = np.random.default_rng(seed)
    band = math.sqrt(rate / 2.0)
    fd = f @ r + noise * ACCEL_NOISE * band * rng.standard_normal(f.shape)   # r.T f per row
    wd = w @ r + bias + noise * GYRO_NOISE * band * rng.standard_normal(w.shape)
    cols = [t, *fd.T, *wd.T] + ([v] if speed else [])
    header = HEADER if speed else HEADER.rsplit(',', 1)[0]
    np.savetxt(path, np.column_stack(cols), delimiter=',', header=header, comments='',
               fmt='%.9g')
    return seat_f
