"""The recorder's parameters and the topics it knows (declared by recorder_node, checked here).

Every parameter is read-only (set at start: a params file or ``-p``); units in the
descriptions. :data:`KNOWN_TYPES` lists the topics of docs/interfaces.md with their types, so
the recorder subscribes to them before any publisher exists (no first tick missed); other
topics get their type from the graph.
"""

from typing import Any, Dict, List, Mapping, Tuple

from headneck_common.conventions import (
    CLOCK_TOPIC, DIAGNOSTICS_TOPIC, HEAD_IMU_TOPIC, HEAD_POSE_TOPIC, HEAD_TWIST_TOPIC,
    JOINT_STATES_TOPIC, MARKERS_TOPIC, ODOM_TOPIC, PERTURBATION_TOPIC, PLANT_START_TOPIC,
    RECORDER_READY_TOPIC, SICKNESS_TOPIC, TICK_STATUS_TOPIC, TORQUE_CMD_TOPIC, TRUNK_IMU_TOPIC)
from headneck_common.node import ParameterSpec, SAMPLES_QOS

KNOWN_TYPES: Dict[str, str] = {
    PERTURBATION_TOPIC: 'geometry_msgs/msg/AccelStamped',
    JOINT_STATES_TOPIC: 'sensor_msgs/msg/JointState',
    ODOM_TOPIC: 'nav_msgs/msg/Odometry',
    TORQUE_CMD_TOPIC: 'sensor_msgs/msg/JointState',
    HEAD_POSE_TOPIC: 'geometry_msgs/msg/PoseStamped',
    HEAD_TWIST_TOPIC: 'geometry_msgs/msg/TwistStamped',
    MARKERS_TOPIC: 'visualization_msgs/msg/MarkerArray',
    DIAGNOSTICS_TOPIC: 'diagnostic_msgs/msg/DiagnosticArray',
    CLOCK_TOPIC: 'rosgraph_msgs/msg/Clock',
    PLANT_START_TOPIC: 'std_msgs/msg/Header',
    TICK_STATUS_TOPIC: 'std_msgs/msg/Header',
    HEAD_IMU_TOPIC: 'sensor_msgs/msg/Imu',
    TRUNK_IMU_TOPIC: 'sensor_msgs/msg/Imu',
    SICKNESS_TOPIC: 'diagnostic_msgs/msg/DiagnosticArray',
}
"""Types of the docs/interfaces.md topics (``pkg/msg/Type``)."""
DEFAULT_TOPICS: List[str] = list(KNOWN_TYPES)
"""Every topic of docs/interfaces.md."""
COMPRESSIONS = ('none', 'lz4')
"""Values of the ``compression`` parameter."""

PARAMETERS: Tuple[ParameterSpec, ...] = (
    ParameterSpec('output', '', 'bag directory to create (rosbag2 layout)', 'string'),
    ParameterSpec('topics', list(DEFAULT_TOPICS), 'absolute topic names to record',
                  'string_array'),
    ParameterSpec('types', [''], 'pkg/msg/Type per topic, or [""]: the docs/interfaces.md '
                  'type for known topics, "" = take it from the graph once a publisher exists',
                  'string_array'),
    ParameterSpec('chunk_bytes', 4 * 1024 * 1024, 'a chunk is written when it exceeds this '
                  'many bytes (our choice: a cap; flush_period normally closes chunks first)',
                  'integer', imin=1024, imax=1 << 30),
    ParameterSpec('flush_period', 1.0, 'close the open chunk every this many s: the data lost '
                  'on a kill (s)', 'double', fmin=0.01, fmax=60.0),
    ParameterSpec('compression', 'none', 'chunk compression: none | lz4', 'string'),
    ParameterSpec('depth', SAMPLES_QOS.depth, 'subscription queue depth (messages)', 'integer',
                  imin=10, imax=100000),
    ParameterSpec('write_period', 0.05, 'period of the bag write timer (s); our choice',
                  'double', fmin=0.001, fmax=1.0),
    ParameterSpec('diagnostics_period', 1.0, 'period of /diagnostics (s), 1 Hz as the contract '
                  'says', 'double', fmin=0.1, fmax=60.0),
    ParameterSpec('discovery_period', 0.2, 'period of the graph query for topics of unknown '
                  'type and of the matched-publisher check (s); our choice', 'double',
                  fmin=0.01, fmax=10.0),
    ParameterSpec('ready_topics', [''], 'recorded topics that must each have a matched '
                  'publisher before ready_topic is published ([""] = none: ready at once)',
                  'string_array'),
    ParameterSpec('ready_topic', RECORDER_READY_TOPIC, 'latched std_msgs/Header published '
                  'once every ready_topics topic is matched', 'string'),
)


def topic_types(topics: List[str], types: List[str]) -> List[str]:
    """The ``types`` parameter one per topic ("" = the known type or from the graph) for the
    ``topics`` parameter (every name absolute); ValueError naming the parameter. Shared by the
    recorder and the live view."""
    types = [] if list(types) == [''] else list(types)
    if types and len(types) != len(topics):
        raise ValueError(f'parameter types: {len(types)} entries for {len(topics)} topics '
                         '(give one per topic, "" to discover from the graph)')
    for name in topics:
        if not name.startswith('/'):
            raise ValueError(f'parameter topics: {name!r} is not an absolute topic name')
    return types or [''] * len(topics)


def check_parameters(values: Mapping[str, Any]) -> Dict[str, Any]:
    """Checks beyond the declared ranges (ValueError naming the parameter); returns the values
    with ``types`` one per topic ("" = known type or from the graph) and ``ready_topics``
    without empty entries."""
    out = dict(values)
    if not out['output']:
        raise ValueError('parameter output: the bag directory is required')
    topics = list(out['topics'])
    out['types'] = topic_types(topics, list(out['types']))
    out['ready_topics'] = [t for t in out['ready_topics'] if t]
    for name in out['ready_topics']:
        if name not in topics:
            raise ValueError(f'parameter ready_topics: {name!r} is not one of the recorded '
                             f'topics {topics}')
    if out['compression'] not in COMPRESSIONS:
        raise ValueError(f'parameter compression: {out["compression"]!r} (none | lz4)')
    return out
