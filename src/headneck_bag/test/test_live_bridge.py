"""Live view core: channel table and schema texts, drop counting, CDR of the TF, and the
Foxglove WebSocket server checked with a protocol client of our own (headneck_bag.live_client,
written against the published spec, not foxglove-sdk's) and independent CDR decoders
(rosbags' Jazzy type store, mcap_ros2's schema-built decoders). No rclpy node, no DDS."""

import socket
import time

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from mcap_ros2._dynamic import generate_dynamic
from nav_msgs.msg import Odometry
import pytest
from rclpy.serialization import serialize_message
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from sensor_msgs.msg import JointState

from headneck_bag import bag, live_bridge, live_tf
from headneck_bag.live_client import FoxgloveClient, SUBPROTOCOL

pytestmark = pytest.mark.unit

STORE = get_typestore(Stores.ROS2_JAZZY)
JS = '/headneck/joint_states'
TYPES = {JS: 'sensor_msgs/msg/JointState', '/trunk/odom': 'nav_msgs/msg/Odometry',
         '/headneck/head_pose': 'geometry_msgs/PoseStamped',
         '/headneck/markers': 'visualization_msgs/msg/MarkerArray'}
TIMEOUT = 10.0
"""s: generous bound on a local WebSocket round trip (the test fails only beyond it)."""


def _odom(k: int) -> Odometry:
    m = Odometry()
    m.header.stamp = Time(sec=100 + k, nanosec=5_000_000 * k)
    m.header.frame_id = 'world'
    m.child_frame_id = 'trunk'
    p = m.pose.pose
    p.position.x, p.position.y, p.position.z = 0.1 * k, -0.2, 1.5
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = 0.0, 0.6, 0.0, 0.8
    m.twist.twist.linear.x = 9.0   # after the pose: must not leak into the transform
    return m


def _head_pose(k: int) -> PoseStamped:
    m = PoseStamped()
    m.header.stamp = Time(sec=7, nanosec=k)
    m.header.frame_id = 'trunk'
    m.pose.position.x, m.pose.position.z = 0.02 * k, 0.25
    m.pose.orientation.x, m.pose.orientation.w = 0.28, 0.96
    return m


def _joint_state(k: int) -> JointState:
    m = JointState()
    m.header.stamp = Time(sec=1, nanosec=k)
    m.header.frame_id = 'trunk'
    m.name = ['lower_pitch', 'upper_pitch']
    m.position = [0.01 * k, -0.5]
    m.velocity = [1.0, 2.0]
    m.effort = [0.5 * k, 0.0]
    return m


# ---------------------------------------------------------------------------------------------
# channel table, schemas
# ---------------------------------------------------------------------------------------------

def test_channel_table_matches_the_recorders_schemas():
    table = live_bridge.channel_table(TYPES)
    assert [c.topic for c in table] == [JS, '/trunk/odom', '/tf', '/headneck/head_pose',
                                        '/headneck/markers']
    by = {c.topic: c for c in table}
    for topic, type_name in TYPES.items():
        c = by[topic]
        assert c.type == bag.full_type(type_name)
        assert (c.encoding, c.schema_encoding) == ('cdr', 'ros2msg')
        # the same text the recorder writes as the MCAP schema of that type
        assert c.schema == bag.message_definition(c.type)
    assert by['/headneck/markers'].schema.count('MSG: std_msgs/Header') == 1
    tf = by['/tf']
    assert tf.type == 'tf2_msgs/msg/TFMessage'
    assert tf.schema.startswith('geometry_msgs/TransformStamped[] transforms\n' + '=' * 80)
    for dep in ('geometry_msgs/TransformStamped', 'geometry_msgs/Transform',
                'geometry_msgs/Vector3', 'geometry_msgs/Quaternion', 'std_msgs/Header',
                'builtin_interfaces/Time'):
        assert tf.schema.count(f'MSG: {dep}\n') == 1, dep
    # rosbags parses it into the field list of its own tf2_msgs/msg/TFMessage
    parsed = get_types_from_msg(tf.schema, 'tf2_msgs/msg/TFMessage')
    assert [f[0] for f in parsed['tf2_msgs/msg/TFMessage'][1]] == ['transforms']
    assert [f[0] for f in parsed['geometry_msgs/msg/TransformStamped'][1]] == [
        'header', 'child_frame_id', 'transform']


def test_channel_table_without_tf_and_bad_input():
    assert [c.topic for c in live_bridge.channel_table(TYPES, tf=False)] == list(TYPES)
    assert [c.topic for c in live_bridge.channel_table({JS: TYPES[JS]})] == [JS]
    with pytest.raises(bag.BagError, match='not an absolute topic'):
        live_bridge.channel_table({'headneck/joint_states': TYPES[JS]})
    with pytest.raises(bag.BagError, match='no_such_msgs'):
        live_bridge.channel_table({'/x': 'no_such_msgs/msg/Thing'})


# ---------------------------------------------------------------------------------------------
# drop-and-count queue
# ---------------------------------------------------------------------------------------------

def test_drop_queue_drops_oldest_and_counts_per_topic():
    q = live_bridge.DropQueue(3)
    assert [q.put('/a', 1, b'1'), q.put('/b', 2, b'2'), q.put('/a', 3, b'3')] == [True] * 3
    assert q.put('/b', 4, b'4') is False     # /a's 1 dropped
    assert q.put('/a', 5, b'5') is False     # /b's 2 dropped
    assert q.dropped == {'/a': 1, '/b': 1} and q.total_dropped == 2
    assert q.high_water == 3 and len(q) == 3
    assert [e[1] for e in q.drain(2)] == [3, 4]
    assert q.drain() == [('/a', 5, b'5')]
    assert q.drain() == [] and len(q) == 0
    with pytest.raises(ValueError, match='capacity'):
        live_bridge.DropQueue(0)


def test_diagnostic_values_without_server():
    q = live_bridge.DropQueue(1)
    q.put('/a', 1, b'')
    q.put('/a', 2, b'')
    values = dict(live_bridge.diagnostic_values(None, q, {'/b': 4}))
    assert values['/a dropped'] == '1' and values['/b lost'] == '4'
    assert values['dropped'] == '1' and values['lost'] == '4' and values['queued'] == '1'
    assert values['clients'] == '0'


# ---------------------------------------------------------------------------------------------
# CDR of the TF
# ---------------------------------------------------------------------------------------------

def test_transforms_from_the_plants_poses():
    t = live_tf.odometry_transform(serialize_message(_odom(3)))
    assert (t.sec, t.nanosec, t.parent, t.child) == (103, 15_000_000, 'world', 'trunk')
    assert t.translation == (0.1 * 3, -0.2, 1.5)      # the float64s as serialized
    assert t.rotation == (0.0, 0.6, 0.0, 0.8)
    h = live_tf.pose_stamped_transform(serialize_message(_head_pose(2)), 'head')
    assert (h.sec, h.nanosec, h.parent, h.child) == (7, 2, 'trunk', 'head')
    assert h.translation == (0.04, 0.0, 0.25) and h.rotation == (0.28, 0.0, 0.0, 0.96)
    # big-endian CDR (another writer) decodes the same
    odom = STORE.deserialize_cdr(serialize_message(_odom(3)), 'nav_msgs/msg/Odometry')
    big = STORE.serialize_cdr(odom, 'nav_msgs/msg/Odometry', little_endian=False)
    assert big[1] == 0 and live_tf.odometry_transform(big) == t


def test_tf_message_decodes_with_rosbags_and_mcap_ros2():
    ts = [live_tf.Transform(5, 6, 'world', 'trunk', (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0)),
          live_tf.Transform(7, 8, 'trunk', 'head', (0.1, 0.0, 0.2), (0.5, 0.5, 0.5, 0.5))]
    data = live_tf.encode_tf_message(ts)
    msg = STORE.deserialize_cdr(data, 'tf2_msgs/msg/TFMessage')
    assert len(msg.transforms) == 2
    a, b = msg.transforms
    assert (a.header.stamp.sec, a.header.stamp.nanosec, a.header.frame_id,
            a.child_frame_id) == (5, 6, 'world', 'trunk')
    assert (a.transform.translation.x, a.transform.translation.z) == (1.0, 3.0)
    assert (b.child_frame_id, b.transform.rotation.w) == ('head', 0.5)
    # decoders built from our schema text, as Foxglove builds them
    dec = generate_dynamic('tf2_msgs/msg/TFMessage', live_tf.tf_definition())
    got = dec['tf2_msgs/msg/TFMessage'](data)
    assert got.transforms[1].header.frame_id == 'trunk'
    assert got.transforms[1].transform.translation.z == 0.2
    assert STORE.deserialize_cdr(live_tf.encode_tf_message([]),
                                 'tf2_msgs/msg/TFMessage').transforms == []


def test_tf_builder_counts_bad_payloads():
    tf = live_tf.TfBuilder()
    assert tf.tf_for(JS, serialize_message(_joint_state(1))) is None
    good = tf.tf_for('/headneck/head_pose', serialize_message(_head_pose(1)))
    msg = STORE.deserialize_cdr(good, 'tf2_msgs/msg/TFMessage')
    assert msg.transforms[0].child_frame_id == 'head'
    assert tf.tf_for('/trunk/odom', serialize_message(_odom(1))[:40]) is None
    assert tf.tf_for('/trunk/odom', b'\x07\x00\x00\x00') is None
    assert (tf.sent, tf.errors) == (1, 2) and tf.last_error.startswith('/trunk/odom: ')


def test_live_bridge_re_exports_the_tf_names():
    for name in ('CdrError', 'CdrReader', 'encode_tf_message', 'TF_TOPIC', 'TfBuilder',
                 'Transform'):
        assert getattr(live_bridge, name) is getattr(live_tf, name)


# ---------------------------------------------------------------------------------------------
# the server, seen by a protocol client
# ---------------------------------------------------------------------------------------------

@pytest.fixture
def server():
    s = live_bridge.LiveServer(live_bridge.channel_table(TYPES),
                               live_bridge.ServerSettings(port=0, backlog=64))
    yield s
    s.stop()


def _wait(cond, timeout=TIMEOUT):
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, 'condition not met in time'
        time.sleep(0.01)


def _data(client, topic, n, timeout=TIMEOUT):
    out = []
    end = time.monotonic() + timeout
    while len(out) < n:
        d = client.recv(max(end - time.monotonic(), 0.001))
        if d is not None and d.topic == topic:
            out.append(d)
    return out


def test_server_speaks_the_protocol(server):
    c = FoxgloveClient(server.url, timeout=TIMEOUT)
    try:
        assert c.subprotocol == SUBPROTOCOL
        assert c.server_info['name'] == 'headneck live_view'
        assert 'cdr' in c.server_info['supportedEncodings']
        chans = c.wait_channels(list(TYPES) + ['/tf'], TIMEOUT)
        js = chans[JS]
        assert (js['encoding'], js['schemaName'], js['schemaEncoding']) == (
            'cdr', 'sensor_msgs/msg/JointState', 'ros2msg')
        assert js['schema'] == bag.message_definition('sensor_msgs/msg/JointState')
        assert chans['/tf']['schemaName'] == 'tf2_msgs/msg/TFMessage'
        assert not any(server.wanted(t) for t in TYPES)
        subs = c.subscribe([JS, '/tf'])
        _wait(lambda: server.subscriptions() == {JS: 1, '/tf': 1})
        assert server.clients() == 1
        # watched: the subscribed topic, and the poses /tf is made of
        assert [server.wanted(t) for t in TYPES] == [True, True, True, False]
        assert not server.wanted('/not/served')
        payloads = [serialize_message(_joint_state(k)) for k in range(5)]
        for k, p in enumerate(payloads):
            server.log(JS, 1_000 + k, p)
        server.log('/headneck/markers', 9, b'\x00\x01\x00\x00')   # not subscribed
        server.log('/trunk/odom', 2_000, serialize_message(_odom(4)))
        got = _data(c, JS, 5)
        assert [d.subscription for d in got] == [subs[JS]] * 5
        assert [d.log_time_ns for d in got] == [1_000 + k for k in range(5)]
        assert [d.payload for d in got] == payloads          # the CDR bytes as given
        msg = STORE.deserialize_cdr(got[3].payload, 'sensor_msgs/msg/JointState')
        assert list(msg.name) == ['lower_pitch', 'upper_pitch'] and msg.position[0] == 0.03
        tf = _data(c, '/tf', 1)[0]
        assert tf.log_time_ns == 2_000
        t = STORE.deserialize_cdr(tf.payload, 'tf2_msgs/msg/TFMessage').transforms[0]
        assert (t.header.frame_id, t.child_frame_id, t.transform.translation.x) == (
            'world', 'trunk', 0.1 * 4)
        assert server.stats[JS].forwarded == 5 and server.stats['/tf'].forwarded == 1
        assert server.stats['/headneck/markers'].forwarded == 1
        # unsubscribing stops the data
        c.unsubscribe([subs[JS]])
        _wait(lambda: JS not in server.subscriptions())
        server.log(JS, 3_000, payloads[0])
        server.log('/headneck/head_pose', 3_001, serialize_message(_head_pose(1)))
        nxt = _data(c, '/tf', 1)[0]
        assert nxt.log_time_ns == 3_001
    finally:
        c.close()
    _wait(lambda: server.clients() == 0)


def test_channel_added_later_is_advertised(server):
    c = FoxgloveClient(server.url, timeout=TIMEOUT)
    try:
        c.wait_channels([JS], TIMEOUT)
        server.add_channel(live_bridge.ChannelSpec(
            '/headneck/tick_status', 'std_msgs/msg/Header',
            bag.message_definition('std_msgs/msg/Header')))
        ch = c.wait_channels(['/headneck/tick_status'], TIMEOUT)['/headneck/tick_status']
        assert ch['schemaName'] == 'std_msgs/msg/Header'
        assert server.topics()[-1] == '/headneck/tick_status'
    finally:
        c.close()


def test_disconnect_and_reconnect(server):
    payload = serialize_message(_joint_state(1))
    for round_ in range(2):
        c = FoxgloveClient(server.url, timeout=TIMEOUT)
        c.wait_channels([JS], TIMEOUT)
        c.subscribe([JS])
        _wait(lambda: server.clients() == 1)
        server.log(JS, round_, payload)
        assert _data(c, JS, 1)[0].log_time_ns == round_
        c.close()
        _wait(lambda: server.clients() == 0)
    assert server.clients_seen() == 2


def test_slow_client_loses_data_and_blocks_nothing(server):
    """A client that stops reading: ``log`` returns at once; the SDK keeps at most its
    backlog (64 here) for it, so it gets far fewer messages than sent; a second, reading
    client gets everything after its subscription."""
    slow = FoxgloveClient(server.url, timeout=TIMEOUT, max_queue=1)
    fast = FoxgloveClient(server.url, timeout=TIMEOUT)
    try:
        for cl in (slow, fast):
            cl.wait_channels([JS], TIMEOUT)
            cl.subscribe([JS])
        _wait(lambda: server.subscriptions().get(JS) == 2)
        big = b'\x00\x01\x00\x00' + bytes(64 * 1024)    # 64 KB: socket buffers fill fast
        n = 600       # ~39 MB for each client, far beyond the kernel's socket buffers
        got_fast = []
        logging_s = 0.0
        batch = 16    # < the backlog: the fast client, read after each batch, can lose none
        for k0 in range(0, n, batch):
            t0 = time.monotonic()
            for k in range(k0, min(k0 + batch, n)):
                server.log(JS, k, big)
            logging_s += time.monotonic() - t0
            got_fast += [d.log_time_ns for d in _data(fast, JS, min(batch, n - k0))]
        assert got_fast == list(range(n))
        # the n log calls never wait for a client: a blocked one would take the TIMEOUT
        assert logging_s < TIMEOUT, logging_s
        got_slow = slow.collect(1.0).get(JS, [])
        assert len(got_slow) < n / 2, len(got_slow)
        assert got_slow and got_slow[-1].log_time_ns == n - 1   # the newest survived
    finally:
        slow.close()
        fast.close()


def test_port_in_use_is_an_error():
    with socket.socket() as sock:
        sock.bind(('127.0.0.1', 0))
        sock.listen(1)
        port = sock.getsockname()[1]
        with pytest.raises(RuntimeError):
            live_bridge.LiveServer([], live_bridge.ServerSettings(port=port))
