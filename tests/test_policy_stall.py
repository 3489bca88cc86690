"""A stall injected into the real-time MPC is covered by the plant's policy follower.

Processes: the MPC (real time, ``stall_at_tick``/``stall_ticks``: it answers nothing for 20
ticks once) and the plant (real time, 200 Hz wall timer, start gate, ``end_time``); the test
node plays the perturbation player (d = 0 stamped t_k for each state) and records the plant's
per-tick status and its diagnostics. Not timed: the head must stay up through the stall (the
plant exits 0 at end_time), the stalled ticks must be policy ticks (counted by the plant and
visible in /headneck/tick_status), and held ticks few.
"""

from pathlib import Path
import time
from typing import Callable, Dict, List

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from headneck_common.conventions import TICK_STATUS_TOPIC
from headneck_common.messages import stamp_to_ns
from headneck_common.node import DATA_QOS, DIAGNOSTICS_QOS
from headneck_common.testing import ros_args, ros_test_env, start_node, stop_process
from headneck_plant.policy import HELD, POLICY

pytestmark = [pytest.mark.node, pytest.mark.process, pytest.mark.realtime]

STALL_TICKS = 20
STALL_AFTER = 100
"""Answers before the stall (our choice: 0.5 s after the start gate, the loop settled)."""
END_TIME = 1.5
"""s of plant time (300 ticks: the stall and 1 s after it)."""
MATCH_TIMEOUT = 90.0
"""s: two node processes start and discover each other on a busy 2-core machine."""
POLICY_TICKS_MIN = 15
"""Of the 20 stalled ticks at least 15 must be policy ticks: a few may fall on ticks the MPC
answered late anyway, or be seen as its own late answers (large margin, no timing)."""
HELD_TICKS_MAX = 10
"""Held ticks: only misses no policy covers (u_0 late at the start; a host stall > 25
ticks). Large margin for a loaded CI machine; the stall itself must not cause any."""


class Probe:
    """Plays the player; keeps the plant's tick status and last diagnostics values."""

    def __init__(self, env) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(env['ROS_DOMAIN_ID']))
        self.node = rclpy.create_node('stall_probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.status: Dict[int, str] = {}
        self.plant_diag: Dict[str, str] = {}
        self.pub_accel = self.node.create_publisher(AccelStamped, '/trunk/accel', DATA_QOS)
        self.node.create_subscription(JointState, '/headneck/joint_states', self._on_state,
                                      DATA_QOS)
        self.node.create_subscription(Header, TICK_STATUS_TOPIC, self._on_status, DATA_QOS)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag,
                                      DIAGNOSTICS_QOS)

    def _on_state(self, msg: JointState) -> None:
        out = AccelStamped()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = 'world'
        self.pub_accel.publish(out)             # d = 0 (trunk at rest) for this tick

    def _on_status(self, msg: Header) -> None:
        self.status[stamp_to_ns(msg.stamp)] = msg.frame_id

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.startswith('plant_node'):
                self.plant_diag = {kv.key: kv.value for kv in st.values}

    def spin_until(self, done: Callable[[], bool], timeout: float, what: str, logs) -> None:
        deadline = time.monotonic() + timeout
        while not done():
            if time.monotonic() > deadline:
                text = '\n'.join(f'--- {p}:\n{p.read_text()[-3000:]}' for p in logs)
                pytest.fail(f'timeout ({timeout} s) waiting for {what}\n{text}')
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)


def longest_run(status: Dict[int, str], value: str) -> List[int]:
    """Stamps of the longest run of consecutive ticks with ``value``."""
    best: List[int] = []
    run: List[int] = []
    for stamp in sorted(status):
        if status[stamp] == value and (not run or stamp - run[-1] == 5_000_000):
            run.append(stamp)
        elif status[stamp] == value:
            run = [stamp]
        else:
            run = []
        if len(run) > len(best):
            best = list(run)
    return best


def test_a_stalled_mpc_is_covered_by_the_policy(monkeypatch, tmp_path: Path):
    env = ros_test_env()
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    probe = Probe(env)
    procs = []
    mpc_log, plant_log = tmp_path / 'mpc.log', tmp_path / 'plant.log'
    try:
        procs.append(start_node('headneck_mpc.mpc_node', ros_args(
            {'stall_at_tick': STALL_AFTER, 'stall_ticks': STALL_TICKS}), env=env, log=mpc_log))
        node = probe.node
        probe.spin_until(lambda: node.count_subscribers('/headneck/joint_states') >= 2
                         and node.count_publishers('/headneck/torque_cmd') >= 1,
                         MATCH_TIMEOUT, 'the MPC node endpoints', [mpc_log])
        plant = start_node('headneck_plant.plant_node', ros_args(
            {'mode': 'realtime', 'end_time': END_TIME, 'marker_rate': 0.0,
             'diagnostics_rate': 5.0}), env=env, log=plant_log)
        procs.append(plant)
        probe.spin_until(lambda: plant.poll() is not None, MATCH_TIMEOUT + 30.0,
                         'the plant to finish', [mpc_log, plant_log])
        probe.spin_until(lambda: probe.plant_diag.get('state') in ('finished', 'limit_stop'),
                         5.0, 'the plant final diagnostics', [plant_log])
    finally:
        for proc in procs:
            stop_process(proc)
        probe.close()
    assert plant.returncode == 0, plant_log.read_text()[-3000:]   # the head stayed up
    assert 'stall of 20 ticks after 100 answers' in mpc_log.read_text()
    diag = probe.plant_diag
    policy_ticks, held = int(diag['policy_ticks']), int(diag['held_ticks'])
    assert policy_ticks >= POLICY_TICKS_MIN, diag
    assert held <= HELD_TICKS_MAX, diag
    assert int(diag['deadline_misses']) == policy_ticks + held, diag
    # the stall in the per-tick status: one run of >= 15 consecutive policy ticks
    assert len(longest_run(probe.status, POLICY)) >= POLICY_TICKS_MIN, probe.status
    assert sum(v == HELD for v in probe.status.values()) <= HELD_TICKS_MAX
