"""Stack YAML: the launcher's description of a whole trial (ROS-free).

Layout (``config/stack.yaml``; every key optional except ``nodes``)::

    stack:
      mode: realtime              # realtime | lockstep
      duration: null              # s; null = the perturbation profile's length
      profile: ap_0p3_2p0         # player profile (name in config/profiles or a path)
      output_dir: runs            # bags go to <output_dir>/<UTC time>_<mode> unless --bag-dir
      startup_timeout: 60.0       # s, for every subscription to match
      shutdown_timeout: 10.0      # s per escalation step (SIGINT, SIGTERM, SIGKILL)
      environment:                # for every node process (and the launcher);
        FASTRTPS_DEFAULT_PROFILES_FILE: ${stack_dir}/fastdds_profiles.xml  # = this file's dir
        ROS_AUTOMATIC_DISCOVERY_RANGE: SYSTEM_DEFAULT
      scheduling: {nice: 10, cpus: [0]}   # the launcher itself (after the nodes started)
      record: {enabled: true, topics: [/trunk/accel, ...], parameters: {flush_period: 1.0},
               scheduling: {nice: 10}}
      live: {port: 8765, host: 127.0.0.1, topics: [], parameters: {},   # launcher --live
             scheduling: {nice: 10, cpus: [0]}}
      nodes:                      # started in this order, each its own process group
        plant:
          module: headneck_plant.plant_node       # run as `python -m <module>`
          node_name: headneck_plant               # the ROS node name (for the graph check)
          params_file: plant.yaml                 # config file (config_path) or a path
          package: headneck_plant                 # owner of params_file
          parameters: {}                          # -p overrides for every mode
          modes: {lockstep: {mode: lockstep, use_sim_time: true}, realtime: {...}}
          scheduling: {nice: 0, cpus: [1], threads: {'dds.asyn*': [0]}}  # see Scheduling
      wiring:                     # what must be matched before the trial runs
        - {topic: /trunk/accel, publisher: player, subscribers: [plant, mpc, recorder]}
        - {topic: /clock, publisher: plant, subscribers: [player, mpc], modes: [lockstep]}

The recorder node is implicit (``headneck_bag.recorder_node``) when ``record.enabled``; the
live view (``headneck_monitor.live_view``) when the launcher is given ``--live``.
Errors (:class:`StackError`) name the file and the field path (``stack.nodes.plant.module``).

Longer than ~400 lines because it is one thing: the stack file's schema (typed dataclasses) and
its validation with the field named; the launcher that runs it is in
:mod:`headneck_bringup.plan` and :mod:`headneck_bringup.trial`.
"""

from dataclasses import dataclass, field
import os
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional

from headneck_common.user_input import load_yaml, UserInputError
from headneck_bag.live_bridge import DEFAULT_HOST, DEFAULT_PORT, MAX_PORT
from headneck_bringup.proc_watch import WarmStartSettings

MODES = ('realtime', 'lockstep')
RECORDER = 'recorder'
"""Key of the implicit recorder node in :attr:`Stack.nodes`."""
MPC = 'mpc'
PLANT = 'plant'
"""Stack node keys of the MPC and the plant (config/stack.yaml): ``--mpc-config`` configures
both, and the plant's muscles follow the MPC's settings file."""
LIVE = 'live'
"""Key of the live view node (launcher ``--live``; :attr:`Stack.live`)."""
LIVE_MODULE = 'headneck_monitor.live_view'


class StackError(UserInputError):
    """A stack file is malformed; the message names the file and the field."""


@dataclass
class Scheduling:
    """How the launcher schedules a node process (Linux). ``nice`` and ``cpus`` are applied
    right after the start, before the interpreter has started any thread, so every thread
    inherits them; ``threads`` during start-up, as soon as every named thread exists (before
    the plant's tick 0; whatever is still missing when the graph has matched is warned about).

    Attributes:
        nice: niceness -20..19 (None: inherited). Raising it needs no privilege; lowering it
            below the launcher's needs CAP_SYS_NICE (the launcher warns and goes on).
        cpus: CPU indices the process may run on (None: all); CPUs the launcher may not use
            are dropped with a warning, none left = not applied.
        threads: thread-name pattern (fnmatch, against /proc/<pid>/task/<tid>/comm, at most
            15 characters) -> CPU indices for the threads of that name, e.g.
            ``{'dds.asyn*': [0]}`` moves Fast DDS's asynchronous sender (participant
            announcements) off the CPU of the tick path. A pattern matching no thread is
            warned about. A pattern may also map to ``{cpus: [..], fifo: N}`` (either key).
        fifo: real-time priority of every thread of the process, applied once the graph has
            matched, before tick 0 (threads started later inherit their creator's): 1..99 =
            SCHED_FIFO at that priority, 0 = SCHED_OTHER, None = unchanged. Only with the
            stack's ``realtime_scheduling`` on; refused (no CAP_SYS_NICE, RLIMIT_RTPRIO 0):
            one warning, the trial runs on unchanged.
        thread_fifo: thread-name pattern -> priority as ``fifo`` (wins over ``fifo`` for the
            threads it matches), from the mapping form of ``threads``.
        mlockall: the node locks its memory (``mlockall(MCL_CURRENT | MCL_FUTURE)`` before
            spinning, :func:`headneck_common.realtime.realtime_setup`; the launcher sets
            the environment switch). Only with ``realtime_scheduling`` on.
    """

    nice: Optional[int] = None
    cpus: Optional[List[int]] = None
    threads: Dict[str, List[int]] = field(default_factory=dict)
    fifo: Optional[int] = None
    thread_fifo: Dict[str, int] = field(default_factory=dict)
    mlockall: bool = False


@dataclass
class NodeSpec:
    """One node process of the trial.

    Attributes:
        key: the name under ``nodes`` (player, plant, mpc, recorder).
        module: Python module run as ``python -m module`` (its main() is the entry point).
        node_name: ROS node name, passed as ``-r __node:=<node_name>``; the graph check looks
            for it.
        params_file: ROS params file path (resolved) or None.
        parameters: ``-p`` overrides applied in every mode.
        modes: extra ``-p`` overrides per mode.
        scheduling: niceness and CPU affinity of the process.
    """

    key: str
    module: str
    node_name: str
    params_file: Optional[Path] = None
    parameters: Dict[str, Any] = field(default_factory=dict)
    modes: Dict[str, Dict[str, Any]] = field(default_factory=dict)
    scheduling: Scheduling = field(default_factory=Scheduling)

    def parameters_for(self, mode: str) -> Dict[str, Any]:
        """Overrides of this node in ``mode`` (mode-specific ones win)."""
        out = dict(self.parameters)
        out.update(self.modes.get(mode, {}))
        return out


@dataclass
class Wire:
    """A topic that must be matched: the publisher node and every subscriber node present."""

    topic: str
    publisher: str
    subscribers: List[str]
    modes: List[str] = field(default_factory=lambda: list(MODES))


@dataclass
class LiveSettings:
    """The live view (``stack.live``), started only with the launcher's ``--live``.

    Attributes:
        port: TCP port of the Foxglove WebSocket server (``--live-port`` overrides).
        host: bind address.
        topics: topics to serve (empty: the recorded topics, else every interface topic).
        parameters: further ``-p`` overrides of the live_view node.
        scheduling: its niceness and CPUs (off the tick path).
    """

    port: int = DEFAULT_PORT
    host: str = DEFAULT_HOST
    topics: List[str] = field(default_factory=list)
    parameters: Dict[str, Any] = field(default_factory=dict)
    scheduling: Scheduling = field(default_factory=Scheduling)

    def spec(self) -> 'NodeSpec':
        """The live_view node (lockstep: on sim time, as the recorder)."""
        return NodeSpec(key=LIVE, module=LIVE_MODULE, node_name='live_view',
                        modes={'lockstep': {'use_sim_time': True}},
                        scheduling=self.scheduling)


@dataclass
class Stack:
    """A parsed stack file (units: s).

    Attributes:
        path: the file it came from.
        mode: default mode (realtime | lockstep).
        duration: trial length (s) or None (= profile length).
        profile: perturbation profile spec for the player.
        output_dir: parent of the default bag directory.
        startup_timeout: s without a sign of progress (a node's start-up status, one more
            topic matched) before the start-up fails.
        max_deadline_misses: real time: a run whose fraction of deadline misses is above
            this did not keep up (its exit code says so: EXIT_NOT_KEPT_UP).
        shutdown_timeout: wait per escalation step when stopping (s).
        environment: extra environment of every node process.
        record: whether the recorder runs; record_topics, record_parameters,
            record_scheduling its settings.
        scheduling: the launcher process's own (all its threads, applied once the nodes are
            started so that they do not inherit it; ``threads`` is not allowed here).
        realtime_scheduling: apply the nodes' ``fifo``/``thread_fifo``/``mlockall`` (the
            launcher's ``--realtime-scheduling on|off`` overrides).
        warm_start: when tick 0 may come (:class:`headneck_bringup.proc_watch.WarmStartSettings`;
            ``timeout`` 0 = no waiting for idle nodes).
        nodes: node specs by key, in start order.
        wiring: the matches to wait for.
        live: the live view's settings (not in ``nodes``: the launcher adds it with --live).
    """

    path: Path
    mode: str = 'realtime'
    duration: Optional[float] = None
    profile: str = 'ap_0p3_2p0'
    output_dir: Path = Path('runs')
    startup_timeout: float = 60.0
    shutdown_timeout: float = 10.0
    max_deadline_misses: float = 0.01
    environment: Dict[str, str] = field(default_factory=dict)
    record: bool = True
    record_topics: List[str] = field(default_factory=list)
    record_parameters: Dict[str, Any] = field(default_factory=dict)
    record_scheduling: Scheduling = field(default_factory=Scheduling)
    scheduling: Scheduling = field(default_factory=Scheduling)
    realtime_scheduling: bool = False
    warm_start: WarmStartSettings = field(default_factory=WarmStartSettings)
    nodes: Dict[str, NodeSpec] = field(default_factory=dict)
    wiring: List[Wire] = field(default_factory=list)
    live: LiveSettings = field(default_factory=LiveSettings)

    def wires_for(self, mode: str) -> List[Wire]:
        """The wires of ``mode`` whose nodes all run (no recorder wires without recording)."""
        present = set(self.nodes)
        out = []
        for w in self.wiring:
            if mode not in w.modes or w.publisher not in present:
                continue
            subs = [s for s in w.subscribers if s in present]
            if subs:
                out.append(Wire(w.topic, w.publisher, subs, w.modes))
        return out


class _Fields:
    """Typed access to a mapping with errors naming file and field path."""

    def __init__(self, data: Any, where: str, path: str) -> None:
        if not isinstance(data, Mapping):
            raise StackError(f'{where}: {path}: expected a mapping, got {type(data).__name__}')
        self.data, self.where, self.path = data, where, path
        self.used: set = set()

    def err(self, key: str, text: str) -> StackError:
        return StackError(f'{self.where}: {self.path}.{key}: {text}')

    def get(self, key: str, default: Any, kind: Any, *, low: Optional[float] = None,
            at_least: Optional[float] = None, choices: Optional[tuple] = None) -> Any:
        self.used.add(key)
        if key not in self.data or self.data[key] is None:
            return default
        v = self.data[key]
        if kind is float:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise self.err(key, f'expected a number, got {v!r}')
            v = float(v)
            if low is not None and not v > low:
                raise self.err(key, f'{v} must be > {low}')
            if at_least is not None and not v >= at_least:
                raise self.err(key, f'{v} must be >= {at_least}')
        elif kind is str:
            if not isinstance(v, str) or not v:
                raise self.err(key, f'expected a non-empty string, got {v!r}')
            if choices and v not in choices:
                raise self.err(key, f'{v!r} is not one of {", ".join(choices)}')
        elif kind is bool:
            if not isinstance(v, bool):
                raise self.err(key, f'expected true or false, got {v!r}')
        elif kind is list:
            if not isinstance(v, list):
                raise self.err(key, f'expected a list, got {v!r}')
        elif kind is dict:
            if not isinstance(v, Mapping):
                raise self.err(key, f'expected a mapping, got {v!r}')
            v = dict(v)
        return v

    def sub(self, key: str) -> '_Fields':
        self.used.add(key)
        return _Fields(self.data.get(key) or {}, self.where, f'{self.path}.{key}')

    def check_unknown(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise StackError(f'{self.where}: {self.path}: unknown field(s) {extra}')


def _resolve_params_file(spec: str, package: str, base: Path, where: str) -> Path:
    """A params file: absolute/relative path if it exists, else a config file of package."""
    p = Path(os.path.expandvars(spec))
    for cand in (p, base / p):
        if cand.is_file():
            return cand.resolve()
    from headneck_common.resources import config_path
    try:
        return config_path(spec, package)
    except FileNotFoundError as exc:
        raise StackError(f'{where}: params_file {spec!r}: {exc}') from exc


def _scalar_params(f: _Fields, key: str) -> Dict[str, Any]:
    params = f.get(key, {}, dict)
    for k, v in params.items():
        if not isinstance(k, str) or not (isinstance(v, (bool, int, float, str)) or (
                isinstance(v, list) and all(isinstance(x, (bool, int, float, str))
                                            for x in v))):
            raise f.err(f'{key}.{k}', f'expected a scalar or a list of scalars, got {v!r}')
    return params


def _cpu_list(sf: _Fields, key: str, cpus: Any) -> List[int]:
    if not isinstance(cpus, list) or not cpus or not all(
            isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in cpus):
        raise sf.err(key, f'expected a non-empty list of CPU indices >= 0, got {cpus!r}')
    return [int(c) for c in cpus]


def _scheduling(f: _Fields, key: str, threads: bool = True) -> Scheduling:
    sf = f.sub(key)
    out = Scheduling()
    nice = sf.data.get('nice')
    sf.used.add('nice')
    if nice is not None:
        if isinstance(nice, bool) or not isinstance(nice, int) or not -20 <= nice <= 19:
            raise sf.err('nice', f'expected an integer -20..19, got {nice!r}')
        out.nice = nice
    cpus = sf.get('cpus', None, list)
    if cpus is not None:
        out.cpus = _cpu_list(sf, 'cpus', cpus)
    if threads:     # a node's (the launcher's own scheduling has no threads, fifo, mlockall)
        out.fifo = _fifo(sf, 'fifo')
        out.mlockall = sf.get('mlockall', False, bool)
        tf = sf.sub('threads')
        for pattern, tcpus in tf.data.items():
            tf.used.add(pattern)
            if not isinstance(pattern, str) or not pattern:
                raise tf.err(str(pattern), 'expected a thread-name pattern (non-empty string)')
            if isinstance(tcpus, Mapping):  # {cpus: [..], fifo: N}
                pf = tf.sub(pattern)
                cpus = pf.get('cpus', None, list)
                if cpus is not None:
                    out.threads[pattern] = _cpu_list(pf, 'cpus', cpus)
                fifo = _fifo(pf, 'fifo')
                if fifo is not None:
                    out.thread_fifo[pattern] = fifo
                pf.check_unknown()
            else:
                out.threads[pattern] = _cpu_list(tf, pattern, tcpus)
    sf.check_unknown()
    return out


FIFO_MAX = 99
"""Highest SCHED_FIFO priority on Linux (sched_get_priority_max(SCHED_FIFO))."""


def _fifo(sf: _Fields, key: str) -> Optional[int]:
    v = sf.data.get(key)
    sf.used.add(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= FIFO_MAX:
        raise sf.err(key, f'expected an integer 0..{FIFO_MAX} (0 = SCHED_OTHER), got {v!r}')
    return v


def _warm_start(f: _Fields) -> WarmStartSettings:
    wf = f.sub('warm_start')
    d = WarmStartSettings()
    out = WarmStartSettings(window=wf.get('window', d.window, float, low=0.0),
                            tolerance=wf.get('tolerance', d.tolerance, float, low=0.0),
                            busy=wf.get('busy', d.busy, float, low=0.0),
                            min_wait=wf.get('min_wait', d.min_wait, float, at_least=0.0),
                            timeout=wf.get('timeout', d.timeout, float, at_least=0.0))
    wf.check_unknown()
    return out


def _live(f: _Fields) -> LiveSettings:
    lf = f.sub('live')
    out = LiveSettings()
    port = lf.data.get('port', out.port)
    lf.used.add('port')
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= MAX_PORT:
        raise lf.err('port', f'expected a TCP port 1..{MAX_PORT}, got {port!r}')
    out.port = port
    out.host = lf.get('host', out.host, str)
    out.topics = lf.get('topics', [], list)
    for i, t in enumerate(out.topics):
        if not isinstance(t, str) or not t.startswith('/'):
            raise lf.err(f'topics[{i}]', f'expected an absolute topic name, got {t!r}')
    out.parameters = _scalar_params(lf, 'parameters')
    for key in ('port', 'host', 'topics'):
        if key in out.parameters:
            raise lf.err(f'parameters.{key}', f'set stack.live.{key} instead')
    out.scheduling = _scheduling(lf, 'scheduling')
    lf.check_unknown()
    return out


def load_stack(path: os.PathLike) -> Stack:
    """Parse and check a stack file; StackError naming the file and field on any problem."""
    path = Path(path)
    where = str(path)
    raw = load_yaml(path, StackError)
    top = _Fields(raw, where, '<file>')
    f = top.sub('stack')
    top.check_unknown()
    st = Stack(path=path)
    st.mode = f.get('mode', st.mode, str, choices=MODES)
    st.duration = f.get('duration', None, float, low=0.0)
    st.profile = f.get('profile', st.profile, str)
    st.output_dir = Path(f.get('output_dir', str(st.output_dir), str))
    st.startup_timeout = f.get('startup_timeout', st.startup_timeout, float, low=0.0)
    st.shutdown_timeout = f.get('shutdown_timeout', st.shutdown_timeout, float, low=0.0)
    st.max_deadline_misses = f.get('max_deadline_misses', st.max_deadline_misses, float,
                                   low=0.0)
    env = f.get('environment', {}, dict)
    stack_dir = str(path.resolve().parent)
    st.environment = {str(k): str(v).replace('${stack_dir}', stack_dir)
                      for k, v in env.items()}
    for k, v in st.environment.items():
        if '${' in v:
            raise f.err(f'environment.{k}', f'unknown placeholder in {v!r} (only ${{stack_dir}})')
    profiles = st.environment.get('FASTRTPS_DEFAULT_PROFILES_FILE')
    if profiles is not None and not Path(profiles).is_file():
        raise f.err('environment.FASTRTPS_DEFAULT_PROFILES_FILE', f'no such file: {profiles}')
    st.scheduling = _scheduling(f, 'scheduling', threads=False)
    st.realtime_scheduling = f.get('realtime_scheduling', False, bool)
    st.warm_start = _warm_start(f)
    rec = f.sub('record')
    st.record = rec.get('enabled', True, bool)
    st.record_topics = rec.get('topics', [], list)
    for i, t in enumerate(st.record_topics):
        if not isinstance(t, str) or not t.startswith('/'):
            raise rec.err(f'topics[{i}]', f'expected an absolute topic name, got {t!r}')
    st.record_parameters = _scalar_params(rec, 'parameters')
    st.record_scheduling = _scheduling(rec, 'scheduling')
    rec.check_unknown()
    st.live = _live(f)
    nodes = f.sub('nodes')
    if not nodes.data:
        raise f.err('nodes', 'at least one node is required')
    for key in nodes.data:
        n = nodes.sub(str(key))
        if key == RECORDER:
            raise nodes.err(key, 'the recorder is configured under stack.record')
        if key == LIVE:
            raise nodes.err(key, 'the live view is configured under stack.live')
        module = n.get('module', None, str)
        if module is None:
            raise n.err('module', 'required (python module with the node main())')
        package = n.get('package', module.split('.')[0], str)
        pf = n.get('params_file', None, str)
        spec = NodeSpec(key=str(key), module=module,
                        node_name=n.get('node_name', str(key), str),
                        params_file=(_resolve_params_file(pf, package, path.parent,
                                                          f'{where}: {n.path}')
                                     if pf else None),
                        parameters=_scalar_params(n, 'parameters'),
                        scheduling=_scheduling(n, 'scheduling'))
        modes = n.sub('modes')
        for m in modes.data:
            if m not in MODES:
                raise modes.err(m, f'unknown mode (one of {", ".join(MODES)})')
            spec.modes[m] = _scalar_params(modes, m)
        modes.check_unknown()
        n.check_unknown()
        st.nodes[spec.key] = spec
    nodes.check_unknown()
    if st.record:
        # first in start order: it subscribes before any publisher exists (no tick missed)
        rec_spec = NodeSpec(key=RECORDER, module='headneck_bag.recorder_node',
                            node_name='recorder', modes={'lockstep': {'use_sim_time': True}},
                            scheduling=st.record_scheduling)
        st.nodes = {RECORDER: rec_spec, **st.nodes}
    wiring = f.get('wiring', [], list)
    known = set(st.nodes) | {RECORDER}
    for i, w in enumerate(wiring):
        wf = _Fields(w, where, f'stack.wiring[{i}]')
        topic = wf.get('topic', None, str)
        if topic is None or not topic.startswith('/'):
            raise wf.err('topic', f'expected an absolute topic name, got {topic!r}')
        pub = wf.get('publisher', None, str)
        subs = wf.get('subscribers', [], list)
        modes_ = wf.get('modes', list(MODES), list)
        for name in [pub] + subs:
            if name not in known:
                raise wf.err('publisher/subscribers', f'{name!r} is not a node of the stack '
                             f'({sorted(known)})')
        for m in modes_:
            if m not in MODES:
                raise wf.err('modes', f'{m!r} is not one of {", ".join(MODES)}')
        wf.check_unknown()
        st.wiring.append(Wire(topic, pub, [str(s) for s in subs], [str(m) for m in modes_]))
    f.check_unknown()
    return st
