"""Live inspection: ``topic list [-t] [-c]``, ``topic echo TOPIC``, ``topic hz TOPIC``,
``topic info TOPIC [-v]``.

What ``ros2 topic list/echo/hz/info`` give, for a ROS install without ros2cli (``ros2 topic``
runs this through :mod:`headneck_bringup.ros2_verbs` there). Works on any topic of
the current ROS_DOMAIN_ID from another process (it discovers the graph itself; there is no
daemon, so each command first waits ``--spin-time`` s for discovery).

Rate statistics (:func:`rate_stats`, ROS-free) are over the receive times of the last
``--window`` messages: rate = 1 / mean period (Hz), period mean/min/max/std (s), jitter p99 =
99th percentile of |period - mean| (s).
"""

import argparse
from collections import deque
import math
import sys
import time
from typing import Any, Deque, Dict, List, Optional, Sequence

import numpy as np

NS_PER_S = 1_000_000_000


# ---------------------------------------------------------------------------------------------
# ROS-free helpers
# ---------------------------------------------------------------------------------------------

def rate_stats(times_ns: Sequence[int]) -> Optional[Dict[str, float]]:
    """Rate statistics of receive times (ns, increasing); None with fewer than 2 samples."""
    if len(times_ns) < 2:
        return None
    t = np.asarray(times_ns, dtype=np.int64)
    periods = np.diff(t).astype(float) / NS_PER_S
    mean = float(periods.mean())
    return {
        'rate': 1.0 / mean if mean > 0 else math.inf,
        'mean': mean,
        'min': float(periods.min()),
        'max': float(periods.max()),
        'std': float(periods.std()),
        'jitter_p99': float(np.percentile(np.abs(periods - mean), 99)),
        'window': int(len(t)),
    }


def format_stats(stats: Dict[str, float]) -> str:
    """Multi-line text like ``ros2 topic hz`` plus jitter p99."""
    return (f'average rate: {stats["rate"]:.3f}\n'
            f'\tmin: {stats["min"]:.6f}s max: {stats["max"]:.6f}s '
            f'std dev: {stats["std"]:.6f}s window: {stats["window"]}\n'
            f'\tmean period: {stats["mean"]:.6f}s jitter p99: {stats["jitter_p99"]:.6f}s')


def format_message(msg: Any, indent: int = 0) -> str:
    """Readable YAML-like dump of a rosidl message (numeric arrays on one line)."""
    lines: List[str] = []
    pad = '  ' * indent
    for name in msg.get_fields_and_field_types():
        value = getattr(msg, name)
        if hasattr(value, 'get_fields_and_field_types'):
            lines.append(f'{pad}{name}:')
            lines.append(format_message(value, indent + 1))
        elif isinstance(value, (list, tuple)) or hasattr(value, 'tolist'):
            items = list(value.tolist() if hasattr(value, 'tolist') else value)
            if items and hasattr(items[0], 'get_fields_and_field_types'):
                lines.append(f'{pad}{name}:')
                for item in items:
                    lines.append(f'{pad}-')
                    lines.append(format_message(item, indent + 1))
            else:
                lines.append(f'{pad}{name}: [{", ".join(_scalar(v) for v in items)}]')
        else:
            lines.append(f'{pad}{name}: {_scalar(value)}')
    return '\n'.join(line for line in lines if line)


def format_info(topic: str, types: Sequence[str], publishers: Sequence[str],
                subscriptions: Sequence[str], verbose: bool = False) -> str:
    """``ros2 topic info`` text: the type, the publisher and subscription counts and, with
    ``verbose``, each endpoint's description (``publishers``, ``subscriptions``: one text per
    endpoint, rclpy's ``str(TopicEndpointInfo)``: node, type, endpoint kind, GID, QoS)."""
    type_text = types[0] if len(types) == 1 else str(list(types))
    if not verbose:
        return (f'Type: {type_text}\nPublisher count: {len(publishers)}\n'
                f'Subscription count: {len(subscriptions)}')
    parts = [f'Type: {type_text}', f'Publisher count: {len(publishers)}', *publishers,
             f'Subscription count: {len(subscriptions)}', *subscriptions]
    return '\n\n'.join(p.rstrip('\n') for p in parts)


def _scalar(v: Any) -> str:
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, bytes):
        return str(list(v))
    return str(v)


# ---------------------------------------------------------------------------------------------
# ROS side
# ---------------------------------------------------------------------------------------------

def _node(name: str):
    """A hidden-ish helper node (no rosout, no parameter services), unique per process."""
    import os
    from rclpy.node import Node
    return Node(f'_{name}_{os.getpid()}', enable_rosout=False, start_parameter_services=False)


def _spin_for(node, seconds: float) -> None:
    import rclpy
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=min(0.05, max(end - time.monotonic(), 0.0)))


def _wait_for_type(node, topic: str, timeout: float) -> str:
    import rclpy
    end = time.monotonic() + timeout
    while True:
        types = sorted({i.topic_type for i in node.get_publishers_info_by_topic(topic)})
        if len(types) == 1:
            return types[0]
        if len(types) > 1:
            raise SystemExit(f'topic {topic}: publishers disagree on the type {types}')
        if time.monotonic() > end:
            raise SystemExit(f'topic {topic}: no publisher within {timeout:g} s '
                             f'(ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE?)')
        rclpy.spin_once(node, timeout_sec=0.05)


def _matching_qos(node, topic: str):
    """Reliable/transient-local only if every publisher offers it (as ros2 topic echo)."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    infos = node.get_publishers_info_by_topic(topic)
    reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(depth=100,
                      reliability=(ReliabilityPolicy.RELIABLE if reliable
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


def cmd_list(node, args: argparse.Namespace) -> int:
    _spin_for(node, args.spin_time)
    names = node.get_topic_names_and_types()
    for name, types in sorted(names):
        line = name
        if args.show_types:
            line += f' [{", ".join(types)}]'
        if args.count:
            line += (f' publishers: {node.count_publishers(name)}'
                     f' subscribers: {node.count_subscribers(name)}')
        print(line)
    return 0


def cmd_info(node, args: argparse.Namespace) -> int:
    """``topic info TOPIC [-v]``; exit 1 (``Unknown topic``) if the graph does not have it."""
    _spin_for(node, args.spin_time)
    types = dict(node.get_topic_names_and_types()).get(args.topic)
    if not types:
        print(f"Unknown topic '{args.topic}'", file=sys.stderr)
        return 1
    pubs = node.get_publishers_info_by_topic(args.topic)
    subs = node.get_subscriptions_info_by_topic(args.topic)
    print(format_info(args.topic, list(types), [str(i) for i in pubs],
                      [str(i) for i in subs], args.verbose))
    return 0


def cmd_echo(node, args: argparse.Namespace) -> int:
    import rclpy
    from headneck_bag.bag import message_class
    type_name = _wait_for_type(node, args.topic, args.timeout)
    received: Deque[Any] = deque()
    node.create_subscription(message_class(type_name), args.topic, lambda m: received.append(m),
                             _matching_qos(node, args.topic))
    limit = 1 if args.once else args.n
    printed = 0
    end = time.monotonic() + args.timeout if limit else math.inf
    while limit == 0 or printed < limit:
        rclpy.spin_once(node, timeout_sec=0.1)
        while received and (limit == 0 or printed < limit):
            print(format_message(received.popleft()))
            print('---', flush=True)
            printed += 1
            end = time.monotonic() + args.timeout
        if time.monotonic() > end:
            print(f'topic {args.topic}: {printed} of {limit} messages within the timeout',
                  file=sys.stderr)
            return 1
    return 0


def cmd_hz(node, args: argparse.Namespace) -> int:
    import rclpy
    from headneck_bag.bag import message_class
    type_name = _wait_for_type(node, args.topic, args.timeout)
    times: Deque[int] = deque(maxlen=args.window)

    def callback(_data: bytes, info: dict) -> None:
        stamp = info.get('received_timestamp', 0) if isinstance(info, dict) else 0
        times.append(int(stamp) if stamp else time.time_ns())

    node.create_subscription(message_class(type_name), args.topic, callback,
                             _matching_qos(node, args.topic), raw=True)
    start = time.monotonic()
    last_print = start
    stats = None
    while args.duration <= 0 or time.monotonic() - start < args.duration:
        rclpy.spin_once(node, timeout_sec=0.05)
        if time.monotonic() - last_print >= 1.0:
            last_print = time.monotonic()
            stats = rate_stats(list(times))
            print(format_stats(stats) if stats else 'no new messages', flush=True)
    stats = rate_stats(list(times))
    if stats is None:
        print(f'topic {args.topic}: fewer than 2 messages in {args.duration:g} s',
              file=sys.stderr)
        return 1
    print(format_stats(stats), flush=True)
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='topic', description=__doc__.split('\n')[0])
    sub = p.add_subparsers(dest='command', required=True)
    ls = sub.add_parser('list', help='topics of the graph')
    ls.add_argument('-t', '--show-types', action='store_true', help='print the types')
    ls.add_argument('-c', '--count', action='store_true',
                    help='print publisher and subscriber counts')
    ls.add_argument('--spin-time', type=float, default=2.0,
                    help='discovery wait before listing (s); ours: Fast DDS localhost discovery '
                    'of a new process takes up to ~1.5 s here')
    inf = sub.add_parser('info', help='type and endpoint counts of a topic')
    inf.add_argument('topic')
    inf.add_argument('-v', '--verbose', action='store_true',
                     help='every endpoint: node, type, GID, QoS')
    inf.add_argument('--spin-time', type=float, default=2.0,
                     help='discovery wait before answering (s); as for list')
    ec = sub.add_parser('echo', help='print messages of a topic')
    ec.add_argument('topic')
    ec.add_argument('-n', type=int, default=0, help='stop after N messages (0: never)')
    ec.add_argument('--once', action='store_true', help='print one message and exit')
    ec.add_argument('--timeout', type=float, default=10.0,
                    help='give up after this long without a publisher or a message (s)')
    hz = sub.add_parser('hz', help='rate statistics of a topic')
    hz.add_argument('topic')
    hz.add_argument('--window', type=int, default=10000,
                    help='messages the statistics are computed over')
    hz.add_argument('--duration', type=float, default=0.0,
                    help='print final statistics and exit after S s (0: run until Ctrl-C)')
    hz.add_argument('--timeout', type=float, default=10.0,
                    help='give up after this long without a publisher (s)')
    return p


def main(argv: Optional[List[str]] = None) -> None:
    """Entry point ``topic``."""
    args = parser().parse_args(argv)
    if args.command in ('echo', 'hz', 'info') and not args.topic.startswith('/'):
        args.topic = '/' + args.topic
    if args.command == 'hz' and args.window < 2:
        raise SystemExit('--window: at least 2 messages')
    import rclpy
    from rclpy.executors import ExternalShutdownException
    code = 0
    rclpy.init()
    node = None
    try:
        node = _node(f'topic_{args.command}')
        code = {'list': cmd_list, 'echo': cmd_echo, 'hz': cmd_hz,
                'info': cmd_info}[args.command](node, args)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(code)


if __name__ == '__main__':
    main()
