"""Fixed-layout CDR of the tick path's messages: the bytes deserialize to the messages the
ordinary path builds and equal rclpy's serialization of them but for the alignment padding
(which rclpy leaves as it finds it in its buffer: zero here); reading them gives the same
numbers; another layout is left to deserialization."""

from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header

from headneck_common.cdr import FixedLayout
from headneck_common.conventions import JOINT_NAMES, N_STATE, WORLD_FRAME
from headneck_common.messages import (
    joint_state_message, ns_to_stamp, trunk_odometry_message, trunk_state_from_odometry)
from headneck_common import wire

pytestmark = pytest.mark.unit

STAMP = 1_798_160_796_585_000_000
"""ns, a wall-clock stamp of 2026 (both halves of builtin_interfaces/Time non-zero)."""


def _rng():
    return np.random.default_rng(7)


def _same(data: bytes, msg) -> bool:
    """``data`` is ``msg``: equal messages after deserialization, equal bytes but for the
    padding the layout zeroes."""
    ref = bytes(serialize_message(msg))
    layout = FixedLayout(msg, {})
    pad = [i for i, (a, b) in enumerate(zip(layout.template, ref)) if a != b]
    return (deserialize_message(data, type(msg)) == msg and len(data) == len(ref)
            and all(data[i] == 0 for i in pad)
            and bytes(b for i, b in enumerate(data) if i not in pad)
            == bytes(b for i, b in enumerate(ref) if i not in pad))


def test_joint_state_bytes_are_the_messages_serialization():
    q, qd, e = _rng().normal(size=(3, 6))
    assert _same(wire.joint_state_bytes(STAMP, q, qd, e), joint_state_message(STAMP, q, qd, e))
    stamp, got = wire.read_joint_state(wire.joint_state_bytes(STAMP, q, qd, e))
    assert stamp == STAMP
    np.testing.assert_array_equal(got['position'], q)
    np.testing.assert_array_equal(got['velocity'], qd)
    np.testing.assert_array_equal(got['effort'], e)


def test_command_bytes_round_trip_and_other_orders_are_left_to_rclpy():
    tau = _rng().normal(size=6)
    data = wire.command_bytes(STAMP, tau)
    assert _same(data, joint_state_message(STAMP, None, None, tau))
    assert wire.read_command(data)[0] == STAMP
    np.testing.assert_array_equal(wire.read_command(data)[1], tau)
    other = JointState(name=list(reversed(JOINT_NAMES)), effort=list(tau))
    other.header.stamp = ns_to_stamp(STAMP)
    assert wire.read_command(bytes(serialize_message(other))) is None
    short = JointState(name=list(JOINT_NAMES[:5]), effort=list(tau[:5]))
    assert wire.read_command(bytes(serialize_message(short))) is None


def test_odometry_bytes_and_the_trunk_state_read_back():
    x = np.zeros(N_STATE)
    x[12:24] = _rng().normal(scale=0.2, size=12)
    data = wire.odometry_bytes(STAMP, x)
    assert _same(data, trunk_odometry_message(STAMP, x))
    stamp, trunk = wire.read_trunk_state(data)
    assert stamp == STAMP
    np.testing.assert_array_equal(
        trunk, trunk_state_from_odometry(deserialize_message(data, Odometry)))
    np.testing.assert_allclose(trunk, x[12:24], atol=1e-12)


def test_a_bad_odometry_is_left_to_the_checked_path():
    msg = trunk_odometry_message(STAMP, np.zeros(N_STATE))
    msg.pose.pose.orientation.w = 2.0          # not a unit quaternion
    assert wire.read_trunk_state(bytes(serialize_message(msg))) is None
    msg = trunk_odometry_message(STAMP, np.zeros(N_STATE))
    msg.twist.twist.linear.x = float('nan')
    assert wire.read_trunk_state(bytes(serialize_message(msg))) is None


def test_accel_bytes_and_an_empty_frame_id():
    d = _rng().normal(size=6)
    msg = AccelStamped()
    msg.header.stamp = ns_to_stamp(STAMP)
    msg.header.frame_id = WORLD_FRAME
    (msg.accel.linear.x, msg.accel.linear.y, msg.accel.linear.z, msg.accel.angular.x,
     msg.accel.angular.y, msg.accel.angular.z) = (float(v) for v in d)
    assert _same(wire.accel_bytes(STAMP, d), msg)
    np.testing.assert_array_equal(wire.read_accel(wire.accel_bytes(STAMP, d))[1], d)
    msg.header.frame_id = ''
    assert wire.read_accel(bytes(serialize_message(msg))) is None


def test_header_bytes():
    for source in ('fresh', 'policy', 'held'):
        assert _same(wire.header_bytes(STAMP, source),
                     Header(stamp=ns_to_stamp(STAMP), frame_id=source))


def test_a_layout_without_header_and_a_long_sequence():
    values = _rng().normal(size=3625)
    layout = FixedLayout(Float64MultiArray(data=list(values)), {'data': 'data'},
                         stamped=False)
    data = layout.pack(data=values[::-1])
    assert _same(data, Float64MultiArray(data=list(values[::-1])))
    np.testing.assert_array_equal(layout.unpack(data)[1]['data'], values[::-1])
    assert layout.unpack(data[:-8]) is None


def test_garbage_in_the_padding_of_a_foreign_message_still_reads():
    tau = _rng().normal(size=6)
    data = bytearray(wire.command_bytes(STAMP, tau))
    layout = wire.command_layout()
    pad = [i for i in range(len(data)) if not any(a <= i < b for a, b in layout._fixed)
           and not any(o <= i < o + 8 * n for o, n in layout.slots.values()) and i >= 12]
    assert pad, 'the command layout has padding'
    for i in pad:
        data[i] = 0xA5
    np.testing.assert_array_equal(wire.read_command(bytes(data))[1], tau)


def test_a_slot_that_is_no_float64_run_is_refused():
    with pytest.raises(ValueError, match='no float64'):
        FixedLayout(Header(), {'x': 'frame_id'})


def test_imu_bytes_are_the_filled_message():
    from sensor_msgs.msg import Imu
    from headneck_common.messages import fill_imu_message, imu_from_cdr
    f, w = _rng().normal(size=(2, 3))
    quat = np.array([0.1, -0.2, 0.05, 0.0])
    quat[3] = np.sqrt(1.0 - quat @ quat)
    msg = fill_imu_message(Imu(header=Header(frame_id='head')), STAMP, f, w, quat)
    data = wire.imu_bytes(STAMP, 'head', f, w, quat)
    assert _same(data, msg)
    stamp, f_read, w_read = imu_from_cdr(data)     # the sickness node's reader
    assert stamp == STAMP and f_read == tuple(f) and w_read == tuple(w)
