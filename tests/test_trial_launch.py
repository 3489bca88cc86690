"""Whole trials through ``launch_trial`` (four node processes + recorder): a short real-time
trial, a killed recorder, a killed MPC, a perturbation replayed from a recorded bag and bad
perturbation files. Bags are counted with rosbags (an independent reader)."""

import os
from pathlib import Path
import signal
import subprocess
import time
from typing import Any, Callable, Dict, List, Optional, Sequence

import numpy as np
import pytest

from headneck_common.testing import ros_test_env
from headneck_bag import bag
from headneck_bag.trial_summary import read_topics, read_trial

pytestmark = pytest.mark.process

DT_NS = 5_000_000
NODE_MODULES = ('headneck_bag.recorder_node', 'headneck_mpc.mpc_node',
                'headneck_plant.plant_node', 'perturbation_player.player_node')


def alive(pid: int) -> bool:
    try:
        state = (Path('/proc') / str(pid) / 'stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return state != 'Z'


def assert_nothing_left(pids: Sequence[int]) -> None:
    left = [p for p in pids if alive(p)]
    assert not left, f'node processes still running: {left}'


def accel(msg) -> np.ndarray:
    a, w = msg.accel.linear, msg.accel.angular
    return np.array([a.x, a.y, a.z, w.x, w.y, w.z])


# ---------------------------------------------------------------------------------------------

REALTIME_DURATION = 4.0
"""s: 800 ticks. Timing figures are not asserted here: whether the head is held in real time
follows the host (benchmarks/bench_load.py measures it, with the real-time acceptance of
<= 0.1 % misses in 60 s): on a shared 2-core machine a busy minute can make the MPC answer only
a fraction of the ticks in time and the plant stop at its limits. What must hold either way
is asserted: the bag accounts for every
tick (state, perturbation, the source of its torque, the plant's counters), and the run ends
in one of two ways, each complete: finished (every node exits 0 after 800 ticks at 200 Hz) or
a limit stop (the plant exits 1 naming the joint, the launcher stops the others, which exit
0)."""
REALTIME_RATE_TOLERANCE = 1.0
"""Hz: the plant follows the wall clock (it catches up after a stall), so ticks / wall time
is 200 Hz to the start/stop edges of the span (measured 199.9-201.0 Hz)."""


def run_realtime_trial(d: Path, trial_launcher,
                       during: Optional[Callable[[Any, Dict[str, int]], None]] = None) -> str:
    """A real-time trial of REALTIME_DURATION into bag ``d`` (``during(launch, pids)`` runs
    once the nodes are started), checked for what must hold whatever the host's speed
    (REALTIME_DURATION's docstring); returns the plant's end state, 'finished' or
    'limit_stop'."""
    launch = trial_launcher.start(['--mode', 'realtime', '--duration', str(REALTIME_DURATION),
                                   '--bag-dir', str(d)], ros_test_env())
    assert launch.wait_line('nodes started', 30), launch.text
    children = launch.children(NODE_MODULES)
    pids = list(children.values())
    if during is not None:
        during(launch, children)
    code = launch.wait(120)
    out = launch.text
    assert 'recorder matched on' in out, out
    assert_nothing_left(pids)
    n = read_trial(d)
    ticks = int(n.plant_number('tick'))
    assert n.t0_ns is not None and n.t0_ns % DT_NS == 0, n
    # every tick's state recorded once from t0 (x_0..x_ticks), counted with rosbags
    assert n.distinct_from_t0['/headneck/joint_states'] == n.from_t0[
        '/headneck/joint_states'] == ticks + 1, (n, out)
    # commands: one per answered state at most, each answering a recorded state
    topics = read_topics(d, ['/headneck/joint_states', '/headneck/torque_cmd', '/trunk/accel',
                             '/headneck/tick_status'])
    states = {s for s, _ in topics['/headneck/joint_states']}
    # (before t0 the MPC also answers x_0 copies published before the recorder matched)
    cmds = [s for s, _ in topics['/headneck/torque_cmd'] if s >= n.t0_ns]
    assert len(cmds) == len(set(cmds)) and set(cmds) <= states, out
    misses = int(n.plant_number('deadline_misses'))
    # (with a motor delay of n_m ticks, the plant's diagnostics' motor_delay_s, tick k applies
    # the command stamped t_{k-n_m}: before t0, the command that answered x_0's copies)
    n_m = int(round(n.plant_number('motor_delay_s') / 0.005))
    # a tick answered on time applied a recorded command (its count is checked below against
    # the ticks marked 'fresh')
    assert ticks - misses <= n.from_t0['/headneck/torque_cmd'] + n_m, n
    # perturbation: one sample per grid tick, stamps strictly increasing on the dt grid
    acc = [s for s, _ in topics['/trunk/accel']]
    assert all(b > a for a, b in zip(acc, acc[1:])) and all(s % DT_NS == 0 for s in acc)
    # every tick k = 0..ticks-1 has its state and its perturbation sample (the player sends
    # the samples of late timer callbacks late, in order)
    assert n.ticks_covered['/headneck/joint_states'] == ticks, n
    assert n.ticks_covered['/trunk/accel'] == ticks, n
    # and its torque's source in the bag (/headneck/tick_status, a status for each tick
    # without a fresh command): the MPC's policy or the held command; every other tick
    # applied its command, on time and in the bag. The MPC answers only the newest state,
    # so not every tick has a command.
    status = {s: m.frame_id for s, m in topics['/headneck/tick_status'] if s >= n.t0_ns}
    grid = [n.t0_ns + k * DT_NS for k in range(ticks)]
    assert set(status) <= set(grid) and 'fresh' not in status.values(), n
    fresh = set(grid) - set(status)
    lag = n_m * DT_NS
    answered = set(cmds) | {n.t0_ns - k * DT_NS for k in range(1, n_m + 1)}
    assert len(fresh) == ticks - misses and {s - lag for s in fresh} <= answered, n
    assert n.tick_sources.get('fresh') == ticks - misses, n
    policy = sum(v == 'policy' for v in status.values())
    assert policy == int(n.plant_number('policy_ticks')), n
    assert misses - policy == int(n.plant_number('held_ticks')), n
    # the MPC's preparation thread was moved off the tick CPU before the trial ran
    placed = out.find("thread(s) 'mpc.prepare'")
    assert 0 <= placed < out.find('topics matched after'), out
    fraction = misses / ticks if ticks else 1.0
    rate = n.plant_number('run_tick_rate_hz')
    print(f'realtime: {ticks} ticks, {rate:.2f} Hz, deadline misses {100 * fraction:.2f} %, '
          f'{n.ticks_covered["/headneck/torque_cmd"]} of {ticks} ticks with a command, '
          f'{policy} policy ticks, '
          f'round trip p99 {n.plant_number("run_command_latency_p99_ms"):.2f} ms, '
          f'state {n.plant.get("state")}')
    state = n.plant.get('state')
    for line in ('node recorder  exit 0', 'node mpc       exit 0', 'node player    exit 0'):
        assert line in out, out     # also after a limit stop: stopped by the launcher
    if state == 'finished':        # the head held to the end
        assert code == 0 and 'node plant     exit 0' in out, out
        assert ticks == int(round(REALTIME_DURATION / 0.005)), n
        assert abs(rate - 200.0) <= REALTIME_RATE_TOLERANCE, n
    else:                          # the head lost on a slow or loaded host (see above)
        assert state == 'limit_stop' and ticks < int(round(REALTIME_DURATION / 0.005)), n
        assert code == 1 and 'node plant     exit 1' in out and 'plant died (exit code 1)' in out
        assert 'beyond its limit' in n.plant.get('failure', ''), n.plant
    return state


@pytest.mark.realtime
def test_realtime_trial_four_nodes(tmp_path, trial_launcher):
    state = run_realtime_trial(tmp_path / 'bag', trial_launcher)
    print(f'realtime trial: {state}')


@pytest.mark.realtime
def test_realtime_trial_head_lost(tmp_path, trial_launcher):
    """The limit-stop ending, made certain: the MPC process is frozen (SIGSTOP: the limit of an
    MPC that gets no CPU) once the trial runs; the plant follows the MPC's last policy, then
    holds its last torque, until the head leaves its limits and the plant exits 1. The MPC is
    then let go (SIGCONT) and stops on the launcher's SIGINT like the others; the bag still
    accounts for every tick."""
    def freeze_mpc(launch, pids: Dict[str, int]) -> None:
        assert launch.wait_line('running', 60), launch.text
        mpc = launch.children(NODE_MODULES)['headneck_mpc.mpc_node']
        time.sleep(0.5)
        os.kill(mpc, signal.SIGSTOP)
        try:
            assert launch.wait_line('plant died (exit code 1)', 30), launch.text
        finally:
            os.kill(mpc, signal.SIGCONT)

    assert run_realtime_trial(tmp_path / 'bag', trial_launcher, freeze_mpc) == 'limit_stop'


def test_recorder_killed_mid_trial(tmp_path, trial_launcher):
    # lockstep: the trial itself is deterministic and independent of the recorder
    d = tmp_path / 'bag'
    # 20 s of sim time: several s of wall time even at lockstep's x3.5 (measured), so the kill
    # lands mid-trial
    launch = trial_launcher.start(['--mode', 'lockstep', '--duration', '20', '--bag-dir',
                                   str(d)], ros_test_env())
    assert launch.wait_line('running', 60), launch.text
    pids = launch.children(NODE_MODULES)
    assert set(pids) == set(NODE_MODULES), pids
    # wait until the recorder has flushed a chunk holding the plant start and tick states
    # (flush_period 1 s; read like a killed bag, up to its last complete record)
    deadline = time.monotonic() + 60.0
    while True:
        try:
            seen = {m.topic for m in bag.read_messages(
                d, ['/headneck/plant_start', '/headneck/joint_states'])}
        except bag.BagError:
            seen = set()
        if len(seen) == 2:
            break
        assert time.monotonic() < deadline, launch.text
        time.sleep(0.1)
    assert '[trial] summary' not in launch.text, launch.text   # still running
    os.kill(pids['headneck_bag.recorder_node'], signal.SIGKILL)
    code = launch.wait(120)
    out = launch.text
    assert code != 0, out
    assert 'recorder died (exit code -9)' in out, out
    assert 'node plant     exit 0' in out and 'node mpc       exit 0' in out, out
    assert 'node player    exit 0' in out, out
    assert 'repairing' in out, out                     # no metadata.yaml: bag repaired
    assert_nothing_left(list(pids.values()))
    assert (d / bag.METADATA_FILE).is_file()
    n = read_trial(d)                                  # rosbags reads the repaired bag
    got = n.from_t0['/headneck/joint_states']
    assert got > 0 and n.distinct_from_t0['/headneck/joint_states'] == got, n
    # what was written is a gap-free prefix of the ticks (0, dt, 2 dt, ...)
    stamps = [s for s, _ in read_topics(d, ['/headneck/joint_states'])[
        '/headneck/joint_states']]
    assert stamps == [k * DT_NS for k in range(len(stamps))]


@pytest.mark.realtime
def test_mpc_killed_mid_trial(tmp_path, trial_launcher):
    d = tmp_path / 'bag'
    launch = trial_launcher.start(['--mode', 'realtime', '--duration', '6', '--bag-dir', str(d)],
                                  ros_test_env())
    assert launch.wait_line('running', 60), launch.text
    pids = launch.children(NODE_MODULES)
    assert set(pids) == set(NODE_MODULES), pids
    time.sleep(1.0)
    os.kill(pids['headneck_mpc.mpc_node'], signal.SIGKILL)
    code = launch.wait(120)
    out = launch.text
    assert code != 0, out
    assert 'mpc died (exit code -9)' in out, out
    assert_nothing_left(list(pids.values()))
    n = read_trial(d)
    ticks = int(n.plant_number('tick'))
    cmds = n.from_t0['/headneck/torque_cmd']
    fresh = n.tick_sources.get('fresh', 0)      # ticks the plant ran on a command of its tick
    # the plant ticked on without commands: every tick without a fresh command is a miss (the
    # plant's own count). The recorded commands and the fresh ticks differ both ways: the
    # recorder, stopped with the failed trial, may lack the last command in flight (measured
    # fresh 210, recorded 209), and a command late for its tick is recorded but was not fresh
    # (measured fresh 204, recorded 206); both end before the plant does
    assert ticks > fresh and ticks > cmds, (n, out)
    assert int(n.plant_number('deadline_misses')) >= ticks - fresh, (n, out)
    assert n.plant.get('state') in ('limit_stop', 'running'), n.plant
    assert n.distinct_from_t0['/headneck/joint_states'] >= ticks, n


def test_perturbation_replayed_from_a_recorded_bag(tmp_path, trial_launcher):
    first, second = tmp_path / 'first', tmp_path / 'second'
    r = subprocess.run(trial_launcher.command('--mode', 'lockstep', '--duration', '1.5',
                                              '--bag-dir', str(first)),
                       env=ros_test_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    r = subprocess.run(trial_launcher.command('--mode', 'lockstep', '--duration', '1.0',
                                              '--bag-dir', str(second), '--perturbation-bag',
                                              str(first)),
                       env=ros_test_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    rec = {s: accel(m) for s, m in read_topics(first, ['/trunk/accel'])['/trunk/accel']}
    rep = {s: accel(m) for s, m in read_topics(second, ['/trunk/accel'])['/trunk/accel']}
    ticks = int(round(1.0 / 0.005))
    assert sorted(rep) == [k * DT_NS for k in range(ticks + 2)], sorted(rep)[:5]
    for s, value in rep.items():
        np.testing.assert_array_equal(value, rec[s], err_msg=f'stamp {s} ns')
    assert max(float(np.max(np.abs(v))) for v in rep.values()) > 0.0


def _csv(path: Path, rows: List[str], header: str = 't,ax,ay,az,alpha_x,alpha_y,alpha_z',
         comment: Optional[str] = None) -> Path:
    lines = ([comment] if comment else []) + [header] + rows
    path.write_text('\n'.join(lines) + '\n')
    return path


def _rows(n: int, dt: float = 0.005, bad: Optional[int] = None) -> List[str]:
    return [f'{k * dt:.6f},{"nan" if k == bad else 0.1},0,0,0,0,0' for k in range(n)]


@pytest.mark.parametrize('case, needle', [
    ('missing_column', 'line 1: missing column'),
    ('nan', '.csv:5: column 2 (ax)'),
    ('wrong_rate', 'wrong rate 100 Hz, expected 200 Hz'),   # signals.py names no line here
])
def test_bad_perturbation_file_through_the_launcher(tmp_path, trial_launcher, case, needle):
    f = tmp_path / f'{case}.csv'
    if case == 'missing_column':
        _csv(f, [r.rsplit(',', 1)[0] for r in _rows(10)],
             header='t,ax,ay,az,alpha_x,alpha_y')
    elif case == 'nan':
        _csv(f, _rows(10, bad=3))                  # header line 1, row k=3 is line 5
    else:
        _csv(f, _rows(10, dt=0.01), comment='# rate: 200')   # t column says 100 Hz
    env = ros_test_env()
    r = subprocess.run(trial_launcher.command('--mode', 'lockstep', '--duration', '1',
                                              '--bag-dir', str(tmp_path / 'bag'),
                                              '--perturbation-csv', str(f)),
                       env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert str(f) in r.stderr and needle in r.stderr, r.stderr
    assert not (tmp_path / 'bag').exists()
    assert not _node_processes(env['ROS_DOMAIN_ID'])   # nothing started, nothing left


def _node_processes(domain: str) -> List[int]:
    """Node processes (NODE_MODULES) running in ROS domain ``domain`` (this test's only)."""
    out = []
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit():
            try:
                cmd = (entry / 'cmdline').read_bytes()
                env = (entry / 'environ').read_bytes().split(b'\0')
            except OSError:
                continue
            if (any(m.encode() in cmd for m in NODE_MODULES)
                    and f'ROS_DOMAIN_ID={domain}'.encode() in env):
                out.append(int(entry.name))
    return out
