"""ROS messages of the plant's outputs: head pose and twist, body markers (frame ``trunk``).

Message packing (the values come from :class:`headneck_plant.plant.PlantLoop`) and
:class:`PlantOutputs`, which publishes them off the command round trip; the state messages
shared with the MPC are in :mod:`headneck_common.node`.
"""

from dataclasses import dataclass
import time
from typing import Any, List, Mapping, Sequence, Tuple

from builtin_interfaces.msg import Duration as DurationMsg, Time
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

from headneck_common.conventions import HEAD_FRAME, TRUNK_FRAME
from headneck_common.messages import ns_to_stamp
from headneck_common.node import PUBLISHER_QOS
from headneck_common.wire import header_bytes, imu_bytes
from headneck_plant.markers import MarkerShape
from headneck_plant.plant import HeadSignals, PlantLoop
from headneck_plant.policy import FRESH
from headneck_plant.stats import Histogram

MARKER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
"""Visual only: reliable so that RViz's default (reliable) subscription matches; depth 1, only
the newest pose matters."""

MARKER_COLOURS = {'link1': (0.85, 0.75, 0.6), 'link2': (0.85, 0.75, 0.6),
                  'head': (0.95, 0.8, 0.7)}
"""RGB of each shape (our choice, bone / skin tones); others grey."""


def head_pose_message(stamp: Time, head: HeadSignals) -> PoseStamped:
    """The head relative to the trunk: CoM position (m) and orientation, frame ``trunk``."""
    pose = PoseStamped()
    pose.header.stamp = stamp
    pose.header.frame_id = TRUNK_FRAME
    pp, po = pose.pose.position, pose.pose.orientation
    pp.x, pp.y, pp.z = (float(v) for v in head.position)
    po.x, po.y, po.z, po.w = (float(v) for v in head.orientation)
    return pose


def head_twist_message(stamp: Time, head: HeadSignals) -> TwistStamped:
    """The head relative to the trunk: CoM velocity (m/s) and angular velocity (rad/s),
    frame ``trunk``."""
    twist = TwistStamped()
    twist.header.stamp = stamp
    twist.header.frame_id = TRUNK_FRAME
    tl, ta = twist.twist.linear, twist.twist.angular
    tl.x, tl.y, tl.z = (float(v) for v in head.velocity)
    ta.x, ta.y, ta.z = (float(v) for v in head.angular_velocity)
    return twist


def marker_array_message(stamp: Time, shapes: Sequence[MarkerShape]) -> MarkerArray:
    """Rods (cylinders) and head (sphere) as markers of namespace ``headneck``, frame
    ``trunk``, ids in the order of ``shapes``, no lifetime limit."""
    arr = MarkerArray()
    for i, shape in enumerate(shapes):
        m = Marker()
        m.header.stamp = stamp
        m.header.frame_id = TRUNK_FRAME
        m.ns = 'headneck'
        m.id = i
        m.type = Marker.CYLINDER if shape.kind == 'cylinder' else Marker.SPHERE
        m.action = Marker.ADD
        mp, mo = m.pose.position, m.pose.orientation
        mp.x, mp.y, mp.z = (float(v) for v in shape.position)
        mo.x, mo.y, mo.z, mo.w = (float(v) for v in shape.orientation)
        m.scale.x, m.scale.y, m.scale.z = (float(v) for v in shape.scale)
        m.color.r, m.color.g, m.color.b = MARKER_COLOURS.get(shape.name, (0.7, 0.7, 0.7))
        m.color.a = 1.0
        m.lifetime = DurationMsg(sec=0, nanosec=0)
        arr.markers.append(m)
    return arr


@dataclass(frozen=True)
class OutputRates:
    """Ticks between the messages of each output (0 = none): the per-tick state, command and
    status are the canonical record; these are derived from it (the analysis recomputes them
    from the joint states with the same functions) and sent at what their consumers need.

    Attributes:
        markers: body markers (viewers).
        head: head pose and twist (viewers, the live view's head transform).
        imu: the virtual IMUs (the sickness node's model step).
    """

    markers: int = 0
    head: int = 1
    imu: int = 1


def _due(every: int, k: int) -> bool:
    """Tick ``k`` carries an output sent every ``every`` ticks (0 = never)."""
    return every > 0 and k % every == 0


class PlantOutputs:
    """The plant's outputs besides the MPC's inputs: the tick status and IMUs of the last step
    (stamp t_{k-1}) and head pose, twist (and markers) of the published x_k. They become
    pending (:meth:`step_done`, :meth:`state_published`) and are built and published later,
    off the command round trip (:meth:`flush`, or :meth:`collect` now and :meth:`publish`
    later).

    Args:
        node: the rclpy node that owns the publishers.
        loop: the plant loop whose x_k and last step they describe.
        rates: ticks between the messages of each derived output.
        status_every: a tick status for every step; else only for the steps whose torque
            was not a fresh command (the ordinary step needs no message: a bag then says
            where every tick's torque came from by the statuses it has).
        topics: topic of each output: status, pose, twist, markers, head_imu, trunk_imu.
        imu: publish the virtual IMUs.
    """

    def __init__(self, node, loop: PlantLoop, rates: OutputRates, topics: Mapping[str, str],
                 imu: bool, status_every: bool = True) -> None:
        self.loop = loop
        self.rates = rates
        self.status_every = status_every
        pub = PUBLISHER_QOS
        self.pub_pose = node.create_publisher(PoseStamped, topics['pose'], pub)
        self.pub_twist = node.create_publisher(TwistStamped, topics['twist'], pub)
        self.pub_markers = node.create_publisher(MarkerArray, topics['markers'], MARKER_QOS)
        self.pub_status = node.create_publisher(Header, topics['status'], pub)
        self.pub_imu = None
        if imu:
            self.pub_imu = (node.create_publisher(Imu, topics['head_imu'], pub),
                            node.create_publisher(Imu, topics['trunk_imu'], pub))
        self.imu_cost = Histogram()
        """Wall time of each step's IMU evaluation and message fill (monotonic clock), s."""
        self._status_pending = False
        self._outputs_pending = False

    def step_done(self) -> None:
        """A step x_{k-1} -> x_k was made: its tick status (and IMUs) are pending."""
        self._status_pending = True

    def state_published(self) -> None:
        """x_k was published: its head pose, twist (and markers) are pending."""
        self._outputs_pending = True

    def flush(self) -> None:
        """Publish whatever is pending."""
        self.publish(self.collect())

    @staticmethod
    def publish(outputs: List[Tuple[Any, Any]]) -> None:
        """Publish (publisher, message) pairs of :meth:`collect`."""
        for publisher, msg in outputs:
            publisher.publish(msg)

    def collect(self) -> List[Tuple[Any, Any]]:
        """The pending outputs as (publisher, message) pairs, built now from x_k and the last
        step, to be published later (lockstep: after x_{k+1}); nothing pending afterwards."""
        out: List[Tuple[Any, Any]] = []
        loop = self.loop
        if self._status_pending:
            self._status_pending = False
            stamp_ns = loop.stamp_ns(loop.k - 1)
            if self.status_every or loop.last_source != FRESH:
                out.append((self.pub_status, header_bytes(stamp_ns, loop.last_source)))
            if self.pub_imu is not None and _due(self.rates.imu, loop.k - 1):
                out += self._imu_outputs(stamp_ns)
        if not self._outputs_pending:
            return out
        self._outputs_pending = False
        k = loop.k
        stamp = ns_to_stamp(loop.stamp_ns())
        if _due(self.rates.head, k):
            head = loop.head()
            out.append((self.pub_pose, head_pose_message(stamp, head)))
            out.append((self.pub_twist, head_twist_message(stamp, head)))
        if _due(self.rates.markers, k):
            out.append((self.pub_markers, marker_array_message(stamp, loop.markers())))
        return out

    def _imu_outputs(self, stamp_ns: int) -> List[Tuple[Any, Any]]:
        """The IMU messages of the last step (stamp t_{k-1}, PlantLoop.imu), serialized; the
        evaluation and packing are timed (imu_cost; the publication is not)."""
        start = time.monotonic_ns()
        out = self.loop.imu()
        if out is None:
            return []
        head = imu_bytes(stamp_ns, HEAD_FRAME, out['head_f'], out['head_omega'],
                         out['head_quat'])
        trunk = imu_bytes(stamp_ns, TRUNK_FRAME, out['trunk_f'], out['trunk_omega'],
                          out['trunk_quat'])
        self.imu_cost.add((time.monotonic_ns() - start) / 1e9)
        return [(self.pub_imu[0], head), (self.pub_imu[1], trunk)]
