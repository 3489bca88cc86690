"""Workspace-level closed loops: the MPC with the plant's tick core and the player's profiles.

No ROS: headneck_plant.plant.PlantLoop (the core the plant node runs) ticks in lockstep with
the RTI controller of config/mpc.yaml (with its neuromuscular timing: the timed controller, the
plant's motor path the same timing) on perturbation_player profiles, as the stack does over
topics.
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from headneck_common.resources import config_path
from headneck_plant.model import default_body_path, load_body, scale_body
from headneck_plant.loop_settings import PlantSettings
from headneck_plant.plant import PlantLoop
from perturbation_player.signals import load_profile
from headneck_mpc.ocp import load_mpc_settings, prediction_dynamics
from headneck_mpc.simulate import run_closed_loop
from headneck_mpc.timed import make_rti

pytestmark = pytest.mark.unit

DT_NS = 5_000_000


@pytest.fixture(scope='module')
def settings():
    s = load_mpc_settings(config_path('mpc.yaml', 'headneck_mpc'))
    # no time budget: a loaded test machine must not change the trajectory
    return replace(s, feedback_budget_ms=float('inf'))


@pytest.fixture(scope='module')
def rti(settings):
    return make_rti(settings, prediction_dynamics(settings))


def _plant_loop_run(ctrl, body, d, timing, backend='casadi'):
    loop = PlantLoop(body, PlantSettings(backend=backend, timing=timing))
    xs = [loop.x.copy()]
    for k, dk in enumerate(d):
        stamp = k * DT_NS
        assert loop.offer_perturbation(stamp, dk) is None
        u = ctrl.make_step(loop.x, dk)
        assert loop.offer_command(stamp, u) is None
        ctrl.prepare()
        assert loop.ready()
        xs.append(loop.advance())
    return loop, np.array(xs)


def test_plant_loop_core_with_rti_reproduces_the_offline_simulator(rti, settings):
    """The node's tick core and headneck_mpc.simulate give the same trajectory (round-off:
    both evaluate the same SX plant step; 1e-12 rad allows for evaluation-order effects)."""
    body = load_body(default_body_path())
    d = load_profile('ap_0p3_4p0').samples(0.005)[400:800]     # 2 s after the fade-in
    rti.reset()
    loop, xs = _plant_loop_run(rti, body, d, settings.timing)
    assert loop.deadline_misses == 0 and loop.perturbation_misses == 0
    assert loop.failure is None
    rti.reset()
    ref = run_closed_loop(rti, prediction_dynamics(settings), np.zeros(24), d,
                          timing=settings.timing)
    np.testing.assert_allclose(xs, ref.x, rtol=0, atol=1e-12)


def test_mpc_with_its_own_body_model_stabilizes_a_different_plant(settings, tmp_path: Path):
    """Model mismatch on purpose: the MPC predicts with a 1.65 m / 60 kg subject (geometric
    scaling of the default body), the plant is the 50th percentile male. Under the 0.3-8 Hz
    multisine the loop stays stable and within the torque bounds; the head moves more than a
    few microradians (the perturbation acts) and less than 0.2 rad (stabilized)."""
    small = scale_body(load_body(default_body_path()), stature=1.65, body_mass=60.0)
    assert small.head.mass < load_body(default_body_path()).head.mass
    tree = yaml.safe_load(default_body_path().read_text())
    tree['body']['scale_to'] = {'stature': 1.65, 'body_mass': 60.0}
    body_file = tmp_path / 'body_small.yaml'
    body_file.write_text(yaml.safe_dump(tree))
    s = replace(settings, body_file=str(body_file))
    dyn = prediction_dynamics(s)
    assert dyn.body.head.mass == pytest.approx(small.head.mass)
    ctrl = make_rti(s, dyn)
    d = load_profile('ap_0p3_8p0').samples(0.005)[400:1000]
    loop, xs = _plant_loop_run(ctrl, load_body(default_body_path()), d, s.timing)
    assert loop.failure is None and ctrl.stats.fallbacks == 0
    pitch = np.array([loop.dynamics.head_kinematics(x)['angles'][0] for x in xs])
    assert 1e-4 < np.max(np.abs(pitch)) < 0.2
    assert np.max(np.abs(xs[:, 6:12])) < 5.0     # inside the MPC's pitch-rate bounds
