"""One case of a sweep (:mod:`headneck_analysis.sweep`): :func:`run_case` runs the offline
loop of a :class:`~headneck_analysis.sweep_grid.Case` and computes its row (the metrics of
the sweep module's docstring), :func:`finish_row` adds the VAF against a reference. Worker
processes keep the compiled controller, plant and IMU of each body in :data:`TOOLS`.
"""

from collections import OrderedDict
from dataclasses import dataclass, replace
import os
from pathlib import Path
import socket
import time
from typing import Any, Dict, Optional, Sequence, Tuple

import numpy as np
import yaml

from headneck_common.conventions import JOINT_NAMES
from headneck_common.conventions import HEAD_SIGNALS
from headneck_analysis.sweep_grid import Case, DT, n_samples

MAX_CACHED_BODIES = 8
"""Bodies whose compiled controller a worker process keeps (our choice: a few MB each)."""


# -- one case ---------------------------------------------------------------------------------

@dataclass
class CaseOutput:
    """What a worker returns: the row (without VAF) and the window's head signals."""

    row: Dict[str, Any]
    signals: Dict[str, np.ndarray]


class _BodyTools:
    """Everything a process builds once per body: dynamics, plant, IMU, controllers."""

    def __init__(self, body: Any) -> None:
        from headneck_plant.codegen import CodegenError, compiled
        from headneck_plant.dynamics import Dynamics
        from headneck_plant.imu import VirtualImu
        from headneck_plant.integrator import IntegratorSettings, PlantIntegrator
        from headneck_analysis.simulator import SimulationSettings
        s = SimulationSettings()
        self.dynamics = Dynamics(body)
        self.plant = PlantIntegrator(self.dynamics, IntegratorSettings(s.dt, s.plant_substeps))
        self.imu = VirtualImu(self.dynamics)
        try:   # generated C of the IMU function (cached; faster than the CasADi VM)
            self.imu.function = compiled(self.imu.function)
        except CodegenError:
            pass   # no C compiler: the VM evaluates the same function (slower, same numbers)
        self.controllers: Dict[Tuple[Any, ...], Tuple[Any, Any]] = {}

    def controller(self, mpc_config_yaml: Optional[str], body_scaling: Optional[str] = None,
                   timing: Optional[Any] = None) -> Tuple[Any, Any]:
        """(RTI controller, its MPC settings before the body scaling) for an MPC settings
        text (None: mpc.yaml), a ``body_scaling`` override and a neuromuscular ``timing``
        (None: the settings')."""
        key = (mpc_config_yaml, body_scaling, timing)
        if key not in self.controllers:
            from headneck_analysis.mpc_adapter import default_settings
            from headneck_analysis.simulator import make_controller
            ctrl = _with_mpc_file(mpc_config_yaml, lambda p: make_controller(
                'rti', self.dynamics, None, p, body_scaling=body_scaling, timing=timing))
            base = _with_mpc_file(mpc_config_yaml, default_settings)
            if body_scaling is not None:
                base = replace(base, body_scaling=body_scaling)
            if timing is not None:
                base = replace(base, timing=timing)
            self.controllers[key] = (ctrl, base)
            BUILDS['controllers'] += 1
        return self.controllers[key]


TOOLS: 'OrderedDict[Any, _BodyTools]' = OrderedDict()
_SVC_X0: Dict[str, np.ndarray] = {}
BUILDS: Dict[str, int] = {'controllers': 0}
"""Controllers this process has built (for tests of the per-process cache)."""


def _tools(body: Any) -> _BodyTools:
    """The per-process cached tools of ``body`` (LRU of MAX_CACHED_BODIES)."""
    if body in TOOLS:
        TOOLS.move_to_end(body)
    else:
        TOOLS[body] = _BodyTools(body)
        while len(TOOLS) > MAX_CACHED_BODIES:
            TOOLS.popitem(last=False)
    return TOOLS[body]


def _with_mpc_file(text: Optional[str], build):
    """Call build(path or None) with the MPC settings text written to a private file."""
    if text is None:
        return build(None)
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / 'mpc.yaml'
        p.write_text(text, encoding='utf-8')
        return build(p)


_PROFILES: 'OrderedDict[Tuple[str, str, bool, int], Tuple[Any, np.ndarray]]' = OrderedDict()
MAX_CACHED_PROFILES = 32
"""Profiles (and their samples at DT) a process keeps: building a multisine runs its crest
factor reduction (our choice of size: a grid's profiles fit)."""


def _profile_and_samples(case: Case) -> Tuple[Any, np.ndarray]:
    """(Profile, samples at DT) of the case, cached per process (read-only arrays)."""
    key = (case.profile, case.profile_yaml, case.random_phases,
           case.seed if case.random_phases else 0)
    if key in _PROFILES:
        _PROFILES.move_to_end(key)
    else:
        prof = case_profile(case)
        samples = prof.samples(DT)
        samples.flags.writeable = False
        _PROFILES[key] = (prof, samples)
        while len(_PROFILES) > MAX_CACHED_PROFILES:
            _PROFILES.popitem(last=False)
    return _PROFILES[key]


def case_profile(case: Case) -> Any:
    """The case's Profile (phases drawn from the seed if ``random_phases``)."""
    from perturbation_player.signals import profile_from_dict
    data = yaml.safe_load(case.profile_yaml)
    if case.random_phases:
        for comp in data.get('components', []):
            if isinstance(comp, dict) and comp.get('type') == 'multisine':
                comp['phases'] = 'random'
                comp['seed'] = case.seed
    return profile_from_dict(data, Path(case.profile).stem, case.profile)


def _window(prof: Any, n: int) -> Tuple[int, int]:
    """Sample range of the analysis window (module docstring)."""
    if prof.analysis_window is not None:
        a = int(round(prof.analysis_window[0] / DT))
        b = min(int(round(prof.analysis_window[1] / DT)), n)
        if b > a:
            return a, b
    return 0, n


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(v * v))) if v.size else float('nan')


def _peak(v: np.ndarray) -> float:
    return float(np.max(np.abs(v))) if v.size else float('nan')


def _sickness(f: np.ndarray, omega: np.ndarray) -> Dict[str, float]:
    """Sickness figures of a head IMU record sampled at DT (sickness_cli's path)."""
    from headneck_analysis import sickness as sk
    from headneck_analysis.sickness_cli import ImuRecord, on_model_grid
    scheme = sk.SvcScheme()
    if 'x0' not in _SVC_X0:
        _SVC_X0['x0'] = sk.initial_state(sk.SvcParameters(), scheme)[0]
    if f.shape[0] < 2:
        return {k: float('nan') for k in ('msi_final_percent', 'msi_max_percent', 'msdv_z',
                                          'vomiting_percent')}
    rec = ImuRecord(np.arange(f.shape[0]) * DT, f, omega, 'head imu')
    fg, og, _ = on_model_grid(rec, scheme.dt)
    res = sk.simulate_svc(fg, og, scheme=scheme, x0=_SVC_X0['x0'])
    return sk.summary(res, fg[:, 2], scheme.dt)


def _kill_once(marker: str) -> None:
    """Testing aid of :attr:`Case.kill_marker`: SIGKILL this process the first time."""
    import signal
    p = Path(marker)
    if not p.exists():
        p.write_text(f'{os.getpid()}\n')
        os.kill(os.getpid(), signal.SIGKILL)


def run_case(case: Case, reuse: bool = True) -> CaseOutput:
    """Run one case through the offline loop and compute its row (VAF: :func:`finish_row`).

    ``reuse``: take the body's controller, plant and IMU from this process's cache and set
    the case's weights (the workers' way); False builds them afresh (a plain serial run).
    """
    from scipy.spatial.transform import Rotation

    from headneck_mpc.body_scaling import settings_for_body
    from headneck_mpc.controller_stats import ControllerStats
    from headneck_analysis.mpc_adapter import weight_fields, WEIGHT_FIELDS
    from headneck_analysis.simulator import make_controller, SimulationSettings, simulate
    t_start = time.perf_counter()
    prof, samples = _profile_and_samples(case)
    d = samples[:n_samples(prof, case.duration)] * case.amplitude
    if reuse:
        tools = _tools(case.body_model)
        ctrl, base = tools.controller(case.mpc_config_yaml, case.body_scaling, case.timing)
        if case.weights_value is not None:
            base = replace(base, **{k: tuple(v) for k, v in
                                    weight_fields(case.weights_value).items()})
        scaled = settings_for_body(base, case.body_model)
        ctrl.set_weights(**{k: getattr(scaled, k) for k in WEIGHT_FIELDS})
        ctrl.stats = ControllerStats()
        plant = tools.plant
    else:
        tools = _BodyTools(case.body_model)
        ctrl = _with_mpc_file(case.mpc_config_yaml, lambda p: make_controller(
            'rti', tools.dynamics, case.weights_value, p, body_scaling=case.body_scaling,
            timing=case.timing))
        plant = None
    if case.kill_marker:
        _kill_once(case.kill_marker)
    t_sim = time.perf_counter()
    res = simulate(ctrl, tools.dynamics, d, SimulationSettings(), plant=plant)
    sim_wall = time.perf_counter() - t_sim
    n = d.shape[0]
    good = n if res.stopped_at is None else res.stopped_at
    a, b = _window(prof, n)
    bg = max(a, min(b, good))
    body = case.body_model
    tau = res.u if res.applied is None else res.applied     # the torque the joints felt
    imu = tools.imu.evaluate(res.x[:good], tau[:good], d[:good]) if good else None
    row: Dict[str, Any] = {
        'case_id': case.case_id, 'body': case.body, 'sex': body.subject.sex,
        'stature_m': body.subject.stature, 'body_mass_kg': body.subject.body_mass,
        'profile': case.profile,
        'f_min_hz': float(prof.excited_frequencies.min()) if prof.excited_frequencies.size
        else float('nan'),
        'bandwidth_hz': float(prof.excited_frequencies.max()) if prof.excited_frequencies.size
        else float('nan'),
        'amplitude_scale': case.amplitude, 'weights': case.weights, 'seed': case.seed,
        'duration_s': n * DT, 'window_start_s': a * DT, 'window_stop_s': b * DT,
        'completed': bool(res.completed), 'stopped_at': res.stopped_at, 'ticks': n,
    }
    sig = {k: res.signals[k][a:b] for k in HEAD_SIGNALS}
    row['pitch_rms_rad'] = _rms(res.signals['pitch'][a:bg])
    row['pitch_peak_rad'] = _peak(res.signals['pitch'][a:bg])
    row['x_rh_rms_m'] = _rms(res.signals['x_rh'][a:bg])
    row['x_rh_peak_m'] = _peak(res.signals['x_rh'][a:bg])
    trunk = np.linalg.norm(d[a:bg, 0:3], axis=1)
    row['trunk_acc_rms_mps2'] = _rms(trunk)
    if imu is not None:
        g_vec = np.array([0.0, 0.0, -body.gravity])
        acc = Rotation.from_quat(imu['head_quat']).apply(imu['head_f']) + g_vec
        w = acc[a:bg]
        row['head_acc_rms_mps2'] = _rms(np.linalg.norm(w, axis=1))
        row['head_acc_x_rms_mps2'] = _rms(w[:, 0])
        row['head_acc_peak_mps2'] = _peak(np.linalg.norm(w, axis=1))
        sick = _sickness(imu['head_f'], imu['head_omega'])
    else:
        row.update(head_acc_rms_mps2=float('nan'), head_acc_x_rms_mps2=float('nan'),
                   head_acc_peak_mps2=float('nan'))
        sick = _sickness(np.zeros((0, 3)), np.zeros((0, 3)))
    tr = row['trunk_acc_rms_mps2']
    row['head_trunk_acc_ratio'] = row['head_acc_rms_mps2'] / tr if tr > 0 else float('nan')
    row['pitch_gain_rad_per_mps2'] = row['pitch_rms_rad'] / tr if tr > 0 else float('nan')
    u = res.u[:good]
    row['tau_peak_Nm'] = _peak(u)
    for j, name in enumerate(JOINT_NAMES):
        row[f'tau_peak_{name}_Nm'] = _peak(u[:, j])
    for k, v in sick.items():
        row[f'head_{k}'] = float(v)
    for k in HEAD_SIGNALS:
        row[f'vaf_{k}_percent'] = float('nan')
    st = ctrl.stats
    row.update(qp_failures=st.qp_failures, fallback_zero=st.fallback_zero,
               fallback_shifted=st.fallback_shifted, bound_active_ticks=st.bound_active_ticks)
    row['sim_wall_s'] = sim_wall            # the whole simulate() call
    row['case_wall_s'] = time.perf_counter() - t_start
    row['worker'] = f'{socket.gethostname()}:{os.getpid()}'
    return CaseOutput(row, sig)


def finish_row(out: CaseOutput, reference: Optional[Any] = None) -> Dict[str, Any]:
    """The case's row with the VAF (%) of its head signals against ``reference`` (a Trial of
    the same profile sampled at DT), over the window samples."""
    from headneck_analysis.metrics import vaf
    row = dict(out.row)
    if reference is not None:
        a = int(round(row['window_start_s'] / DT))
        for k in HEAD_SIGNALS:
            y = out.signals[k]
            row[f'vaf_{k}_percent'] = vaf(reference.signals[k][a:a + y.size], y)
    return row


def process_builds() -> int:
    """:data:`BUILDS` controllers of this process (run on workers by tests)."""
    return BUILDS['controllers']


def warm_process(bodies: Sequence[Tuple[Any, Optional[str]]]) -> int:
    """Build (and cache in this process) the tools and controller of each (body, MPC settings
    text); compiles the generated C on first use. Returns the process id."""
    for body, mpc in bodies:
        _tools(body).controller(mpc)
    return os.getpid()
