"""Parameters of the plant node (names, defaults, descriptions, ranges) and their checks.

All read-only; ``config/plant.yaml`` sets the same values for a trial. Attribute names on the
node equal the parameter names. Stamps and periods are derived from ``dt`` in integer ns.
"""

import math
from typing import Any, Mapping, Tuple

from headneck_common.conventions import (
    HEAD_IMU_TOPIC, HEAD_POSE_TOPIC, HEAD_TWIST_TOPIC, JOINT_STATES_TOPIC, MARKERS_TOPIC,
    MAX_ANGULAR_ACCEL, MAX_LINEAR_ACCEL, MPC_POLICY_TOPIC, N_Q, NS_PER_S, ODOM_TOPIC,
    PERTURBATION_TOPIC, PLANT_START_TOPIC, RECORDER_READY_TOPIC, TICK_DT, TICK_STATUS_TOPIC,
    TORQUE_CMD_TOPIC, TRUNK_IMU_TOPIC)
from headneck_common.node import ParameterSpec
from headneck_plant.integrator import IntegratorSettings
from headneck_plant.loop_settings import PlantSettings
from headneck_plant.neuromuscular import DEFAULT_TIMING, load_timing_file
from headneck_plant.policy import POLICY_LAWS, RECEDING

MODES = ('realtime', 'lockstep')
BACKENDS = ('auto', 'compiled', 'casadi')
DEFAULT_BODY = 'body_50th_male.yaml'

PARAMETERS: Tuple[ParameterSpec, ...] = (
    ParameterSpec(
        'body_file', '',
        f'body YAML file; empty = the installed {DEFAULT_BODY} '
        '(headneck_common.resources.config_path)',
        'string'),
    ParameterSpec(
        'timing_file', '',
        'YAML file whose top-level timing: section (s) gives the motor delay and muscle '
        'activation between a command and the joint torque (the MPC settings file: '
        'launch_trial passes it); a file without the section: none, the command is the '
        "torque of its tick; empty = the default model's (DEFAULT_TIMING, config/mpc.yaml's)",
        'string'),
    ParameterSpec(
        'dt', TICK_DT,
        's, tick length (paper: 0.005); a whole number of ns',
        'double', fmin=1e-4, fmax=0.1),
    ParameterSpec(
        'substeps', 2,
        'RK4 steps per tick',
        'integer', imin=1, imax=100),
    ParameterSpec(
        'mode', 'realtime',
        'realtime (200 Hz wall timer) or lockstep (publishes /clock, waits for u_k, d_k)',
        'string'),
    ParameterSpec(
        'end_time', 0.0,
        's of plant time after which the node logs a summary and exits 0; 0 = forever',
        'double', fmin=0.0, fmax=1e7),
    ParameterSpec(
        'q0', [0.0] * N_Q,
        'rad, initial joint angles in JOINT_NAMES order (rates start at 0)',
        'double_array'),
    ParameterSpec(
        'max_torque', 100.0,
        'N m, per joint: larger commands are rejected (our choice, far above the MPC '
        'bounds of +-20 N m)',
        'double', fmin=1e-3, fmax=1e6),
    ParameterSpec(
        'max_linear_accel', MAX_LINEAR_ACCEL,
        'm/s^2, |a| above it is rejected (our choice, 5 g)',
        'double', fmin=1e-3, fmax=1e6),
    ParameterSpec(
        'max_angular_accel', MAX_ANGULAR_ACCEL,
        'rad/s^2, |alpha| above it is rejected (our choice)',
        'double', fmin=1e-3, fmax=1e6),
    ParameterSpec(
        'perturbation_max_age', 0.05,
        's, realtime: a perturbation older than t_k minus this is stale (our choice: 10 '
        'ticks)',
        'double', fmin=1e-4, fmax=10.0),
    ParameterSpec(
        'require_perturbation', True,
        'lockstep: wait for d_k as well (false: run without a player, d = latest or 0); '
        'realtime: count perturbation misses',
        'bool'),
    ParameterSpec(
        'backend', 'auto',
        'plant step: compiled (C, bit-identical to the SX step, ~25x faster), casadi (SX '
        'virtual machine) or auto (compiled, casadi if no C compiler)',
        'string'),
    ParameterSpec(
        'marker_rate', 30.0,
        'Hz, marker publication rate (rounded to a whole number of ticks); 0 = off',
        'double', fmin=0.0, fmax=1000.0),
    ParameterSpec(
        'head_rate', 50.0,
        'Hz, head pose and twist publication rate (rounded to a whole number of ticks; at '
        'most the tick rate); 0 = off. For viewers: the analysis computes the head from '
        'the joint states at every tick (the same function), so no tick needs them',
        'double', fmin=0.0, fmax=1000.0),
    ParameterSpec(
        'imu_rate', 100.0,
        'Hz, virtual IMU publication rate (rounded to a whole number of ticks): 100 = every '
        'second step, the samples the sickness node steps its 0.01 s model on',
        'double', fmin=0.0, fmax=1000.0),
    ParameterSpec(
        'diagnostics_rate', 1.0,
        'Hz, /diagnostics rate (steady clock)',
        'double', fmin=0.01, fmax=100.0),
    ParameterSpec(
        'lockstep_resend_period', 1.0,
        's (steady clock), lockstep: publish the current tick again after this long '
        'without progress',
        'double', fmin=0.01, fmax=60.0),
    ParameterSpec(
        'command_max_age', 0.010,
        's, realtime: a late command up to this much older than t_k is still held as the '
        'latest command (applied from the next tick; the missed tick counts as a deadline '
        'miss); 0 = only u_k (our choice 0.010 = 2 ticks)',
        'double', fmin=0.0, fmax=10.0),
    ParameterSpec(
        'start_gate', True,
        'realtime: hold x_0 (re-published each period) until the first command answers '
        'it, then start the clock (false: integrate from the first tick, zero torque '
        'until a command arrives)',
        'bool'),
    ParameterSpec(
        'wait_for_subscribers', 1,
        'start (lockstep tick 0, real-time start gate) only once the joint state and odom '
        'publishers each have this many matched subscriptions (DDS matching, not the '
        'graph; stack.yaml: the MPC and the recorder)',
        'integer', imin=0, imax=100),
    ParameterSpec(
        'wait_for_recorder', False,
        'start only after the recorder has matched every recorded per-tick topic (its '
        'latched recorder_ready_topic), so tick 0 is in the bag',
        'bool'),
    ParameterSpec(
        'recorder_ready_topic', RECORDER_READY_TOPIC,
        'latched std_msgs/Header the recorder publishes once '
        'matched',
        'string'),
    ParameterSpec(
        'tick_status_every', False,
        'publish tick_status_topic for every step (true) or only for the steps whose torque '
        'was not a fresh command (false: policy or held; a step without a status applied '
        'its fresh command)',
        'bool'),
    ParameterSpec(
        'imu', True,
        'publish the virtual head and trunk IMUs (head_imu_topic, trunk_imu_topic) at '
        'imu_rate (headneck_plant.imu; compiled at set-up like the step)',
        'bool'),
    ParameterSpec(
        'policy_law', RECEDING,
        'realtime: a tick without u_k applies the MPC policy by this law: receding (its '
        'first row at every step, measured to match fresh solves) or plan (row j of the '
        'plan); headneck_plant.policy',
        'string'),
    ParameterSpec(
        'perturbation_lookahead', 10,
        'perturbations stamped up to this many ticks after t_k are kept for their tick '
        '(the player sends them early: lockstep d_{k+1} on /clock t_k, real time '
        'lead_ticks ahead; our choice 10 = the data QoS depth)',
        'integer', imin=0, imax=1000),

)

TOPICS: Tuple[Tuple[str, str], ...] = (
    ('joint_states_topic', JOINT_STATES_TOPIC), ('odom_topic', ODOM_TOPIC),
    ('head_pose_topic', HEAD_POSE_TOPIC), ('head_twist_topic', HEAD_TWIST_TOPIC),
    ('markers_topic', MARKERS_TOPIC), ('torque_cmd_topic', TORQUE_CMD_TOPIC),
    ('perturbation_topic', PERTURBATION_TOPIC), ('plant_start_topic', PLANT_START_TOPIC),
    ('policy_topic', MPC_POLICY_TOPIC), ('tick_status_topic', TICK_STATUS_TOPIC),
    ('head_imu_topic', HEAD_IMU_TOPIC), ('trunk_imu_topic', TRUNK_IMU_TOPIC))
"""(parameter, default topic name) of every topic parameter."""


def check_parameters(values: Mapping[str, Any]) -> None:
    """Checks beyond the declared ranges; ValueError naming the parameter."""
    for name, choices in (('mode', MODES), ('backend', BACKENDS),
                          ('policy_law', POLICY_LAWS)):
        if values[name] not in choices:
            raise ValueError(f'parameter {name}: {values[name]!r} is not one of '
                             f'{", ".join(choices)}')
    q0 = list(values['q0'])
    if len(q0) != N_Q or not all(math.isfinite(v) for v in q0):
        raise ValueError(f'parameter q0: expected {N_Q} finite angles, got {q0}')
    dt_ns = values['dt'] * NS_PER_S
    if abs(dt_ns - round(dt_ns)) > 1e-3:
        raise ValueError(f'parameter dt: {values["dt"]} s is not a whole number of ns')


def plant_settings(values: Mapping[str, Any], t0_ns: int) -> PlantSettings:
    """The loop's settings from the (checked) parameter values; tick 0 stamped ``t0_ns``.

    backend ``auto`` asks for the compiled step (the node falls back to casadi if compiling
    fails). A ``timing_file`` is read here (a bad one raises TimingConfigError naming it;
    none: :data:`headneck_plant.neuromuscular.DEFAULT_TIMING`, the MPC node's default)."""
    return PlantSettings(
        integrator=IntegratorSettings(values['dt'], values['substeps']),
        lockstep=values['mode'] == 'lockstep',
        require_perturbation=values['require_perturbation'], max_torque=values['max_torque'],
        max_linear_accel=values['max_linear_accel'],
        max_angular_accel=values['max_angular_accel'],
        perturbation_max_age=values['perturbation_max_age'],
        backend='casadi' if values['backend'] == 'casadi' else 'compiled', t0_ns=t0_ns,
        perturbation_lookahead=values['perturbation_lookahead'],
        command_max_age=values['command_max_age'], imu=values['imu'],
        policy_law=values['policy_law'],
        timing=load_timing_file(values['timing_file']) if values['timing_file']
        else DEFAULT_TIMING)
