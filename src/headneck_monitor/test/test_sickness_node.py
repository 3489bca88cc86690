"""The sickness node's sample decoding: :func:`headneck_common.messages.imu_from_cdr` against
rclpy's own (de)serialization of sensor_msgs/Imu (no ROS graph needed)."""

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu

from headneck_common.messages import fill_imu_message, imu_from_cdr, MessageError

pytestmark = pytest.mark.unit


@pytest.mark.parametrize('frame', ['', 'h', 'head', 'trunk', 'a_longer_frame_name_x'])
def test_imu_from_cdr_reads_what_rclpy_serialized(frame):
    rng = np.random.default_rng(len(frame))
    msg = Imu()
    msg.header.frame_id = frame       # its length moves the float64 block (8-byte alignment)
    f, w, q = rng.normal(size=3), rng.normal(size=3), rng.normal(size=4)
    stamp = 1_797_502_213_180_000_000 + len(frame)
    fill_imu_message(msg, stamp, f, w, q)
    msg.orientation_covariance[0] = -1.0          # other fields must not leak into f, omega
    msg.linear_acceleration_covariance[8] = 7.0
    got_stamp, got_f, got_w = imu_from_cdr(serialize_message(msg))
    assert got_stamp == stamp
    assert list(got_f) == list(f) and list(got_w) == list(w)     # bit for bit


def test_imu_from_cdr_rejects_other_encodings_and_short_data():
    data = serialize_message(Imu())
    with pytest.raises(MessageError, match='little-endian'):
        imu_from_cdr(b'\x00\x00' + data[2:])
    with pytest.raises(MessageError, match='too short'):
        imu_from_cdr(data[:40])
