"""A node stopped with SIGINT or SIGTERM while its callbacks run exits 0, without a traceback.

With rclpy's own signal handler the context was shut down from the signal while the
EventsExecutor went on running queued callbacks, which then published into the invalid
context (seen in CI: the MPC node exited 1 at the end of a trial). The node below publishes at
1 kHz from a timer and again from its subscription callback (after 0.5 ms of work), so a stop
lands among running callbacks: with rclpy's handler the first SIGINT stop failed here that way.
"""

from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest

from headneck_common.testing import ros_test_env, stop_process

NODE = '''
from pathlib import Path
import sys
import time

from rclpy.node import Node
from std_msgs.msg import Header

from headneck_common.node import DATA_QOS, PUBLISHER_QOS, run_closing_node

READY = Path(sys.argv[1])


class Echo(Node):
    executor_kind = 'events'

    def __init__(self):
        super().__init__('stop_signal_echo')
        self.received = 0
        self.pub_x = self.create_publisher(Header, 'stop_signal/x', PUBLISHER_QOS)
        self.pub_y = self.create_publisher(Header, 'stop_signal/y', PUBLISHER_QOS)
        self.create_subscription(Header, 'stop_signal/x', self.on_x, DATA_QOS)
        self.create_timer(0.001, lambda: self.pub_x.publish(Header()))

    def on_x(self, msg):
        time.sleep(0.0005)   # a callback with work in it (the MPC's tick is about this long)
        self.pub_y.publish(msg)
        self.received += 1
        if self.received == 200:
            READY.write_text('ready')

    def close(self):
        pass


run_closing_node('stop_signal_echo', Echo, [])
'''

STOPS = 10
"""Stops per signal, our choice (with rclpy's handler a scripted loop of such stops failed 10
times in 25)."""


@pytest.mark.process
@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_stop_signal_among_running_callbacks_exits_0(tmp_path: Path, signum: int):
    script = tmp_path / 'echo_node.py'
    script.write_text(NODE)
    env = ros_test_env()
    for i in range(STOPS):
        ready = tmp_path / f'ready_{i}'
        log = tmp_path / f'echo_{i}.log'
        with open(log, 'w') as out:
            proc = subprocess.Popen([sys.executable, str(script), str(ready)], env=env,
                                    stdout=out, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 30.0
            while not ready.exists():
                assert proc.poll() is None, log.read_text()
                assert time.monotonic() < deadline, f'stop {i}: no messages\n{log.read_text()}'
                time.sleep(0.05)
            proc.send_signal(signum)
            code = proc.wait(timeout=10.0)
        finally:
            stop_process(proc)
        text = log.read_text()
        assert code == 0 and 'Traceback' not in text, f'stop {i}: exit {code}\n{text}'
