"""What is not matched yet at start-up: a wire of the stack without its publisher, a
subscriber or compatible QoS (from the ROS graph), or the recorder without its ready message.
Used by the launcher's start-up loop; each returns one line for the failure, or None."""

from typing import Mapping, Optional

from headneck_bringup.plan import Plan, ready_topics
from headneck_bringup.stack import Wire
from headneck_common.conventions import RECORDER_READY_TOPIC


def wire_problem(node, nodes: Mapping[str, object], w: Wire) -> Optional[str]:
    """Why wire ``w`` is not matched in ``node``'s view of the graph (None: matched);
    ``nodes``: the stack's nodes by key (their ``node_name``)."""
    from rclpy.qos import QoSCompatibility, qos_check_compatible
    pubs = [i for i in node.get_publishers_info_by_topic(w.topic)
            if i.node_name == nodes[w.publisher].node_name]
    if not pubs:
        return f'topic {w.topic}: no publisher from {w.publisher} ' \
               f'(node {nodes[w.publisher].node_name})'
    subs = node.get_subscriptions_info_by_topic(w.topic)
    for s in w.subscribers:
        mine = [i for i in subs if i.node_name == nodes[s].node_name]
        if not mine:
            return f'topic {w.topic}: subscriber {s} (node {nodes[s].node_name}) ' \
                   f'not matched'
        ok = [qos_check_compatible(pubs[0].qos_profile, i.qos_profile)[0]
              != QoSCompatibility.ERROR for i in mine]
        if not any(ok):
            return f'topic {w.topic}: {s} subscribes with QoS incompatible with ' \
                   f'{w.publisher}'
    return None


def recorder_problem(plan: Plan, numbers: Mapping[str, float]) -> str:
    """Why the recorder is not ready: its topics without a matched publisher (from its
    last /diagnostics, if any yet)."""
    topics = ready_topics(plan)
    missing = [t for t in topics if numbers.get(f'{t} matched_publishers', 0.0) < 1]
    return (f'recorder: no {RECORDER_READY_TOPIC} yet; subscriptions without a matched '
            f'publisher: {", ".join(missing) if missing else "(none reported yet)"}')
