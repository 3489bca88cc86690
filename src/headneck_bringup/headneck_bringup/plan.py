"""The plan of a trial (ROS-free): which node processes to start with which arguments.

A :class:`Plan` is resolved from a stack (:mod:`headneck_bringup.stack`) by :func:`make_plan`
(the launcher) or :func:`trial_commands` (trial.launch.py): mode, duration, the perturbation,
the bag directory, the wires to check and one command per node.

Parameter values in the stack may use placeholders: ``${duration}`` (s, a number),
``${profile}``, ``${source}``, ``${mode}``, ``${bag_dir}``, ``${record}`` (true when the
recorder runs), ``${subscribers:/topic}`` (the number of wired subscriber nodes of /topic that
run in this trial, an integer), ``${start_topic}`` and ``${start_wait}`` (the plant's start
trigger: ``/headneck/start_permit`` and true under this launcher; under trial.launch.py, which
publishes no permit, the recorder's ready topic and ``${record}``).
"""

from dataclasses import dataclass, field
from datetime import datetime, timezone
import os
from pathlib import Path
import sys
from typing import Any, Dict, List, Mapping, Optional, Tuple

from headneck_bringup.stack import (
    LIVE, load_stack, MAX_PORT, MPC, NodeSpec, PLANT, RECORDER, Stack, StackError, Wire)
from headneck_bringup.vehicle_source import use_vehicle_bridge, VehicleSource
from headneck_common.conventions import RECORDER_READY_TOPIC, START_PERMIT_TOPIC
from headneck_common.resources import config_path
from headneck_common.user_input import load_yaml, UserInputError


@dataclass
class Plan:
    """A resolved trial: mode, duration (s), the perturbation, bag dir and commands per node."""

    stack: Stack
    mode: str
    duration: float
    source: str
    profile: str
    bag_dir: Optional[Path]
    log_dir: Path
    commands: Dict[str, List[str]] = field(default_factory=dict)
    wires: List[Wire] = field(default_factory=list)
    launcher: bool = True
    """Run by this launcher (it publishes START_PERMIT_TOPIC); False for trial.launch.py."""
    live_url: Optional[str] = None
    """ws:// URL of the live view (``--live``), None without."""


def substitute(value: Any, context: Mapping[str, Any]) -> Any:
    """Replace ``${name}`` placeholders; a value that is exactly one placeholder keeps its type."""
    if isinstance(value, list):
        return [substitute(v, context) for v in value]
    if not isinstance(value, str) or '${' not in value:
        return value
    for name, v in context.items():
        if value == '${' + name + '}':
            return v
    out = value
    for name, v in context.items():
        out = out.replace('${' + name + '}', str(v))
    if '${' in out:
        raise StackError(f'parameter value {value!r}: unknown placeholder (known: '
                         f'{", ".join(sorted(context))})')
    return out


def _param_text(v: Any) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, list):
        return '[' + ', '.join(_param_text(x) if not isinstance(x, str) else repr(x)
                               for x in v) + ']'
    return str(v)


def node_parameters(spec: NodeSpec, mode: str, context: Mapping[str, Any]) -> Dict[str, Any]:
    """The ``-p`` parameters of a node in a mode, placeholders substituted."""
    return {k: substitute(v, context) for k, v in spec.parameters_for(mode).items()}


def node_command(spec: NodeSpec, mode: str, context: Mapping[str, Any],
                 extra: Mapping[str, Any] = ()) -> List[str]:
    """``python -m module --ros-args -r __node:=name [--params-file f] -p k:=v ...``."""
    cmd = [sys.executable, '-m', spec.module, '--ros-args', '-r', f'__node:={spec.node_name}']
    if spec.params_file is not None:
        cmd += ['--params-file', str(spec.params_file)]
    params = node_parameters(spec, mode, context)
    params.update(dict(extra))
    for k, v in params.items():
        cmd += ['-p', f'{k}:={_param_text(v)}']
    return cmd


def _params_file_value(spec: NodeSpec, name: str) -> Any:
    """The value of parameter ``name`` in a node's ROS params file (any node section), or None."""
    if spec.params_file is None:
        return None
    try:
        tree = load_yaml(spec.params_file, StackError)
    except UserInputError:
        return None      # the node itself reports an unreadable params file
    for section in (tree or {}).values():
        params = section.get('ros__parameters', {}) if isinstance(section, dict) else {}
        if isinstance(params, dict) and params.get(name):
            return params[name]
    return None


def share_mpc_timing(stack: Stack) -> None:
    """The plant's muscles are the MPC's: a plant without a ``timing_file`` of its own (in the
    stack's parameters or its params file) gets the MPC's settings file (its ``config_file``
    from the stack or its params file, default the installed mpc.yaml) as ``timing_file``, so
    that both model the neuromuscular timing of one file. In place; nothing without both
    nodes."""
    if MPC not in stack.nodes or PLANT not in stack.nodes:
        return
    plant = stack.nodes[PLANT]
    if plant.parameters.get('timing_file') or _params_file_value(plant, 'timing_file'):
        return
    mpc = stack.nodes[MPC]
    cfg = mpc.parameters.get('config_file') or _params_file_value(mpc, 'config_file')
    plant.parameters['timing_file'] = str(cfg or config_path('mpc.yaml', 'headneck_mpc'))


def make_plan(stack: Stack, mode: Optional[str] = None, duration: Optional[float] = None,
              profile: Optional[str] = None, bag_dir: Optional[Path] = None,
              perturbation_bag: Optional[Path] = None, record: Optional[bool] = None,
              profile_duration: Optional[float] = None,
              perturbation_csv: Optional[Path] = None, live: bool = False,
              live_port: Optional[int] = None,
              vehicle: Optional[VehicleSource] = None) -> Plan:
    """Resolve mode, duration, perturbation and per-node commands of a trial.

    ``live``: also start the live view (``stack.live``; added to ``stack.nodes`` as
    :data:`~headneck_bringup.stack.LIVE`, last), on ``live_port`` if given. ``vehicle``: the
    live vehicle bridge in place of the player (:mod:`headneck_bringup.vehicle_source`;
    ``stack`` is changed so).
    """
    mode = mode or stack.mode
    share_mpc_timing(stack)
    if vehicle is not None:
        use_vehicle_bridge(stack, vehicle)
        source, spec = 'vehicle', vehicle.imu_topic
    elif perturbation_bag is not None:
        source, spec = 'bag', str(perturbation_bag)
    elif perturbation_csv is not None:
        source, spec = 'csv', str(perturbation_csv)
    else:
        source, spec = 'synth', profile or stack.profile
    dur = duration or stack.duration or profile_duration
    if dur is None or not dur > 0:
        raise StackError(f'{stack.path}: no trial duration (give --duration, stack.duration '
                         'or a profile with a length)')
    record = stack.record if record is None else record
    if record and bag_dir is None:
        stamp = datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%SZ')
        bag_dir = stack.output_dir / f'{stamp}_{mode}'
    plan = Plan(stack=stack, mode=mode, duration=float(dur), source=source, profile=spec,
                bag_dir=Path(bag_dir) if record else None,
                log_dir=(Path(f'{bag_dir}_logs') if record else
                         stack.output_dir / 'logs'))
    present = dict(stack.nodes)
    if not record:
        present.pop(RECORDER, None)
    plan.wires = [w for w in stack.wires_for(mode) if w.publisher in present]
    for w in plan.wires:
        w.subscribers = [s for s in w.subscribers if s in present]
    plan.wires = [w for w in plan.wires if w.subscribers]   # e.g. recorder-only wires
    context = plan_context(plan)
    for key, ns in stack.nodes.items():
        if key == RECORDER:
            if not record:
                continue
            extra: Dict[str, Any] = {'output': str(plan.bag_dir)}
            if stack.record_topics:
                extra['topics'] = list(stack.record_topics)
            ready = ready_topics(plan)
            if ready:
                extra['ready_topics'] = ready
                extra['ready_topic'] = RECORDER_READY_TOPIC
            extra.update({k: substitute(v, context) for k, v in
                          stack.record_parameters.items()})
            plan.commands[key] = node_command(ns, mode, context, extra)
        else:
            plan.commands[key] = node_command(ns, mode, context)
    if live:
        settings = stack.live
        port = settings.port if live_port is None else int(live_port)
        stack.nodes[LIVE] = settings.spec()
        extra = {'host': settings.host, 'port': port}
        topics = settings.topics or stack.record_topics
        if topics:
            extra['topics'] = list(topics)
        extra.update({k: substitute(v, context) for k, v in settings.parameters.items()})
        plan.commands[LIVE] = node_command(stack.nodes[LIVE], mode, context, extra)
        plan.live_url = f'ws://{settings.host}:{port}'
    return plan


def port_problem(host: str, port: int) -> Optional[str]:
    """Why the live view cannot listen on host:port (None if it can: bound and released
    here, so a busy port is an error before any node starts)."""
    import socket
    if not 1 <= port <= MAX_PORT:
        return f'{port}: expected a TCP port 1..{MAX_PORT}'
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as exc:
            return f'{host}:{port}: cannot listen ({exc.strerror})'
    return None


def plan_context(plan: Plan) -> Dict[str, Any]:
    """The placeholder values of a plan (see the module docstring)."""
    record = plan.bag_dir is not None
    context: Dict[str, Any] = {
        'duration': plan.duration, 'profile': plan.profile, 'source': plan.source,
        'mode': plan.mode, 'bag_dir': str(plan.bag_dir or ''), 'record': record,
        'start_topic': START_PERMIT_TOPIC if plan.launcher else RECORDER_READY_TOPIC,
        'start_wait': True if plan.launcher else record}
    # ${subscribers:/topic}: how many wired subscriber nodes run (e.g. the player's
    # wait_for_subscribers is one less without the recorder)
    context.update({f'subscribers:{w.topic}': len(w.subscribers) for w in plan.wires})
    return context


def ready_topics(plan: Plan) -> List[str]:
    """Recorded topics the recorder must have matched before the trial starts: the wired
    topics with the recorder among their subscribers (mode-specific: /clock in lockstep)."""
    recorded = plan.stack.record_topics
    return [w.topic for w in plan.wires if RECORDER in w.subscribers
            and (not recorded or w.topic in recorded)]


def check_perturbation(source: str, spec: str) -> float:
    """Load the perturbation as the player will; return its length (s).

    Raises:
        StackError: the player's ProfileError text (names the file and line/field).
    """
    from perturbation_player.profiles import ProfileError
    from perturbation_player.signals import load_source
    try:
        return float(load_source(source, spec).duration)
    except (ProfileError, OSError) as exc:
        raise StackError(f'perturbation ({source}): {exc}') from exc


def trial_commands(stack_path: os.PathLike, mode: Optional[str] = None,
                   duration: Optional[float] = None) -> Tuple[Plan, Dict[str, Dict[str, Any]]]:
    """For trial.launch.py: the plan and each node's parameter dict (same as the CLI)."""
    stack = load_stack(stack_path)
    length = check_perturbation('synth', stack.profile)
    plan = make_plan(stack, mode, duration, None, None, None, None, length)
    plan.launcher = False    # ros2 launch: no start permit, the plant waits for the recorder
    context = plan_context(plan)
    params = {k: node_parameters(ns, plan.mode, context) for k, ns in stack.nodes.items()}
    if RECORDER in params and plan.bag_dir is not None:
        params[RECORDER]['output'] = str(plan.bag_dir)
        if stack.record_topics:
            params[RECORDER]['topics'] = list(stack.record_topics)
        if ready_topics(plan):
            params[RECORDER]['ready_topics'] = ready_topics(plan)
        params[RECORDER].update(stack.record_parameters)
    return plan, params
