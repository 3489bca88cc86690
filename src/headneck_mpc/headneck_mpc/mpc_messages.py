"""ROS messages of the MPC node: the perturbation it accepts and the prediction it publishes."""

from typing import Optional, Tuple

from builtin_interfaces.msg import Duration as DurationMsg
from geometry_msgs.msg import AccelStamped
import numpy as np
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from headneck_common.conventions import JOINT_NAMES, N_Q, NS_PER_S, TRUNK_FRAME, WORLD_FRAME
from headneck_common.messages import finite_vector, MessageError, ns_to_stamp


def perturbation_from_message(msg: AccelStamped, max_linear: float, max_angular: float
                              ) -> np.ndarray:
    """d = [a (m/s^2), alpha (rad/s^2)] (6, world frame) of an AccelStamped, checked as the
    plant checks it: frame ``world`` or empty, finite, |a| <= max_linear, |alpha| <=
    max_angular.

    Raises:
        MessageError: naming the field and the value.
    """
    if msg.header.frame_id not in ('', WORLD_FRAME):
        raise MessageError(f'header.frame_id {msg.header.frame_id!r}, expected {WORLD_FRAME!r}')
    a, w = msg.accel.linear, msg.accel.angular
    return check_perturbation([a.x, a.y, a.z, w.x, w.y, w.z], max_linear, max_angular)


def check_perturbation(values, max_linear: float, max_angular: float) -> np.ndarray:
    """d (6) checked: finite, |a| <= max_linear (m/s^2), |alpha| <= max_angular (rad/s^2).

    Raises:
        MessageError: naming the field (``accel``, ``accel.linear``, ``accel.angular``).
    """
    d = finite_vector(values, 6, 'accel')
    for field, part, limit in (('accel.linear', d[:3], max_linear),
                               ('accel.angular', d[3:], max_angular)):
        norm = float(np.linalg.norm(part))
        if norm > limit:
            raise MessageError(f'{field}: |value| {norm:.6g} > {limit:g} ({part.tolist()})')
    return d


def prediction_message(stamp_ns: int, dt_ns: int,
                       solution: Optional[Tuple[np.ndarray, np.ndarray]]) -> JointTrajectory:
    """The predicted horizon (states xs (N + 1, 12 or 18 with activation states), torques us
    (N, 6)) as a JointTrajectory stamped ``stamp_ns``, frame ``trunk``: positions q (rad),
    velocities qd (rad/s), effort (N m: the commands), time_from_start = k dt; no points
    without a solution."""
    msg = JointTrajectory()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = TRUNK_FRAME
    msg.joint_names = list(JOINT_NAMES)
    if solution is None:
        return msg
    xs, us = solution
    for k, xk in enumerate(xs):
        pt = JointTrajectoryPoint()
        pt.positions = [float(v) for v in xk[:N_Q]]
        pt.velocities = [float(v) for v in xk[N_Q:2 * N_Q]]
        if k < len(us):
            pt.effort = [float(v) for v in us[k]]
        sec, nsec = divmod(k * dt_ns, NS_PER_S)
        pt.time_from_start = DurationMsg(sec=int(sec), nanosec=int(nsec))
        msg.points.append(pt)
    return msg
