"""The MPC node in-process: input validation in the subscription callbacks, and which states
the real-time node answers from the plan.

The callbacks are called directly with messages (no DDS traffic); the command publisher is
replaced by a list, so the test sees exactly which states were answered. Lockstep
(``use_sim_time``): a state is answered with the perturbation of the same stamp.
"""

import math
import os
import threading
from typing import List

from geometry_msgs.msg import AccelStamped
import numpy as np
import pytest
import rclpy

from headneck_plant.conventions import JOINT_NAMES, N_STATE
from headneck_plant.node_common import (
    joint_state_message, ns_to_stamp, stamp_to_ns, trunk_odometry_message)
from headneck_plant.testing import ros_test_env
from headneck_mpc.background import THREAD_NAME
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


def _node(monkeypatch, lockstep: bool):
    env = ros_test_env()
    for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE'):
        monkeypatch.setenv(k, env[k])
    rclpy.init(args=['--ros-args', '-p', f'use_sim_time:={str(lockstep).lower()}'])
    n = MpcNode()
    n.pub_cmd = Commands()
    return n


def _close(n: MpcNode) -> None:
    if n.preparation is not None:
        n.preparation.close()
    n.destroy_node()
    rclpy.try_shutdown()


@pytest.fixture
def node(monkeypatch):
    n = _node(monkeypatch, lockstep=True)
    yield n
    _close(n)


@pytest.fixture
def realtime_node(monkeypatch):
    n = _node(monkeypatch, lockstep=False)
    yield n
    _close(n)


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
    assert node.pub_cmd.efforts[1] == node.pub_cmd.efforts[0]


@pytest.mark.skipif(not os.path.isdir('/proc/self/task'), reason='Linux /proc only')
def test_the_preparation_runs_on_the_named_thread(node):
    """The thread the stack moves by name exists, and preparations run on it."""
    prep = node.preparation
    assert prep is not None and prep.named
    with open(f'/proc/self/task/{prep._thread.native_id}/comm') as f:
        assert f.read().strip() == THREAD_NAME
    ran_on = []
    inner = prep._prepare
    prep._prepare = lambda: (ran_on.append(threading.get_native_id()), inner())
    node._on_accel(accel(0))
    state(node, 0)
    node._on_accel(accel(DT_NS))
    state(node, DT_NS)                         # waits for the preparation of tick 0
    assert ran_on and set(ran_on) == {prep._thread.native_id}
    assert node.pub_cmd.stamps == [0, DT_NS] and node.counts['prepare_late'] >= 0


def _grid(ns: int) -> int:
    return ns - ns % DT_NS


def test_realtime_late_states_alternate_plan_and_solve(realtime_node):
    """States arriving after their deadline: the first is solved (no plan yet), then plan
    answer and solve alternate; a state on time is solved; every state gets a command."""
    n = realtime_node
    past = _grid(n.get_clock().now().nanoseconds) - 200 * DT_NS   # 1 s late
    n._on_accel(accel(past))
    for k in range(5):
        state(n, past + k * DT_NS, q0=0.02 + 0.001 * k)
    stamps = [past + k * DT_NS for k in range(5)]
    assert n.pub_cmd.stamps == stamps
    assert (n.counts['answered'], n.counts['answered_from_plan']) == (3, 2)
    fresh = _grid(n.get_clock().now().nanoseconds) + 10 * DT_NS   # not late
    n._on_accel(accel(fresh))
    state(n, fresh)
    assert n.pub_cmd.stamps[-1] == fresh and n.counts['answered'] == 4
    state(n, fresh + DT_NS)
    assert n.counts['answered'] == 5            # on time: solved even after a solve


def test_realtime_plan_answer_is_the_planned_torque(realtime_node):
    n = realtime_node
    past = _grid(n.get_clock().now().nanoseconds) - 200 * DT_NS
    n._on_accel(accel(past))
    state(n, past)                             # solved
    planned = n.controller.planned_torque(1)
    state(n, past + DT_NS)                     # late, after a solve: from the plan
    assert n.counts['answered_from_plan'] == 1
    assert n.pub_cmd.efforts[-1] == [float(v) for v in planned]


def test_realtime_states_waiting_for_a_perturbation(realtime_node):
    """Complete states held while no perturbation exists: when one arrives, the older ones
    are answered from the plan (none yet: skipped), the newest is solved."""
    n = realtime_node
    fresh = _grid(n.get_clock().now().nanoseconds) + 40 * DT_NS
    state(n, fresh)
    state(n, fresh + DT_NS)
    assert n.pub_cmd.stamps == []
    n._on_accel(accel(fresh + DT_NS))
    assert n.pub_cmd.stamps == [fresh + DT_NS]
    assert (n.counts['skipped'], n.counts['answered']) == (1, 1)
    state(n, fresh + 2 * DT_NS)
    state(n, fresh + 3 * DT_NS)
    assert n.pub_cmd.stamps[-2:] == [fresh + 2 * DT_NS, fresh + 3 * DT_NS]
