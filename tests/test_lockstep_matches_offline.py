"""A lockstep trial over topics (launch_trial, four processes) reproduces the in-process offline
loop (headneck_analysis.simulator) with the same profile, body and MPC settings to round-off:
with the default settings (their neuromuscular timing: the MPC's delayed senses and efference
copy, the plant's motor path), the timed fit with one sensory delay and the fit without timing
(``--mpc-config``).

The only difference between the two is transport: the MPC node rebuilds the trunk state from
/trunk/odom (rpy -> quaternion -> rpy, ~1e-16 rad) and every value crosses CDR as float64
(exact). So the trajectories agree to round-off amplified by the closed loop; the tolerance is
1e-9 (rad, rad/s, N m), about 1e6 times the round-off of one tick and far below anything a
wrong pairing of x_k, u_k, d_k would give (one tick of delay changes torques by ~1e-2 N m).
"""

from dataclasses import replace
import math
import re
import subprocess
import sys
from pathlib import Path
from typing import Optional

import numpy as np
import pytest

from headneck_common.resources import config_path
from headneck_common.testing import ros_test_env
from headneck_plant.dynamics import Dynamics
from headneck_plant.model import default_body_path, load_body
from headneck_plant.loop_settings import reorder_joints
from headneck_mpc.ocp import load_mpc_settings, prediction_dynamics
from headneck_mpc.timed import make_rti
from perturbation_player.signals import load_profile
from headneck_analysis.simulator import simulate, SimulationSettings
from headneck_bag.trial_summary import read_topics

pytestmark = pytest.mark.process

ROOT = Path(__file__).resolve().parents[1]
PROFILE = 'ap_0p3_2p0'
DURATION = 2.0      # s, 400 ticks
DT_NS = 5_000_000
TOL = 1e-9          # see the module docstring


def _offline(n: int, config: Optional[str]):
    settings = load_mpc_settings(config_path(config or 'mpc.yaml', 'headneck_mpc'))
    # as the MPC node in lockstep: no feedback time budget (the plant waits)
    settings = replace(settings, feedback_budget_ms=math.inf)
    controller = make_rti(settings, prediction_dynamics(settings))
    d = load_profile(PROFILE).samples(0.005)[:n]
    plant_dyn = Dynamics(load_body(default_body_path()))
    return simulate(controller, plant_dyn, d, SimulationSettings()), d


@pytest.mark.parametrize('config', [None, 'mpc_b8ec_timing_fit.yaml',
                                    'mpc_b8ec_untimed_fit.yaml'],
                         ids=['default', 'timing_fit', 'untimed_fit'])
def test_lockstep_trial_reproduces_the_offline_loop(tmp_path, config):
    # default: no --mpc-config, the launcher gives the MPC's mpc.yaml (with its timing) to the
    # plant as its timing_file; the others through --mpc-config
    n = int(round(DURATION / 0.005))
    bag_dir = tmp_path / 'bag'
    res, d = _offline(n, config)     # first: it compiles what the MPC node then finds cached
    assert res.completed
    r = subprocess.run([sys.executable, '-m', 'headneck_bringup.launcher', '--stack',
                        str(ROOT / 'config' / 'stack.yaml'), '--mode', 'lockstep',
                        '--profile', PROFILE, '--duration', str(DURATION), '--bag-dir',
                        str(bag_dir), '--no-progress',
                        *(['--mpc-config', str(config_path(config, 'headneck_mpc'))]
                          if config else [])],
                       env=ros_test_env(), capture_output=True, text=True, timeout=170)
    assert r.returncode == 0, r.stdout + r.stderr
    speed = re.search(r'speed-up x([0-9.]+)', r.stdout)
    assert speed, r.stdout
    print(f'lockstep speed-up (plant tick rate x dt) x{speed.group(1)}')

    topics = read_topics(bag_dir, ['/headneck/joint_states', '/headneck/torque_cmd',
                                   '/trunk/accel'])
    states = {s: m for s, m in topics['/headneck/joint_states']}
    cmds = {s: m for s, m in topics['/headneck/torque_cmd']}
    accels = {s: m for s, m in topics['/trunk/accel']}
    x_err = u_err = d_err = a_err = 0.0
    for k in range(n):
        s = k * DT_NS
        st, cmd, acc = states[s], cmds[s], accels[s]
        xj = np.concatenate([reorder_joints(st.name, st.position),
                             reorder_joints(st.name, st.velocity)])
        u = reorder_joints(cmd.name, cmd.effort)
        if k + 1 < n:      # joint_states effort: the torque applied over the tick before
            a_err = max(a_err, float(np.max(np.abs(
                reorder_joints(states[s + DT_NS].name, states[s + DT_NS].effort)
                - res.applied[k]))))
        dk = np.array([acc.accel.linear.x, acc.accel.linear.y, acc.accel.linear.z,
                       acc.accel.angular.x, acc.accel.angular.y, acc.accel.angular.z])
        x_err = max(x_err, float(np.max(np.abs(xj - res.x[k, :12]))))
        u_err = max(u_err, float(np.max(np.abs(u - res.u[k]))))
        d_err = max(d_err, float(np.max(np.abs(dk - d[k]))))
    print(f'{config}: max |x_topics - x_offline| {x_err:.3g}, |u| {u_err:.3g} N m, applied '
          f'torque {a_err:.3g} N m, |d| {d_err:.3g} over {n} ticks')
    assert d_err == 0.0                      # the same samples, float64 over CDR
    assert x_err < TOL and u_err < TOL and a_err < TOL, (x_err, u_err, a_err)
    # the loop did something: torques well away from zero, so the comparison is not trivial
    assert float(np.max(np.abs(res.u))) > 0.1
