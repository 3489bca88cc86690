"""The linear closed loop with neuromuscular timing: delays, activation, efference copy.

ROS-free. :func:`timed_closed_loop` closes the unconstrained linear MPC around the linearized
plant step (as :func:`headneck_analysis.linear_loop.closed_loop` at first order) with the
timing of :class:`headneck_plant.neuromuscular.NeuromuscularTiming` (n_s, n_m whole ticks,
alpha of the activation; the linear loop uses alpha_act for rising and falling torque alike):

1. **Sensed**: at tick k the controller has the joint state of tick k - n_s and the trunk's
   motion (trunk state and perturbation) of tick k - n_v (x_s, d_s; n_v = n_s unless the
   timing's ``vestibular_delay`` is set) and nothing later.
2. **Efference copy**: it knows its own past commands c_{k-L} .. c_{k-1} (L = n_s + n_m) and
   the activation they produce (its copy of a_{k-n_s-1}, exact in a deterministic model).
3. **Prediction**: from x_s it integrates the MPC's joint model over the L ticks from k - n_s
   to k + n_m with those activations as torques and the base input of the sensed sample
   held (b_s = b0 + cbx x_s + cbd d_s: the trunk motion after the sensed sample is unknown).
4. **Plan with its muscles**: the LQ MPC's state is [x_j, a, b - b0, 1] with the activation
   a as a state and the command c as the control, a+ = a + alpha (c - a), x+ = A x + B a+ +
   E (b - b0) (the torque of a tick is the activation at its end); the command weight is the
   MPC's torque weight on c - u_ref. The first command c_k acts from tick k + n_m.
5. **Plant**: a_k = a_{k-1} + alpha (c_{k-n_m} - a_{k-1}); x_{k+1} = Ap x_k + Bp a_k + Ep d_k.

The loop is assembled by applying one tick of this recursion to identity matrices (every map
is linear), so the matrices and the recursion cannot disagree. Zero timing returns
:func:`closed_loop`'s loop itself (bit for bit).

Closed-loop state (deviations from upright rest, trunk position/velocity dropped as in
closed_loop): [x (18), a_{k-1} .. a_{k-1-n_s} (6 (n_s+1), with activation), c_{k-1} ..
c_{k-L} (6 L), x_{k-1} .. x_{k-n_h} (24 n_h), d_{k-1} .. d_{k-n_h} (6 n_h)] with
n_h = max(n_s, n_v); input [d_k (6), 1]; outputs [HEAD_SIGNALS (4), applied torque deviation
a_k (6)] as closed_loop's.
"""

from typing import Optional, Tuple

import numpy as np

from headneck_analysis.linear_loop import closed_loop, LinearClosedLoop
from headneck_analysis.linearized import LinearModel, lq_gain, MpcWeights, riccati_first_gain
from headneck_common.conventions import (
    N_BASE_INPUT, N_JOINT_STATE, N_PERTURBATION, N_Q, N_STATE)
from headneck_plant.neuromuscular import NeuromuscularTiming


def lq_gain_activation(model: LinearModel, weights: MpcWeights, horizon: int, alpha: float,
                       u_ref: np.ndarray) -> np.ndarray:
    """First-step gain G (6 x (12 + 6 + 9 + 1)) of the LQ MPC that plans with activation.

    State z = [x_j, a - u_g, b - b0, 1] (a the activation of the previous tick), control
    v = c - u_ref; c_0 = u_ref - G z (module docstring, step 4)."""
    n, m, nb = N_JOINT_STATE, N_Q, N_BASE_INPUT
    nz = n + m + nb + 1
    k0 = u_ref - model.u_gravity                 # command offset of v = 0, as a deviation
    az = np.zeros((nz, nz))
    bz = np.zeros((nz, m))
    # a+ = (1 - alpha) a + alpha (v + k0); x+ = A x + B a+ + E db
    az[n:n + m, n:n + m] = (1.0 - alpha) * np.eye(m)
    az[n:n + m, -1] = alpha * k0
    bz[n:n + m] = alpha * np.eye(m)
    az[:n, :n] = model.a
    az[:n, n:n + m] = model.b @ az[n:n + m, n:n + m]
    az[:n, n + m:n + m + nb] = model.e
    az[:n, -1] = model.b @ az[n:n + m, -1]
    bz[:n] = model.b @ bz[n:n + m]
    az[n + m:, n + m:] = np.eye(nb + 1)
    return riccati_first_gain(az, bz, weights, horizon)


class _Layout:
    """Index blocks of the closed-loop state (module docstring)."""

    def __init__(self, n_s: int, n_m: int, act: bool, n_v: Optional[int] = None) -> None:
        self.n_s, self.n_m, self.act = n_s, n_m, act
        self.n_v = n_s if n_v is None else n_v
        self.n_h = max(n_s, self.n_v)
        self.L = n_s + n_m
        i = 0

        def block(size: int) -> slice:
            nonlocal i
            s = slice(i, i + size)
            i += size
            return s

        self.x = block(N_STATE)
        self.a = [block(N_Q) for _ in range(n_s + 1)] if act else []
        self.c = [block(N_Q) for _ in range(self.L)]
        self.xh = [block(N_STATE) for _ in range(self.n_h)]
        self.dh = [block(N_PERTURBATION) for _ in range(self.n_h)]
        self.size = i


def _tick(model: LinearModel, lay: _Layout, alpha: float, k0: np.ndarray,
          gain: Tuple[np.ndarray, ...], s: np.ndarray, u: np.ndarray
          ) -> Tuple[np.ndarray, np.ndarray]:
    """One closed-loop tick on column stacks: s (size, m) states, u (7, m) inputs [d, 1];
    returns (s_next, y)."""
    d, one = u[:N_PERTURBATION], u[N_PERTURBATION:]
    nj = N_JOINT_STATE
    x = s[lay.x]
    # 1. sensed sample: joint state of k - n_s, trunk motion of k - n_v
    xv = s[lay.xh[lay.n_v - 1]] if lay.n_v else x
    xs = np.vstack([(s[lay.xh[lay.n_s - 1]] if lay.n_s else x)[:nj], xv[nj:]])
    ds = s[lay.dh[lay.n_v - 1]] if lay.n_v else d
    db = model.cbx @ xs + model.cbd @ ds
    cmds = [s[b] for b in lay.c]               # c_{k-1}, ..., c_{k-L}

    def activation(prev: np.ndarray, cmd: np.ndarray) -> np.ndarray:
        target = cmd + np.outer(k0, one)
        return prev + alpha * (target - prev) if lay.act else target

    # 2.-3. prediction over k - n_s .. k + n_m - 1 with the efference copy
    xj = xs[:nj]
    a_prev = s[lay.a[-1]] if lay.act else None      # a_{k-n_s-1}
    for j in range(lay.L):                           # tick k - n_s + j, command c_{k-L+j}
        a_j = activation(a_prev, cmds[lay.L - 1 - j])
        xj = model.a @ xj + model.b @ a_j + model.e @ db
        a_prev = a_j
    # 4. the command of tick k
    if lay.act:
        g = gain[0]
        z = np.vstack([xj, a_prev if lay.L else s[lay.a[0]], db, one])
        c_k = -g @ z
    else:
        k, kb, k1 = gain
        c_k = -(k @ xj + kb @ db + np.outer(k1, one))
    # 5. the plant
    c_in = cmds[lay.n_m - 1] if lay.n_m else c_k
    a_k = activation(s[lay.a[0]] if lay.act else None, c_in)
    x_next = model.ap @ x + model.bp @ a_k + model.ep @ d
    y = np.vstack([model.ch @ x, a_k])
    nxt = np.zeros_like(s)
    nxt[lay.x] = x_next
    if lay.act:
        nxt[lay.a[0]] = a_k
        for i in range(1, len(lay.a)):
            nxt[lay.a[i]] = s[lay.a[i - 1]]
    if lay.L:
        nxt[lay.c[0]] = c_k
        for i in range(1, lay.L):
            nxt[lay.c[i]] = s[lay.c[i - 1]]
    if lay.n_h:
        nxt[lay.xh[0]], nxt[lay.dh[0]] = x, d
        for i in range(1, lay.n_h):
            nxt[lay.xh[i]], nxt[lay.dh[i]] = s[lay.xh[i - 1]], s[lay.dh[i - 1]]
    return nxt, y


def timed_closed_loop(model: LinearModel, weights: MpcWeights, horizon: int,
                      timing: NeuromuscularTiming, torque_reference: str = 'gravity'
                      ) -> LinearClosedLoop:
    """First-order closed loop of the linear MPC with ``timing`` (module docstring).

    Zero timing: :func:`closed_loop` (order 1). Otherwise an LTI :class:`LinearClosedLoop`
    whose states are the module docstring's (``k``, ``kb``, ``k1`` are the gains of the
    delay-free MPC; with activation the planning gain is :func:`lq_gain_activation`'s)."""
    if torque_reference not in ('gravity', 'zero'):
        raise ValueError(f"torque_reference must be 'gravity' or 'zero', got "
                         f'{torque_reference!r}')
    if timing.is_zero:
        return closed_loop(model, weights, horizon, torque_reference, order=1)
    n_s, n_m = timing.ticks(model.dt)
    alpha = timing.alphas(model.dt)[0]
    act = alpha < 1.0
    u_ref = model.u_gravity if torque_reference == 'gravity' else np.zeros(N_Q)
    k0 = u_ref - model.u_gravity
    k, kb, k1 = lq_gain(model, weights, horizon, u_ref)
    gain = (lq_gain_activation(model, weights, horizon, alpha, u_ref),) if act else (k, kb, k1)
    lay = _Layout(n_s, n_m, act, timing.vestibular_ticks(model.dt))
    n_in = N_PERTURBATION + 1
    a_full, y_s = _tick(model, lay, alpha, k0, gain, np.eye(lay.size),
                        np.zeros((n_in, lay.size)))
    b_full, y_u = _tick(model, lay, alpha, k0, gain, np.zeros((lay.size, n_in)),
                        np.eye(n_in))
    keep = np.r_[model.keep, N_STATE:lay.size]
    return LinearClosedLoop(a_full[np.ix_(keep, keep)], b_full[keep], y_s[:, keep], y_u,
                            model.dt, k, kb, k1, model.u_gravity)


def timed_frf(model: LinearModel, weights: MpcWeights, horizon: int,
              timing: NeuromuscularTiming, torque_reference: str, freqs: np.ndarray,
              channel: int = 0) -> Tuple[np.ndarray, float]:
    """(FRF (len(freqs), 10) from d[channel], spectral radius of the loop)."""
    cl = timed_closed_loop(model, weights, horizon, timing, torque_reference)
    return cl.frf(np.asarray(freqs, dtype=float), channel), cl.spectral_radius()
