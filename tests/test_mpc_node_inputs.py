"""The MPC node in-process: input validation in the subscription callbacks, the policy the
real-time node publishes, and a failed preparation (which states it answers, and when a
preparation wait is late: the pure tests of headneck_mpc.answer and headneck_mpc.background).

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
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from headneck_common.conventions import JOINT_NAMES, N_STATE
from headneck_common.messages import (
    joint_state_message, ns_to_stamp, stamp_to_ns, trunk_odometry_message)
from headneck_common.resources import config_path
from headneck_common.testing import ros_test_env
from headneck_mpc.mpc_node import MpcNode
from headneck_plant.policy_msg import policy_from_message

pytestmark = pytest.mark.node

DT_NS = 5_000_000


class Commands:
    """Stands in for the command publisher: keeps the stamps and efforts published."""

    def __init__(self) -> None:
        self.stamps: List[int] = []
        self.efforts: List[List[float]] = []

    def publish(self, msg) -> None:
        if isinstance(msg, bytes):    # the node publishes its commands serialized
            msg = deserialize_message(msg, JointState)
        self.stamps.append(stamp_to_ns(msg.header.stamp))
        self.efforts.append(list(msg.effort))


def _node(monkeypatch, lockstep: bool, config: str = ''):
    env = ros_test_env()
    for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE'):
        monkeypatch.setenv(k, env[k])
    extra = ['-p', f'config_file:={config_path(config, "headneck_mpc")}'] if config else []
    rclpy.init(args=['--ros-args', '-p', f'use_sim_time:={str(lockstep).lower()}', *extra])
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


@pytest.fixture(params=['', 'mpc_b8ec_untimed_fit.yaml'], ids=['default', 'untimed'])
def realtime_any(monkeypatch, request):
    """A real-time node with the default settings (timed) or the delay-free fit."""
    n = _node(monkeypatch, lockstep=False, config=request.param)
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
        assert DT_NS not in node.planner._accel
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
    assert node.pub_cmd.stamps == [] and not node.planner._joint and not node.planner._trunk
    state(node, 0)
    assert node.pub_cmd.stamps == [0]
    state(node, 0)                             # the same state again: the same answer
    assert node.pub_cmd.stamps == [0, 0] and node.planner.counts['repeated'] == 1
    assert node.pub_cmd.efforts[1] == node.pub_cmd.efforts[0]


def test_a_failed_preparation_stops_the_node(node):
    """A preparation error is sticky (the linearization is half-written). The next state must
    get no command (make_step would run on the shifted, stale linearization), and the node
    stops with exit code 1 naming the cause."""
    prep = node.preparation

    def broken() -> None:
        raise RuntimeError('injected preparation fault')

    node._on_accel(accel(0))
    state(node, 0)
    assert node.pub_cmd.stamps == [0]
    prep.wait(5.0)                             # tick 0's preparation is done (and was good)
    prep._prepare = broken                     # the next preparation fails
    node._on_accel(accel(DT_NS))
    state(node, DT_NS)                         # answered; its preparation then fails
    assert node.pub_cmd.stamps == [0, DT_NS]
    with pytest.raises(RuntimeError, match='injected'):
        prep.wait(5.0)                         # the failure happened (and stays sticky)
    assert not prep.busy
    raised = None
    node._on_accel(accel(2 * DT_NS))
    try:
        state(node, 2 * DT_NS)
    except RuntimeError as exc:                # must not be raised out of the callback
        raised = exc
    assert node.pub_cmd.stamps == [0, DT_NS], 'a command after a failed preparation'
    assert raised is None
    assert node.exit_code == 1 and 'injected preparation fault' in node.failure


def _grid(ns: int) -> int:
    return ns - ns % DT_NS


class Policies:
    """Stands in for the policy publisher: keeps the decoded policies."""

    def __init__(self) -> None:
        self.policies = []

    def publish(self, msg) -> None:
        if isinstance(msg, bytes):    # the node publishes its policies serialized
            msg = deserialize_message(msg, Float64MultiArray)
        self.policies.append(policy_from_message(msg))


def test_realtime_policy_follows_each_command(realtime_any):
    """After each solve the policy of that solve, stamped with the state solved for, covering
    policy_steps steps with its first row (the compact policy, policy_rows 1) and the MPC's
    torque bounds; its u_0 is the command (inside the bounds here). The delay-free MPC's
    policy has feedback gains; the timed MPC's is its plan without them (headneck_mpc.timed:
    the plan's feedback acts on the MPC's own predicted state, which the plant does not
    have)."""
    n = realtime_any
    n.pub_policy = Policies()
    fresh = _grid(n.get_clock().now().nanoseconds) + 40 * DT_NS
    n._on_accel(accel(fresh))
    state(n, fresh)
    state(n, fresh + DT_NS)
    pols = n.pub_policy.policies
    assert [p.stamp_ns for p in pols] == [fresh, fresh + DT_NS]
    assert n.counts['policies'] == 2
    lo, hi = n.settings.torque_bounds()
    p = pols[-1]
    assert p.steps == n.policy_steps == 25 and p.dt_ns == DT_NS
    assert p.rows == n.policy_rows == 1
    np.testing.assert_array_equal(p.tau_min, lo)
    np.testing.assert_array_equal(p.tau_max, hi)
    np.testing.assert_allclose(p.u[0], n.pub_cmd.efforts[-1], atol=1e-12)
    assert np.any(p.K != 0.0) == n.settings.timing.is_zero


def test_lockstep_publishes_no_policy(node):
    assert node.pub_policy is None
