"""Real-time trial under load, a soak and a cold start: does the loop keep up on a busy machine?

Runs, one after the other in this process, complete ``launch_trial`` runs of the shipped
``config/stack.yaml`` in real time (``--profile``, default ``ap_0p3_4p0``), recorded and
counted with ``rosbags`` (headneck_bag.trial_summary):

- ``a``: quiet, ``--seconds`` s (default 60);
- ``b``: with a CPU hog (a Python busy loop, nice 0) pinned to the tick CPU (the plant's
  first CPU in the stack, CPU 1);
- ``c``: with the hog pinned to the other CPU (CPU 0);
- ``d``: one hog on each CPU;
- ``e``: a quiet soak of ``--soak-seconds`` s (default 600);
- ``f``: quiet, with stalls injected into the MPC (it answers nothing for
  :data:`STALL_TICKS` ticks every :data:`STALL_EVERY` ticks, ``stall_every``): the plant covers
  them with the policy by its default law (``policy_law: receding``);
- ``g``: as ``f`` with ``policy_law: plan`` (row j of the policy), for comparison;
- ``cold``: the first run of a new user: an empty compiled-function cache
  (``HEADNECK_CACHE`` in the work directory), the set-up step (``precompile``) timed, then
  case ``a``'s trial.

``f`` and ``g`` run a copy of the stack with those parameters added (written to the work
directory); ``--mpc-config FILE`` runs every case with that MPC settings file (e.g.
``config/mpc_paper.yaml``, the paper's weights, against the default fitted ones).

Figures per run (units in the keys): launcher exit code, the plant's exit code and final
state, ticks, deadline misses (count, fraction), the plant's ``policy_ticks``, ``held_ticks``
and the MPC's ``states_dropped`` when their diagnostics have them (absent otherwise), tick
jitter and command round trip, every node's CPU share over the run and their sum (% of one
CPU, the launcher's summary), ticks k = 0..n-1 with a message in the bag per tick topic,
head-pitch and X_RH VAF (%) against the offline loop (headneck_analysis.report.offline_reference of
the recorded perturbation, headneck_analysis.metrics.vaf over the whole recorded run from tick 0),
every node's resident memory at tick 0 and at the end, the launcher's warm-start line and its
load warnings, and per 30 s window the ticks without a fresh command next to the host's steal
time (/proc/stat: a slow host or a slow stack). ``targets`` says, per case, whether the
targets hold: deadline misses <= 0.1 % quiet and <= 1 % with a hog, the head never lost,
head-pitch VAF >= 95 % against the offline loop, the nodes' CPU together <= 100 % of one CPU.
``host_speed`` times a fixed reference workload (benchlib.host_speed) so that two hosts can
be compared: before each case (in the case's figures) and at the end. Prints the JSON; the
last line printed is the path of the saved file (default bench_results/bench_load.json under
the repository root).

Usage (from the repository root, in the development shell; ~5 min with the defaults)::

    python benchmarks/bench_load.py [--seconds 60] [--soak-seconds 600]
                                    [--cases a,b,c] [--mpc-config FILE]
"""

import os
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Dict, List, Optional, Tuple

import benchlib
from headneck_bag.bag import read_decoded
from headneck_bag.trial_summary import read_trial, TICK_TOPICS, TrialNumbers
from headneck_common.conventions import TICK_STATUS_TOPIC
from headneck_bringup.stack import load_stack

CASES = ('a', 'b', 'c', 'd', 'e', 'f', 'g', 'cold')
DEFAULT_CASES = ('a', 'b', 'c')
STALL_CASES = {'f': 'receding', 'g': 'plan'}
"""Cases with injected MPC stalls, and the plant's policy_law in each."""
STALL_AFTER = 200
"""Answers before the first injected stall (1 s of ticks: the loop has settled)."""
STALL_TICKS = 20
STALL_EVERY = 400
"""Injected stalls: 20 ticks (0.1 s, inside the policy's 25 steps) every 400 (2 s): 5 % of the
ticks, ~30 stalls a minute (ours)."""
HOG_CODE = 'while True:\n    pass\n'
"""The CPU hog: a Python busy loop (nice 0)."""
OPTIONAL_COUNTERS = ('policy_ticks', 'held_ticks', 'perturbation_misses')
"""Diagnostics counters of the policy-following plant: reported only when the plant
publishes them."""
MPC_COUNTERS = ('states_dropped', 'perturbation_behind', 'stale_perturbation')
"""The MPC's counters (keys ``mpc_<name>``): ticks between answers left unanswered, answers
with a perturbation older than their state (the player was late), states with a too-old
perturbation only."""
VAF_PITCH = 95.0
"""%, the head-pitch VAF target against the offline loop, every case but g."""
MISS_FRACTION_QUIET = 1e-3
MISS_FRACTION_LOADED = 1e-2
"""Deadline-miss targets: <= 0.1 % quiet (a, e, cold), <= 1 % with a hog (b, c, d)."""
CPU_SUM_PCT = 100.0
"""%, the nodes' CPU together (launcher included) at most one CPU of the two."""
SOAK_RSS_GROWTH_MB = 5.0
"""Soak target: RSS growth of every node <= 5 MB."""
CPU_LINE = re.compile(r'CPU over the run \(([0-9.]+) s, % of one CPU\): (.*); sum ([0-9.]+) %')
CPU_ITEM = re.compile(r'(\w+) ([0-9.]+)')
RSS_LINE = re.compile(r'resident memory \(MB\) at tick 0 -> at the end: (.*)$')
RSS_ITEM = re.compile(r'(\w+) ([0-9.]+) -> ([0-9.]+)')
NODE_EXIT = re.compile(r'^\s+node (\w+)\s+exit (-?\d+|None)')


WINDOW_S = 30.0
"""s, the windows of the per-window figures (deadline misses and host steal time)."""
STEAL_PERIOD_S = 1.0
"""s between two readings of the host's steal time (/proc/stat)."""


class StealSampler:
    """Reads the machine's total steal time (/proc/stat ``cpu`` line, 8th value: time the
    hypervisor ran something else while a vCPU wanted to run) every STEAL_PERIOD_S in a
    thread: (wall clock s, steal s) pairs, to tell a slow host from a slow stack."""

    def __init__(self) -> None:
        self.samples: List[Tuple[float, float]] = []
        self._stop = threading.Event()
        self._hz = os.sysconf('SC_CLK_TCK')
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _read(self) -> Optional[float]:
        try:
            with open('/proc/stat', encoding='ascii') as f:
                fields = f.readline().split()
        except OSError:
            return None
        return int(fields[8]) / self._hz if len(fields) > 8 else None

    def _run(self) -> None:
        while not self._stop.is_set():
            steal = self._read()
            if steal is not None:
                self.samples.append((time.time(), steal))
            self._stop.wait(STEAL_PERIOD_S)

    def __enter__(self) -> 'StealSampler':
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._thread.join()

    def steal_between(self, t0: float, t1: float) -> Optional[float]:
        """Steal seconds (all vCPUs) between wall-clock times t0 and t1 (the samples
        nearest inside), None without two samples there."""
        inside = [v for t, v in self.samples if t0 <= t <= t1]
        return inside[-1] - inside[0] if len(inside) >= 2 else None


def tick_windows(bag: Path, n: TrialNumbers, steal: StealSampler) -> Dict[str, Any]:
    """Per WINDOW_S of the run (tick 0 to the last tick, wall clock: real-time stamps): ticks
    not fresh (policy or held: /headneck/tick_status, published for those ticks only) and the
    host's steal seconds; and the steal over the whole run. Empty without tick 0's stamp."""
    if n.t0_ns is None or not n.ticks_run or not n.dt_ns:
        return {}
    not_fresh = [m.stamp.sec + m.stamp.nanosec * 1e-9
                 for _, _, m in read_decoded(bag, [TICK_STATUS_TOPIC]) if m.frame_id != 'fresh']
    t0 = n.t0_ns / 1e9
    t_end = t0 + n.ticks_run * n.dt_ns / 1e9
    windows = []
    start = t0
    while start < t_end:
        stop = min(start + WINDOW_S, t_end)
        windows.append({'start_s': round(start - t0, 3),
                        'not_fresh_ticks': sum(1 for t in not_fresh if start <= t < stop),
                        'steal_s': steal.steal_between(start, stop)})
        start += WINDOW_S
    return {'window_s': WINDOW_S, 'windows': windows,
            'steal_s_whole_run': steal.steal_between(t0, t_end)}


def hog_cpus(case: str, tick_cpu: int, other_cpu: int) -> List[int]:
    """The CPUs a case puts a hog on."""
    return {'b': [tick_cpu], 'c': [other_cpu], 'd': [tick_cpu, other_cpu]}.get(case, [])


def start_hog(cpu: int) -> subprocess.Popen:
    """A busy loop pinned to ``cpu`` (affinity set from here after the start: no
    preexec_fn)."""
    p = subprocess.Popen([sys.executable, '-c', HOG_CODE], stdin=subprocess.DEVNULL)
    os.sched_setaffinity(p.pid, [cpu])
    return p


def case_stack(work: Path, case: str, mpc_config: Optional[Path]) -> Path:
    """The stack of ``case``: the shipped one, or a copy (``${stack_dir}`` resolved to the
    shipped one) whose MPC stalls (STALL_*) and whose plant follows the policy by the case's
    law (f, g), and whose MPC reads ``mpc_config`` (``--mpc-config``) if given."""
    if case not in STALL_CASES and mpc_config is None:
        return benchlib.STACK
    import yaml
    text = benchlib.STACK.read_text(encoding='utf-8').replace(
        '${stack_dir}', str(benchlib.STACK.parent))
    doc = yaml.safe_load(text)
    nodes = doc['stack']['nodes']
    mpc = nodes['mpc'].setdefault('parameters', {})
    if mpc_config is not None:     # as launch_trial --mpc-config: MPC and plant (its timing)
        mpc['config_file'] = str(mpc_config.resolve())
        nodes['plant'].setdefault('parameters', {})['timing_file'] = str(mpc_config.resolve())
    if case in STALL_CASES:
        mpc.update(stall_at_tick=STALL_AFTER, stall_ticks=STALL_TICKS, stall_every=STALL_EVERY)
        nodes['plant'].setdefault('parameters', {})['policy_law'] = STALL_CASES[case]
        if STALL_CASES[case] == 'plan':    # the row-j law needs every row of the plan
            mpc['policy_rows'] = mpc.get('policy_steps', 25)
    for spec in nodes.values():
        pf = spec.get('params_file')
        if pf and not Path(pf).is_absolute() and (benchlib.STACK.parent / pf).is_file():
            spec['params_file'] = str(benchlib.STACK.parent / pf)
    out = work / f'stack_case_{case}.yaml'
    out.write_text(yaml.safe_dump(doc, sort_keys=False), encoding='utf-8')
    return out


def parse_launcher(text: str) -> Dict[str, Any]:
    """Node exit codes, RSS per node, warm-start line and load-warning count from the
    launcher's output."""
    out: Dict[str, Any] = {'node_exit': {}, 'rss_mb': {}, 'warm_start': None,
                           'load_warnings': 0, 'fifo': []}
    for line in text.splitlines():
        m = NODE_EXIT.match(line)
        if m:
            out['node_exit'][m.group(1)] = None if m.group(2) == 'None' else int(m.group(2))
        m = RSS_LINE.search(line)
        if m:
            for name, start, end in RSS_ITEM.findall(m.group(1)):
                out['rss_mb'][name] = {'tick0': float(start), 'end': float(end),
                                       'growth': round(float(end) - float(start), 3)}
        if '] warm start:' in line:
            out['warm_start'] = line.split('] ', 1)[1]
        if 'cannot keep up' in line:
            out['load_warnings'] += 1
        if 'SCHED_FIFO' in line or 'real-time scheduling not applied' in line:
            out['fifo'].append(line.split('] ', 1)[1])
        m = CPU_LINE.search(line)
        if m:
            out['cpu_share_pct'] = {name: float(v) for name, v in CPU_ITEM.findall(m.group(2))}
            out['cpu_share_sum_pct'] = float(m.group(3))
            out['cpu_share_seconds'] = float(m.group(1))
    return out


def vaf_against_offline(bag: Path, mpc_config: Optional[Path] = None) -> Dict[str, Any]:
    """Head-pitch and X_RH VAF (%) of the bag against the offline loop of its perturbation
    (its MPC on ``mpc_config``, default mpc.yaml: the run's), over the whole recorded run (the
    report's reference and VAF)."""
    from headneck_analysis.experiment import read_mcap
    from headneck_analysis.metrics import vaf
    from headneck_analysis.report import offline_reference
    try:
        trial = read_mcap(bag, name='bag (stack)')
        ref = offline_reference(trial, mpc_config)
    except Exception as exc:  # noqa: BLE001 - any failure is a figure of the run, not fatal
        return {'error': f'{type(exc).__name__}: {exc}'}
    return {'pitch': vaf(ref.signals['pitch'], trial.signals['pitch']),
            'x_rh': vaf(ref.signals['x_rh'], trial.signals['x_rh']),
            'samples': int(trial.t.size), 'window': 'whole recorded run from tick 0'}


def run_case(case: str, seconds: float, profile: str, work: Path, tick_cpu: int,
             other_cpu: int, mpc_config: Optional[Path] = None) -> Dict[str, Any]:
    """One trial of ``case`` (the MPC on ``mpc_config`` if given); its figures (module
    docstring)."""
    bag = work / f'case_{case}'
    cpus = hog_cpus(case, tick_cpu, other_cpu)
    speed = benchlib.host_speed()       # before the case: the host's speed may change
    setup, env = cold_setup(work) if case == 'cold' else (None, None)
    stack = case_stack(work, case, mpc_config)
    cmd = benchlib.launcher_command(stack, 'realtime', seconds, bag, profile)
    print(f'[bench_load] case {case}: {seconds:g} s, hogs on cpus {cpus}'
          + (f', MPC stalls of {STALL_TICKS} ticks every {STALL_EVERY}, policy_law '
             f'{STALL_CASES[case]}' if case in STALL_CASES else ''), flush=True)
    hogs = [start_hog(c) for c in cpus]
    try:
        with StealSampler() as steal:
            proc, wall = benchlib.run_launcher(cmd, env)
    finally:
        for h in hogs:
            h.terminate()
            h.wait()
    out: Dict[str, Any] = {'case': case, 'seconds': seconds, 'host_speed': speed, 'hog_cpus': cpus,
                           'exit_code': proc.returncode, 'launcher_wall_s': wall}
    if setup is not None:
        out['setup'] = setup
    if case in STALL_CASES:
        out['stalls'] = {'policy_law': STALL_CASES[case], 'after_answers': STALL_AFTER,
                         'ticks': STALL_TICKS, 'every_ticks': STALL_EVERY}
    out.update(parse_launcher(proc.stdout))
    out['plant_exit'] = out['node_exit'].get('plant')
    if not (bag / 'metadata.yaml').is_file():
        out['error'] = 'no bag'
        return out
    n = read_trial(bag)
    p = n.plant_number
    out.update({
        'plant_state': n.plant.get('state', '?'),
        'ticks': n.ticks_run,
        'deadline_misses': int(p('deadline_misses')) if n.plant else None,
        'deadline_miss_fraction': n.deadline_miss_fraction,
        **benchlib.plant_timing(p),
        'ticks_covered': {t: n.ticks_covered.get(t, 0) for t in TICK_TOPICS},
        'tick_sources': dict(n.tick_sources),
    })
    for key in OPTIONAL_COUNTERS:
        value = n.counter(key)
        if value is not None:
            out[key] = value
    for key in MPC_COUNTERS + (('stalled',) if case in STALL_CASES else ()):
        value = n.mpc_counter(key)
        if value is not None:
            out[f'mpc_{key}'] = value
    out['vaf_pct'] = vaf_against_offline(bag, mpc_config)
    out['per_window'] = tick_windows(bag, n, steal)
    return out


def targets(run: Dict[str, Any]) -> Dict[str, Optional[bool]]:
    """The targets for one run (None: the figure is missing)."""
    case = run['case']
    out: Dict[str, Optional[bool]] = {
        'no_limit_stop': run.get('plant_exit') == 0 and run.get('plant_state') == 'finished',
        'all_exit_0': run.get('exit_code') == 0 and bool(run.get('node_exit')) and all(
            v == 0 for v in run['node_exit'].values())}
    if case == 'g':
        return out      # the row-j law, for comparison: no further target
    frac = run.get('deadline_miss_fraction')
    bound = MISS_FRACTION_LOADED if case in ('b', 'c', 'd') else MISS_FRACTION_QUIET
    if case not in STALL_CASES:
        out[f'deadline_misses_at_most_{100 * bound:g}_percent'] = (
            None if frac is None else frac <= bound)
    vaf_pitch = run.get('vaf_pct', {}).get('pitch')
    out[f'pitch_vaf_at_least_{VAF_PITCH:g}'] = None if vaf_pitch is None else (
        vaf_pitch >= VAF_PITCH)
    cpu = run.get('cpu_share_sum_pct')
    out[f'cpu_sum_at_most_{CPU_SUM_PCT:g}_percent'] = None if cpu is None else (
        cpu <= CPU_SUM_PCT)
    if case == 'e':
        ticks = run.get('ticks', 0)
        # every tick's state and perturbation in the bag, and a fresh command or the policy
        # applied on every tick (the plant's /headneck/tick_status; a command per tick is no
        # goal since the MPC answers the newest state)
        covered = run.get('ticks_covered', {})
        sources = run.get('tick_sources', {})
        out['every_tick_in_the_bag'] = bool(ticks) and all(
            covered.get(t) == ticks for t in TICK_TOPICS if t != '/headneck/torque_cmd') and (
            sources.get('fresh', 0) + sources.get('policy', 0) == ticks)
        rss = run.get('rss_mb', {})
        out['rss_growth_at_most_5_mb'] = (all(v['growth'] <= SOAK_RSS_GROWTH_MB
                                              for v in rss.values()) if rss else None)
    if case == 'cold':
        out['setup_exit_0'] = run.get('setup', {}).get('exit_code') == 0
    return out


def cold_setup(work: Path) -> Tuple[Dict[str, Any], Dict[str, str]]:
    """The set-up step with an empty cache in ``work``: its figures and the environment
    whose ``HEADNECK_CACHE`` the cold trial then uses."""
    cache = work / 'cold-cache'
    env = dict(os.environ, HEADNECK_CACHE=str(cache))
    print(f'[bench_load] cold: precompile into an empty {cache}', flush=True)
    t = time.monotonic()
    proc = subprocess.run([sys.executable, '-m', 'headneck_bringup.precompile'], env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    print(proc.stdout, end='', flush=True)
    return {'exit_code': proc.returncode, 'seconds': round(time.monotonic() - t, 1),
            'compiled': sum(1 for ln in proc.stdout.splitlines() if '] compiled ' in ln
                            and ' in ' in ln)}, env


def main(argv: Optional[List[str]] = None) -> int:
    parser = benchlib.parser(__doc__)
    parser.add_argument('--seconds', type=float, default=60.0,
                        help='length of the cases a-d, s')
    parser.add_argument('--soak-seconds', type=float, default=600.0,
                        help='length of the soak (case e), s')
    parser.add_argument('--cases', default=','.join(DEFAULT_CASES),
                        help=f'comma-separated subset of {",".join(CASES)}')
    parser.add_argument('--mpc-config', type=Path, default=None,
                        help='MPC settings YAML for every case (e.g. config/mpc_paper.yaml, '
                        'the paper\'s weights); default: the shipped config/mpc.yaml')
    benchlib.add_profile(parser)
    benchlib.add_keep(parser)
    benchlib.add_output(parser, 'bench_load')
    args = parser.parse_args(argv)
    cases = [c.strip() for c in args.cases.split(',') if c.strip()]
    bad = [c for c in cases if c not in CASES]
    if bad or not cases:
        print(f'bench_load: --cases {args.cases}: expected a subset of {",".join(CASES)}',
              file=sys.stderr)
        return 2
    if args.mpc_config is not None and not args.mpc_config.is_file():
        print(f'bench_load: --mpc-config {args.mpc_config}: no such file', file=sys.stderr)
        return 2
    for name, v in (('--seconds', args.seconds), ('--soak-seconds', args.soak_seconds)):
        if not v > 0:
            print(f'bench_load: {name} {v}: must be > 0', file=sys.stderr)
            return 2
    stack = load_stack(benchlib.STACK)
    allowed = sorted(os.sched_getaffinity(0))
    tick_cpu = (stack.nodes['plant'].scheduling.cpus or allowed)[0]
    other_cpu = next((c for c in allowed if c != tick_cpu), tick_cpu)
    runs: Dict[str, Dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix='bench_load_') as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        for case in cases:
            seconds = args.soak_seconds if case == 'e' else args.seconds
            run = run_case(case, seconds, args.profile, work, tick_cpu, other_cpu,
                           args.mpc_config)
            run['targets'] = targets(run)
            runs[case] = run
    summary = {
        'benchmark': 'bench_load', 'profile': args.profile, 'seconds': args.seconds,
        'soak_seconds': args.soak_seconds, 'cases': cases,
        'mpc_config': None if args.mpc_config is None else str(args.mpc_config),
        'tick_cpu': tick_cpu, 'other_cpu': other_cpu,
        'machine': benchlib.machine('cpus', 'platform', 'load_average_1min_at_end'),
        'runs': runs,
        'all_targets_met': all(v is not False for r in runs.values()
                               for v in r['targets'].values()),
    }
    benchlib.save(summary, args.output)
    return 0


if __name__ == '__main__':
    sys.exit(main())
