"""The occupant of an imported drive: the offline closed loop, the virtual IMUs and motion
sickness of head and trunk, written as a report (ROS-free).

The loop is the stack's own offline loop (:func:`headneck_analysis.simulator.simulate`, the
RTI MPC of mpc.yaml and the plant's integrator: what a lockstep trial computes, faster); the
IMUs are the plant's (:class:`headneck_plant.imu.VirtualImu`); the sickness figures those of
``sickness`` (6-DoF SVC IN1 MSI, ISO 2631-1 MSDV_z and vomiting incidence).
"""

from dataclasses import dataclass
import json
from pathlib import Path
from typing import Dict, Optional

import numpy as np

from headneck_common.conventions import TICK_DT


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
    """

    t: np.ndarray
    d: np.ndarray
    head_pitch: np.ndarray
    head_roll: np.ndarray
    sickness: Dict[str, Dict[str, float]]
    msi: Dict[str, tuple]
    completed: bool
    real_time_factor: float


def ride(d: np.ndarray, body: Optional[Path] = None, progress: bool = False) -> OccupantRun:
    """The occupant (``body`` YAML, default the 50th-percentile male) riding ``d`` (n, 6)."""
    from headneck_analysis import sickness as sk
    from headneck_analysis.sickness_cli import evaluate, ImuRecord
    from headneck_analysis.simulator import make_controller, simulate, SimulationSettings
    from headneck_plant.dynamics import Dynamics
    from headneck_plant.imu import VirtualImu
    from headneck_plant.model import default_body_path, load_body

    dyn = Dynamics(load_body(body or default_body_path()))
    res = simulate(make_controller('rti', dyn), dyn, d, SimulationSettings(progress=progress))
    n = res.stopped_at if res.stopped_at is not None else res.t.size
    imu = VirtualImu(dyn).evaluate(res.x[:n], res.u[:n], res.d[:n])
    figures, msi = {}, {}
    for key in ('head', 'trunk'):
        rec = ImuRecord(res.t[:n], imu[f'{key}_f'], imu[f'{key}_omega'], key)
        out, figures[key] = evaluate(rec, sk.SvcScheme())
        msi[key] = (out.t, out.msi)
    return OccupantRun(res.t[:n], d[:n], res.signals['pitch'][:n], res.x[:n, 1] + res.x[:n, 4],
                       figures, msi, res.completed, res.real_time_factor)


def plot_ride(run: OccupantRun, path: Path, title: str) -> Path:
    """Trunk acceleration, head pitch and roll relative to the trunk, and MSI over the drive."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(4, 1, sharex=True, figsize=(9, 9))
    for j, name in enumerate(('x forward', 'y left')):
        ax[0].plot(run.t, run.d[:, j], lw=0.6, label=name)
    ax[0].set_ylabel('trunk acc.\nm/s$^2$')
    ax[1].plot(run.t, np.degrees(run.head_pitch), lw=0.7)
    ax[1].set_ylabel('head pitch\n(+ flexion), deg')
    ax[2].plot(run.t, np.degrees(run.head_roll), lw=0.7)
    ax[2].set_ylabel('head roll\n(+ left), deg')
    for key, (t, msi) in run.msi.items():
        ax[3].plot(t, msi, lw=1.0, label=key)
    ax[3].set_ylabel('MSI, %')
    ax[3].set_xlabel('time from the first sample, s')
    for a in ax:
        a.grid(alpha=0.3)
    ax[0].legend(loc='upper right')
    ax[3].legend(loc='upper left')
    ax[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_report(run: OccupantRun, out: Path, recording: str, sidecar: dict) -> Path:
    """``out/report.md`` and ``out/ride.png`` of a ride; ``out/ride.json`` its figures."""
    plot_ride(run, out / 'ride.png', f'occupant riding {Path(recording).name}')
    pitch, roll = np.degrees(run.head_pitch), np.degrees(run.head_roll)
    acc = np.linalg.norm(run.d[:, :2], axis=1)
    figures = {
        'recording': recording, 'duration_s': round(run.t.size * TICK_DT, 3),
        'completed': run.completed, 'real_time_factor': round(run.real_time_factor, 2),
        'trunk_horizontal_acceleration_m_s2': {'rms': float(np.sqrt(np.mean(acc ** 2))),
                                               'max': float(acc.max())},
        'head_pitch_deg': {'rms': float(np.sqrt(np.mean(pitch ** 2))),
                           'max_abs': float(np.abs(pitch).max())},
        'head_roll_deg': {'rms': float(np.sqrt(np.mean(roll ** 2))),
                          'max_abs': float(np.abs(roll).max())},
        'sickness': run.sickness, 'mount': sidecar['mount'],
    }
    (out / 'ride.json').write_text(json.dumps(figures, indent=2) + '\n', encoding='utf-8')
    s, m = run.sickness, sidecar['mount']
    lines = [
        '# Occupant ride', '',
        f'Recording `{recording}`, {figures["duration_s"]:.1f} s; mount {m["method"]} (roll, '
        f'pitch, yaw {", ".join(f"{a:.1f}" for a in m["roll_pitch_yaw_deg"])} deg, confidence '
        f'{m["confidence"]}); offline closed loop (RTI MPC of mpc.yaml) x'
        f'{run.real_time_factor:.1f} real time'
        + ('' if run.completed else '; **the head left the body limits: the run stopped**')
        + '.', '',
        '| | RMS | max |', '|---|---|---|',
        f'| trunk horizontal acceleration, m/s^2 | '
        f'{figures["trunk_horizontal_acceleration_m_s2"]["rms"]:.3g} | '
        f'{figures["trunk_horizontal_acceleration_m_s2"]["max"]:.3g} |',
        f'| head pitch re trunk, deg | {figures["head_pitch_deg"]["rms"]:.3g} | '
        f'{figures["head_pitch_deg"]["max_abs"]:.3g} |',
        f'| head roll re trunk, deg | {figures["head_roll_deg"]["rms"]:.3g} | '
        f'{figures["head_roll_deg"]["max_abs"]:.3g} |', '',
        '## Motion sickness (6-DoF SVC IN1; ISO 2631-1 MSDV_z)', '',
        '| IMU | MSI final % | MSI max % | MSDV_z m/s^1.5 | vomiting % |', '|---|---|---|---|---|']
    for key in ('head', 'trunk'):
        v = s[key]
        lines.append(f'| {key} | {v["msi_final_percent"]:.4g} | {v["msi_max_percent"]:.4g} | '
                     f'{v["msdv_z"]:.4g} | {v["vomiting_percent"]:.4g} |')
    lines += ['', 'Figure: `ride.png` (trunk acceleration, head pitch and roll, MSI); the '
              'import: `trunk.png`, `trunk.json`.', '',
              'The default controller\'s lateral response is not yet compared with people: '
              'head roll and the head\'s figures of lateral drives are to be read with that in '
              'mind (docs/vehicle.md, "Limits").', '']
    path = out / 'report.md'
    path.write_text('\n'.join(lines), encoding='utf-8')
    return path
