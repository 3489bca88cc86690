"""The plant node's status (ROS-free): the values and message of its diagnostics.

Times in the values are ms (``*_ms``), rates Hz, counts plain integers; the node packs them
into diagnostic_msgs (:func:`headneck_common.messages.diagnostic_status`).
"""

from dataclasses import dataclass
from typing import Dict, Mapping, Optional

from headneck_common.conventions import N_Q
from headneck_plant.loop_settings import INPUT_KINDS, REJECT_REASONS
from headneck_plant.plant import PlantLoop
from headneck_plant.stats import Histogram


@dataclass
class NodeCounters:
    """What the node counts besides the loop (all since start).

    Attributes:
        late_ticks: real time: ticks integrated late, by a catch-up after a stall.
        start_answers: late answers to an x_0 copy of the start gate (ignored).
        start_not_ready: answers to x_0 before every endpoint of the first tick matched.
        policies: policies received (real time).
        resends: lockstep: ticks published again after no progress.
    """

    late_ticks: int = 0
    start_answers: int = 0
    start_not_ready: int = 0
    policies: int = 0
    resends: int = 0


class NewWarnings:
    """Counts the loop's problems (deadline and perturbation misses, rejected inputs) between
    two diagnostics: the number since the last call sets the WARN level."""

    def __init__(self) -> None:
        self._misses = 0
        self._rejected = 0

    def since_last(self, loop: PlantLoop) -> int:
        """Misses plus rejections since the previous call (all of them at the first)."""
        misses = loop.deadline_misses + loop.perturbation_misses
        rejected = sum(sum(v.values()) for v in loop.rejections.values())
        new = (misses - self._misses) + (rejected - self._rejected)
        self._misses, self._rejected = misses, rejected
        return new


def rejection_counts(loop: PlantLoop, topics: Mapping[str, str]) -> Dict[str, int]:
    """Non-zero rejections as ``{'<topic>:<reason>': count}`` (topics by input kind)."""
    return {f'{topics[kind]}:{reason}': loop.rejections[kind][reason]
            for kind in INPUT_KINDS for reason in REJECT_REASONS
            if loop.rejections[kind][reason]}


def status_values(loop: PlantLoop, mode: str, state: str, window: Mapping[str, float],
                  run: Mapping[str, float], latency: Mapping[str, float],
                  counters: NodeCounters, recorder_ready: bool, topics: Mapping[str, str],
                  imu_cost: Optional[Histogram]) -> Dict[str, object]:
    """The diagnostics' key/values: ``window`` = TickStats.summary, ``run`` =
    TickStats.run_summary, ``latency`` = LatencyStats.summary (all s), ``imu_cost`` = the
    IMU evaluation times (None without IMUs)."""
    rejected = sum(sum(v.values()) for v in loop.rejections.values())
    values: Dict[str, object] = {
        'mode': mode, 'state': state, 'backend': loop.settings.backend,
        'tick': loop.k, 'plant_time_s': loop.time,
        'tick_rate_hz': window['tick_rate'],
        'period_p50_ms': window['period_p50'] * 1e3,
        'jitter_p50_ms': window['jitter_p50'] * 1e3,
        'jitter_p99_ms': window['jitter_p99'] * 1e3,
        'jitter_max_ms': window['jitter_max'] * 1e3,
        'jitter_max_since_start_ms': window['max_jitter'] * 1e3,
        'deadline_misses': loop.deadline_misses,
        'policy_ticks': loop.policy_ticks,
        'held_ticks': loop.held_ticks,
        'policies_received': counters.policies,
        'deadline_miss_fraction': (loop.deadline_misses / loop.k if loop.k else 0.0),
        'run_ticks': int(run['ticks']), 'run_tick_rate_hz': run['tick_rate'],
        'run_jitter_p50_ms': run['jitter_p50'] * 1e3,
        'run_jitter_p99_ms': run['jitter_p99'] * 1e3,
        'run_jitter_max_ms': run['jitter_max'] * 1e3,
        'run_command_latency_p50_ms': latency['p50'] * 1e3,
        'run_command_latency_p99_ms': latency['p99'] * 1e3,
        'run_command_latency_max_ms': latency['max'] * 1e3,
        'perturbation_misses': loop.perturbation_misses,
        'lockstep_resends': counters.resends,
        'late_ticks': counters.late_ticks,
        'start_gate_late_answers': counters.start_answers,
        'start_gate_unmatched_answers': counters.start_not_ready,
        'recorder_ready': int(recorder_ready),
        'rejected_total': rejected,
        'motor_delay_s': loop.settings.timing.motor_delay,
        'activation_s': loop.settings.timing.activation,
        'deactivation_s': loop.settings.timing.deactivation,
    }
    if imu_cost is not None:
        p50, p99 = imu_cost.quantiles((0.5, 0.99))
        values.update({'run_imu_p50_ms': p50 * 1e3, 'run_imu_p99_ms': p99 * 1e3,
                       'run_imu_max_ms': imu_cost.max * 1e3})
    for kind in INPUT_KINDS:
        for reason in REJECT_REASONS:
            values[f'rejected {topics[kind]} {reason}'] = loop.rejections[kind][reason]
    if loop.failure is not None:
        values['failure'] = str(loop.failure)
    return values


def status_message(loop: PlantLoop, state: str, lockstep: bool, end_time: float) -> str:
    """One line: stopped (and why), finished, waiting (for what) or running."""
    if loop.failure is not None:
        return f'stopped: {loop.failure}'
    if state == 'finished':
        return f'finished at end_time {end_time} s'
    if state == 'waiting' and lockstep:
        return 'lockstep: waiting for command/perturbation publishers'
    if state == 'waiting':
        return 'realtime: start gate, holding x_0 until the first command'
    return 'running'


def end_summary(loop: PlantLoop, end_time: float, wall: float, topics: Mapping[str, str]
                ) -> str:
    """The log line at end_time: ticks, plant and wall time (s), misses, rejections, final q."""
    rejected = rejection_counts(loop, topics)
    return (f'end_time {end_time} s reached: {loop.k} ticks, plant time '
            f'{loop.time:.6g} s in {wall:.3f} s wall, deadline misses '
            f'{loop.deadline_misses} (policy {loop.policy_ticks}, held '
            f'{loop.held_ticks}), perturbation misses {loop.perturbation_misses}, '
            f'rejected {sum(rejected.values())} {rejected}, final q {loop.x[0:N_Q].tolist()}')
