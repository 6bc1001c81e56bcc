"""The interior-point Riccati iteration with general stage inequalities h_i(x_i) >= 0.

The stage inequalities are Eqs. C1 (ZMP in the shrunk support polygon) and C3 (terminal DCM) of
:mod:`ocp_preview.problem.symbolic_constraints`, h_i = b_i - A_i q_i(x_i) with q = ZMP (Eq. 1) or
DCM (Eq. C2). They get slacks s_i >= 0 with the same log barrier as the gain bounds,
h_i(x_i) - s_i = 0, and multipliers y_i >= 0 (Lagrangian f + lam' g - y' (h - s) - mu sum log s).
Eliminating ds = J dx + h - s and y+ = mu / s - Sigma ds (Sigma = diag(y / s)) from the primal-dual
Newton system leaves the same structured quadratic subproblem with, per step,

    Hessian of x_i:  H_xx + sum_j y_j (-d2 h_j) + J' Sigma J,
    gradient of x_i: grad_x l - J' (mu / s - Sigma (h - s)),

which the unchanged Riccati recursion (:func:`ocp_preview.solvers.riccati.riccati_solve`) solves.
J' Sigma J is formed through the 2-vectors q (the ZMP and the DCM): J_h = -A dq/dx, so
J' Sigma J = dq/dx' (A' Sigma A) dq/dx, and the curvature term is d2 ((A' y) . q). Gains fixed by
equal bounds (C1, C2 with constraints) are pinned: a huge diagonal (1e20, so that the step the
Riccati recursion gives them, |J' lam| / 1e20, leaves no defect in the states) and no gradient in the step,
reset to their value after it, their bound multiplier absorbs their gradient.

Iterative refinement of the step (docs/solvers.md sections 4 and 12): with strongly active rows
(Sigma ~ 1e15) the condensed multipliers y+ carry the rounding of h - s and J dx times Sigma, a floor
of the stationarity far above tol. When the caller asks (``refine_above`` finite), the residual of the
uncondensed system at the step (gradient of the Lagrangian at the new multipliers plus its Hessian
times the step, and the linearised defects; the slack and complementarity rows hold by construction)
is solved again with the same factorisation (:func:`ocp_preview.solvers.riccati.riccati_resolve`,
matrix-vector products only), ds += J dx', y+ -= Sigma J dx' (no h - s term, so no new rounding);
up to REFINEMENT_ROUNDS rounds while the step's residual exceeds ``refine_above``, each kept only if
the residual drops.

Residuals of the new iterate (honest, with the new multipliers): primal = max(|g|_inf, |h - s|_inf),
stationarity = |grad f + J_g' lam_g + lam_x - J_h' y|_inf (fixed gains excluded),
complementarity = max over the gain bounds and the inequality rows of (distance x multiplier);
``violation`` = max(0, -h)_inf, the constraint violation of the new iterate itself.
"""

from __future__ import annotations

from dataclasses import fields
from functools import lru_cache

import casadi as ca

from ocp_preview.models.hand import FecMode
from ocp_preview.problem.constraints import N_ROWS, N_ZMP_ROWS, NP_CONSTRAINT_STAGE
from ocp_preview.problem.symbolic import (
    NP_STAGE,
    NW,
    _unpack_global,
    global_size,
    split_lifted,
    stage_functions,
    state_size,
)
from ocp_preview.solvers.riccati import (
    RiccatiFactor,
    _fraction_to_boundary,
    riccati_resolve,
    riccati_solve_factored,
    riccati_steps_for,
    riccati_vector_step,
)

PIN_HESSIAN = 1e20  # diagonal of a gain fixed by equal bounds in the Newton step
REFINEMENT_ROUNDS = 2  # iterative refinement rounds of the Newton step (docs/solvers.md section 4)


def _constraint_terms(x: ca.SX, ps: ca.SX, pc: ca.SX, pg: ca.SX, fec_mode: FecMode
                      ) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX, ca.SX, ca.SX, ca.SX]:
    """(h, zmp, dzmp/dx, dxi/dx, A_zmp, A_dcm, offsets) of one step (symbolic)."""
    _, cost = stage_functions(fec_mode)
    g = _unpack_global(pg, fec_mode)
    zmp = cost(x, ca.SX.zeros(NW), ps, pg)[1]  # Eq. 1
    omega = ca.sqrt(g["g"] / g["z"])  # Eq. C2
    xi = ca.vertcat(x[9] + x[10] / omega, x[12] + x[13] / omega)
    normals = ca.reshape(pc[: 2 * N_ROWS], 2, N_ROWS).T
    offsets = pc[2 * N_ROWS:]
    a_z, a_t = normals[:N_ZMP_ROWS, :], normals[N_ZMP_ROWS:, :]
    h = offsets - ca.vertcat(ca.mtimes(a_z, zmp), ca.mtimes(a_t, xi))
    return h, zmp, ca.jacobian(zmp, x), ca.jacobian(xi, x), a_z, a_t, offsets


@lru_cache(maxsize=4)
def constrained_stage_functions(fec_mode: FecMode) -> dict[str, ca.Function]:
    """Per-step SX functions: the Newton blocks with the barrier of the inequalities
    (``stage``, the outputs of ``newton_stage_function``), the slack step (``slack_step``) and the
    residual terms (``residual``)."""
    fec_mode = FecMode(fec_mode)
    dyn, cost = stage_functions(fec_mode)
    nx = state_size(fec_mode)
    n_global = global_size(fec_mode)
    xp = ca.SX.sym("x_prev", nx)
    w = ca.SX.sym("w", NW)
    x = ca.SX.sym("x", nx)
    lam = ca.SX.sym("lam", nx)
    ps = ca.SX.sym("p_stage", NP_STAGE)
    pg = ca.SX.sym("p_global", n_global)
    pc = ca.SX.sym("p_constraint", NP_CONSTRAINT_STAGE)
    s = ca.SX.sym("s", N_ROWS)
    y = ca.SX.sym("y", N_ROWS)
    mu = ca.SX.sym("mu")
    h, zmp, jz, jt, a_z, a_t, _ = _constraint_terms(x, ps, pc, pg, fec_mode)

    fx = dyn(xp, w, ps, pg)
    l_i = cost(x, w, ps, pg)[0]
    dl_dw = ca.gradient(l_i, w)
    dl_dx = ca.gradient(l_i, x)
    lf = ca.dot(lam, fx)
    dlf_dw = ca.gradient(lf, w)
    sig = y / s
    r = mu / s - sig * (h - s)
    # -J' r with J = -[A_z dzmp/dx; A_t dxi/dx]
    gx = dl_dx + ca.mtimes(jz.T, ca.mtimes(a_z.T, r[:N_ZMP_ROWS])) + ca.mtimes(jt.T, ca.mtimes(a_t.T, r[N_ZMP_ROWS:]))
    m_z = ca.mtimes(a_z.T, ca.mtimes(ca.diag(sig[:N_ZMP_ROWS]), a_z))  # A' Sigma A, 2 x 2
    m_t = ca.mtimes(a_t.T, ca.mtimes(ca.diag(sig[N_ZMP_ROWS:]), a_t))
    lam_zmp = ca.mtimes(a_z.T, y[:N_ZMP_ROWS])  # sum_j y_j (-d2 h_j) = d2 (A' y) . zmp (the DCM is linear)
    curvature, _ = ca.hessian(ca.dot(lam_zmp, zmp), x)
    h_xx = (ca.jacobian(dl_dx, x) + curvature + ca.mtimes(jz.T, ca.mtimes(m_z, jz))
            + ca.mtimes(jt.T, ca.mtimes(m_t, jt)))
    d = ca.densify
    stage = ca.Function(
        "constrained_newton_stage", [xp, w, x, lam, ps, pg, pc, s, y, mu],
        [x - fx, ca.jacobian(fx, xp), ca.jacobian(fx, w), d(dl_dw), d(gx),
         ca.jacobian(dl_dw, w) - ca.jacobian(dlf_dw, w), -ca.jacobian(dlf_dw, xp),
         -ca.jacobian(ca.gradient(lf, xp), xp), h_xx],
        ["x_prev", "w", "x", "lam", "p_stage", "p_global", "p_constraint", "s", "y", "mu"],
        ["g", "a", "b", "gw", "gx", "h_ww", "h_wxp", "h_xpxp", "h_xx"])
    dx = ca.SX.sym("dx", nx)
    ds = h + ca.mtimes(ca.jacobian(h, x), dx) - s
    dy = mu / s - y - sig * ds
    slack_step = ca.Function("slack_step", [x, dx, ps, pc, pg, s, y, mu], [ds, dy],
                             ["x", "dx", "p_stage", "p_constraint", "p_global", "s", "y", "mu"], ["ds", "dy"])
    # the inequality term of the stationarity of x_i: -J_h' y
    stat_x = ca.mtimes(jz.T, ca.mtimes(a_z.T, y[:N_ZMP_ROWS])) + ca.mtimes(jt.T, ca.mtimes(a_t.T, y[N_ZMP_ROWS:]))
    residual = ca.Function("constraint_residual", [x, ps, pc, pg], [h], ["x", "p_stage", "p_constraint", "p_global"],
                           ["h"])
    stationarity = ca.Function("constraint_stationarity", [x, ps, pc, pg, y], [d(stat_x)],
                               ["x", "p_stage", "p_constraint", "p_global", "y"], ["stat_x"])
    # Residual of the uncondensed Newton system of a step (dxp, dw, dx) with new multipliers
    # (lam_new, y_new): gradient of the stage Lagrangian at the new multipliers plus its Hessian at the
    # current ones times the step, the linearised defect, and J_h dx (iterative refinement).
    dxp = ca.SX.sym("dx_prev", nx)
    dw = ca.SX.sym("dw", NW)
    lam_new = ca.SX.sym("lam_new", nx)
    y_new = ca.SX.sym("y_new", N_ROWS)
    zs, dzs = ca.vertcat(xp, w, x), ca.vertcat(dxp, dw, dx)

    def lagrangian(lam_: ca.SX, y_: ca.SX) -> ca.SX:
        return l_i + ca.dot(lam_, x - fx) - ca.dot(y_, h)

    r = ca.gradient(lagrangian(lam_new, y_new), zs) + ca.jtimes(ca.gradient(lagrangian(lam, y), zs), zs, dzs)
    defect = x - fx + ca.jtimes(x - fx, zs, dzs)
    step_residual = ca.Function(
        "step_residual", [xp, w, x, dxp, dw, dx, lam, y, lam_new, y_new, ps, pg, pc],
        [d(r[:nx]), d(r[nx:nx + NW]), d(r[nx + NW:]), d(defect), d(ca.vertcat(dl_dw, dl_dx))],
        ["x_prev", "w", "x", "dx_prev", "dw", "dx", "lam", "y", "lam_new", "y_new", "p_stage", "p_global",
         "p_constraint"], ["r_xp", "r_w", "r_x", "defect", "grad_l"])
    row_step = ca.Function("row_step", [x, dx, ps, pc, pg], [d(ca.jtimes(h, x, dx))],
                           ["x", "dx", "p_stage", "p_constraint", "p_global"], ["jh_dx"])
    return {"stage": stage, "slack_step": slack_step, "residual": residual, "stationarity": stationarity,
            "step_residual": step_residual, "row_step": row_step}


@lru_cache(maxsize=4)
def _riccati(fec_mode: FecMode) -> tuple[ca.Function, ca.Function, ca.Function]:
    stage = constrained_stage_functions(FecMode(fec_mode))["stage"]
    backward, forward = riccati_steps_for(stage, with_factor=True)
    vector = riccati_vector_step(stage)
    if backward.sparsity_out(5) != vector.sparsity_in(6):
        raise RuntimeError("Cholesky factor sparsity of the backward pass and of the vector pass differ")
    return backward, forward, vector


def constrained_functions(n_steps: int, fec_mode: FecMode, kkt_stationarity: ca.Function,
                          tau: float = 0.995) -> list[ca.Function]:
    """``constrained_ipm_iteration`` and ``constraint_values`` for horizon ``n_steps`` (>= 2).

    ``constrained_ipm_iteration``(x, lam_g, z_l, z_u, s, y, p, p_c, lb, ub, fixed, mu, delta,
    refine_above) -> (x, lam_g, z_l, z_u, s, y, min_pivot, alpha_pr, alpha_du, primal_inf,
    stationarity_inf, grad_f_inf, compl_inf, violation, step_residual_unrefined, step_residual): one
    primal-dual iteration (gain bounds and stage inequalities), the residuals of the new iterate
    (module docstring); refine_above: refinement threshold on the step's residual (inf: none, and the
    two step residuals are NaN). z_l, z_u, lb, ub, fixed (1 where lb = ub): 2 x N
    for K_i, C_i; s, y: N_ROWS x N; p_c: NP_CONSTRAINT_STAGE x N. ``kkt_stationarity`` is the
    oracle's (x, p, lam_g, lam_x) -> (grad f + J' lam_g + lam_x, |grad f|_inf).

    ``constraint_values``(x, p, p_c) -> h (N_ROWS x N).
    """
    n = n_steps
    if n < 2:
        raise ValueError("the Riccati Newton step needs N >= 2")
    fec_mode = FecMode(fec_mode)
    fns = constrained_stage_functions(fec_mode)
    stage = fns["stage"]
    backward, forward, vector = _riccati(fec_mode)
    nx = state_size(fec_mode)
    nz = NW + nx
    n_global = global_size(fec_mode)
    v = ca.MX.sym("x", nz * n)
    lam_g = ca.MX.sym("lam_g", nx * n)
    zl = ca.MX.sym("z_l", 2, n)
    zu = ca.MX.sym("z_u", 2, n)
    s = ca.MX.sym("s", N_ROWS, n)
    y = ca.MX.sym("y", N_ROWS, n)
    p = ca.MX.sym("p", n_global + NP_STAGE * n)
    pc = ca.MX.sym("p_c", NP_CONSTRAINT_STAGE, n)
    lb = ca.MX.sym("lb", 2, n)
    ub = ca.MX.sym("ub", 2, n)
    fixed = ca.MX.sym("fixed", 2, n)
    mu = ca.MX.sym("mu")
    delta = ca.MX.sym("delta")
    refine_above = ca.MX.sym("refine_above")

    sp = split_lifted(v, p, n, lam_g)
    z, ws, xs, xp, lam, ps, pg = sp.z, sp.ws, sp.xs, sp.xp, sp.lam, sp.ps, sp.pg

    free = 1 - fixed
    sl = ca.if_else(fixed, 1.0, z[0:2, :] - lb)  # fixed gains: no barrier (placeholder distances)
    su = ca.if_else(fixed, 1.0, ub - z[0:2, :])
    dhess = ca.vertcat(ca.if_else(fixed, PIN_HESSIAN, zl / sl + zu / su), ca.MX.zeros(NW - 2, n))
    blocks = list(stage.map(n)(xp, ws, xs, lam, ps, pg, pc, s, y, mu))
    blocks[3] = blocks[3] * ca.vertcat(free, ca.MX.ones(NW - 2, n))  # no gradient on fixed gains
    dgrad = ca.vertcat(free * (-mu / sl + mu / su), ca.MX.zeros(NW - 2, n))
    dx, lam_qp, min_pivot, factor = riccati_solve_factored(n, stage, backward, forward, blocks, dgrad, dhess,
                                                           delta)
    dz = ca.reshape(dx, nz, n)
    dz = ca.vertcat(dz[0:2, :] * free, dz[2:, :])
    lam_qp = ca.reshape(lam_qp, nx, n)
    ds, dy = fns["slack_step"].map(n)(xs, dz[NW:, :], ps, pc, pg, s, y, mu)

    # Iterative refinement (module docstring): residual of the uncondensed system, correction by the
    # same factorisation, ds += J dx', dy -= Sigma J dx'; only when refine_above is finite (the caller's
    # choice), a round only while the step's residual exceeds refine_above, kept only if it drops.
    ctx = {"xp": xp, "ws": ws, "xs": xs, "lam": lam, "y": y, "sig": y / s, "ps": ps, "pg": pg, "pc": pc,
           "free": free, "dgrad": dgrad[0:2, :], "dhess": dhess[0:2, :], "delta": delta,
           "p_n": factor.p_n, "p_rev": factor.p_rev, "l_rev": factor.l_rev, "k_rev": factor.k_rev,
           "k_fw": factor.k_fw, "p_fw": factor.p_fw,
           "a": factor.a, "b": factor.b, "a_rev": factor.a_rev, "b_rev": factor.b_rev}
    refinement = _refinement(n, fns, vector, forward, ctx)
    dz, lam_qp, ds, dy, err_unrefined, err = refinement(refine_above < ca.inf, *ctx.values(), dz, lam_qp, ds, dy,
                                                        refine_above)
    dv = dz[0:2, :]
    dzl = free * (mu / sl - zl - zl / sl * dv)
    dzu = free * (mu / su - zu + zu / su * dv)
    a_pr = ca.fmin(ca.fmin(_fraction_to_boundary(ca.vec(sl), ca.vec(dv), tau),
                           _fraction_to_boundary(ca.vec(su), ca.vec(-dv), tau)),
                   _fraction_to_boundary(ca.vec(s), ca.vec(ds), tau))
    a_du = ca.fmin(ca.fmin(_fraction_to_boundary(ca.vec(zl + fixed), ca.vec(dzl), tau),
                           _fraction_to_boundary(ca.vec(zu + fixed), ca.vec(dzu), tau)),
                   _fraction_to_boundary(ca.vec(y), ca.vec(dy), tau))
    v_new = v + a_pr * ca.vec(dz)
    lam_new = lam + a_pr * (lam_qp - lam)
    zl_new = zl + a_du * dzl
    zu_new = zu + a_du * dzu
    s_new = s + a_pr * ds
    y_new = y + a_du * dy

    # residuals of the new iterate
    z_new = ca.reshape(v_new, nz, n)
    h_new = fns["residual"].map(n)(z_new[NW:, :], ps, pc, pg)
    stat_x = fns["stationarity"].map(n)(z_new[NW:, :], ps, pc, pg, y_new)
    lam_x = ca.vec(ca.vertcat(zu_new - zl_new, ca.MX.zeros(NW - 2, n), stat_x))
    stat, grad_f_inf = kkt_stationarity(v_new, p, ca.vec(lam_new), lam_x)
    stat = ca.reshape(stat, nz, n)
    stat_inf = ca.mmax(ca.fabs(ca.vertcat(stat[0:2, :] * free, stat[2:, :])))
    g_inf = kkt_point_defects(v_new, p, n, fec_mode)
    primal = ca.fmax(g_inf, ca.mmax(ca.fabs(h_new - s_new)))
    zn = z_new[0:2, :]
    compl = ca.fmax(ca.fmax(ca.mmax(free * ca.if_else(lb > -ca.inf, zl_new * (zn - lb), 0.0)),
                            ca.mmax(free * ca.if_else(ub < ca.inf, zu_new * (ub - zn), 0.0))),
                    ca.mmax(s_new * y_new))
    violation = ca.fmax(0.0, ca.mmax(-h_new))
    iteration = ca.Function(
        "constrained_ipm_iteration", [v, lam_g, zl, zu, s, y, p, pc, lb, ub, fixed, mu, delta, refine_above],
        [v_new, ca.vec(lam_new), zl_new, zu_new, s_new, y_new, min_pivot, a_pr, a_du, primal, stat_inf,
         grad_f_inf, compl, violation, err_unrefined, err],
        ["x", "lam_g", "z_l", "z_u", "s", "y", "p", "p_c", "lb", "ub", "fixed", "mu", "delta", "refine_above"],
        ["x_next", "lam_g_next", "z_l_next", "z_u_next", "s_next", "y_next", "min_pivot", "alpha_pr",
         "alpha_du", "primal_inf", "stationarity_inf", "grad_f_inf", "compl_inf", "violation",
         "step_residual_unrefined", "step_residual"])
    values = ca.Function("constraint_values", [v, p, pc], [fns["residual"].map(n)(xs, ps, pc, pg)],
                         ["x", "p", "p_c"], ["h"])
    return [iteration, values]


def _step_residual(n: int, fns: dict[str, ca.Function], ctx: dict[str, ca.MX], dz: ca.MX, lam_new: ca.MX,
                   dy: ca.MX) -> list[ca.MX]:
    """(r_w, r_x, defect, err): residual of the uncondensed Newton system at the step (dz, lam_new,
    y + dy): the w and x rows of its stationarity (with the gain-bound multipliers of the step and the
    regularisation delta, fixed gains excluded), the linearised defects, and err = max(|defect|_inf,
    |r|_inf / max(1, |grad f|_inf)) (the KKT residual's scaling)."""
    nx = ctx["xs"].size1()
    zeros_x = ca.MX.zeros(nx, 1)
    dxs = dz[NW:, :]
    free, delta = ctx["free"], ctx["delta"]
    r_xp, r_w, r_x, defect, grad_l = fns["step_residual"].map(n)(
        ctx["xp"], ctx["ws"], ctx["xs"], ca.horzcat(zeros_x, dxs[:, : n - 1]), dz[:NW, :], dxs, ctx["lam"],
        ctx["y"], lam_new, ctx["y"] + dy, ctx["ps"], ctx["pg"], ctx["pc"])
    bound = ctx["dgrad"] + free * ctx["dhess"] * dz[0:2, :]  # z_u+ - z_l+ of the free gains
    r_w = ca.vertcat(free * (r_w[0:2, :] + bound), r_w[2:, :]) + delta * dz[:NW, :]
    r_x = r_x + ca.horzcat(r_xp[:, 1:], zeros_x) + delta * dxs
    scale = ca.fmax(1.0, ca.mmax(ca.fabs(grad_l)))
    err = ca.fmax(ca.mmax(ca.fabs(defect)), ca.fmax(ca.mmax(ca.fabs(r_w)), ca.mmax(ca.fabs(r_x))) / scale)
    return [r_w, r_x, defect, err]


def _refinement_round(n: int, fns: dict[str, ca.Function], vector: ca.Function, forward: ca.Function,
                      ctx: dict[str, ca.MX]) -> ca.Function:
    """(refine, *ctx, dz, lam, ds, dy, r_w, r_x, defect, err) -> the same state after one refinement
    round when refine is true (the corrected step if its residual is smaller, else the step given),
    unchanged otherwise; one conditional call, so a step that needs no refinement costs nothing more."""
    sym = {k: ca.MX.sym(k, e.sparsity()) for k, e in ctx.items()}
    names = ["dz", "lam_step", "ds", "dy", "r_w", "r_x", "defect", "err"]
    nx = sym["xs"].size1()
    nz = NW + nx
    shapes = [(nz, n), (nx, n), (N_ROWS, n), (N_ROWS, n), (NW, n), (nx, n), (nx, n), (1, 1)]
    st = [ca.MX.sym(k, *sh) for k, sh in zip(names, shapes, strict=True)]
    dz, lam_qp, ds, dy, r_w, r_x, defect, err = st
    factor = RiccatiFactor(*(sym[f.name] for f in fields(RiccatiFactor)))
    ddz, ddlam = riccati_resolve(n, factor, vector, forward, defect, r_w, r_x)
    ddz = ca.reshape(ddz, nz, n)
    ddz = ca.vertcat(ddz[0:2, :] * sym["free"], ddz[2:, :])
    jdx = fns["row_step"].map(n)(sym["xs"], ddz[NW:, :], sym["ps"], sym["pc"], sym["pg"])
    new = [dz + ddz, lam_qp + ca.reshape(ddlam, nx, n), ds + jdx, dy - sym["sig"] * jdx]
    new += _step_residual(n, fns, sym, new[0], new[1], new[3])
    better = new[-1] < err
    out = [ca.if_else(better, a1, a0) for a1, a0 in zip(new, st, strict=True)]
    inputs = [*sym.values(), *st]
    in_names = [*sym, *names]
    out_names = [k + "_next" for k in names]
    f_round = ca.Function("refinement_round", inputs, out, in_names, out_names)
    f_keep = ca.Function("refinement_skipped", inputs, st, in_names, out_names)
    return ca.Function.if_else("refinement_round_if", f_round, f_keep)


def _refinement(n: int, fns: dict[str, ca.Function], vector: ca.Function, forward: ca.Function,
                ctx: dict[str, ca.MX]) -> ca.Function:
    """(on, *ctx, dz, lam, ds, dy, refine_above) -> (dz, lam, ds, dy, err_unrefined, err): when on, the
    step's residual and up to REFINEMENT_ROUNDS rounds (each only while err > refine_above); when off,
    the step unchanged and NaN residuals, at no cost (one conditional call)."""
    sym = {k: ca.MX.sym(k, e.sparsity()) for k, e in ctx.items()}
    names = ["dz", "lam_step", "ds", "dy"]
    nx = sym["xs"].size1()
    nz = NW + nx
    shapes = [(nz, n), (nx, n), (N_ROWS, n), (N_ROWS, n)]
    st = [ca.MX.sym(k, *sh) for k, sh in zip(names, shapes, strict=True)]
    above = ca.MX.sym("refine_above")
    state = [*st, *_step_residual(n, fns, sym, st[0], st[1], st[3])]
    err_unrefined = state[-1]
    round_ = _refinement_round(n, fns, vector, forward, sym)
    for _ in range(REFINEMENT_ROUNDS):
        state = round_(state[-1] > above, *sym.values(), *state)
    inputs, in_names = [*sym.values(), *st, above], [*sym, *names, "refine_above"]
    out_names = [k + "_next" for k in names] + ["err_unrefined", "err"]
    nan = ca.MX(float("nan"))
    f_on = ca.Function("refinement_on", inputs, [*state[:4], err_unrefined, state[-1]], in_names, out_names)
    f_off = ca.Function("refinement_off", inputs, [*st, nan, nan], in_names, out_names)
    return ca.Function.if_else("refinement", f_on, f_off)


def kkt_point_defects(v: ca.MX, p: ca.MX, n: int, fec_mode: FecMode) -> ca.MX:
    """|x_i - f(x_{i-1}, w_i)|_inf over the horizon (the dynamics defects)."""
    dyn, _ = stage_functions(fec_mode)
    sp = split_lifted(v, p, n)
    return ca.mmax(ca.fabs(sp.xs - dyn.map(n)(sp.xp, sp.ws, sp.ps, sp.pg)))
