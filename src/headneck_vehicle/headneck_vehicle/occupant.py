"""The occupant of an imported drive: the offline closed loop, the virtual IMUs, motion
sickness, ISO 2631-1 comfort and the drive's segments, written as a report (ROS-free).

The loop is the stack's own offline loop (:func:`headneck_analysis.simulator.simulate`, the
RTI MPC of mpc.yaml and the plant's integrator: what a lockstep trial computes, faster), with
the plant step and the IMUs compiled to C (``headneck_plant.codegen`` with the plant's
COMPILED_CFLAGS, no FMA contraction: the same numbers as the CasADi virtual machine the nodes
run by default; without a C compiler the virtual machine itself); the IMUs are the plant's
(:class:`headneck_plant.imu.VirtualImu`); the sickness figures those of ``sickness`` (6-DoF SVC
IN1 MSI, ISO 2631-1 MSDV_z and vomiting incidence); the comfort figures
:mod:`headneck_vehicle.comfort`'s; the segments :mod:`headneck_vehicle.segments`'.
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

from headneck_common.conventions import TICK_DT
from headneck_vehicle.segments import Segment


@dataclass
class OccupantRun:
    """An occupant's ride of a trunk perturbation.

    Attributes:
        t: (n,) s from the first sample.
        d: (n, 6) the trunk perturbation.
        head_pitch: (n,) rad, head pitch relative to the trunk (+ flexion).
        head_roll: (n,) rad, lower + upper roll joint angles (head roll relative to the trunk
            for small angles; + to the left).
        sickness: per IMU ('head', 'trunk'): MSI final and max (%), MSDV_z (m/s^1.5),
            vomiting (%).
        msi: per IMU, (time s, MSI %) arrays for the figure.
        completed: False if the head left the body's limits (the run stops there).
        real_time_factor: simulated time over wall time.
        comfort: per IMU, :func:`headneck_vehicle.comfort.comfort` of its acceleration.
        segments: the drive's manoeuvres and stops with the occupant's figures.
        segments_from: what the stops and the longitudinal manoeuvres were found from:
            'speed' or 'trunk acceleration'.
        trunk_acc: (n, 3) m/s^2, the trunk's acceleration in its own frame (its IMU's
            specific force less 1 g up): the seat's, whether the trunk stays level or turns.
    """

    t: np.ndarray
    d: np.ndarray
    head_pitch: np.ndarray
    head_roll: np.ndarray
    sickness: Dict[str, Dict[str, float]]
    msi: Dict[str, tuple]
    completed: bool
    real_time_factor: float
    comfort: Dict[str, dict] = field(default_factory=dict)
    segments: List[Segment] = field(default_factory=list)
    segments_from: str = ''
    trunk_acc: Optional[np.ndarray] = None


def offline_loop(dyn, d: np.ndarray, progress: bool = False):
    """:func:`headneck_analysis.simulator.simulate` of ``d`` with the RTI MPC and the plant
    step compiled (module docstring); its SimulationResult."""
    from headneck_analysis.simulator import make_controller, simulate, SimulationSettings
    from headneck_plant.codegen import CodegenError
    from headneck_plant.integrator import IntegratorSettings, PlantIntegrator

    settings = SimulationSettings(progress=progress)
    integrator = IntegratorSettings(settings.dt, settings.plant_substeps)
    try:
        plant = PlantIntegrator(dyn, integrator, compiled=True)
    except CodegenError:
        plant = PlantIntegrator(dyn, integrator)      # the same numbers, slower
    return simulate(make_controller('rti', dyn), dyn, d, settings, plant=plant)


def imu_readings(dyn, x: np.ndarray, u: np.ndarray, d: np.ndarray) -> Dict[str, np.ndarray]:
    """The virtual IMUs of a record (:meth:`headneck_plant.imu.VirtualImu.evaluate`), the
    function compiled as the plant node compiles it (library ``headneck_plant_imu``)."""
    from headneck_plant.codegen import CodegenError, compile_functions, load_compiled
    from headneck_plant.imu import IMU_OUTPUTS, VirtualImu
    from headneck_plant.integrator import COMPILED_CFLAGS

    imu = VirtualImu(dyn)
    try:
        fn = load_compiled(compile_functions('headneck_plant_imu', [imu.function],
                                             COMPILED_CFLAGS), imu.function.name())
    except CodegenError:
        return imu.evaluate(x, u, d)
    out = fn.map(x.shape[0])(x.T, u.T, d.T)
    return {name: np.asarray(v).T for name, v in zip(IMU_OUTPUTS, out)}


def ride(d: np.ndarray, body: Optional[Path] = None, progress: bool = False,
         speed: Optional[np.ndarray] = None, facing: str = 'forward') -> OccupantRun:
    """The occupant (``body`` YAML, default the 50th-percentile male) riding ``d`` (n, 6)
    through the offline loop; ``speed`` (n,) m/s on the same samples if the recording has
    one; ``facing`` the seat's ('rear': the trunk's x and y are the vehicle's negated)."""
    from headneck_plant.dynamics import Dynamics
    from headneck_plant.model import default_body_path, load_body

    dyn = Dynamics(load_body(body or default_body_path()))
    res = offline_loop(dyn, d, progress)
    n = res.stopped_at if res.stopped_at is not None else res.t.size
    tau = res.u if res.applied is None else res.applied   # with a motor path: its output
    return occupant_of(dyn, res.t[:n], res.x[:n], tau[:n], res.d[:n], res.completed,
                       res.real_time_factor, speed, facing)


def occupant_of(dyn, t: np.ndarray, x: np.ndarray, u: np.ndarray, d: np.ndarray,
                completed: bool, real_time_factor: float,
                speed: Optional[np.ndarray] = None, facing: str = 'forward') -> OccupantRun:
    """The figures of a ride's record: times t (n,) s, plant states x (n, 24), applied torques
    u (n, 6) and perturbation d (n, 6) of ``dyn``'s body (the offline loop's or a trial's
    bag); :func:`ride`'s other arguments."""
    from headneck_analysis import sickness as sk
    from headneck_analysis.sickness_cli import evaluate, ImuRecord
    from headneck_vehicle.comfort import comfort
    from headneck_vehicle.segments import find_segments, segment_table

    n = t.size
    imu = imu_readings(dyn, x, u, d)
    figures, msi, comfort_of = {}, {}, {}
    up = np.array([0.0, 0.0, sk.SVC_G_NORM])
    for key in ('head', 'trunk'):
        rec = ImuRecord(t, imu[f'{key}_f'], imu[f'{key}_omega'], key)
        out, figures[key] = evaluate(rec, sk.SvcScheme())
        msi[key] = (out.t, out.msi)
        comfort_of[key] = comfort(imu[f'{key}_f'] - up, 1.0 / TICK_DT)
    pitch, roll = dyn.validation_signals(x)['pitch'], x[:, 1] + x[:, 4]
    trunk_acc = imu['trunk_f'] - up
    vehicle = trunk_acc * ([-1.0, -1.0, 1.0] if facing == 'rear' else 1.0)
    found = find_segments(vehicle, 1.0 / TICK_DT, None if speed is None else speed[:n])
    segments = segment_table(found, t, vehicle, pitch, roll, msi)
    return OccupantRun(t, d, pitch, roll, figures, msi, completed, real_time_factor,
                       comfort_of, segments,
                       'trunk acceleration' if speed is None else 'speed', trunk_acc)
