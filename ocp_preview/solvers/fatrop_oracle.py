"""Compiled library of the lifted preview NLP: fatrop's derivative oracle and the Newton engine.

The lifted NLP (``ocp_preview.problem.symbolic.lifted_nlp``) has variables w_1, x_1, ..., w_N, x_N
and constraints g_i = x_i - f(x_{i-1}, w_i), i.e. fatrop's ordering x_0, u_0, x_1, u_1, ..., x_N
with an empty x_0 (the initial state is a parameter): stage 0 holds u_0 = w_1, stage k = 1..N-1
holds (x_k, u_k = w_{k+1}), stage N holds x_N.

Instead of letting CasADi differentiate the whole problem, per-step SX functions return their
own derivative blocks (dynamics Jacobians, cost gradient, Lagrangian Hessian blocks). They are
mapped over the horizon inside MX functions carrying the names and signatures nlpsol asks its
oracle for (``nlp``, ``nlp_f``, ``nlp_g``, ``nlp_grad_f``, ``nlp_jac_g``, ``nlp_hess_l``,
``nlp_grad``), together with a warm-state rollout (``warm_start_x``), KKT residuals
(``kkt_stationarity``, ``kkt_point``) and the Newton engine of :mod:`ocp_preview.solvers.riccati`
(``newton_step``, ``ipm_iteration``). All of them are generated into one C file, compiled with
gcc -O3 -march=native (portable -O3 if that fails) and cached in ``~/.cache/ocp-preview/`` (or
``$OCP_PREVIEW_CACHE``) under the SHA-256 of the code, the flags, the CasADi version and the CPU,
so a clean machine builds on first use. The stage code is N-independent (maps), but the sparsity
patterns and index tables of the whole-horizon Jacobian, Hessian and block reversals are not:
about 21 kB of C per step (measured: 1.3 MB at N = 50, 3.4 MB at 150, 11 MB at 500), built in
7-8 s at N <= 150, 34 s at N = 400 and 117 s at N = 1000 on 2 shared cores; N = 5000 took over
240 s and 1 GB. Hence ``MAX_COMPILED_N`` (the fast solver refuses longer horizons, naming N),
and a build announces itself and its duration on stderr.
Without a working C compiler :func:`oracle_library` reports why and the caller falls back to
the interpreted SX problem.

The stage cost must not couple w_i and x_i in its Hessian (fatrop's stage blocks pair x_k with
w_{k+1}); Eq. 13 is separable in that sense and the build checks it structurally.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from ocp_preview.errors import SolverError
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.symbolic import NP_STAGE, NW, NX, global_size, split_lifted, stage_functions, state_size
from ocp_preview.solvers.codegen import BuildError, cached_library, compiler
from ocp_preview.solvers.riccati import ipm_iteration_function, newton_functions

MAX_COMPILED_N = 1000  # longest horizon the fast solver builds (compile time grows with N, module docstring)


def fatrop_structure(n_steps: int, nx: int = NX) -> dict[str, object]:
    """fatrop's manual structure of the lifted NLP: N stages, nx, nu, ng per stage (``nx`` states
    per step, :func:`~ocp_preview.problem.symbolic.state_size`)."""
    return {"structure_detection": "manual", "N": n_steps,
            "nx": [0] + [nx] * n_steps, "nu": [NW] * n_steps + [0], "ng": [0] * (n_steps + 1)}


@lru_cache(maxsize=4)
def step_functions(fec_mode: FecMode) -> dict[str, ca.Function]:
    """Per-step SX functions of (x_prev, w, x, lam, p_stage, p_global, sigma) and their blocks."""
    dyn, cost = stage_functions(FecMode(fec_mode))
    nx = state_size(fec_mode)
    xp = ca.SX.sym("x_prev", nx)
    w = ca.SX.sym("w", NW)
    x = ca.SX.sym("x", nx)
    lam = ca.SX.sym("lam", nx)
    ps = ca.SX.sym("p_stage", NP_STAGE)
    pg = ca.SX.sym("p_global", global_size(fec_mode))
    sigma = ca.SX.sym("sigma")
    fx = dyn(xp, w, ps, pg)
    l_i = cost(x, w, ps, pg)[0]
    g = x - fx
    a_mat = ca.jacobian(fx, xp)
    b_mat = ca.jacobian(fx, w)
    dl_dw = ca.gradient(l_i, w)
    dl_dx = ca.gradient(l_i, x)
    if ca.jacobian(dl_dw, x).nnz() != 0:
        raise SolverError("the stage cost couples w_i and x_i; the fatrop stage structure cannot hold it")
    lf = ca.dot(lam, fx)
    dlf_dw = ca.gradient(lf, w)
    d = ca.densify
    h_ww = sigma * ca.jacobian(dl_dw, w) - ca.jacobian(dlf_dw, w)
    h_wxp = -ca.jacobian(dlf_dw, xp)
    h_xpxp = -ca.jacobian(ca.gradient(lf, xp), xp)
    h_xx = sigma * ca.jacobian(dl_dx, x)
    base = [xp, w, x, ps, pg]
    names = ["x_prev", "w", "x", "p_stage", "p_global"]
    return {
        "cost": ca.Function("step_cost", [x, w, ps, pg], [l_i]),
        "g": ca.Function("step_g", base, [g], names, ["g"]),
        "grad": ca.Function("step_grad", [x, w, ps, pg], [d(dl_dw), d(dl_dx)]),
        "jac": ca.Function("step_jac", base, [g, d(-a_mat), d(-b_mat)], names, ["g", "neg_a", "neg_b"]),
        "lgrad": ca.Function(
            "step_lgrad", [*base, lam],
            [d(dl_dw - ca.mtimes(b_mat.T, lam)), d(-ca.mtimes(a_mat.T, lam)), d(dl_dx + lam)],
            [*names, "lam"], ["gw", "gxp", "gx"]),
        "hess": ca.Function(
            "step_hess", [*base, lam, sigma],
            [d(sigma * dl_dw - ca.mtimes(b_mat.T, lam)), d(-ca.mtimes(a_mat.T, lam)),
             d(sigma * dl_dx + lam), d(h_ww), d(h_wxp), d(h_xpxp), d(h_xx)],
            [*names, "lam", "sigma"], ["gw", "gxp", "gx", "h_ww", "h_wxp", "h_xpxp", "h_xx"]),
    }


def _csc(n_rows: int, n_cols: int, rows: np.ndarray, cols: np.ndarray, src: np.ndarray
         ) -> tuple[ca.Sparsity, np.ndarray]:
    """Sparsity of the triplets (rows, cols) and the source index of each nonzero in CCS order."""
    order = np.lexsort((rows, cols))
    rows, cols, src = rows[order], cols[order], src[order]
    colind = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=n_cols))])
    return ca.Sparsity(n_rows, n_cols, colind.tolist(), rows.tolist()), src


def _block(r0: np.ndarray, c0: np.ndarray, n_r: int, n_c: int, src0: np.ndarray, ld: int
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triplets of dense column-major blocks at (r0[k], c0[k]) read from src0[k] + c ld + r."""
    rr, cc = np.meshgrid(np.arange(n_r), np.arange(n_c), indexing="ij")
    rows = (r0[:, None, None] + rr[None]).ravel()
    cols = (c0[:, None, None] + cc[None]).ravel()
    src = (src0[:, None, None] + cc[None] * ld + rr[None]).ravel()
    return rows, cols, src


def jacobian_pattern(n: int, nx: int = NX) -> tuple[ca.Sparsity, np.ndarray]:
    """Pattern of d g / d vars (NX N x (NX + NW) N) and indices into [vec(-A_all); vec(-B_all); 1]."""
    k = np.arange(n)
    nz = NW + nx
    parts = [
        _block(nx * k[1:], nz * (k[1:] - 1) + NW, nx, nx, nx * nx * k[1:], nx),  # -A_i on x_{i-1}
        _block(nx * k, nz * k, nx, NW, nx * nx * n + nx * NW * k, nx),  # -B_i on w_i
    ]
    eye_r = (nx * k[:, None] + np.arange(nx)[None]).ravel()
    eye_c = (nz * k[:, None] + NW + np.arange(nx)[None]).ravel()
    parts.append((eye_r, eye_c, np.full(eye_r.size, nx * nx * n + nx * NW * n)))
    rows, cols, src = (np.concatenate(z) for z in zip(*parts, strict=True))
    return _csc(nx * n, nz * n, rows, cols, src)


def hessian_pattern(n: int, nx: int = NX) -> tuple[ca.Sparsity, np.ndarray]:
    """Full symmetric pattern of the Lagrangian Hessian ((NX + NW) N square), indices into
    [vec(H_ww_all); vec(H_xx_total_all); vec(H_wxp_all)]."""
    k = np.arange(n)
    nz = NW + nx
    o_xx = NW * NW * n
    o_wx = o_xx + nx * nx * n
    parts = [
        _block(nz * k, nz * k, NW, NW, NW * NW * k, NW),  # (w_i, w_i)
        _block(nz * k + NW, nz * k + NW, nx, nx, o_xx + nx * nx * k, nx),  # (x_i, x_i)
    ]
    # (w_{i+1}, x_i) = H_wxp of step i+1 (4 x 15, column-major, leading dimension 4), and its transpose.
    r, c, s = _block(nz * k[1:], nz * (k[1:] - 1) + NW, NW, nx, o_wx + NW * nx * k[1:], NW)
    parts += [(r, c, s), (c, r, s)]
    rows, cols, src = (np.concatenate(z) for z in zip(*parts, strict=True))
    return _csc(nz * n, nz * n, rows, cols, src)


def nlp_functions(n_steps: int, fec_mode: FecMode) -> list[ca.Function]:
    """The MX oracle functions nlpsol (fatrop) looks up, plus ``warm_start_x``."""
    n = n_steps
    sf = step_functions(FecMode(fec_mode))
    nx = state_size(fec_mode)
    nz = NW + nx
    v = ca.MX.sym("x", nz * n)
    p = ca.MX.sym("p", global_size(fec_mode) + NP_STAGE * n)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", nx * n)
    sp = split_lifted(v, p, n, lam_g)
    ws, xs, xp, x0, lam, ps, pg = sp.ws, sp.xs, sp.xp, sp.x0, sp.lam, sp.ps, sp.pg

    f = ca.sum2(sf["cost"].map(n)(xs, ws, ps, pg))
    g = ca.vec(sf["g"].map(n)(xp, ws, xs, ps, pg))
    gw, gx = sf["grad"].map(n)(xs, ws, ps, pg)
    grad_f = ca.vec(ca.vertcat(gw, gx))

    g_j, neg_a, neg_b = sf["jac"].map(n)(xp, ws, xs, ps, pg)
    jsp, jsrc = jacobian_pattern(n, nx)
    jac = ca.MX(jsp, ca.vertcat(ca.vec(neg_a), ca.vec(neg_b), ca.MX(1.0))[jsrc.tolist()])

    lw, lxp, lx, h_ww, h_wxp, h_xpxp, h_xx = sf["hess"].map(n)(xp, ws, xs, ps, pg, lam, lam_f)
    zeros = ca.MX.zeros(nx, nx)
    zeros1 = ca.MX.zeros(nx, 1)
    h_xx_tot = h_xx + (ca.horzcat(h_xpxp[:, nx:], zeros) if n > 1 else zeros)
    grad_l = ca.vec(ca.vertcat(lw, lx + (ca.horzcat(lxp[:, 1:], zeros1) if n > 1 else zeros1)))
    hsp, hsrc = hessian_pattern(n, nx)
    hess = ca.MX(hsp, ca.vertcat(ca.vec(h_ww), ca.vec(h_xx_tot), ca.vec(h_wxp))[hsrc.tolist()])

    gamma = lam_f * f + ca.dot(lam_g, g)
    grad_p = ca.gradient(gamma, p)  # only for nlpsol's lam_p (rarely needed; exact)

    # Stationarity of the Lagrangian with bound multipliers: grad f + J' lam_g + lam_x.
    lam_x = ca.MX.sym("lam_x", nz * n)
    sw, sxp, sx = sf["lgrad"].map(n)(xp, ws, xs, ps, pg, lam)
    stat = ca.vec(ca.vertcat(sw, sx + (ca.horzcat(sxp[:, 1:], zeros1) if n > 1 else zeros1))) + lam_x

    w_in = ca.MX.sym("w", NW, n)
    dyn, _ = stage_functions(FecMode(fec_mode))
    x_roll = dyn.mapaccum("rollout", n)(x0, w_in, ps, pg)
    xp_, ip = ["x", "p"], ["x", "p", "lam_f", "lam_g"]
    kkt_point = ca.Function("kkt_point", [v, p, lam_g, lam_x],
                            [ca.norm_inf(g), ca.norm_inf(stat), ca.norm_inf(grad_f)],
                            ["x", "p", "lam_g", "lam_x"], ["g_inf", "stationarity_inf", "grad_f_inf"])
    newton = newton_functions(n, fec_mode) if n >= 2 else []
    if newton:
        newton.append(ipm_iteration_function(n, fec_mode, newton[0], kkt_point))
    return [
        ca.Function("nlp", [v, p], [f, g], xp_, ["f", "g"]),
        ca.Function("nlp_f", [v, p], [f], xp_, ["f"]),
        ca.Function("nlp_g", [v, p], [g], xp_, ["g"]),
        ca.Function("nlp_grad_f", [v, p], [grad_f], xp_, ["grad_f_x"]),
        ca.Function("nlp_jac_g", [v, p], [g_j_vec := ca.vec(g_j), jac], xp_, ["g", "jac_g_x"]),
        ca.Function("nlp_hess_l", [v, p, lam_f, lam_g], [grad_l, hess], ip,
                    ["grad_gamma_x", "hess_gamma_x_x"]),
        ca.Function("nlp_grad", [v, p, lam_f, lam_g], [f, g_j_vec, grad_l, grad_p], ip,
                    ["f", "g", "grad_gamma_x", "grad_gamma_p"]),
        ca.Function("kkt_stationarity", [v, p, lam_g, lam_x], [stat, ca.norm_inf(grad_f)],
                    ["x", "p", "lam_g", "lam_x"], ["stationarity", "grad_f_norm_inf"]),
        kkt_point,
        ca.Function("warm_start_x", [w_in, p], [ca.vec(ca.vertcat(w_in, x_roll))], ["w", "p"], ["x"]),
        *newton,
    ]


@dataclass(frozen=True)
class OracleLibrary:
    """Where the oracle of one (N, fec_mode) lives.

    path: compiled shared library (None if it could not be built); functions: the MX oracle
    functions (interpreted twins, always available); note: how it was obtained, or why compiling
    failed; build_time_s: time spent generating and compiling (0 for a cache hit).
    """

    n_steps: int
    fec_mode: FecMode
    path: Path | None
    functions: dict[str, ca.Function]
    note: str
    build_time_s: float

    @property
    def compiled(self) -> bool:
        return self.path is not None

    def function(self, name: str) -> ca.Function:
        """A compiled oracle function by name (its interpreted twin when not compiled)."""
        if self.path is None:
            return self.functions[name]
        return ca.external(name, str(self.path))


@lru_cache(maxsize=16)
def oracle_library(n_steps: int, fec_mode: FecMode, compile_code: bool = True) -> OracleLibrary:
    """Generate, compile (once per code hash) and locate the oracle of (n_steps, fec_mode)."""
    import time

    fec_mode = FecMode(fec_mode)
    t0 = time.perf_counter()
    fns = nlp_functions(n_steps, fec_mode)
    by_name = {f.name(): f for f in fns}
    if not compile_code:
        return OracleLibrary(n_steps, fec_mode, None, by_name, "interpreted (compile_code=False)", 0.0)
    cc = compiler()
    if cc is None:
        return OracleLibrary(n_steps, fec_mode, None, by_name, "interpreted: no C compiler (gcc) found", 0.0)
    stem = f"preview_oracle_{fec_mode.name.lower()}_{n_steps}"

    def announce(target: Path) -> None:
        print(f"ocp-preview: compiling the fast solver for N = {n_steps} ({fec_mode.value}; once, cached in "
              f"{target.parent}) ...", file=sys.stderr, flush=True)

    try:
        build = cached_library(stem, fns, cc, announce)
    except BuildError as exc:
        return OracleLibrary(n_steps, fec_mode, None, by_name, f"interpreted: {exc}", 0.0)
    except OSError as exc:
        return OracleLibrary(n_steps, fec_mode, None, by_name, f"interpreted: build failed: {exc}", 0.0)
    if not build.built:
        return OracleLibrary(n_steps, fec_mode, build.path, by_name, f"compiled (cached {build.path})", 0.0)
    build_s = time.perf_counter() - t0
    print(f"ocp-preview: fast solver for N = {n_steps} compiled in {build_s:.1f} s", file=sys.stderr, flush=True)
    return OracleLibrary(n_steps, fec_mode, build.path, by_name, f"compiled (built {build.path})", build_s)
