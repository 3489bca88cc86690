"""The offline reference of a recorded trial and whether the trial kept up (ROS-free).

The report (:mod:`headneck_analysis.report`) compares a bag with the offline closed loop of
its recorded perturbation: the same MPC settings (given, or the ones the MPC's diagnostics
recorded as ``settings_file``) on the nonlinear plant from rest. A real-time trial whose head
does not follow that loop did not keep up (:func:`kept_up`).
"""

from pathlib import Path
from typing import Dict, Optional

from headneck_analysis.experiment import Trial

MIN_OFFLINE_VAF = 95.0
"""%, ours: a real-time trial whose head pitch or X_RH follows its own offline loop less than
this did not keep up (lockstep gives 100 %, a quiet real-time run 100.0 %)."""


def offline_reference(bag: Trial, mpc_config: Optional[Path] = None) -> Trial:
    """The offline simulation (RTI MPC of ``mpc_config``, default the installed
    config/mpc.yaml; plant from rest) of the bag's recorded perturbation, on the bag's time
    grid. Give the MPC settings file the trial ran with: another file's weights give another
    response (the paper's weights against the default reference: head-pitch VAF -1.3 %)."""
    from headneck_plant.dynamics import Dynamics
    from headneck_plant.model import default_body_path, load_body
    from headneck_analysis.simulator import make_controller, simulate
    dyn = Dynamics(load_body(default_body_path()))
    res = simulate(make_controller('rti', dyn, mpc_config=mpc_config), dyn, bag.d)
    if not res.completed:
        raise RuntimeError(f'offline simulation stopped at tick {res.stopped_at} (limits)')
    return Trial(bag.t.copy(), bag.d.copy(), res.signals, 'offline simulation', bag.period,
                 bag.excited)


def recorded_mpc_settings(bag_path: Path) -> Optional[Path]:
    """The MPC settings file the trial ran with (the MPC's diagnostics key
    ``settings_file``), if the bag records one that exists here; else None (mpc.yaml)."""
    from headneck_common.bag_reader import read_decoded
    found = None
    for _, _, msg in read_decoded(bag_path, ['/diagnostics']):
        for status in msg.status:
            for kv in status.values:
                if kv.key == 'settings_file':
                    found = kv.value
    return Path(found) if found and Path(found).is_file() else None


PLANT_TIMING_KEYS = ('motor_delay', 'activation', 'deactivation')
"""The timing fields the plant's diagnostics record (as ``<field>_s``)."""


def recorded_plant_timing(bag_path: Path) -> Optional[Dict[str, float]]:
    """The plant's motor delay, activation and deactivation (s) as its last diagnostics in the
    bag give them, or None if they are not recorded."""
    from headneck_common.bag_reader import read_decoded
    found: Optional[Dict[str, float]] = None
    for _, _, msg in read_decoded(bag_path, ['/diagnostics']):
        for status in msg.status:       # only the plant's status has these keys
            values = {kv.key: kv.value for kv in status.values}
            try:
                found = {k: float(values[f'{k}_s']) for k in PLANT_TIMING_KEYS}
            except (KeyError, ValueError):
                continue
    return found


def timing_mismatch(plant: Optional[Dict[str, float]], mpc_timing) -> Optional[str]:
    """None if the plant's recorded timing (:func:`recorded_plant_timing`) is the MPC
    settings' ``timing`` (a :class:`headneck_plant.neuromuscular.NeuromuscularTiming`) or is
    not recorded, else the difference in one line: the MPC then predicts muscles the plant does
    not have, and the offline reference (whose plant takes the MPC's timing) is not the
    trial's loop."""
    if plant is None:
        return None
    plant, mpc = dict(plant), mpc_timing.as_dict()
    for t in (plant, mpc):          # deactivation 0 is the activation time constant
        t['deactivation'] = t['deactivation'] or t['activation']
    diff = [f'{k} {plant[k] * 1e3:g} ms vs {mpc[k] * 1e3:g} ms' for k in PLANT_TIMING_KEYS
            if abs(plant[k] - mpc[k]) > 1e-9]
    if not diff:
        return None
    return ('the plant ran other neuromuscular timing than the MPC settings (plant vs MPC: '
            + ', '.join(diff) + '): give both the same file (launch_trial --mpc-config, or the '
            "plant's timing_file)")


def bag_timing_mismatch(bag_path: Path, mpc_config: Optional[Path] = None) -> Optional[str]:
    """:func:`timing_mismatch` of the bag's plant and the MPC settings file (default
    mpc.yaml) of its offline reference."""
    from headneck_analysis.mpc_adapter import default_settings
    return timing_mismatch(recorded_plant_timing(bag_path), default_settings(mpc_config).timing)


def kept_up(vaf: Dict[str, float]) -> Optional[str]:
    """None if head pitch and X_RH follow the offline loop (VAF >= MIN_OFFLINE_VAF %), else
    why not: the trial did not run as the model would (deadline misses, a late perturbation),
    so its bag shows the stack's timing more than the model's response."""
    low = {k: vaf[k] for k in ('pitch', 'x_rh') if not vaf[k] >= MIN_OFFLINE_VAF}
    if not low:
        return None
    return (', '.join(f'{k} VAF {v:.1f} %' for k, v in low.items()) + f' against the offline '
            f'loop (< {MIN_OFFLINE_VAF:g} %): the bag does not show the model\'s response to '
            'its perturbation (deadline misses: repeat the trial on a quieter machine or in '
            'lockstep; or the trial ran other MPC settings: give them with --mpc-config)')
