"""Riccati recursion of the RTI QP without its bounds, parametric in the feedback data.

ROS-free, symbolic (CasADi SX, generated to C with the preparation phase). The QP of one RTI
step, in deltas about the linearization point (see headneck_mpc.solver):

    min  sum_k 0.5 [dx_k; du_k]' H_k [dx_k; du_k] + g_k' [dx_k; du_k]
         + 0.5 dx_N' H_N dx_N + g_N' dx_N
    s.t. dx_{k+1} = A_k dx_k + B_k du_k + c_k,   c_k = gap_k + E_k db,   dx_0 given,

with db the change of the base inputs (trunk proper acceleration, angular velocity and
acceleration; 9) between the preparation and the measurement, the same on every stage (the
perturbation is held over the horizon). Its solution is affine in dx0 and z_c = [1, db].
The backward pass (in the preparation) carries the value function
V_k(dx) = 0.5 dx' P_k dx + (p_k z_c)' dx with z_c = [1, db] and p_k (12 x 10), and leaves the
gains du_k = K_k dx_k + k_k z_c; the forward pass (in the feedback, ~10 kflop) rolls the plan out
from the measured dx0 and db. Standard derivation: Rawlings, Mayne & Diehl, *Model
Predictive Control* (2nd ed., 2017), section 1.3 (LQ regulator by dynamic programming), with
the affine and parametric terms carried as extra columns.

Cost: about 25 (nx + nu)^3 flops for the 12-state, 6-input problem of horizon 25 in the
preparation; the feedback's forward pass is 25 stages of matrix-vector products.
"""

from typing import List, Optional, Tuple

import casadi as ca

from headneck_mpc.ocp import cholesky_solve, NB, NU, NX

NZ_C = 1 + NB
"""Columns of the affine part z_c = [1, db]."""


def riccati_functions(nx: int = NX, a_sparsity: Optional[ca.Sparsity] = None,
                      b_sparsity: Optional[ca.Sparsity] = None
                      ) -> Tuple[ca.Function, ca.Function]:
    """``(back, fwd)``, SX functions of one stage.

    ``back(P, p, A, B, C, H, g) -> (P_prev, p_prev, K, k)``: one backward Riccati step with
    P (12 x 12), p (12 x 10) of stage k+1, C = [gap_k, E_k] (12 x 10), H (18 x 18, [x, u]
    ordering), g (18); K (6 x 12) and k (6 x 10) give du_k = K dx_k + k z_c.
    ``fwd(dx, K, k, A, B, C, zc) -> (du, dx_next)``: one forward step, z_c = [1, db].
    Sizes for nx = 12 states; ``nx`` = 18 with the activation states. ``a_sparsity``,
    ``b_sparsity``: structural zeros of A and B (default dense), skipped in the generated code.
    """
    p_next = ca.SX.sym('P', nx, nx)
    pv_next = ca.SX.sym('p', nx, NZ_C)
    a = ca.SX.sym('A', a_sparsity or ca.Sparsity.dense(nx, nx))
    b = ca.SX.sym('B', b_sparsity or ca.Sparsity.dense(nx, NU))
    c = ca.SX.sym('C', nx, NZ_C)
    h = ca.SX.sym('H', nx + NU, nx + NU)
    g = ca.SX.sym('g', nx + NU)
    pa = p_next @ a
    pb = p_next @ b
    q_xx = h[:nx, :nx] + a.T @ pa
    q_ux = h[nx:, :nx] + b.T @ pa
    q_uu = h[nx:, nx:] + b.T @ pb
    pc = p_next @ c + pv_next
    e1 = ca.horzcat(ca.SX.ones(1, 1), ca.SX.zeros(1, NZ_C - 1))
    q_x = g[:nx] @ e1 + a.T @ pc
    q_u = g[nx:] @ e1 + b.T @ pc
    sol = cholesky_solve(q_uu, ca.horzcat(q_ux, q_u))
    gain = -sol[:, :nx]
    ff = -sol[:, nx:]
    p_prev = q_xx + q_ux.T @ gain
    p_prev = 0.5 * (p_prev + p_prev.T)
    pv_prev = q_x + q_ux.T @ ff
    back = ca.Function('riccati_back', [p_next, pv_next, a, b, c, h, g],
                       [p_prev, pv_prev, gain, ff],
                       ['P', 'p', 'A', 'B', 'C', 'H', 'g'], ['P_prev', 'p_prev', 'K', 'k'])

    dx = ca.SX.sym('dx', nx)
    gain_in = ca.SX.sym('K', NU, nx)
    ff_in = ca.SX.sym('k', NU, NZ_C)
    zc = ca.SX.sym('zc', NZ_C)
    du = gain_in @ dx + ff_in @ zc
    dx_next = a @ dx + b @ du + c @ zc
    fwd = ca.Function('riccati_fwd', [dx, gain_in, ff_in, a, b, c, zc], [du, dx_next],
                      ['dx', 'K', 'k', 'A', 'B', 'C', 'zc'], ['du', 'dx_next'])
    return back, fwd


def backward_pass(a_all: ca.MX, b_all: ca.MX, cs: List[ca.MX], h_all: ca.MX, g_all: ca.MX,
                  h_n: ca.MX, g_n: ca.MX, horizon: int, nx: int = NX,
                  sparsities: Tuple[Optional[ca.Sparsity], Optional[ca.Sparsity]] = (None, None)
                  ) -> Tuple[ca.MX, ca.MX]:
    """Gains of the bound-free QP from its stage data: a_all (12 x 12N), b_all (12 x 6N), cs
    (N matrices C_k = [gap_k, E_k], 12 x 10), h_all (18 x 18N), g_all (18 x N), terminal h_n
    (12 x 12), g_n (12). Returns K (6 x 12N) and k (6 x 10N), horizontally stacked per stage:
    du_k = K_k dx_k + k_k [1; db]. Sizes for nx = 12 states (``nx``: this problem's)."""
    n = horizon
    back, _ = riccati_functions(nx, *sparsities)
    p_mat = h_n
    p_vec = ca.horzcat(g_n, ca.MX(nx, NZ_C - 1))
    gains: List[ca.MX] = [ca.MX()] * n
    ffs: List[ca.MX] = [ca.MX()] * n
    for k in reversed(range(n)):
        p_mat, p_vec, gains[k], ffs[k] = back(
            p_mat, p_vec, a_all[:, k * nx:(k + 1) * nx], b_all[:, k * NU:(k + 1) * NU], cs[k],
            h_all[:, k * (nx + NU):(k + 1) * (nx + NU)], g_all[:, k])
    return ca.densify(ca.horzcat(*gains)), ca.densify(ca.horzcat(*ffs))


def forward_pass(a_all: ca.MX, b_all: ca.MX, cs: List[ca.MX], gains: ca.MX, ffs: ca.MX,
                 zc: ca.MX, dx0: ca.MX, horizon: int, nx: int = NX,
                 sparsities: Tuple[Optional[ca.Sparsity], Optional[ca.Sparsity]] = (None, None)
                 ) -> ca.MX:
    """The step dw (QP layout [dx0, du0, ..., dx_N]) of the bound-free QP for the measured
    z_c = [1, db] (10) and dx0 (nx), from the backward pass's gains and feedforwards."""
    _, fwd = riccati_functions(nx, *sparsities)
    dx = dx0
    parts: List[ca.MX] = []
    for k in range(horizon):
        du, dx_next = fwd(dx, gains[:, k * nx:(k + 1) * nx], ffs[:, k * NZ_C:(k + 1) * NZ_C],
                          a_all[:, k * nx:(k + 1) * nx], b_all[:, k * NU:(k + 1) * NU], cs[k],
                          zc)
        parts += [dx, du]
        dx = dx_next
    parts.append(dx)
    return ca.vertcat(*parts)
