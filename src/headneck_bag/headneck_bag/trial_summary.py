"""The numbers of a finished trial, read from its bag (ROS-free).

The bag is read with :func:`headneck_common.bag_reader.read_decoded`, the one reader of
recorded bags (also the report's and the player's); the tests check the recorder's bags with
independent readers (``rosbags``, ``mcap_ros2``). Ticks are told apart from the start gate's
x_0 copies and the player's pre-roll by the plant's tick-0 stamp t0 (the latched
``/headneck/plant_start``; lockstep: 0): a message stamped >= t0 belongs to the trial.

Numbers (units in the names): messages per topic; per-tick topics counted from t0 (distinct
stamps) and the ticks k = 0..n-1 of the run (n = the plant's last tick count) each topic holds
a message for (stamp t0 + k dt, dt the most common step between state stamps); the plant's last
``/diagnostics`` (whole-run tick rate Hz, deadline misses, tick jitter and command round-trip
latency median/p99/max ms).
"""

from dataclasses import dataclass, field
import math
import os
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from headneck_common.bag_reader import read_decoded
from headneck_common.conventions import (
    DIAGNOSTICS_TOPIC, JOINT_STATES_TOPIC, PERTURBATION_TOPIC, PLANT_START_TOPIC,
    TICK_FRESH, TICK_STATUS_TOPIC, TORQUE_CMD_TOPIC)

TICK_TOPICS = (JOINT_STATES_TOPIC, TORQUE_CMD_TOPIC, PERTURBATION_TOPIC)
"""Per-tick topics the summary counts from t0: states, commands, perturbations."""
START_TOPIC = PLANT_START_TOPIC
DIAGNOSTICS = DIAGNOSTICS_TOPIC
PLANT_STATUS = 'plant_node: plant'
"""Name of the plant's DiagnosticStatus (headneck_plant.plant_node)."""
MPC_STATUS = 'headneck_mpc: controller'
"""Name of the MPC's DiagnosticStatus (headneck_mpc.mpc_node)."""
OPTIONAL_PLANT_COUNTERS = ('policy_ticks', 'held_ticks')
"""Counters of the policy-following plant: ticks that applied the MPC's published
policy, and ticks that held the last torque. Shown only when the plant's diagnostics have them
(older plants do not)."""


@dataclass
class TrialNumbers:
    """What a bag says about a trial.

    Attributes:
        messages: messages per topic (every message in the bag).
        t0_ns: the plant's tick-0 stamp (ns), None if /headneck/plant_start is absent.
        from_t0: per tick topic, messages stamped >= t0 (all if t0 is None).
        distinct_from_t0: the same, distinct stamps (a re-sent tick counts once).
        before_t0: per tick topic, messages stamped < t0 (x_0 copies, pre-roll, answers).
        plant: the plant's last diagnostics values (key -> text).
        mpc: the MPC's last diagnostics values (key -> text; e.g. ``states_dropped``,
            ``perturbation_behind``).
        dt_ns: tick length inferred from the state stamps (ns), None with < 2 states.
        ticks_run: n, the plant's ticks (its last diagnostics' ``tick``), 0 if unknown.
        ticks_covered: per tick topic, how many of the ticks k = 0..n-1 have a message
            stamped t0 + k dt.
        tick_sources: from /headneck/tick_status, how many of the ticks k = 0..n-1 applied a
            fresh command, the MPC's policy or a held torque (source -> ticks). The plant
            sends a status for every tick or (its default) only for the ticks without a
            fresh command: then the other ticks are counted ``fresh``. Empty without the
            plant's diagnostics and statuses.
    """

    messages: Dict[str, int] = field(default_factory=dict)
    t0_ns: Optional[int] = None
    from_t0: Dict[str, int] = field(default_factory=dict)
    distinct_from_t0: Dict[str, int] = field(default_factory=dict)
    before_t0: Dict[str, int] = field(default_factory=dict)
    plant: Dict[str, str] = field(default_factory=dict)
    mpc: Dict[str, str] = field(default_factory=dict)
    dt_ns: Optional[int] = None
    ticks_run: int = 0
    ticks_covered: Dict[str, int] = field(default_factory=dict)
    tick_sources: Dict[str, int] = field(default_factory=dict)

    def counter(self, key: str) -> Optional[int]:
        """An integer plant diagnostics counter, None if the plant does not publish it."""
        value = self.plant_number(key)
        return int(value) if math.isfinite(value) else None

    def mpc_counter(self, key: str) -> Optional[int]:
        """An integer MPC diagnostics counter, None if the MPC does not publish it."""
        try:
            return int(float(self.mpc[key]))
        except (KeyError, ValueError, OverflowError):
            return None

    def plant_number(self, key: str) -> float:
        """A plant diagnostics value as a float (nan if absent or not a number)."""
        try:
            return float(self.plant[key])
        except (KeyError, ValueError):
            return math.nan

    @property
    def deadline_miss_fraction(self) -> float:
        """Deadline misses / ticks of the plant's last diagnostics (nan without ticks)."""
        ticks = self.plant_number('tick')
        misses = self.plant_number('deadline_misses')
        return misses / ticks if ticks > 0 else math.nan

    def lines(self) -> List[str]:
        """The summary lines the launcher prints (indented two spaces)."""
        out = []
        if self.plant:
            p = self.plant_number
            out.append(
                f'  plant: ticks {p("tick"):.0f}, tick rate {p("run_tick_rate_hz"):.3f} Hz '
                f'(whole run), deadline misses {p("deadline_misses"):.0f} = '
                f'{100 * self.deadline_miss_fraction:.3f} %, tick jitter median '
                f'{p("run_jitter_p50_ms"):.3f} ms p99 {p("run_jitter_p99_ms"):.3f} ms max '
                f'{p("run_jitter_max_ms"):.3f} ms, state {self.plant.get("state", "?")}')
            out.append(
                f'  plant: command round trip (x_k published -> u_k received) median '
                f'{p("run_command_latency_p50_ms"):.3f} ms p99 '
                f'{p("run_command_latency_p99_ms"):.3f} ms max '
                f'{p("run_command_latency_max_ms"):.3f} ms')
            counts = [f'{k.replace("_", " ")} {self.counter(k)}' for k in OPTIONAL_PLANT_COUNTERS
                      if self.counter(k) is not None]
            if counts:
                out.append(f'  plant: {", ".join(counts)} (of {p("tick"):.0f} ticks)')
        else:
            out.append('  plant: no plant /diagnostics in the bag')
        t0 = 'none' if self.t0_ns is None else f'{self.t0_ns} ns'
        out.append(f'  messages counted by rosbags from tick 0 (t0 {t0}):')
        for topic in TICK_TOPICS:
            out.append(f'    {topic:<24} {self.from_t0.get(topic, 0):>7} '
                       f'({self.distinct_from_t0.get(topic, 0)} distinct stamps, '
                       f'{self.before_t0.get(topic, 0)} before t0)')
        if self.ticks_run and self.dt_ns:
            out.append(f'  ticks k = 0..{self.ticks_run - 1} of the run (dt {self.dt_ns} ns) '
                       'with a message stamped t0 + k dt:')
            for topic in TICK_TOPICS:
                have = self.ticks_covered.get(topic, 0)
                missing = self.ticks_run - have
                out.append(f'    {topic:<24} {have:>7} of {self.ticks_run}'
                           + (f' ({missing} missing)' if missing else ''))
            if self.tick_sources:
                seen = ', '.join(f'{k} {v}' for k, v in sorted(self.tick_sources.items()))
                out.append(f'  torque applied per tick ({TICK_STATUS_TOPIC}): {seen} (of '
                           f'{self.ticks_run})')
        return out


def _stamp_ns(msg) -> int:
    header = getattr(msg, 'header', msg)   # std_msgs/Header itself (tick status, plant start)
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def read_trial(bag_dir: os.PathLike) -> TrialNumbers:
    """Count a (closed or repaired) bag (:func:`headneck_common.bag_reader.read_decoded`); see
    :class:`TrialNumbers`."""
    out = TrialNumbers()
    stamps: Dict[str, List[int]] = {t: [] for t in TICK_TOPICS}
    sources: Dict[int, str] = {}
    decoded = set(TICK_TOPICS) | {TICK_STATUS_TOPIC, START_TOPIC, DIAGNOSTICS}
    for topic, _, msg in read_decoded(bag_dir, decode=decoded):
        out.messages[topic] = out.messages.get(topic, 0) + 1
        if topic in stamps:
            stamps[topic].append(_stamp_ns(msg))
        elif topic == TICK_STATUS_TOPIC:
            sources[_stamp_ns(msg)] = msg.frame_id
        elif topic == START_TOPIC and out.t0_ns is None:
            out.t0_ns = _stamp_ns_header(msg)
        elif topic == DIAGNOSTICS:
            for st in msg.status:
                if st.name == PLANT_STATUS:
                    out.plant = {kv.key: kv.value for kv in st.values}
                elif st.name == MPC_STATUS:
                    out.mpc = {kv.key: kv.value for kv in st.values}
    t0 = out.t0_ns
    for topic, values in stamps.items():
        kept = [s for s in values if t0 is None or s >= t0]
        out.from_t0[topic] = len(kept)
        out.distinct_from_t0[topic] = len(set(kept))
        out.before_t0[topic] = len(values) - len(kept)
    states = sorted({s for s in stamps[TICK_TOPICS[0]] if t0 is None or s >= t0})
    if len(states) >= 2:
        steps = np.diff(states)
        values, counts = np.unique(steps, return_counts=True)
        out.dt_ns = int(values[np.argmax(counts)])
    ticks = out.plant_number('tick')
    out.ticks_run = int(ticks) if math.isfinite(ticks) and ticks > 0 else 0
    if out.dt_ns and out.ticks_run:
        base = 0 if t0 is None else t0
        grid = base + out.dt_ns * np.arange(out.ticks_run, dtype=np.int64)
        for topic, values in stamps.items():
            out.ticks_covered[topic] = int(np.isin(grid, np.asarray(values, dtype=np.int64)).sum())
        for stamp in grid.tolist():
            if stamp in sources:
                out.tick_sources[sources[stamp]] = out.tick_sources.get(sources[stamp], 0) + 1
        if TICK_FRESH not in out.tick_sources and out.plant:
            # statuses only for the ticks without a fresh command (tick_status_every false):
            # every other tick of the run applied its fresh command
            out.tick_sources[TICK_FRESH] = out.ticks_run - sum(out.tick_sources.values())
    return out


def _stamp_ns_header(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def read_topics(bag_dir: os.PathLike,
                topics: Sequence[str]) -> Dict[str, List[Tuple[int, object]]]:
    """(header stamp ns, decoded message) per topic in bag order (log time), read with
    :func:`headneck_common.bag_reader.read_decoded` (for stamped types: every topic of
    docs/interfaces.md but /clock)."""
    out: Dict[str, List[Tuple[int, object]]] = {t: [] for t in topics}
    for topic, _, msg in read_decoded(bag_dir, list(topics)):
        out[topic].append((_stamp_ns(msg), msg))
    return out
