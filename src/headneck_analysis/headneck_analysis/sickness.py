"""Motion sickness and comfort from a head (or trunk) IMU record (ROS-free).

Two established measures:

1. The 6-DoF subjective vertical conflict (SVC) model, parameter set IN1 (Inoue, Liu and Wada,
   "Revisiting motion sickness models based on SVC theory considering motion perception", SAE
   Technical Paper 2023-01-0176, 2023; initialisation: Wada and Bos, Biological Cybernetics
   2025). Equations, parameters and scheme as in the authors' public MATLAB code (GitHub
   ``wachan459/6DoF-SVC_model-IN1_Vestibular``, MIT: ``sixdofSVC_IN1_public.m``,
   ``setSVCIN1Param.m``, ``test6dofSVC_IN1_public.m``); this is an independent
   re-implementation. Inputs: the gravito-inertial acceleration f = g + a (m/s^2, what a
   head-fixed accelerometer reads: (0, 0, +9.81) at rest; head axes x forward, y left, z up)
   and the head angular velocity omega (rad/s, head axes). Output: motion sickness incidence
   MSI (%) and the conflict |v_s - hv_s| (m/s^2) between the sensed and the expected
   vertical.
2. ISO 2631-1:1997 motion sickness dose value MSDV_z = (integral a_w^2 dt)^(1/2) (m/s^1.5) of
   the vertical acceleration weighted with Wf, and the percentage of people who may vomit,
   K_m MSDV_z with K_m = 1/3 (ISO 2631-1 Annex D, mixed population of men and women).

SVC state (23, the published order): x_scc (3), dx_scc (3), v_s (3), hv_s (3), x_hscc (3),
x_vc (3), g (3), dMSI, MSI. With omega_s = (1/tau_d + 1/tau_a) dx_scc + x_scc/(tau_d tau_a) +
omega (semicircular canals), a = f - g, a_s = f - v_s,
hf = (K_a a + K_vc x_vc + K_ac (a_s + hv_s)) / (1 + K_ac),
homega_s = (x_hscc + K_w omega + K_wc omega_s) / (1 + K_wc), x_H = c^2 / (1 + c^2) with
c = |v_s - hv_s| / b:

    d x_scc  = dx_scc
    d dx_scc = -(1/tau_d + 1/tau_a) dx_scc - x_scc / (tau_d tau_a) - omega
    d v_s    = (f - v_s) / tau - omega_s x v_s
    d hv_s   = (hf - hv_s) / tau - homega_s x hv_s
    d x_hscc = -(x_hscc + K_w omega + K_wc (omega_s - homega_s)) / tau_d
    d x_vc   = v_s - hv_s
    d g      = -omega x g
    d dMSI   = (P x_H - MSI - 2 tau_I dMSI) / tau_I^2,   d MSI = dMSI

Scheme (published): forward Euler at dt = 0.01 s (any dt accepted), one input sample held
per step, g renormalised to |g| = 9.81 after each step. Two-step start: (1) from the
tentative state (v_s = hv_s = g = f_rest, x_vc = f_rest / K_vc, the rest zero) run the model
with the rest input (omega = 0, f = f_rest) for up to 1800 s (the published 30 min), stopping
at the first step that changes the state by at most ``init_tol`` (2-norm; the published script
runs all steps and checks 1e-6 at the end; the tentative state is already the rest
equilibrium, so the early stop changes nothing beyond round-off), then (2) reset g = f_rest,
dMSI = MSI = 0. Row k of a result holds the state after k steps (k = 0: that initial state).

Speed: the Euler steps run in chunks of :data:`CHUNK` steps as one CasADi ``mapaccum``
function, compiled to C once (headneck_plant.codegen, cached in $HEADNECK_CACHE); without a C
compiler the CasADi virtual machine runs the same function (slower, same numbers).

Wf filter (ISO 2631-1:1997 Annex A; parameters as ISO 8041 lists them): band limits
f1 = 0.08 Hz, f2 = 0.63 Hz (2nd-order Butterworth high- and low-pass, Q = 1/sqrt 2),
acceleration-velocity transition f3 = inf, f4 = 0.25 Hz, Q4 = 0.86, upward step
f5 = 0.0625 Hz, Q5 = 0.80, f6 = 0.1 Hz, Q6 = 0.80, gain 1:
H = Hh Hl Ht Hs with Hh = s^2 / (s^2 + w1 s / Q1 + w1^2), Hl = w2^2 / (s^2 + w2 s / Q2 + w2^2),
Ht = w4^2 / (s^2 + w4 s / Q4 + w4^2), Hs = (s^2 + w5 s / Q5 + w5^2) / (s^2 + w6 s / Q6 + w6^2).
Discretised section by section with the bilinear transform prewarped at each section's pole
frequency (w1, w2, w4, w6): our choice; the ISO 8041 reference code prewarps the band limits
(MATLAB ``butter``) but not the other two sections. At 100 Hz ours is within 0.2 % of the
analogue |Wf| up to 1 Hz; above, the frequency warping of the roll-off grows (2 % at 4 Hz,
where |Wf| < 1e-4, i.e. 1e-6 of the peak).

Longer than ~400 lines because it holds the two published models whole (SVC IN1 with its
parameters and integration scheme, ISO 2631-1 weighting and MSDV), each a transcription that is
easier to check against its source in one place.
"""

from dataclasses import astuple, dataclass, fields
import ctypes
import math
from typing import Dict, Optional, Sequence, Tuple

import casadi as ca
import numpy as np
from scipy import signal

N_SVC_STATE = 23
"""SVC state size (published layout, module docstring)."""
SVC_G_NORM = 9.81
"""m/s^2: |g| the internal gravity is renormalised to (published code)."""
DEFAULT_DT = 0.01
"""s: the published Euler step."""
REST_F: Tuple[float, float, float] = (0.0, 0.0, 9.81)
"""m/s^2: the published rest input f (head upright) of the initialisation."""
CHUNK = 1000
"""Euler steps per compiled mapaccum call (our choice: amortises the call overhead)."""
MSI_INDEX = 22
DMSI_INDEX = 21
G_STATE = slice(18, 21)
V_S = slice(6, 9)
HV_S = slice(9, 12)
X_VC = slice(15, 18)


@dataclass(frozen=True)
class SvcParameters:
    """The 11 parameters of the 6-DoF SVC model; defaults = set IN1 (setSVCIN1Param.m).

    Attributes:
        Ka: weight of the internal-model acceleration a in hf (-).
        Kw: weight of omega in the internal canal model (-).
        Kwc: angular-velocity conflict feedback gain (-).
        Kvc: vertical conflict integral gain (-).
        Kac: acceleration conflict feedback gain (-).
        taud: semicircular canal time constant, s.
        taua: canal adaptation time constant, s.
        tau: otolith-like vertical low-pass time constant, s.
        P: MSI scaling, %.
        tauI: MSI second-order integration time constant, s.
        b: conflict saturation (Hill function) constant, m/s^2.
    """

    Ka: float = 0.1
    Kw: float = 0.1
    Kwc: float = 10.0
    Kvc: float = 5.0
    Kac: float = 0.5
    taud: float = 7.0
    taua: float = 190.0
    tau: float = 2.0
    P: float = 85.0
    tauI: float = 720.0
    b: float = 0.5

    def __post_init__(self) -> None:
        for fl in fields(self):
            v = getattr(self, fl.name)
            if not math.isfinite(v) or (fl.name not in ('Ka', 'Kw', 'Kac') and v <= 0):
                raise ValueError(f'SvcParameters.{fl.name} = {v!r}: must be finite'
                                 + ('' if fl.name in ('Ka', 'Kw', 'Kac') else ' and > 0'))


@dataclass(frozen=True)
class SvcScheme:
    """Integration scheme and start of the SVC model (defaults: the published scheme).

    Attributes:
        dt: Euler step, s.
        two_step_start: initialise at rest, then reset g, dMSI and MSI (published); False
            starts from the tentative rest state directly.
        rest_f: rest input f (m/s^2, head axes) of the initialisation; scaled to |f| = 9.81.
        init_duration: maximum length of the rest initialisation, s (published: 30 min).
        init_tol: the initialisation stops at the first step with |x_next - x| <= init_tol
            (2-norm); 0 runs the whole ``init_duration``.
    """

    dt: float = DEFAULT_DT
    two_step_start: bool = True
    rest_f: Tuple[float, float, float] = REST_F
    init_duration: float = 1800.0
    init_tol: float = 1e-12

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f'SvcScheme.dt = {self.dt!r}: must be finite and > 0')
        if not np.all(np.isfinite(self.rest_f)) or np.linalg.norm(self.rest_f) == 0:
            raise ValueError(f'SvcScheme.rest_f = {self.rest_f!r}: must be finite, nonzero')
        if not (self.init_duration >= 0 and self.init_tol >= 0):
            raise ValueError('SvcScheme.init_duration and init_tol must be >= 0')


@dataclass
class SvcResult:
    """SVC output, one row per step boundary (row k: state after k steps).

    Attributes:
        t: times k dt from the first input sample, s (n + 1,).
        msi: motion sickness incidence, % (n + 1,).
        conflict: |v_s - hv_s|, m/s^2 (n + 1,).
        states: full states (n + 1, 23), published layout.
        init_steps: Euler steps the rest initialisation took.
    """

    t: np.ndarray
    msi: np.ndarray
    conflict: np.ndarray
    states: np.ndarray
    init_steps: int


def _svc_step() -> ca.Function:
    """One Euler step x_next = step(x, u, pd): u = [omega, f], pd = [11 parameters, dt]."""
    x = ca.SX.sym('x', N_SVC_STATE)
    u = ca.SX.sym('u', 6)
    pd = ca.SX.sym('pd', len(fields(SvcParameters)) + 1)
    ka, kw, kwc, kvc, kac, taud, taua, tau, p_msi, taui, b_c, dt = ca.vertsplit(pd)
    x_scc, dx_scc, v_s, hv_s = x[0:3], x[3:6], x[6:9], x[9:12]
    x_hscc, x_vc, g, dmsi, msi = x[12:15], x[15:18], x[18:21], x[21], x[22]
    omega, f = u[0:3], u[3:6]
    c1, c2 = 1.0 / taud + 1.0 / taua, 1.0 / (taud * taua)
    omega_s = c1 * dx_scc + c2 * x_scc + omega
    acc = f - g
    a_s = f - v_s
    hf = (ka * acc + kvc * x_vc + kac * (a_s + hv_s)) / (1 + kac)
    homega_s = (x_hscc + kw * omega + kwc * omega_s) / (1 + kwc)
    c = ca.sumsqr(v_s - hv_s) / b_c ** 2
    x_h = c / (1 + c)
    xdot = ca.vertcat(
        dx_scc,
        -c1 * dx_scc - c2 * x_scc - omega,
        (f - v_s) / tau - ca.cross(omega_s, v_s),
        (hf - hv_s) / tau - ca.cross(homega_s, hv_s),
        -(x_hscc + kw * omega + kwc * (omega_s - homega_s)) / taud,
        v_s - hv_s,
        -ca.cross(omega, g),
        (p_msi * x_h - msi - 2 * taui * dmsi) / taui ** 2,
        dmsi)
    xn = x + dt * xdot
    gn = xn[18:21]
    xn = ca.vertcat(xn[0:18], gn * (SVC_G_NORM / ca.norm_2(gn)), xn[21:23])
    return ca.Function('svc_in1_step', [x, u, pd], [xn], ['x', 'u', 'pd'], ['x_next'])


def svc_step() -> ca.Function:
    """The Euler step ``x_next = svc_in1_step(x, u, pd)`` (u = [omega, f], pd = the 11
    parameters in :class:`SvcParameters` order and dt), as the chunks use it: for stepping
    the model one sample at a time (:mod:`headneck_analysis.sickness_online`)."""
    return _svc_step()


def _chunk_casadi() -> ca.Function:
    step = _svc_step()
    acc = step.mapaccum('svc_in1_acc', CHUNK)
    x0 = ca.MX.sym('x0', N_SVC_STATE)
    u = ca.MX.sym('U', 6, CHUNK)
    pd = ca.MX.sym('pd', step.size1_in(2))
    return ca.Function('svc_in1_chunk', [x0, u, pd], [acc(x0, u, ca.repmat(pd, 1, CHUNK))],
                       ['x0', 'U', 'pd'], ['X'])


class _CompiledChunk:
    """The generated C of ``svc_in1_chunk`` called through ctypes on numpy buffers (no CasADi
    matrix conversions, which cost more than the steps themselves)."""

    def __init__(self, lib_path: str) -> None:
        lib = ctypes.CDLL(lib_path)
        c_int = ctypes.c_longlong              # casadi_int of the generated code
        sizes = [c_int() for _ in range(4)]
        lib.svc_in1_chunk_work(*(ctypes.byref(v) for v in sizes))
        n_arg, n_res, n_iw, n_w = (int(v.value) for v in sizes)
        self._fn = lib.svc_in1_chunk
        self._fn.restype = ctypes.c_int
        self._arg = (ctypes.c_void_p * max(n_arg, 3))()
        self._res = (ctypes.c_void_p * max(n_res, 1))()
        self._iw = np.zeros(max(n_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(n_w, 1))
        self._lib = lib

    def __call__(self, x0: np.ndarray, u: np.ndarray, pd: np.ndarray, out: np.ndarray) -> None:
        """out (CHUNK, 23) <- states after each step; u (CHUNK, 6) C-contiguous."""
        for i, a in enumerate((x0, u, pd)):
            self._arg[i] = a.ctypes.data
        self._res[0] = out.ctypes.data
        if self._fn(self._arg, self._res, self._iw.ctypes.data_as(ctypes.c_void_p),
                    self._w.ctypes.data_as(ctypes.c_void_p), 0) != 0:
            raise RuntimeError('svc_in1_chunk: generated code returned an error')


class _VmChunk:
    """Fallback without a C compiler: the same function in the CasADi virtual machine."""

    def __init__(self) -> None:
        self._fn = _chunk_casadi()

    def __call__(self, x0: np.ndarray, u: np.ndarray, pd: np.ndarray, out: np.ndarray) -> None:
        out[:] = np.asarray(self._fn(x0, u.T, pd)).T


_RUNNERS: Dict[str, object] = {}


def svc_chunk_runner():
    """Runner of :data:`CHUNK` Euler steps, ``runner(x0, U, pd, out)`` with U (CHUNK, 6) the
    held inputs and out (CHUNK, 23) the states after each step: compiled C when a compiler
    exists (cached in $HEADNECK_CACHE), else the CasADi VM."""
    if 'chunk' not in _RUNNERS:
        from headneck_plant.codegen import CodegenError, compile_functions
        try:
            _RUNNERS['chunk'] = _CompiledChunk(str(compile_functions('svc_in1',
                                                                     [_chunk_casadi()])))
        except CodegenError:
            _RUNNERS['chunk'] = _VmChunk()   # same numbers, slower (module docstring)
    return _RUNNERS['chunk']


def _pd(params: SvcParameters, dt: float) -> np.ndarray:
    return np.array([*astuple(params), dt], dtype=float)


def _run(x0: np.ndarray, u: np.ndarray, pd: np.ndarray) -> np.ndarray:
    """States after each of the len(u) steps (n, 23) from x0 with inputs u (n, 6)."""
    run = svc_chunk_runner()
    n = u.shape[0]
    full = -(-n // CHUNK) * CHUNK
    u_pad = np.empty((full, 6))
    u_pad[:n] = u
    u_pad[n:] = u[-1] if n else 0.0     # padded steps are computed and discarded
    out = np.empty((full, N_SVC_STATE))
    x = np.ascontiguousarray(x0, dtype=float)
    for a in range(0, full, CHUNK):
        run(x, u_pad[a:a + CHUNK], pd, out[a:a + CHUNK])
        x = out[a + CHUNK - 1].copy()
    return out[:n]


def tentative_state(params: SvcParameters, rest_f: Sequence[float]) -> np.ndarray:
    """The published tentative start: v_s = hv_s = g = f_rest, x_vc = f_rest / K_vc."""
    f0 = np.asarray(rest_f, dtype=float)
    f0 = f0 / np.linalg.norm(f0) * SVC_G_NORM
    x = np.zeros(N_SVC_STATE)
    x[V_S] = x[HV_S] = x[G_STATE] = f0
    x[X_VC] = f0 / params.Kvc
    return x


def initial_state(params: SvcParameters = SvcParameters(),
                  scheme: SvcScheme = SvcScheme()) -> Tuple[np.ndarray, int]:
    """The SVC start state (23) and the number of rest steps taken (module docstring)."""
    x = tentative_state(params, scheme.rest_f)
    if not scheme.two_step_start:
        return x, 0
    f0 = x[G_STATE].copy()
    pd = _pd(params, scheme.dt)
    total = int(round(scheme.init_duration / scheme.dt))
    rest = np.tile(np.concatenate([np.zeros(3), f0]), (CHUNK, 1))
    done = 0
    while done < total:
        m = min(CHUNK, total - done)
        xs = _run(x, rest[:m], pd)
        deltas = np.linalg.norm(np.diff(np.vstack([x, xs]), axis=0), axis=1)
        hit = np.nonzero(deltas <= scheme.init_tol)[0]
        if scheme.init_tol > 0 and hit.size:
            x, done = xs[hit[0]], done + int(hit[0]) + 1
            break
        x, done = xs[-1], done + m
    x = x.copy()
    x[G_STATE] = f0
    x[DMSI_INDEX] = x[MSI_INDEX] = 0.0
    return x, done


def conflict_of(states: np.ndarray) -> np.ndarray:
    """|v_s - hv_s| (m/s^2) of states (n, 23)."""
    return np.linalg.norm(states[:, V_S] - states[:, HV_S], axis=1)


def simulate_svc(f: np.ndarray, omega: np.ndarray, params: SvcParameters = SvcParameters(),
                 scheme: SvcScheme = SvcScheme(), x0: Optional[np.ndarray] = None
                 ) -> SvcResult:
    """Run the SVC model over inputs sampled at ``scheme.dt``: f, omega (n, 3), head axes.

    Sample k is held over step k (t in [k dt, (k+1) dt)). ``x0`` overrides the start state
    (23), else :func:`initial_state`. Returns n + 1 rows (row 0: the start state).
    """
    f = np.asarray(f, dtype=float).reshape(-1, 3)
    omega = np.asarray(omega, dtype=float).reshape(-1, 3)
    if f.shape != omega.shape:
        raise ValueError(f'svc: f {f.shape} and omega {omega.shape} differ in length')
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(omega))):
        raise ValueError('svc: non-finite input samples')
    if x0 is None:
        x0, init_steps = initial_state(params, scheme)
    else:
        x0, init_steps = np.asarray(x0, dtype=float).ravel(), 0
    states = np.vstack([x0, _run(x0, np.hstack([omega, f]), _pd(params, scheme.dt))])
    t = np.arange(states.shape[0]) * scheme.dt
    return SvcResult(t, states[:, MSI_INDEX].copy(), conflict_of(states), states, init_steps)


# -- ISO 2631-1 Wf and MSDV ---------------------------------------------------------------------

@dataclass(frozen=True)
class WfParameters:
    """ISO 2631-1:1997 / ISO 8041 parameters of the Wf weighting (Hz, -)."""

    f1: float = 0.08
    q1: float = 1.0 / math.sqrt(2.0)
    f2: float = 0.63
    q2: float = 1.0 / math.sqrt(2.0)
    f4: float = 0.25
    q4: float = 0.86
    f5: float = 0.0625
    q5: float = 0.80
    f6: float = 0.1
    q6: float = 0.80


VOMITING_KM = 1.0 / 3.0
"""K_m of ISO 2631-1:1997 Annex D (mixed population): vomiting % = K_m MSDV_z."""


def _sections(p: WfParameters):
    """Analogue sections (b, a, w_prewarp) of Wf, polynomials in s (descending powers)."""
    w1, w2, w4, w5, w6 = (2 * math.pi * f for f in (p.f1, p.f2, p.f4, p.f5, p.f6))
    return [([1.0, 0.0, 0.0], [1.0, w1 / p.q1, w1 * w1], w1),
            ([w2 * w2], [1.0, w2 / p.q2, w2 * w2], w2),
            ([w4 * w4], [1.0, w4 / p.q4, w4 * w4], w4),
            ([1.0, w5 / p.q5, w5 * w5], [1.0, w6 / p.q6, w6 * w6], w6)]


def wf_response(freq: np.ndarray, p: WfParameters = WfParameters()) -> np.ndarray:
    """Complex analogue Wf response at frequencies ``freq`` (Hz)."""
    s = 2j * np.pi * np.asarray(freq, dtype=float)
    h = np.ones_like(s)
    for b, a, _ in _sections(p):
        h = h * np.polyval(b, s) / np.polyval(a, s)
    return h


def wf_sos(fs: float, p: WfParameters = WfParameters()) -> np.ndarray:
    """Digital Wf (second-order sections) at sample rate ``fs`` (Hz), bilinear prewarped."""
    out = []
    for b, a, w0 in _sections(p):
        fs_warp = w0 / (2.0 * math.tan(w0 / (2.0 * fs)))
        bz, az = signal.bilinear(np.pad(b, (3 - len(b), 0)), a, fs=fs_warp)
        out.append(np.concatenate([bz / az[0], az / az[0]]))
    return np.array(out)


def wf_filter(a: np.ndarray, fs: float, p: WfParameters = WfParameters()) -> np.ndarray:
    """Wf-weighted acceleration a_w (m/s^2) of samples ``a`` at ``fs`` Hz (zero initial state)."""
    return signal.sosfilt(wf_sos(fs, p), np.asarray(a, dtype=float))


def msdv(a: np.ndarray, fs: float, p: WfParameters = WfParameters()) -> float:
    """MSDV = (sum a_w^2 / fs)^(1/2), m/s^1.5, of an acceleration (m/s^2, gravity removed)."""
    aw = wf_filter(a, fs, p)
    return float(np.sqrt(np.sum(aw * aw) / fs))


def vomiting_percent(msdv_z: float) -> float:
    """Percentage of people who may vomit, K_m MSDV_z (ISO 2631-1 Annex D)."""
    return VOMITING_KM * msdv_z


def summary(res: SvcResult, f_z: np.ndarray, dt: float) -> Dict[str, float]:
    """The figures of one record: final and max MSI (%), MSDV_z of f_z - 9.81 (m/s^1.5),
    vomiting % (f_z the vertical specific force, m/s^2, at the model step dt)."""
    m = msdv(np.asarray(f_z, dtype=float) - SVC_G_NORM, 1.0 / dt)
    return {'msi_final_percent': float(res.msi[-1]), 'msi_max_percent': float(res.msi.max()),
            'msdv_z': m, 'vomiting_percent': vomiting_percent(m)}
