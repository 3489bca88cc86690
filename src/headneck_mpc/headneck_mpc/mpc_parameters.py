"""Parameters of the MPC node (names, defaults, descriptions, ranges) and their checks.

All read-only; attribute names on the node equal the parameter names. The controller's own
settings (horizon, weights, bounds, solver) are in the settings file (``config_file``,
:mod:`headneck_mpc.ocp`).
"""

from typing import Any, Mapping, Tuple

from headneck_common.conventions import (
    JOINT_STATES_TOPIC, MAX_ANGULAR_ACCEL, MAX_LINEAR_ACCEL, MPC_POLICY_TOPIC, ODOM_TOPIC,
    PERTURBATION_TOPIC, PREDICTION_TOPIC, TORQUE_CMD_TOPIC)
from headneck_common.node import ParameterSpec

MODES = ('rti', 'converged')
MIN_POLICY_STEPS = 10
"""Fewest policy steps (at least 10 ticks: 50 ms of stall covered)."""

PARAMETERS: Tuple[ParameterSpec, ...] = (
    ParameterSpec(
        'config_file', '',
        'MPC settings YAML (section mpc:, see config/mpc.yaml); empty = the installed '
        'mpc.yaml of headneck_mpc',
        'string'),
    ParameterSpec(
        'mode', 'rti',
        'rti (real-time iteration, the real-time controller) or converged (SQP to '
        'tolerance each tick; validation only, not real time; it has no neuromuscular '
        'timing: give a config_file without a timing: section, e.g. '
        'mpc_b8ec_untimed_fit.yaml, and the plant the same file as timing_file)',
        'string'),
    ParameterSpec(
        'perturbation_max_age', 0.05,
        's, realtime: a perturbation older than the state by more than this is stale (our '
        'choice: 10 ticks, as the plant)',
        'double', fmin=1e-4, fmax=10.0),
    ParameterSpec(
        'max_linear_accel', MAX_LINEAR_ACCEL,
        'm/s^2, a perturbation with |a| above it is rejected (as the plant: our choice, '
        '5 g)',
        'double', fmin=1e-3, fmax=1e6),
    ParameterSpec(
        'max_angular_accel', MAX_ANGULAR_ACCEL,
        'rad/s^2, a perturbation with |alpha| above it is rejected (as the plant: our '
        'choice)',
        'double', fmin=1e-3, fmax=1e6),
    ParameterSpec(
        'diagnostics_rate', 1.0,
        'Hz, /diagnostics rate (steady clock)',
        'double', fmin=0.01, fmax=100.0),
    ParameterSpec(
        'prepare_thread', True,
        'run the preparation phase on its own thread (OS name mpc.prepare, which the '
        'stack moves to the other CPU) instead of inline after each answer',
        'bool'),
    ParameterSpec(
        'publish_prediction', False,
        'publish the predicted trajectory (JointTrajectory) every tick',
        'bool'),
    ParameterSpec(
        'publish_policy', True,
        'publish the policy (plan and feedback gains, std_msgs/Float64MultiArray) after '
        'each solve; the real-time plant applies it to ticks without a command',
        'bool'),
    ParameterSpec(
        'policy_steps', 25,
        f'ticks of the policy published ({MIN_POLICY_STEPS}..horizon; default 25 = the '
        'horizon of config/mpc.yaml: a 0.125 s stall covered)',
        'integer', imin=MIN_POLICY_STEPS, imax=10000),
    ParameterSpec(
        'policy_rows', 1,
        'rows of the plan in each policy (1..policy_steps): 1 (default) sends the compact '
        'policy, the first row, all the plant\'s receding law uses (1.3 kB instead of 29 kB '
        'a tick); policy_steps for the plant\'s plan law (row j)',
        'integer', imin=1, imax=10000),
    ParameterSpec(
        'stall_at_tick', -1,
        'testing, realtime: after this many answers, answer nothing for stall_ticks '
        'ticks, once (-1 = never)',
        'integer', imin=-1, imax=2**31 - 1),
    ParameterSpec(
        'stall_ticks', 0,
        'testing, realtime: length of the injected stall, ticks (0 = none)',
        'integer', imin=0, imax=100000),
    ParameterSpec(
        'stall_every', 0,
        'testing, realtime: ticks from one injected stall\'s start to the next (0 = once; '
        'else > stall_ticks)',
        'integer', imin=0, imax=100000),

)

TOPICS: Tuple[Tuple[str, str], ...] = (
    ('joint_states_topic', JOINT_STATES_TOPIC), ('odom_topic', ODOM_TOPIC),
    ('perturbation_topic', PERTURBATION_TOPIC), ('torque_cmd_topic', TORQUE_CMD_TOPIC),
    ('prediction_topic', PREDICTION_TOPIC), ('policy_topic', MPC_POLICY_TOPIC))
"""(parameter, default topic name) of every topic parameter."""


def check_parameters(values: Mapping[str, Any]) -> None:
    """Checks beyond the declared ranges; ValueError naming the parameter."""
    if values['mode'] not in MODES:
        raise ValueError(f'parameter mode: {values["mode"]!r} is not one of {", ".join(MODES)}')


def check_policy_steps(steps: int, horizon: int) -> int:
    """``policy_steps`` within MIN_POLICY_STEPS..horizon (ValueError naming the parameter)."""
    if not MIN_POLICY_STEPS <= steps <= horizon:
        raise ValueError(f'parameter policy_steps: {steps} outside '
                         f'{MIN_POLICY_STEPS}..{horizon} (the horizon)')
    return steps
