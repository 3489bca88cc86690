"""The plant's motor path (neuromuscular timing) in the loop and in its parameters; no rclpy."""

import numpy as np
import pytest

from headneck_common.conventions import N_STATE
from headneck_plant.integrator import IntegratorSettings, PlantIntegrator
from headneck_plant.loop_settings import PlantSettings
from headneck_plant.neuromuscular import (
    DEFAULT_TIMING, MotorPath, NeuromuscularTiming, TimingConfigError)
from headneck_plant.plant import PlantLoop
from headneck_plant.plant_parameters import PARAMETERS, plant_settings
from headneck_plant.policy import FRESH

pytestmark = pytest.mark.unit

TIMING = NeuromuscularTiming(motor_delay=0.01, activation=0.02, deactivation=0.05)


def _pd(x):
    """A pitch PD law about the gravity torque (test gains, ours); roll and yaw stay at rest
    (sagittal start and perturbation)."""
    gains = np.array([10.0, 0.0, 0.0, 10.0, 0.0, 0.0])
    return -gains * x[:6] - 0.1 * gains * x[6:12] + np.array([-0.6, 0, 0, -0.6, 0, 0])


def test_loop_applies_the_motor_path_and_matches_an_offline_recursion(body, dyn):
    ref = PlantIntegrator(dyn, IntegratorSettings())
    motor = MotorPath(TIMING)
    x = np.zeros(N_STATE)
    x[0] = 0.05
    loop = PlantLoop(body, PlantSettings(timing=TIMING), x0=x.copy(), dynamics=dyn)
    lag = 0.0
    for k in range(120):
        t = loop.stamp_ns()
        c = _pd(loop.x)
        d = np.array([0.5 * np.sin(0.1 * k), 0, 0, 0, 0, 0.0])
        assert loop.offer_command(t, c) is None and loop.offer_perturbation(t, d) is None
        loop.advance()
        a = motor.step(c)
        x = ref.step(x, a, d)
        np.testing.assert_array_equal(loop.applied_torque, a)   # effort: applied torque
        np.testing.assert_array_equal(loop.x, x)
        lag = max(lag, float(np.max(np.abs(a - c))))
    assert lag > 0.05        # the motor path did act
    assert loop.deadline_misses == 0


def test_first_command_fills_the_motor_path():
    motor = MotorPath(TIMING)
    c0 = np.full(6, -0.6)
    np.testing.assert_array_equal(motor.step(c0), c0)
    assert motor.pending.shape == (2, 6)
    np.testing.assert_array_equal(motor.step(np.zeros(6)), c0)    # still delayed


def test_zero_timing_has_no_motor_path(body, dyn):
    assert PlantLoop(body, PlantSettings(), dynamics=dyn).motor is None


def _values(**changes):
    values = {p.name: p.default for p in PARAMETERS}
    values.update(changes)
    return values


def test_timing_file_parameter(tmp_path):
    f = tmp_path / 'mpc_timed.yaml'
    f.write_text('mpc: {horizon: 25}\ntiming: {sensory_delay: 0.015, motor_delay: 0.005, '
                 'activation: 0.03}\n')
    s = plant_settings(_values(timing_file=str(f)), 0)
    assert s.timing == NeuromuscularTiming(0.015, 0.005, 0.03)
    assert plant_settings(_values(), 0).timing == DEFAULT_TIMING    # the MPC node's default
    f.write_text('mpc: {horizon: 25}\n')                # no timing: section: none
    assert plant_settings(_values(timing_file=str(f)), 0).timing.is_zero
    f.write_text('timing: {motor_delay: -0.005}\n')
    with pytest.raises(TimingConfigError, match=r'mpc_timed.yaml: timing: timing.motor_delay'):
        plant_settings(_values(timing_file=str(f)), 0)
    with pytest.raises(TimingConfigError, match=r'missing.yaml: cannot read'):
        plant_settings(_values(timing_file=str(tmp_path / 'missing.yaml')), 0)


def test_realtime_command_is_in_time_until_its_muscles_need_it(body, dyn):
    # motor delay 10 ms = 2 ticks: the command stamped t_j acts from tick j + 2, so it may
    # come up to two ticks late without a deadline miss; a slot whose command never came is
    # a miss (the newest earlier command held)
    loop = PlantLoop(body, PlantSettings(lockstep=False, timing=TIMING), dynamics=dyn)
    c0, c1, c3 = np.full(6, -0.5), np.full(6, -0.4), np.full(6, -0.3)
    applied = []

    def step():
        loop.offer_perturbation(loop.stamp_ns(), np.zeros(6))
        loop.advance()
        applied.append(loop.last_source)

    assert loop.offer_command(loop.stamp_ns(0), c0) is None
    step()                                            # tick 0: slot t_-2, the first command
    step()                                            # tick 1: slot t_-1, the first command
    assert loop.offer_command(loop.stamp_ns(1), c1) is None     # late by one tick
    step()                                            # tick 2: slot t_0 = c0
    assert loop.offer_command(loop.stamp_ns(3), c3) is None
    step()                                            # tick 3: slot t_1 = c1, in time
    assert loop.deadline_misses == 0 and applied == [FRESH] * 4
    step()                                            # tick 4: slot t_2 never came
    assert loop.deadline_misses == 1 and loop.held_ticks == 1
    step()                                            # tick 5: slot t_3 = c3
    assert loop.deadline_misses == 1 and applied[-1] == FRESH


def test_start_gate_fills_the_slots_before_t0(body, dyn):
    # the start command answered an earlier copy of x_0: the slots t0 - 2 dt, t0 - dt still
    # hold it (the muscles held it), so ticks 0 and 1 are no deadline misses
    loop = PlantLoop(body, PlantSettings(lockstep=False, timing=TIMING), dynamics=dyn)
    dt = loop.settings.dt_ns
    t0 = 100 * dt
    loop.start(t0, np.full(6, -0.5), stamp_ns=t0 - 7 * dt)
    for _ in range(2):
        loop.offer_perturbation(loop.stamp_ns(), np.zeros(6))
        loop.advance()
    assert loop.deadline_misses == 0 and loop.last_source == FRESH
