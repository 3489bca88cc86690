"""launch_trial as a process with a small stack (real player + recorder, a failing node)."""

import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from headneck_common.testing import ros_test_env
from headneck_bag import bag, trial_summary

pytestmark = pytest.mark.process

CONFIG = Path(__file__).resolve().parents[3] / 'config'
DT_NS = 5_000_000   # player tick (200 Hz)

STACK = '''
stack:
  mode: realtime
  profile: step_ap
  startup_timeout: 30.0
  shutdown_timeout: 5.0
  record:
    topics: [/trunk/accel, /diagnostics]
    parameters: {{flush_period: 0.5}}
  nodes:
    player:
      module: perturbation_player.player_node
      node_name: perturbation_player
      params_file: {player}
      parameters: {{profile: '${{profile}}', source: '${{source}}'}}
      modes: {{realtime: {{mode: realtime, wait_for_subscribers: 1}}}}
{extra}
  wiring:
    - {{topic: /trunk/accel, publisher: player, subscribers: [recorder]}}
{extra_wire}
'''


def _stack(tmp_path: Path, extra: str = '', extra_wire: str = '') -> Path:
    p = tmp_path / 'stack.yaml'
    p.write_text(STACK.format(player=CONFIG / 'player.yaml', extra=extra,
                              extra_wire=extra_wire))
    return p


def _launch(tmp_path, *args, timeout=60):
    env = ros_test_env()
    return subprocess.run([sys.executable, '-m', 'headneck_bringup.launcher', '--no-progress',
                           *args], env=env, capture_output=True, text=True, timeout=timeout,
                          cwd=tmp_path)


def _no_children_left(tmp_path):
    out = subprocess.run(['ps', '-eo', 'pid,args'], capture_output=True, text=True).stdout
    return [line for line in out.splitlines() if str(tmp_path) in line]


@pytest.mark.realtime
def test_short_realtime_run_records_the_player(tmp_path):
    d = tmp_path / 'bag'
    r = _launch(tmp_path, '--stack', str(_stack(tmp_path)), '--duration', '2',
                '--bag-dir', str(d))
    assert r.returncode == 0, r.stdout + r.stderr
    assert 'all 1 topics matched' in r.stdout
    s = bag.bag_summary(d)
    counts = {t: n for t, _, n in s['topics']}
    # the player starts on its own match (maybe before the launcher sees the graph), runs
    # at least the 2 s and is stopped then: >= 400 samples, one per 5 ms tick of their stamps'
    # span (late ticks are sent late, in order, up to its catch_up; receive times bunch up
    # then, so the stamps are counted, not the bag's log-time span); at most 2 % skipped
    # under load (older than catch_up; our tolerance)
    n = counts['/trunk/accel']
    assert n >= 400, r.stdout
    stamps = [st for st, _ in trial_summary.read_topics(d, ['/trunk/accel'])['/trunk/accel']]
    assert len(stamps) == n
    steps = np.diff(stamps)
    assert np.all(steps > 0) and np.all(steps % DT_NS == 0), steps
    ticks = (stamps[-1] - stamps[0]) // DT_NS + 1
    assert ticks - n <= 0.02 * ticks, (n, ticks)
    assert 'node player    exit 0' in r.stdout
    assert '0 stale left' in r.stdout
    assert not _no_children_left(tmp_path)


def test_dead_node_is_reported_and_fails(tmp_path):
    extra = ('    broken:\n      module: headneck_bringup.no_such_node\n'
             '      node_name: broken\n')
    r = _launch(tmp_path, '--stack', str(_stack(tmp_path, extra)), '--duration', '2',
                '--bag-dir', str(tmp_path / 'bag'))
    assert r.returncode != 0
    assert 'broken exited with code 1' in r.stdout, r.stdout
    assert not _no_children_left(tmp_path)


def test_unmatched_topic_is_named(tmp_path):
    wire = '    - {topic: /headneck/torque_cmd, publisher: player, subscribers: [recorder]}\n'
    st = _stack(tmp_path, extra_wire=wire).read_text().replace('startup_timeout: 30.0',
                                                               'startup_timeout: 3.0')
    (tmp_path / 'stack.yaml').write_text(st)
    r = _launch(tmp_path, '--stack', str(tmp_path / 'stack.yaml'), '--duration', '2',
                '--bag-dir', str(tmp_path / 'bag'))
    assert r.returncode != 0
    assert 'start-up timeout' in r.stdout and '/headneck/torque_cmd' in r.stdout, r.stdout


def test_bad_perturbation_file_names_file_and_line(tmp_path):
    bad = tmp_path / 'bad_profile.yaml'
    bad.write_text('name: bad\ncomponents:\n  - type: step\n    channel: ax\n'
                   '    amplitude: [oops\n')
    r = _launch(tmp_path, '--stack', str(_stack(tmp_path)), '--profile', str(bad),
                '--bag-dir', str(tmp_path / 'bag'))
    assert r.returncode == 2
    assert str(bad) in r.stderr and 'line' in r.stderr, r.stderr
    assert not (tmp_path / 'bag').exists()  # nothing was started


def test_bad_csv_perturbation_names_line(tmp_path):
    bad = tmp_path / 'bad.csv'
    bad.write_text('t,ax,ay,az,alpha_x,alpha_y,alpha_z\n0,0,0,0,0,0,0\n0.005,x,0,0,0,0,0\n')
    r = _launch(tmp_path, '--stack', str(_stack(tmp_path)), '--perturbation-csv', str(bad),
                '--duration', '1', '--bag-dir', str(tmp_path / 'bag'))
    assert r.returncode == 2, r.stdout + r.stderr
    assert str(bad) in r.stderr and f'{bad.name}:3: column 2 (ax)' in r.stderr, r.stderr
    assert not (tmp_path / 'bag').exists()  # nothing was started
    # mm/s^2 in a m/s^2 column: plant and MPC would refuse every sample
    big = tmp_path / 'mm.csv'
    big.write_text('t,ax,ay,az,alpha_x,alpha_y,alpha_z\n0,0,0,0,0,0,0\n0.005,981,0,0,0,0,0\n')
    r = _launch(tmp_path, '--stack', str(_stack(tmp_path)), '--perturbation-csv', str(big),
                '--duration', '1', '--bag-dir', str(tmp_path / 'bag'))
    assert r.returncode == 2, r.stdout + r.stderr
    assert f'{big}: line 3: linear acceleration' in r.stderr, r.stderr
    assert 'Traceback' not in r.stderr and not (tmp_path / 'bag').exists()


def test_shipped_stack_prints_commands(tmp_path):
    r = _launch(tmp_path, '--stack', str(CONFIG / 'stack.yaml'), '--duration', '3',
                '--mode', 'lockstep', '--bag-dir', str(tmp_path / 'b'), '--print-commands')
    assert r.returncode == 0, r.stderr
    assert 'plant:' in r.stdout and 'end_time:=3.0' in r.stdout
    assert os.path.basename(sys.executable) in r.stdout
