"""Compile every generated C function of the default trial once, ahead of any node.

The set-up step of both scripts (``scripts/env.sh`` runs it after the build): the plant tick
and its head kinematics, the virtual IMUs, the MPC's preparation and feedback, the offline
loop's plant step (report, simulate) and the SVC motion sickness model, each with the
settings the installed config files give the nodes. Entries already in the cache
(:func:`headneck_plant.codegen.cache_dir`) are only loaded (about a second in all); the first
run compiles them, the MPC's preparation (about a minute) in a process of its own beside the
others, and says what it compiles and about how long it takes. A node that starts with a
configuration compiled here never compiles against the launcher's start-up deadline.

Exit 0 when everything is compiled; 1 with the compiler's message when it failed (the nodes
then fall back where they can: the plant to CasADi's virtual machine).
"""

import argparse
from concurrent.futures import ProcessPoolExecutor
import multiprocessing
import sys
import time
from typing import Callable, Dict, List, Optional, Tuple

from headneck_common import progress
from headneck_plant.codegen import cache_dir, CodegenError

EXIT_OK = 0
EXIT_FAILED = 1


def _say(text: str) -> None:
    print(f'[setup] {text}', flush=True)


def _mpc() -> None:
    """The MPC node's controller with config/mpc.yaml (mode rti; with its timing section the
    timed OCP and the efference-copy prediction)."""
    from headneck_common.resources import config_path
    from headneck_mpc.ocp import load_mpc_settings, prediction_dynamics
    from headneck_mpc.timed import make_rti
    settings = load_mpc_settings(str(config_path('mpc.yaml', 'headneck_mpc')))
    make_rti(settings, prediction_dynamics(settings))


def _plant() -> None:
    """The plant node's loop (config/plant.yaml's body and integrator, IMUs on) and the
    offline loop's plant step (the report's and simulate's reference)."""
    from headneck_common.resources import config_path
    from headneck_common.user_input import load_yaml
    from headneck_plant.dynamics import Dynamics
    from headneck_plant.integrator import IntegratorSettings, PlantIntegrator
    from headneck_plant.loop_settings import PlantSettings
    from headneck_plant.model import load_body
    from headneck_plant.plant import PlantLoop
    from headneck_plant.plant_parameters import DEFAULT_BODY
    params = load_yaml(config_path('plant.yaml', 'headneck_plant'))['/**']['ros__parameters']
    body = load_body(params.get('body_file') or str(config_path(DEFAULT_BODY)))
    integrator = IntegratorSettings(params['dt'], params['substeps'])
    dynamics = Dynamics(body)
    PlantLoop(body, PlantSettings(integrator=integrator, backend='compiled', imu=True),
              dynamics=dynamics)
    PlantIntegrator(dynamics, integrator, compiled=True)


def _svc() -> None:
    """The SVC motion sickness model (sickness node, report, sickness command)."""
    from headneck_analysis.sickness import svc_chunk_runner
    svc_chunk_runner()


JOBS: Dict[str, Callable[[], None]] = {'mpc': _mpc, 'plant': _plant, 'svc': _svc}
"""Named set-up jobs; 'mpc' holds the slow compilation and runs beside the others."""


def _report(event: str, text: str) -> None:
    if event != 'running':    # start and end of each compilation
        _say(text)


def _run_job(name: str) -> Tuple[str, float, Optional[str]]:
    """Run one job in a worker process: (name, seconds, error text or None)."""
    progress.add_hook(_report)
    start = time.monotonic()
    try:
        JOBS[name]()
    except CodegenError as exc:
        return name, time.monotonic() - start, str(exc)
    return name, time.monotonic() - start, None


def precompile(jobs: List[str]) -> int:
    """Run ``jobs`` (names of :data:`JOBS`) in two worker processes; exit code."""
    start = time.monotonic()
    failed = []
    ctx = multiprocessing.get_context('spawn')   # no CasADi state shared with a fork
    with ProcessPoolExecutor(max_workers=min(2, len(jobs)), mp_context=ctx) as pool:
        for name, _seconds, error in pool.map(_run_job, jobs):
            if error is not None:
                failed.append(name)
                print(f'[setup] {name}: compiling failed: {error}', file=sys.stderr,
                      flush=True)
    took = time.monotonic() - start
    if failed:
        return EXIT_FAILED
    if took > 5.0:
        _say(f'compiled functions ready in {cache_dir()} ({took:.0f} s)')
    return EXIT_OK


def main(args: Optional[List[str]] = None) -> None:
    parser = argparse.ArgumentParser(
        prog='precompile', description='Compile the generated C functions of the default '
        'trial into the cache (HEADNECK_CACHE, else ~/.cache/headneck) once.')
    parser.add_argument('--only', choices=sorted(JOBS), action='append',
                        help='only this job (repeatable); default: all')
    ns = parser.parse_args(args)
    sys.exit(precompile(ns.only or list(JOBS)))


if __name__ == '__main__':
    main()
