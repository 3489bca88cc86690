"""A 3 s lockstep trial over topics with the shipped stack: every tick recorded once."""

from pathlib import Path
import subprocess
import sys

import pytest

from headneck_common.testing import ros_test_env
from headneck_bag import bag
from headneck_bag.trial_summary import read_trial

pytestmark = pytest.mark.process

ROOT = Path(__file__).resolve().parents[1]
DURATION = 3.0  # s, 600 ticks of 5 ms


def test_lockstep_trial_records_every_tick(tmp_path):
    d = tmp_path / 'bag'
    r = subprocess.run([sys.executable, '-m', 'headneck_bringup.launcher', '--stack',
                        str(ROOT / 'config' / 'stack.yaml'), '--mode', 'lockstep',
                        '--duration', str(DURATION), '--bag-dir', str(d), '--no-progress'],
                       env=ros_test_env(), capture_output=True, text=True, timeout=170)
    assert r.returncode == 0, r.stdout + r.stderr
    counts = {t: n for t, _, n in bag.bag_summary(d)['topics']}
    ticks = int(round(DURATION / 0.005))
    # states x_0..x_ticks (the plant publishes the final state too), one u_k each; the
    # player sends d_{k+1} on /clock t_k (lookahead 1), so d_0..d_{ticks+1}
    for t in ('/clock', '/headneck/joint_states', '/trunk/odom', '/headneck/torque_cmd'):
        assert counts[t] == ticks + 1, (t, counts[t], r.stdout)
    # head pose and twist for viewers every 4th tick (head_rate 50 Hz): x_0, x_4, ..., x_600
    for t in ('/headneck/head_pose', '/headneck/head_twist'):
        assert counts[t] == ticks // 4 + 1, (t, counts[t], r.stdout)
    assert counts['/trunk/accel'] == ticks + 2, (counts['/trunk/accel'], r.stdout)
    assert 'deadline misses 0' in r.stdout
    # independent reader (rosbags): every tick's state, command and perturbation, once each
    n = read_trial(d)
    assert n.t0_ns == 0 and n.plant.get('state') == 'finished', n.plant
    for t in ('/headneck/joint_states', '/headneck/torque_cmd'):
        assert n.distinct_from_t0[t] == n.from_t0[t] == ticks + 1, (t, n)
    assert n.distinct_from_t0['/trunk/accel'] == ticks + 2, n
    assert int(n.plant['tick']) == ticks and int(n.plant['deadline_misses']) == 0
    assert '0 stale left' in r.stdout
