"""``launch_trial``: run a whole trial (player, plant, MPC, recorder) as separate processes.

One stack YAML (:mod:`headneck_bringup.stack`) gives each node's module, params file, parameters
per mode and the wiring to check. The launcher

1. checks the perturbation source (a bad profile/CSV/bag: exit 2 naming the file and line;
   ``--source vehicle``: the vehicle bridge in the player's place, its flags checked,
   :mod:`headneck_bringup.vehicle_source`),
2. starts each node with ``python -m <module> --ros-args -r __node:=<name> --params-file F -p
   k:=v`` in its own process group (through :mod:`headneck_bringup.child_exec`: children get
   SIGTERM if the launcher dies), with its niceness and CPUs (stack ``scheduling``),
3. waits until every wire is matched: the publisher node and each subscriber node on the topic
   with compatible QoS (graph query; deadline ``startup_timeout``; the error names the topic
   and the missing node), then, when recording, until the recorder reports that its
   subscriptions have matched the publishers of every wired topic it records (the latched
   /headneck/recorder_ready; DDS matching lags the graph by up to seconds; the plant's start
   waits for the same message with ``wait_for_recorder: ${record}``),
   then places the named threads, sets the real-time priorities (``fifo``, with
   ``realtime_scheduling``; a refusal is one warning line naming the reason), and waits until
   every node is idle (warm start: the CPU share of each node, from /proc/<pid>/stat, stopped
   changing; bounded by ``warm_start.timeout``, reported in one line),
4. lets the plant start: the latched ``/headneck/start_permit`` (the stack passes it to the
   plant as its ``recorder_ready_topic``, placeholder ``${start_topic}``; published after the
   recorder's ready message, so it means that too), then runs for the trial duration
   (``--duration``, else the stack's, else the profile's length) with a one-line progress bar
   (lockstep: sim time from /clock; realtime: wall time); a deadline-miss rate above
   ``LOAD_WARN_RATE`` over the last second gives one warning line naming the busiest other
   processes (at most every ``LOAD_WARN_PERIOD``),
5. stops everything (SIGINT to each process group, then SIGTERM, then SIGKILL; the recorder
   last so it sees every message) on completion, Ctrl-C/SIGTERM, when the plant dies, or
   ``DEAD_NODE_GRACE`` after the MPC or player died (a dead recorder is reported, the trial
   runs on and its bag is repaired),
6. prints a summary (node exit codes, ticks and deadline misses from the plant's
   /diagnostics, messages per topic in the bag, lockstep speed-up, every node's resident
   memory at tick 0 and at the end and its CPU share over the run) and exits 1 if a node died
   or failed, 3 if a real-time run missed more deadlines than ``max_deadline_misses``
   (``--max-deadline-misses``), 0 otherwise.

Parameter values in the stack may use placeholders (:mod:`headneck_bringup.plan`).
"""

import argparse
import math
from pathlib import Path
import sys
from typing import List, Optional

from headneck_bringup.plan import check_perturbation, make_plan, port_problem
from headneck_bringup.stack import load_stack, MPC, PLANT, Stack, StackError
from headneck_bringup.summary import EXIT_BAD_INPUT, EXIT_OK
from headneck_bringup.trial import Trial
from headneck_bringup.vehicle_source import SOURCES, vehicle_source


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='launch_trial', description=__doc__.split('\n')[0])
    p.add_argument('--stack', required=True, type=Path, help='stack YAML')
    p.add_argument('--mode', choices=('realtime', 'lockstep'), help='override stack.mode')
    p.add_argument('--duration', type=float, help='trial length (s)')
    p.add_argument('--profile', help='perturbation profile (name or YAML path)')
    p.add_argument('--bag-dir', type=Path, help='bag directory to create')
    src = p.add_mutually_exclusive_group()
    src.add_argument('--perturbation-bag', type=Path,
                     help='take the trunk perturbation from this bag (player source: bag)')
    src.add_argument('--perturbation-csv', type=Path,
                     help='take the trunk perturbation from this CSV (player source: csv)')
    p.add_argument('--source', choices=SOURCES, default='player',
                   help='player (default: --profile, --perturbation-csv or -bag) or vehicle: '
                   "a car's live IMU topic through the vehicle_bridge node (real time, "
                   'needs --imu-topic and --duration; docs/vehicle.md)')
    p.add_argument('--imu-topic', help='--source vehicle: sensor_msgs/Imu topic of the car')
    p.add_argument('--odom-topic',
                   help='--source vehicle: nav_msgs/Odometry topic of its speed (for the mount)')
    p.add_argument('--mount', help='--source vehicle: auto (default) or ROLL,PITCH,YAW deg '
                   '(--mount=-10,0,90 with a leading minus)')
    p.add_argument('--seat', help='--source vehicle: X,Y,Z m, the seat point from the IMU, '
                   'vehicle frame (default 0,0,0)')
    p.add_argument('--mpc-config', type=Path, metavar='YAML',
                   help="the MPC's settings file (mpc: section, optional timing: section), "
                   "given to the MPC as config_file and to the plant as timing_file (one "
                   "source for the neuromuscular timing of both); default: the stack's")
    p.add_argument('--no-record', action='store_true', help='do not start the recorder')
    p.add_argument('--realtime-scheduling', choices=('on', 'off'),
                   help='override stack.realtime_scheduling (SCHED_FIFO priorities, mlockall)')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    p.add_argument('--max-deadline-misses', type=float, metavar='FRACTION',
                   help='override stack.max_deadline_misses: a real-time run with more '
                   'deadline misses than this fraction ends with exit 3 (1 = never)')
    p.add_argument('--live', action='store_true',
                   help='also serve the run to Foxglove (live_view node, stack.live; prints '
                   'the ws:// URL to open)')
    p.add_argument('--live-port', type=int,
                   help='--live: TCP port (default stack.live.port, 8765)')
    p.add_argument('--print-commands', action='store_true',
                   help='print the node commands and exit')
    return p


def main(argv: Optional[List[str]] = None) -> None:
    """Entry point ``launch_trial``."""
    args = parser().parse_args(argv)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        print(f'launch_trial: --duration {args.duration}: must be > 0', file=sys.stderr)
        sys.exit(EXIT_BAD_INPUT)
    try:
        stack = load_stack(args.stack)
        vehicle = vehicle_source(
            args.source, args.imu_topic, args.odom_topic, args.mount, args.seat,
            {'--profile': args.profile is not None,
             '--perturbation-csv': args.perturbation_csv is not None,
             '--perturbation-bag': args.perturbation_bag is not None},
            args.mode or stack.mode, args.duration or stack.duration)
        length = None
        if vehicle is None:
            if args.perturbation_bag:
                source, spec = 'bag', str(args.perturbation_bag)
            elif args.perturbation_csv:
                source, spec = 'csv', str(args.perturbation_csv)
            else:
                source, spec = 'synth', args.profile or stack.profile
            length = check_perturbation(source, spec)
        if args.mpc_config is not None:
            use_mpc_config(stack, args.mpc_config)
        if args.live_port is not None and not args.live:
            raise StackError('--live-port: only with --live')
        plan = make_plan(stack, args.mode, args.duration, args.profile, args.bag_dir,
                         args.perturbation_bag, False if args.no_record else None, length,
                         args.perturbation_csv, args.live, args.live_port, vehicle)
        if args.live and not args.print_commands:
            port = stack.live.port if args.live_port is None else args.live_port
            problem = port_problem(stack.live.host, port)
            if problem:
                raise StackError(f'--live-port {problem}')
        if plan.bag_dir is not None and plan.bag_dir.exists() and any(plan.bag_dir.iterdir()):
            raise StackError(f'--bag-dir {plan.bag_dir}: exists and is not empty')
        if args.max_deadline_misses is not None:
            if not args.max_deadline_misses >= 0:
                raise StackError(f'--max-deadline-misses {args.max_deadline_misses}: must be '
                                 '>= 0')
            stack.max_deadline_misses = args.max_deadline_misses
        if args.realtime_scheduling is not None:
            stack.realtime_scheduling = args.realtime_scheduling == 'on'
    except StackError as exc:
        print(f'launch_trial: error: {exc}', file=sys.stderr, flush=True)
        sys.exit(EXIT_BAD_INPUT)
    if args.print_commands:
        for key, cmd in plan.commands.items():
            print(f'{key}: {" ".join(cmd)}')
        sys.exit(EXIT_OK)
    sys.exit(Trial(plan, progress=not args.no_progress).run())


def use_mpc_config(stack: Stack, path: Path) -> None:
    """Give the MPC settings file ``path`` to the stack's MPC (``config_file``) and plant
    (``timing_file``), in place; a file the MPC would refuse raises StackError naming it."""
    from headneck_common.user_input import UserInputError
    from headneck_mpc.settings import load_mpc_settings
    path = path.resolve()
    try:
        load_mpc_settings(path)
    except UserInputError as exc:
        raise StackError(f'--mpc-config {exc}') from None
    for key, param in ((MPC, 'config_file'), (PLANT, 'timing_file')):
        if key not in stack.nodes:
            raise StackError(f'{stack.path}: --mpc-config needs the node {key!r}, which this '
                             'stack does not have')
        stack.nodes[key].parameters[param] = str(path)


if __name__ == '__main__':
    main()
