"""One trial run: :class:`Trial` starts the node processes of a
:class:`~headneck_bringup.plan.Plan`, waits for the graph match and the recorder, places the
named threads and sets the real-time priorities, waits for the warm start, sends the start
permit, watches the run (progress, load, dead nodes, lockstep stall), stops every process and
prints the summary (:mod:`headneck_bringup.summary`). Uses rclpy for the graph (imported in
:meth:`Trial.run`).

One state machine over one run's state (process table, diagnostics, failures); what only reads
it at the end (summary) or needs none of it (plan, processes, /proc) has modules of its own.
"""

import gc
import math
import os
import signal
import sys
import time
from typing import Dict, List, Mapping, Optional, Set, Tuple

from headneck_bringup import proc_watch
from headneck_bringup.plan import Plan, ready_topics
from headneck_bringup.proc_watch import (
    LOAD_PROBE, LOAD_WARN_PERIOD, LOAD_WARN_RATE, LOAD_WARN_TOP, LOAD_WARN_WINDOW)
from headneck_bringup.processes import (
    apply_fifo, apply_scheduling, apply_thread_cpus, NO_SUCH_THREAD, Proc, shm_mapped, start,
    stop)
from headneck_bringup.matching import recorder_problem, wire_problem
from headneck_bringup.stack import LIVE, RECORDER
from headneck_bringup.startup_watch import StartupWatch
from headneck_common.startup import EVENT_KEY, READY
from headneck_bringup.summary import (
    diagnostic_numbers, EXIT_INTERRUPTED, EXIT_NODE_FAILED, EXIT_OK, print_summary,
    progress_line)
from headneck_common.conventions import (
    DIAGNOSTICS_TOPIC, RECORDER_READY_TOPIC, START_PERMIT_TOPIC, STARTUP_TOPIC)

POLL_PERIOD = 0.05
"""s, our choice: main-loop period (graph checks, process checks, progress)."""
PROGRESS_PERIOD = 0.5
"""s, our choice: progress-bar redraw period."""
END_GRACE = 5.0
"""s, our choice: after the trial time the plant has this long to exit by itself (end_time)."""
DEAD_NODE_GRACE = 2.0
"""s, our choice: after the MPC or the player died, the plant (which never blocks its clock in
real time) runs on this long before the trial is stopped; a dead recorder stops nothing (the
bag is repaired at the end)."""
STALL_TIMEOUT = 30.0
"""s, our choice: lockstep trial aborted if sim time does not advance for this long."""
RSS_PERIOD = 1.0
"""s, our choice: the nodes' resident memory is read this often during the run; the last value
read before the trial time ran out is the one "at the end" (the plant then exits by itself)."""


def _plant_finished(p: 'Proc') -> bool:
    """The plant exits 0 only at its end_time: the trial is complete."""
    return p.key == 'plant' and p.popen.returncode == 0


class Trial:
    """Start, watch and stop the node processes of a plan (uses rclpy for the graph)."""

    def __init__(self, plan: Plan, progress: bool = True) -> None:
        self.plan = plan
        self.progress = progress
        self.procs: Dict[str, Proc] = {}
        self.stop_requested = ''
        self.sim_ns: Optional[int] = None
        self.diag: Dict[str, Dict[str, float]] = {}
        self.failures: List[str] = []
        self.shm: Dict[str, List[str]] = {}
        self.recorder_ready_at: Optional[float] = None
        """monotonic time of the recorder's ready message (None before)."""
        self.executor = None
        self.finished_before_match = False
        self._threads_pending: Set[str] = set()
        """Nodes whose named threads (Scheduling.threads) are not all placed yet."""
        self._allowed: Optional[Set[int]] = None
        self.permit = None
        """The START_PERMIT_TOPIC publisher (made with the node)."""
        self.miss_rate = proc_watch.MissRate(LOAD_WARN_WINDOW)
        self._miss_fresh = False
        self._load_limiter = proc_watch.RateLimiter(LOAD_WARN_PERIOD)
        self._load_probe: Optional[Tuple[float, Dict[int, Tuple[str, int]], float, float]] = None
        """(monotonic start, /proc snapshot, miss rate, its window s) of a pending warning."""
        self.load_warnings = 0
        self.rss_start: Dict[str, int] = {}
        self.rss_end: Dict[str, int] = {}
        self.cpu = proc_watch.CpuShares()
        """Each node's CPU time from tick 0 to the last sample before the end."""
        self._startup_msgs: List[Tuple[str, str, str]] = []   # (node, event, text), unread
        self.startup: Optional[StartupWatch] = None
        """Bytes per node at tick 0 and as last read before the end (every RSS_PERIOD s)."""

    def _request_stop(self, signum, _frame) -> None:
        self.stop_requested = signal.Signals(signum).name

    def env(self) -> Dict[str, str]:
        env = dict(os.environ)
        env.update(self.plan.stack.environment)
        env['PYTHONUNBUFFERED'] = '1'
        return env

    def node_env(self, key: str, env: Mapping[str, str]) -> Dict[str, str]:
        """The environment of node ``key``: ``env`` plus the memory-lock switch when the
        stack's real-time scheduling is on and the node's ``scheduling.mlockall`` is set."""
        from headneck_common.realtime import MLOCKALL_ENV
        out = dict(env)
        out.pop(MLOCKALL_ENV, None)
        if self.plan.stack.realtime_scheduling and self.plan.stack.nodes[key].scheduling.mlockall:
            out[MLOCKALL_ENV] = '1'
        return out

    def run(self) -> int:
        import rclpy
        from rclpy.signals import SignalHandlerOptions
        env = self.env()
        os.environ.update(self.plan.stack.environment)
        old = {s: signal.signal(s, self._request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        node = None
        code = EXIT_OK
        t_start = time.monotonic()
        t_run = None
        try:
            node = self._make_node()
            from rclpy.executors import SingleThreadedExecutor
            # one executor for the whole run: rclpy.spin_once(node) adds and removes the node
            # (a wait-set rebuild) per call (the launcher used ~0.8 ms of CPU per 50 ms poll
            # with it, 0.3-1 ms after: most of it is elsewhere)
            self.executor = SingleThreadedExecutor()
            self.executor.add_node(node)
            allowed = os.sched_getaffinity(0)
            for key, cmd in self.plan.commands.items():
                self.procs[key] = start(key, cmd, self.node_env(key, env), self.plan.log_dir)
                for text in apply_scheduling(self.procs[key].popen.pid,
                                             self.plan.stack.nodes[key].scheduling, allowed):
                    print(f'[trial] warning: {key}: scheduling not applied: {text}',
                          flush=True)
            for text in apply_scheduling(os.getpid(), self.plan.stack.scheduling, allowed,
                                         all_threads=True):
                print(f'[trial] warning: launcher: scheduling not applied: {text}', flush=True)
            # start-up objects (rclpy, the plan) out of the cyclic GC's reach: no multi-ms
            # full collection of them while the trial runs
            gc.freeze()
            print(f'[trial] {self.plan.mode}: {len(self.procs)} nodes started '
                  f'(logs in {self.plan.log_dir})', flush=True)
            if self.plan.live_url:
                print(f'[trial] live view: open {self.plan.live_url} in Foxglove (Open '
                      'connection > Foxglove WebSocket; layout config/foxglove_layout.json)',
                      flush=True)
            self._threads_pending = {k for k in self.procs
                                     if self.plan.stack.nodes[k].scheduling.threads}
            self._allowed = allowed
            ok = self._wait_matched(node)
            if ok:
                t_match = time.monotonic()
                self._schedule_threads(final=True)
                rec = ('' if self.recorder_ready_at is None else
                       f', recorder matched on {len(ready_topics(self.plan))} topics after '
                       f'{self.recorder_ready_at - t_start:.1f} s')
                if self.finished_before_match:
                    print(f'[trial] the plant finished (exit 0) after {t_match - t_start:.1f} '
                          's, before this process saw every topic matched', flush=True)
                else:
                    print(f'[trial] all {len(self.plan.wires)} topics matched after '
                          f'{t_match - t_start:.1f} s{rec}', flush=True)
                if not self.shm:
                    self._snapshot_shm()    # no named threads to place: not taken yet
                if self.plan.stack.realtime_scheduling:
                    self._apply_fifo()
                if not self.finished_before_match:
                    ok = self._warm_start()
            if not ok:
                code = EXIT_NODE_FAILED
            else:
                self._publish_permit()
                t_run = time.monotonic()
                self.rss_start = self._rss()
                self.rss_end = dict(self.rss_start)
                self.cpu.start(time.monotonic(), self._cpu())
                if not self.finished_before_match:
                    print(f'[trial] start permit sent after {t_run - t_start:.1f} s; running '
                          f'{self.plan.duration:g} s', flush=True)
                code = self._run_trial(node, t_run)
        finally:
            t_end = time.monotonic()
            self._snapshot_shm()    # the trial is over: reading the maps can stall no tick
            self._stop_all()
            if self.executor is not None:
                self.executor.shutdown()
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
            for s, h in old.items():
                signal.signal(s, h)
        code = print_summary(self, code, t_run, t_end)
        return code

    def _make_node(self):
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Header
        node = Node(f'_launch_trial_{os.getpid()}', enable_rosout=False,
                    start_parameter_services=False)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)

        def on_clock(msg) -> None:
            self.sim_ns = int(msg.clock.sec) * 1_000_000_000 + int(msg.clock.nanosec)

        def on_diag(msg) -> None:
            for st in msg.status:
                numbers = diagnostic_numbers({kv.key: kv.value for kv in st.values})
                self.diag[st.name] = numbers
                if 'deadline_misses' in numbers and 'tick' in numbers:   # the plant's
                    self.miss_rate.add(time.monotonic(), numbers['tick'],
                                       numbers['deadline_misses'])
                    self._miss_fresh = True

        def on_startup(msg) -> None:
            event = next((kv.value for kv in msg.values if kv.key == EVENT_KEY), '')
            self._startup_msgs.append((msg.name, event, msg.message))

        def on_ready(_msg) -> None:
            if self.recorder_ready_at is None:
                self.recorder_ready_at = time.monotonic()

        if self.plan.mode == 'lockstep':
            node.create_subscription(Clock, '/clock', on_clock, reliable)
        node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, on_diag, reliable)
        node.create_subscription(DiagnosticStatus, STARTUP_TOPIC, on_startup, QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        if RECORDER in self.procs or RECORDER in self.plan.commands:
            latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
            node.create_subscription(Header, RECORDER_READY_TOPIC, on_ready, latched)
        # the plant's start trigger: latched, as its recorder_ready_topic subscription
        self.permit = node.create_publisher(Header, START_PERMIT_TOPIC, QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        return node

    def _publish_permit(self) -> None:
        from std_msgs.msg import Header
        msg = Header(frame_id='launch_trial')
        ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        msg.stamp.sec, msg.stamp.nanosec = divmod(ns, 1_000_000_000)
        self.permit.publish(msg)

    def _cpu(self) -> Dict[str, int]:
        """CPU clock ticks of every running node and of the launcher (/proc)."""
        pids = {k: p.popen.pid for k, p in self.procs.items() if p.popen.poll() is None}
        pids['launcher'] = os.getpid()
        return {k: v[1] for k, v in ((k, proc_watch.read_cpu(pid)) for k, pid in pids.items())
                if v is not None}

    def _rss(self) -> Dict[str, int]:
        """Resident memory (bytes) of the nodes still running (/proc/<pid>/statm)."""
        out = {}
        for k, p in self.procs.items():
            rss = proc_watch.rss_bytes(p.popen.pid) if p.popen.poll() is None else None
            if rss is not None:
                out[k] = rss
        return out

    def _apply_fifo(self) -> None:
        """Real-time priorities of every node's threads (stack ``fifo``/``thread_fifo``);
        one line per node, what was done or why not."""
        for key, p in self.procs.items():
            sched = self.plan.stack.nodes[key].scheduling
            if sched.fifo is None and not sched.thread_fifo:
                continue
            done, warns = apply_fifo(p.popen.pid, sched)
            for text in done:
                print(f'[trial] {key}: {text}', flush=True)
            for text in warns:
                print(f'[trial] warning: {key}: real-time scheduling not applied, running '
                      f'without it: {text}', flush=True)

    def _startup_alive(self) -> Optional[bool]:
        """During start-up: None if every node runs and no stop was asked for; True if only
        the plant has finished (exit 0, the trial is complete); False (with the failure
        noted) if a node died or a stop was requested."""
        dead = self._dead()
        if dead and all(_plant_finished(p) for p in dead):
            self.finished_before_match = True
            return True
        if dead:
            for p in dead:
                self.failures.append(f'{p.key} exited with code {p.popen.returncode} '
                                     'during start-up')
            return False
        if self.stop_requested:
            self.failures.append(f'{self.stop_requested} during start-up')
            return False
        return None

    def _warm_start(self) -> bool:
        """Wait (bounded) until every node is idle (:class:`proc_watch.WarmStart` on their
        CPU time); one line says how long and the shares seen. False if a node died or a stop
        was requested meanwhile."""
        settings = self.plan.stack.warm_start
        if not settings.timeout > 0:
            return True
        ws = proc_watch.WarmStart(settings, time.monotonic())
        pids = {k: p.popen.pid for k, p in self.procs.items()}
        while True:
            self.executor.spin_once(timeout_sec=POLL_PERIOD)
            alive = self._startup_alive()
            if alive is not None:
                return alive
            cpu = {k: proc_watch.read_cpu(pid) for k, pid in pids.items()}
            if any(v is None for v in cpu.values()):
                continue    # a node is gone: _startup_alive reports it at the next poll
            now = time.monotonic()
            if ws.sample(now, {k: v[1] for k, v in cpu.items()}):
                print(f'[trial] {ws.describe(now)}', flush=True)
                return True

    def _watch_load(self, now: float, t: float) -> None:
        """The machine cannot keep up: miss rate over the last second above LOAD_WARN_RATE
        -> snapshot every process, LOAD_PROBE s later the warning naming the busiest others
        (rate-limited to one per LOAD_WARN_PERIOD)."""
        if self._load_probe is not None:
            t0, before, rate, seconds = self._load_probe
            if now - t0 >= LOAD_PROBE:
                self._load_probe = None
                shares = proc_watch.cpu_shares(before, proc_watch.snapshot(), now - t0)
                ours = {p.popen.pid: k for k, p in self.procs.items()}
                ours[os.getpid()] = 'launcher'
                self.load_warnings += 1
                commands = {s.pid: proc_watch.command_line(s.pid) for s in
                            proc_watch.busiest_others(shares, ours, LOAD_WARN_TOP)}
                text = proc_watch.load_warning(rate, seconds, t, shares, ours, LOAD_WARN_TOP,
                                               commands)
                print(('\n' if self.progress else '') + f'[trial] warning: {text}', flush=True)
            return
        if not self._miss_fresh:
            return
        self._miss_fresh = False
        got = self.miss_rate.rate()
        if got is not None and got[0] > LOAD_WARN_RATE and self._load_limiter.allow(now):
            self._load_probe = (now, proc_watch.snapshot(), got[0], got[1])

    def _dead(self) -> List[Proc]:
        out = []
        for p in self.procs.values():
            if p.popen.poll() is not None:
                if p.exited_at is None:
                    p.exited_at = time.monotonic()
                out.append(p)
        return out

    def _snapshot_shm(self) -> None:
        """Add the Fast DDS segments each live node has mapped to ``self.shm``. Reading
        /proc/<pid>/maps (~1000 lines, 1-7 ms here) holds the node's memory-map lock, which
        stalls its allocations: done before tick 0 and after the run, never during it (taken
        when the launcher saw the last match, ~2.1 s after tick 0, it cost 2-3 misses at tick
        ~414 in several runs)."""
        for k, p in self.procs.items():
            if p.popen.poll() is None:
                self.shm[k] = sorted(set(self.shm.get(k, [])) | set(shm_mapped(p.popen.pid)))

    def _schedule_threads(self, final: bool = False) -> None:
        """Move the named threads of each node (``Scheduling.threads``) as soon as all of
        them exist: polled during start-up, so that it happens before the plant's tick 0 (the
        plant starts on its own matches, which this process may see a second or two later;
        moved after tick 0, the MPC's preparation thread would share CPU 1 with the round trip
        for those seconds). ``final``: apply what exists and
        warn about patterns that match no thread."""
        for key in sorted(self._threads_pending):
            done, warns = apply_thread_cpus(self.procs[key].popen.pid,
                                            self.plan.stack.nodes[key].scheduling,
                                            self._allowed)
            if not final and any(w.endswith(NO_SUCH_THREAD) for w in warns):
                continue    # a thread is not there yet: again at the next poll
            self._threads_pending.discard(key)
            for text in done:
                print(f'[trial] {key}: {text}', flush=True)
            for text in warns:
                print(f'[trial] warning: {key}: scheduling not applied: {text}', flush=True)
            if not self._threads_pending:
                self._snapshot_shm()    # every node is up (it has its threads), tick 0 not yet

    def _wait_matched(self, node) -> bool:
        watch = self.startup = StartupWatch(self.plan.stack.startup_timeout, time.monotonic())
        names = {n.node_name: k for k, n in self.plan.stack.nodes.items()}
        while True:
            for name, event, text in self._startup_msgs:
                watch.node_status(name, text, time.monotonic())
                if event in ('start', 'done') and text != READY:   # what a node compiles
                    print(f'[trial] {names.get(name, name)}: {text}', flush=True)
            self._startup_msgs.clear()
            self.executor.spin_once(timeout_sec=POLL_PERIOD)
            if self._threads_pending:
                self._schedule_threads()
            # a plant not waiting for the permit may start on its own matches, which this
            # process may see later (short lockstep trials): its exit 0 is the trial's end
            alive = self._startup_alive()
            if alive is not None:
                return alive
            problems = [m for m in (wire_problem(node, self.plan.stack.nodes, w)
                                    for w in self.plan.wires) if m]
            if not problems and RECORDER in self.procs and self.recorder_ready_at is None:
                problems = [recorder_problem(self.plan, self.diag.get('recorder', {}))]
            if not problems:
                return True
            watch.problems(len(problems), time.monotonic())
            if watch.expired(time.monotonic()):
                self.failures.append(watch.failure(problems[0], names, time.monotonic()))
                for m in problems[1:]:
                    self.failures.append(f'  also: {m}')
                return False

    def _sim_time(self, t_run: float) -> float:
        if self.plan.mode == 'lockstep':
            return 0.0 if self.sim_ns is None else self.sim_ns / 1e9
        return time.monotonic() - t_run

    def _run_trial(self, node, t_run: float) -> int:
        total = self.plan.duration
        last_draw = 0.0
        last_sim, last_change = -1.0, time.monotonic()
        plant = 'plant' if 'plant' in self.procs else None
        end_seen: Optional[float] = None
        reported: set = set()
        abort_at: Optional[float] = None
        last_rss = time.monotonic()
        while True:
            self.executor.spin_once(timeout_sec=POLL_PERIOD)
            now = time.monotonic()
            t = self._sim_time(t_run)
            if t != last_sim:
                last_sim, last_change = t, now
            if self.progress and now - last_draw >= PROGRESS_PERIOD:
                last_draw = now
                speed = t / (now - t_run) if now > t_run else 0.0
                sys.stderr.write('\r' + progress_line(f'[trial] {self.plan.mode}', t, total,
                                                      note=f'x{speed:.2f} real time'))
                sys.stderr.flush()
            if self.stop_requested:
                self.failures.append(f'stopped by {self.stop_requested}')
                return EXIT_INTERRUPTED
            if self.plan.mode == 'realtime':
                self._watch_load(now, t)
            if now - last_rss >= RSS_PERIOD and t < total:
                # not after the end: the plant exits by itself then (its memory unmapping)
                last_rss = now
                self.rss_end.update(self._rss())
                self.cpu.sample(now, self._cpu())
            for p in self._dead():
                if p.key in reported:
                    continue
                reported.add(p.key)
                if _plant_finished(p):
                    # the plant exits 0 only at its end_time: the trial is complete, even if
                    # this process has not seen the last /clock yet (short lockstep trials)
                    return EXIT_OK
                self.failures.append(f'{p.key} died (exit code {p.popen.returncode}) at '
                                     f't = {t:.2f} s')
                print(f'[trial] {p.key} died (exit code {p.popen.returncode}) at t = {t:.2f} s'
                      + ('' if p.key in (plant, RECORDER, LIVE) else
                         f'; the plant runs on for at most {DEAD_NODE_GRACE:g} s'), flush=True)
                if p.key == plant or plant is None:
                    return EXIT_NODE_FAILED
                if p.key not in (RECORDER, LIVE):   # neither is on the tick path
                    # the plant keeps ticking without it (deadline or perturbation misses,
                    # maybe a limit stop): the specified behaviour, shown for a while
                    abort_at = min(abort_at or math.inf, now + DEAD_NODE_GRACE)
            if abort_at is not None and now >= abort_at:
                return EXIT_NODE_FAILED
            if t >= total:
                end_seen = end_seen or now
                if plant is None or now - end_seen > END_GRACE:
                    return EXIT_OK
            if self.plan.mode == 'lockstep' and now - last_change > STALL_TIMEOUT:
                self.failures.append(f'lockstep stalled: sim time stuck at {t:.3f} s for '
                                     f'{STALL_TIMEOUT:g} s')
                return EXIT_NODE_FAILED

    def _stop_all(self) -> None:
        if self.progress:
            sys.stderr.write('\n')
        order = [k for k in self.procs if k != RECORDER] + (
            [RECORDER] if RECORDER in self.procs else [])
        timeout = self.plan.stack.shutdown_timeout
        for key in order:
            stop(self.procs[key], timeout)
