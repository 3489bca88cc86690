"""The OCP as CasADi functions and their generated, compiled C (ROS-free).

:class:`Problem` builds the preparation (QP blocks and the bound-free Riccati recursion), the
rollout (the feedback phase of a tick whose bounds do not bind) and the HPIPM feedback QP;
:func:`build_compiled` generates C for them, completes the HPIPM options CasADi 3.8.2 leaves
uninitialized (:func:`patch_hpipm_source`), compiles (cached by source hash) and loads them;
:class:`Buffered` evaluates them on preallocated arrays. Used by
:class:`headneck_mpc.solver.RtiController` and :class:`headneck_mpc.converged.
ConvergedController`.
"""

import os
from pathlib import Path
from typing import Dict, Optional, Tuple

import casadi as ca
import numpy as np

from headneck_common.conventions import N_PERTURBATION, N_STATE
from headneck_plant.codegen import compile_functions, DEFAULT_CFLAGS, load_compiled
from headneck_plant.dynamics import Dynamics
from headneck_mpc.ocp import (
    activation_sensitivities, gravity_torque, lsq_functions, lsq_qp_blocks, MpcSettings, NB, NU,
    NX, NY, NYN, OcpLayout, rk4_sensitivities)
from headneck_mpc.riccati import backward_pass, forward_pass, NZ_C

HPIPM_MODE = 'speed_abs'
"""The only HPIPM mode that worked in generated code with CasADi 3.8.2 (``speed`` and
``balance`` reported spurious failures; HPIPM_ARG_MISSING below gives the cause)."""

PREPARE_MATH_FLAGS = ('-fno-math-errno', '-fno-trapping-math', '-fassociative-math',
                      '-fno-signed-zeros', '-freciprocal-math')
"""Extra C flags of the preparation library (model, sensitivities, Riccati): the parts of
-ffast-math that let the compiler reassociate and turn divisions into multiplications (the
Cholesky factors divide by their diagonal), but not -ffinite-math-only (NaN and inf keep their
meaning) and not -ffast-math itself, whose link step adds crtfastmath.o to a shared library
(GCC 12), which switches the whole process to flush-to-zero when it is loaded. Measured
(in-process, interleaved A/B of the same generated code): 318 us instead of 383 us per
preparation; results differ by round-off (5e-14)."""


class SolverBuildError(RuntimeError):
    """Building or compiling the controller failed (message carries the cause)."""


def _casadi_dirs() -> Tuple[str, str]:
    root = os.path.dirname(ca.__file__)
    return os.path.join(root, 'include'), root


class Problem:
    """The OCP as CasADi functions, sparsities and index layout (shared by both controllers).

    ``prepare(w, bbar, rpy, wy, wyn, tref) -> (H, g, A, gaps, E, K, k)``: the QP data at the
    linearization point w (n_w) with base inputs bbar (9 x N), trunk rpy (3), LSQ weights and
    the torque-reference gain tref (1: u_ref = gravity_torque(rpy), 0: u_ref = 0; see
    headneck_mpc.ocp), plus the backward Riccati pass of the same QP without its bounds
    (headneck_mpc.riccati): gains K (6 x 12 N; N m per rad and per rad/s) and feedforwards
    k (6 x 10 N), du_k = K_k dx_k + k_k [1; db].
    ``rollout(A, gaps, E, K, k, x, d, w, b_prep, lbw, ubw) -> (w_new, violation,
    finite_check, b)``: the whole feedback phase of a tick whose bounds do not bind. The base
    input b of the measured plant state x (24) and perturbation d (6), db = b - b_prep (one
    base-input change over the whole horizon, b_prep: the preparation's), dx0 = x[:12] - w[:12],
    the bound-free QP's solution added to w, its largest bound violation
    max(lbw - w_new, w_new - ubw) (<= 0: feasible; fmax skips NaN) and a sum that is
    non-finite when an input or the solution is.
    ``feedback(H, g, A, gaps, E, db, lbw, ubw) -> (dw, lam_x, lam_a, cost)``: the QP solved by
    HPIPM, gaps corrected by E_k db_k, bounds lbw <= dw <= ubw.

    With a muscle activation time constant in ``settings.timing`` the stage state is
    z = [q, qd, a] (``nx`` = 18, :func:`headneck_mpc.ocp.activation_sensitivities`), the
    control the neural command, the preparation has a last input ``alpha`` (the activation
    factor per tick, 1 - exp(-dt / tau_act)) and the rollout's x has 30 entries: the plant state
    (24), then the activation a (6, N m); sizes above are for ``nx`` = 12.
    """

    def __init__(self, settings: MpcSettings, dynamics: Dynamics) -> None:
        self.settings = settings
        self.dynamics = dynamics
        n = settings.horizon
        self.n_act = NU if settings.timing.activation > 0.0 else 0
        """Activation states per stage (6 with a muscle activation time constant, else 0)."""
        self.nx = nx = NX + self.n_act
        nxu = nx + NU
        self.layout = OcpLayout(n, nx)
        # Expanded to SX: the chain products through the RK4 stages become straight-line code
        # that skips the structural zeros (perf: 40 % of the MX version's preparation was
        # CasADi's generic sparse mtimes).
        self.step_sens = rk4_sensitivities(dynamics, settings.dt, settings.substeps).expand()
        self.sparsities = (None, None)
        """Structural sparsity of the stage A and B the Riccati recursion exploits (the
        activation blocks; None: dense, the model without activation)."""
        if self.n_act:
            self.step_sens = activation_sensitivities(self.step_sens)
            self.sparsities = (self.step_sens.sparsity_out(1), self.step_sens.sparsity_out(2))
        self.stage_lsq, self.terminal_lsq = lsq_functions(nx)
        self.stage_qp, self.terminal_qp = lsq_qp_blocks(self.stage_lsq, self.terminal_lsq, nx)
        self.gravity_torque = gravity_torque(dynamics)
        self.base_input_map = dynamics.base_input.map(n)
        parallel = 'openmp' if settings.prepare_openmp else 'serial'

        w = ca.MX.sym('w', self.layout.n_w)
        bbar = ca.MX.sym('bbar', NB, n)
        rpy = ca.MX.sym('rpy', 3)
        wy = ca.MX.sym('wy', NY)
        wyn = ca.MX.sym('wyn', NYN)
        tref = ca.MX.sym('tref')
        alpha_in = [ca.MX.sym('alpha')] if self.n_act else []
        u_ref = tref * self.gravity_torque(rpy)
        stages = ca.reshape(w[:n * nxu], nxu, n)
        xs, us, x_last = stages[:nx, :], stages[nx:, :], w[n * nxu:]
        xnext, a_all, b_all, e_all = self.step_sens.map(n, parallel)(xs, us, bbar, *alpha_in)
        gaps_m = xnext - ca.horzcat(xs[:, 1:], x_last)
        gaps = ca.vec(gaps_m)
        stage_qp = self.stage_qp.map(n, 'serial')
        h_all, g_all = stage_qp(xs, us, ca.repmat(rpy, 1, n), ca.repmat(u_ref, 1, n), wy)
        h_n, g_n = self.terminal_qp(x_last, rpy, wyn)
        h_blocks = [h_all[:, k * nxu:(k + 1) * nxu] for k in range(n)] + [h_n]
        hess = ca.diagcat(*h_blocks)
        grad = ca.vertcat(ca.vec(g_all), g_n)
        minus_i = ca.MX(-ca.DM.eye(nx))
        a_rows = []
        for k in range(n):
            row = [ca.MX(nx, k * nxu), a_all[:, k * nx:(k + 1) * nx],
                   b_all[:, k * NU:(k + 1) * NU], minus_i,
                   ca.MX(nx, self.layout.n_w - (k + 1) * nxu - nx)]
            a_rows.append(ca.horzcat(*row))
        amat = ca.vertcat(*a_rows)
        self.h_sparsity = hess.sparsity()
        self.a_sparsity = amat.sparsity()
        cs = [ca.horzcat(gaps_m[:, k], e_all[:, k * NB:(k + 1) * NB]) for k in range(n)]
        k_mat, kff = backward_pass(a_all, b_all, cs, h_all, g_all, h_n, g_n, n, nx,
                                   self.sparsities)
        self.prepare = ca.Function(
            'mpc_prepare', [w, bbar, rpy, wy, wyn, tref, *alpha_in],
            [hess, grad, amat, gaps, ca.densify(e_all) if self.n_act else e_all, k_mat, kff],
            ['w', 'bbar', 'rpy', 'wy', 'wyn', 'tref', *(['alpha'] if self.n_act else [])],
            ['H', 'g', 'A', 'gaps', 'E', 'K', 'k'])
        self.rollout = self._rollout_function()

        h_in = ca.MX.sym('H', self.h_sparsity)
        a_in = ca.MX.sym('A', self.a_sparsity)
        g_in = ca.MX.sym('g', self.layout.n_w)
        gaps_in = ca.MX.sym('gaps', nx * n)
        e_in = ca.MX.sym('E', nx, NB * n)
        db = ca.MX.sym('db', NB, n)
        lbw = ca.MX.sym('lbw', self.layout.n_w)
        ubw = ca.MX.sym('ubw', self.layout.n_w)
        corr = ca.vertcat(*[e_in[:, k * NB:(k + 1) * NB] @ db[:, k] for k in range(n)])
        rhs = -(gaps_in + corr)
        self.qp = ca.conic('mpc_qp', 'hpipm', {'h': self.h_sparsity, 'a': self.a_sparsity},
                           self.qp_options())
        sol = self.qp(h=h_in, g=g_in, a=a_in, lba=rhs, uba=rhs, lbx=lbw, ubx=ubw)
        # Every HPIPM output is used: CasADi 3.8.2 crashed otherwise (see HPIPM_MODE).
        self.feedback = ca.Function(
            'mpc_feedback', [h_in, g_in, a_in, gaps_in, e_in, db, lbw, ubw],
            [sol['x'], sol['lam_x'], sol['lam_a'], sol['cost']],
            ['H', 'g', 'A', 'gaps', 'E', 'db', 'lbw', 'ubw'], ['dw', 'lam_x', 'lam_a', 'cost'])

    def _rollout_function(self) -> ca.Function:
        n, nx = self.settings.horizon, self.nx
        nxu = nx + NU
        a_in = ca.MX.sym('A', self.a_sparsity)
        gaps_in = ca.MX.sym('gaps', nx * n)
        e_in = ca.MX.sym('E', nx, NB * n)
        k_in = ca.MX.sym('K', NU, nx * n)
        kff_in = ca.MX.sym('k', NU, NZ_C * n)
        x = ca.MX.sym('x', N_STATE + self.n_act)
        d = ca.MX.sym('d', N_PERTURBATION)
        w = ca.MX.sym('w', self.layout.n_w)
        b_prep = ca.MX.sym('b_prep', NB)
        lbw = ca.MX.sym('lbw', self.layout.n_w)
        ubw = ca.MX.sym('ubw', self.layout.n_w)
        b = self.dynamics.base_input(x[:N_STATE], d)
        zc = ca.vertcat(1.0, b - b_prep)
        z0 = ca.vertcat(x[:NX], x[N_STATE:]) if self.n_act else x[:NX]
        dx0 = z0 - w[:nx]
        a_blocks = [a_in[k * nx:(k + 1) * nx, k * nxu:k * nxu + nx] for k in range(n)]
        b_blocks = [a_in[k * nx:(k + 1) * nx, k * nxu + nx:(k + 1) * nxu] for k in range(n)]
        cs = [ca.horzcat(gaps_in[k * nx:(k + 1) * nx], e_in[:, k * NB:(k + 1) * NB])
              for k in range(n)]
        dw = forward_pass(ca.horzcat(*a_blocks), ca.horzcat(*b_blocks), cs, k_in, kff_in, zc,
                          dx0, n, nx, self.sparsities)
        w_new = w + dw
        violation = ca.mmax(ca.vertcat(lbw - w_new, w_new - ubw))
        # fmax ignores NaN (and CasADi folds 0 * y): the sum is non-finite when an input or
        # the solution is
        finite_check = ca.sum1(dw) + ca.sum1(x) + ca.sum1(d)
        return ca.Function(
            'mpc_rollout', [a_in, gaps_in, e_in, k_in, kff_in, x, d, w, b_prep, lbw, ubw],
            [w_new, violation, finite_check, b],
            ['A', 'gaps', 'E', 'K', 'k', 'x', 'd', 'w', 'b_prep', 'lbw', 'ubw'],
            ['w_new', 'violation', 'finite_check', 'b'])

    def qp_options(self) -> dict:
        """HPIPM options: structure given explicitly, mode speed_abs, settings' tolerance."""
        s = self.settings
        n = s.horizon
        tol = s.qp_tol
        return {
            'N': n, 'nx': [self.nx] * (n + 1), 'nu': [NU] * n + [0], 'ng': [0] * (n + 1),
            'error_on_fail': True,
            'hpipm': {'mode': HPIPM_MODE, 'iter_max': s.qp_iter_max, 'mu0': s.qp_mu0,
                      'res_g_max': tol,
                      'res_b_max': tol, 'res_d_max': tol, 'res_m_max': tol},
        }


HPIPM_ARG_MARKER = '  p.hpipm_options.memsize = 0;\n'
"""Last line CasADi 3.8.2 writes when it serializes the HPIPM options into generated code."""

HPIPM_ARG_MISSING = (
    '  p.hpipm_options.dual_gap_max = 1e15;\n'
    '  p.hpipm_options.lam0_min = 1e-9;\n'
    '  p.hpipm_options.t0_min = 1e-9;\n'
    '  p.hpipm_options.t0_init = 2;\n'
    '  p.hpipm_options.update_fact_exit = 0;\n')
"""Fields of HPIPM's d_ocp_qp_ipm_arg that CasADi 3.8.2's code generator leaves uninitialized
(a stack struct: garbage, hence run-to-run random QP failures; this explains the "spurious
failures" a prototype saw with HPIPM's modes speed and balance in generated code). Values =
d_ocp_qp_ipm_arg_set_default(SPEED_ABS) of the wheel's libhpipm, printed by a C program against
its headers, except update_fact_exit = 0 (ours: the factorization on exit is never used; saves
one Riccati)."""


HPIPM_ITER_MARKER = '    d_ocp_qp_ipm_get_iter(&workspace, &d->iter_count);\n'
HPIPM_STATS_GLOBALS = 'headneck_hpipm_iter', 'headneck_hpipm_status'
"""Exported ints of the feedback library: iterations and HPIPM status of the last QP (the
generated solver keeps them in a private struct; the patch copies them out)."""


def patch_hpipm_source(source: str) -> str:
    """Complete the HPIPM options and export the last iteration count and status."""
    if source.count(HPIPM_ARG_MARKER) != 1 or source.count(HPIPM_ITER_MARKER) != 1:
        raise SolverBuildError('generated HPIPM code has an unexpected layout (CasADi version '
                               'changed?): cannot initialize the HPIPM options')
    it, status = HPIPM_STATS_GLOBALS
    source = source.replace(HPIPM_ARG_MARKER, HPIPM_ARG_MARKER + HPIPM_ARG_MISSING)
    source = source.replace(
        HPIPM_ITER_MARKER, HPIPM_ITER_MARKER + f'    {it} = d->iter_count;\n'
        f'    d_ocp_qp_ipm_get_status(&workspace, &{status});\n')
    return f'int {it} = -1;\nint {status} = -1;\n' + source


def build_compiled(problem: Problem) -> Tuple[ca.Function, ca.Function, ca.Function, Path]:
    """Generate C for prepare, rollout and feedback, compile (cached by source hash), load
    them; also returns the feedback library path (for its exported HPIPM statistics).

    The feedback library links the casadi wheel's libhpipm and libblasfeo (rpath set, so no
    LD_LIBRARY_PATH); its generated HPIPM options are completed by :func:`patch_hpipm_source`.
    """
    inc, libdir = _casadi_dirs()
    if not Path(libdir, 'libhpipm.so').is_file():
        raise SolverBuildError(f'{libdir}: libhpipm.so not found in the casadi wheel')
    extra = [f'-I{inc}', f'-L{libdir}', '-lhpipm', '-lblasfeo', f'-Wl,-rpath,{libdir}', '-lm']
    omp = ['-fopenmp'] if problem.settings.prepare_openmp else []
    # Two libraries: QP settings changes do not recompile the (slow to compile) model.
    lib_p = compile_functions('headneck_mpc_prepare', [problem.prepare, problem.rollout],
                              cflags=(*DEFAULT_CFLAGS, *PREPARE_MATH_FLAGS, *omp),
                              extra_args=['-lm', *omp])
    lib_f = compile_functions('headneck_mpc_feedback', [problem.feedback],
                              cflags=DEFAULT_CFLAGS, extra_args=extra, patch=patch_hpipm_source)
    return (load_compiled(lib_p, 'mpc_prepare'), load_compiled(lib_p, 'mpc_rollout'),
            load_compiled(lib_f, 'mpc_feedback'), lib_f)


class Buffered:
    """A CasADi Function evaluated on preallocated numpy arrays (``Function.buffer``): no
    argument conversion per call. ``args``/``res`` are the arrays (nonzeros, column-major);
    write into them in place. Not thread-safe."""

    def __init__(self, function: ca.Function,
                 shared_args: Optional[Dict[int, np.ndarray]] = None) -> None:
        self.function = function
        self.buffer, self._eval = function.buffer()
        shared_args = shared_args or {}
        self.args = [shared_args.get(i, np.zeros(function.nnz_in(i)))
                     for i in range(function.n_in())]
        self.res = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        for i, a in enumerate(self.args):
            assert a.size == function.nnz_in(i) and a.flags.c_contiguous
            self.buffer.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self.buffer.set_res(i, memoryview(r))

    def __call__(self) -> int:
        """Evaluate; returns the function's return code (0 = success)."""
        self._eval()
        return int(self.buffer.ret())
