"""The MPC node in-process: input validation in the subscription callbacks.

The callbacks are called directly with messages (no DDS traffic); the command publisher is
replaced by a list, so the test sees exactly which states were answered. Lockstep
(``use_sim_time``): a state is answered with the perturbation of the same stamp.
"""

import math
from typing import List

from geometry_msgs.msg import AccelStamped
import numpy as np
import pytest
import rclpy

from headneck_plant.conventions import JOINT_NAMES, N_STATE
from headneck_plant.node_common import (
    joint_state_message, ns_to_stamp, stamp_to_ns, trunk_odometry_message)
from headneck_plant.testing import ros_test_env
from headneck_mpc.mpc_node import MpcNode

DT_NS = 5_000_000


class Commands:
    """Stands in for the command publisher: keeps the stamps and efforts published."""

    def __init__(self) -> None:
        self.stamps: List[int] = []
        self.efforts: List[List[float]] = []

    def publish(self, msg) -> None:
        self.stamps.append(stamp_to_ns(msg.header.stamp))
        self.efforts.append(list(msg.effort))


@pytest.fixture
def node(monkeypatch):
    env = ros_test_env()
    for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE'):
        monkeypatch.setenv(k, env[k])
    rclpy.init(args=['--ros-args', '-p', 'use_sim_time:=true'])
    n = MpcNode()
    n.pub_cmd = Commands()
    yield n
    if n.preparation is not None:
        n.preparation.close()
    n.destroy_node()
    rclpy.try_shutdown()


def accel(stamp_ns: int, lin=(0.5, 0.0, 0.0), ang=(0.0, 0.0, 0.0), frame='world'
          ) -> AccelStamped:
    msg = AccelStamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame
    msg.accel.linear.x, msg.accel.linear.y, msg.accel.linear.z = (float(v) for v in lin)
    msg.accel.angular.x, msg.accel.angular.y, msg.accel.angular.z = (float(v) for v in ang)
    return msg


def state(node: MpcNode, stamp_ns: int, q0: float = 0.02) -> None:
    x = np.zeros(N_STATE)
    x[0] = q0
    node._on_joint_state(joint_state_message(stamp_ns, x[0:6], x[6:12], None))
    node._on_odom(trunk_odometry_message(stamp_ns, x))


def test_bad_perturbations_are_rejected_and_not_used(node):
    node._on_accel(accel(0))
    state(node, 0)
    assert node.pub_cmd.stamps == [0]
    bad = [accel(DT_NS, frame='trunk'),                                # wrong frame
           accel(DT_NS, lin=(math.nan, 0.0, 0.0)),                     # non-finite
           accel(DT_NS, lin=(40.0, 30.0, 10.0)),                       # |a| 51 > 50 m/s^2
           accel(DT_NS, ang=(0.0, 120.0, 0.0))]                        # |alpha| > 100
    for i, msg in enumerate(bad):
        node._on_accel(msg)
        assert node.counts['rejected'] == i + 1, msg
        assert DT_NS not in node._accel
    state(node, DT_NS)
    assert node.pub_cmd.stamps == [0]          # x_1 waits: no valid d_1 (lockstep)
    node._on_accel(accel(DT_NS, lin=(40.0, 29.0, 0.0)))   # |a| 49.4: accepted
    assert node.pub_cmd.stamps == [0, DT_NS]
    assert all(math.isfinite(v) for v in node.pub_cmd.efforts[-1])


def test_bad_states_are_rejected(node):
    node._on_accel(accel(0))
    x = np.zeros(N_STATE)
    wrong_names = joint_state_message(0, x[0:6], x[6:12], None)
    wrong_names.name = ['a'] + list(JOINT_NAMES[1:])
    node._on_joint_state(wrong_names)
    nan_state = joint_state_message(0, x[0:6], x[6:12], None)
    nan_state.velocity[2] = math.inf
    node._on_joint_state(nan_state)
    odom = trunk_odometry_message(0, x)
    odom.pose.pose.orientation.w = 2.0         # not a unit quaternion
    node._on_odom(odom)
    late = joint_state_message(DT_NS // 2, x[0:6], x[6:12], None)   # not on the tick grid
    node._on_joint_state(late)
    assert node.counts['rejected'] == 4
    assert node.pub_cmd.stamps == [] and not node._joint and not node._trunk
    state(node, 0)
    assert node.pub_cmd.stamps == [0]
    state(node, 0)                             # the same state again: the same answer
    assert node.pub_cmd.stamps == [0, 0] and node.counts['repeated'] == 1
