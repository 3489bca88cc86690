"""Trunk acceleration from a recorded bag (ROS-free).

Reads a geometry_msgs/AccelStamped topic (default ``/trunk/accel``) from a rosbag2 directory
(storage mcap; the files listed in its metadata.yaml, else every ``*.mcap`` in it) or from a
single ``.mcap`` file, with the one bag reader of the workspace
(:func:`headneck_common.bag_reader.read_decoded`). Time = ``header.stamp`` relative to the first
message (s); the stamps must be uniformly spaced (see
:func:`perturbation_player.profiles.uniform_rate`).
"""

import math
from pathlib import Path
from typing import List, Optional, Tuple, Union

import numpy as np

from headneck_common.bag_reader import BagError, read_decoded, topic_types
from headneck_common.conventions import NS_PER_S, PERTURBATION_TOPIC
from perturbation_player.profiles import (
    check_magnitudes, check_rate, ProfileError, SampledProfile, uniform_rate)

ACCEL_TYPE = 'geometry_msgs/msg/AccelStamped'
"""Schema name of the topic (as stored in rosbag2 MCAP files)."""

ACCEPTED_FRAMES = ('world', '')
"""header.frame_id values accepted: d is in the world frame (empty = unspecified)."""


def read_accel(path: Union[str, Path], topic: str = PERTURBATION_TOPIC
               ) -> Tuple[np.ndarray, np.ndarray]:
    """(stamps in ns (m,), d (m, 6): linear m/s^2 then angular rad/s^2, world frame) of every
    AccelStamped on ``topic``, sorted by stamp.

    Raises:
        ProfileError: naming the bag (or file), the topic and the message index of the first
            problem; a bag the one reader refuses (missing, not MCAP, truncated) keeps the
            reader's text.
    """
    path = Path(path)
    stamps: List[int] = []
    rows: List[List[float]] = []
    where = f'{path}: topic {topic}'
    try:
        found = topic_types(path).get(topic)
        if found is not None and found != ACCEL_TYPE:
            raise ProfileError(f'{where}: type {found or "no schema"}, expected {ACCEL_TYPE}')
        for i, (_, _, msg) in enumerate(read_decoded(path, topics=[topic])):
            if msg.header.frame_id not in ACCEPTED_FRAMES:
                raise ProfileError(f'{where}: message {i}: frame_id '
                                   f'{msg.header.frame_id!r}, expected world')
            lin, ang = msg.accel.linear, msg.accel.angular
            row = [lin.x, lin.y, lin.z, ang.x, ang.y, ang.z]
            if not all(math.isfinite(v) for v in row):
                raise ProfileError(f'{where}: message {i}: non-finite acceleration {row}')
            stamps.append(int(msg.header.stamp.sec) * NS_PER_S + int(msg.header.stamp.nanosec))
            rows.append(row)
    except BagError as exc:
        raise ProfileError(str(exc)) from exc
    if not rows:
        raise ProfileError(f'{path}: no messages on topic {topic}')
    order = np.argsort(np.array(stamps, dtype=np.int64), kind='stable')
    return np.array(stamps, dtype=np.int64)[order], np.array(rows)[order]


def load_bag(path: Union[str, Path], topic: str = PERTURBATION_TOPIC,
             rate: Optional[float] = None) -> SampledProfile:
    """A :class:`SampledProfile` of an AccelStamped topic of a bag.

    Args:
        path: rosbag2 directory or .mcap file.
        topic: the AccelStamped topic.
        rate: if given (Hz), the bag's sample rate must equal it.

    Raises:
        ProfileError: naming the file, topic and message index of the first problem.
    """
    path = Path(path)
    stamps, d = read_accel(path, topic)
    t = (stamps - stamps[0]) * 1e-9
    where = f'{path}: topic {topic}'
    file_rate = uniform_rate(t, where, lambda i: f'message {i} (by stamp)')
    check_rate(file_rate, rate, where, 'header stamps')
    check_magnitudes(d, where, lambda i: f'message {i} (by stamp)')
    return SampledProfile(path.stem, f'bag {path.name} topic {topic}', d, file_rate, 'bag')
