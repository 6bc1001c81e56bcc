"""One exact-Hessian Newton step of the lifted preview NLP by a Riccati recursion, as one CasADi function.

The step solves the quadratic subproblem of a primal-dual interior-point (or SQP) iteration

    min  sum_i 1/2 [dx_{i-1}; dw_i]' H_i [dx_{i-1}; dw_i] + r_i' dw_i + q_i' dx_i
    s.t. dx_i = A_i dx_{i-1} + B_i dw_i - g_i,   dx_0 = 0,

with the exact Lagrangian Hessian blocks H_i, A_i = df/dx_{i-1}, B_i = df/dw_i at the current
iterate, g_i = x_i - f(x_{i-1}, w_i) the defects. The caller adds the barrier terms of the gain
bounds as a diagonal Hessian shift and a gradient shift on w (``dhess``, ``dgrad``) and a primal
regularisation ``delta``. Backward pass (mapaccum over the reversed horizon):
Quu = R + B' P B, Qux = S + B' P A, Qxx = Q + A' P A; feedback K = -Quu^-1 Qux, k = -Quu^-1 qu;
P <- Qxx + Qux' K. Forward pass: dw = K dx + k, dx <- A dx + B dw - g, new multipliers
lam_i = -(P_i dx_i + p_i). Quu is factorised by an explicit Cholesky; its smallest pivot is
returned so that the caller can detect a wrong inertia and retry with a larger ``delta``.
Structural zeros of A, B and the Hessian blocks are kept and only the lower triangles of the
symmetric Quu and P are computed, so the generated code skips the rest (5169 instructions per
backward stage, measured). One function for any N: the horizon is a map / mapaccum, so the code
size does not grow with N (only the index tables of the block reversals do).

``ipm_iteration_function`` wraps the step into one interior-point iteration on the gain bounds.
``riccati_solve_factored`` also returns the factorisation (P, K, the Cholesky factors of Quu) and
``riccati_resolve`` solves the same subproblem for new right-hand sides with it (the constrained
engine's iterative refinement; the unconstrained engine's generated code does not use them).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca

from ocp_preview.models.hand import FecMode
from ocp_preview.problem.symbolic import NP_STAGE, NW, global_size, split_lifted, stage_functions, state_size


@lru_cache(maxsize=4)
def newton_stage_function(fec_mode: FecMode) -> ca.Function:
    """Per step: defect, A, B, cost gradient and Lagrangian Hessian blocks (lam given).

    A, B and the Hessian blocks keep their structural sparsity (measured for Eq. 13, coupled:
    48 / 225, 12 / 60, h_ww 4 / 16, h_wxp 15 / 60, h_xpxp 0 / 225, h_xx 47 / 225 nonzeros), so
    the generated Riccati code skips the zeros.
    """
    dyn, cost = stage_functions(FecMode(fec_mode))
    nx = state_size(fec_mode)
    xp = ca.SX.sym("x_prev", nx)
    w = ca.SX.sym("w", NW)
    x = ca.SX.sym("x", nx)
    lam = ca.SX.sym("lam", nx)
    ps = ca.SX.sym("p_stage", NP_STAGE)
    pg = ca.SX.sym("p_global", global_size(fec_mode))
    fx = dyn(xp, w, ps, pg)
    l_i = cost(x, w, ps, pg)[0]
    dl_dw = ca.gradient(l_i, w)
    dl_dx = ca.gradient(l_i, x)
    lf = ca.dot(lam, fx)
    dlf_dw = ca.gradient(lf, w)
    d = ca.densify
    return ca.Function(
        "newton_stage", [xp, w, x, lam, ps, pg],
        [x - fx, ca.jacobian(fx, xp), ca.jacobian(fx, w), d(dl_dw), d(dl_dx),
         ca.jacobian(dl_dw, w) - ca.jacobian(dlf_dw, w), -ca.jacobian(dlf_dw, xp),
         -ca.jacobian(ca.gradient(lf, xp), xp), ca.jacobian(dl_dx, x)],
        ["x_prev", "w", "x", "lam", "p_stage", "p_global"],
        ["g", "a", "b", "gw", "gx", "h_ww", "h_wxp", "h_xpxp", "h_xx"])


def _cholesky_solve(m: ca.SX, rhs: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """m^-1 rhs by an explicit Cholesky of the small SPD matrix m, m's smallest pivot and the
    lower Cholesky factor."""
    n = m.shape[0]
    lo = [[ca.SX(0) for _ in range(n)] for _ in range(n)]
    pivots = []
    for j in range(n):
        dj = m[j, j] - sum((lo[j][k] ** 2 for k in range(j)), ca.SX(0))
        pivots.append(dj)
        ljj = ca.sqrt(ca.fmax(dj, 1e-300))
        lo[j][j] = ljj
        for i in range(j + 1, n):
            lo[i][j] = (m[i, j] - sum((lo[i][k] * lo[j][k] for k in range(j)), ca.SX(0))) / ljj
    low = ca.SX(n, n)
    for i in range(n):
        for j in range(i + 1):
            low[i, j] = lo[i][j]
    y = ca.solve(low, rhs)  # triangular: CasADi's SX solve on a structurally triangular matrix
    sol = ca.solve(low.T, y)
    min_pivot = pivots[0]
    for pv in pivots[1:]:
        min_pivot = ca.fmin(min_pivot, pv)
    return sol, min_pivot, low


def _cholesky_apply(low: ca.SX, rhs: ca.SX) -> ca.SX:
    """m^-1 rhs from the lower Cholesky factor ``low`` of m."""
    return ca.solve(low.T, ca.solve(low, rhs))


def _symmetric_from_lower(m: ca.SX) -> ca.SX:
    """The symmetric matrix whose lower triangle is that of m (no arithmetic on the upper one)."""
    n = m.shape[0]
    out = ca.SX(n, n)
    for i in range(n):
        for j in range(i + 1):
            out[i, j] = m[i, j]
            out[j, i] = m[i, j]
    return out


@lru_cache(maxsize=4)
def riccati_steps(fec_mode: FecMode) -> tuple[ca.Function, ca.Function]:
    """(backward, forward) Riccati stage functions with A, B of the stage sparsity."""
    return riccati_steps_for(newton_stage_function(FecMode(fec_mode)))


def _stage_symbols(stage: ca.Function) -> tuple[int, ca.SX, ca.SX, ca.SX, ca.SX, ca.SX]:
    """(nx, A, B, P, p, c): the state size of ``stage`` and the symbols of one backward stage's
    dynamics (A, B with the stage's sparsity) and cost-to-go (P, p)."""
    nx = stage.size1_in(0)
    a = ca.SX.sym("a", stage.sparsity_out(1))
    b = ca.SX.sym("b", stage.sparsity_out(2))
    p_mat = ca.SX.sym("P", nx, nx)
    p_vec = ca.SX.sym("p", nx)
    c = ca.SX.sym("c", nx)
    return nx, a, b, p_mat, p_vec, c


def riccati_steps_for(stage: ca.Function, with_factor: bool = False) -> tuple[ca.Function, ca.Function]:
    """(backward, forward) Riccati stage functions for the block sparsity of ``stage`` (outputs as
    :func:`newton_stage_function`'s; the constrained stage has a denser h_xx). ``with_factor``:
    the backward function also returns the Cholesky factor L of Quu (for
    :func:`riccati_vector_step`, a re-solve with the same factorisation)."""
    nx, a, b, p_mat, p_vec, c = _stage_symbols(stage)
    h_ww = ca.SX.sym("h_ww", stage.sparsity_out(5))
    dhess = ca.SX.sym("dhess", NW)
    delta = ca.SX.sym("delta")
    s_mat = ca.SX.sym("S", stage.sparsity_out(6))
    r_vec = ca.SX.sym("r", NW)
    h_xx_prev = ca.SX.sym("h_xx_prev", stage.sparsity_out(8))
    h_xpxp = ca.SX.sym("h_xpxp", stage.sparsity_out(7))
    q_vec = ca.SX.sym("q", nx)
    r_mat = h_ww + ca.diag(dhess + delta)
    q_mat = h_xx_prev + h_xpxp + delta * ca.SX.eye(nx)
    pa = ca.mtimes(p_mat, a)
    pb = ca.mtimes(p_mat, b)
    pc = ca.mtimes(p_mat, c) + p_vec
    quu = r_mat + ca.mtimes(b.T, pb)
    quu = _symmetric_from_lower(quu)
    qux = s_mat + ca.mtimes(b.T, pa)
    qxx = q_mat + ca.mtimes(a.T, pa)
    qu = r_vec + ca.mtimes(b.T, pc)
    qx = q_vec + ca.mtimes(a.T, pc)
    sol, min_pivot, low = _cholesky_solve(quu, ca.horzcat(qux, qu))
    k_mat = -sol[:, :nx]
    k_vec = -sol[:, nx]
    # Only the lower triangle is computed (the SX graph drops the unused upper entries), then mirrored.
    p_new = _symmetric_from_lower(qxx + ca.mtimes(qux.T, k_mat))
    outs = [p_new, qx + ca.mtimes(qux.T, k_vec), k_mat, k_vec, min_pivot]
    names = ["P_prev", "p_prev", "K", "k", "min_pivot"]
    if with_factor:
        outs.append(low)
        names.append("L")
    backward = ca.Function(
        "riccati_backward",
        [p_mat, p_vec, a, b, c, h_ww, dhess, delta, s_mat, r_vec, h_xx_prev, h_xpxp, q_vec], outs,
        ["P", "p", "a", "b", "c", "h_ww", "dhess", "delta", "S", "r", "h_xx_prev", "h_xpxp", "q"], names)
    dx = ca.SX.sym("dx", nx)
    k_in = ca.SX.sym("K", NW, nx)
    kv_in = ca.SX.sym("k", NW)
    dw = ca.mtimes(k_in, dx) + kv_in
    dx_new = ca.mtimes(a, dx) + ca.mtimes(b, dw) + c
    forward = ca.Function(
        "riccati_forward", [dx, k_in, kv_in, a, b, c, p_mat, p_vec],
        [dx_new, dw, -(ca.mtimes(p_mat, dx_new) + p_vec)],
        ["dx", "K", "k", "a", "b", "c", "P", "p"], ["dx_next", "dw", "lam"])
    return backward, forward


def riccati_vector_step(stage: ca.Function) -> ca.Function:
    """The vector part of one backward stage with the factorisation of :func:`riccati_steps_for`
    (``with_factor``) given: p_prev = qx + K' qu, k = -Quu^-1 qu with qu = r + B' (P c + p),
    qx = q + A' (P c + p) (Qux' k = K' qu). A new right-hand side costs matrix-vector products only."""
    nx, a, b, p_mat, p_vec, c = _stage_symbols(stage)
    k_mat = ca.SX.sym("K", NW, nx)
    low = ca.SX.sym("L", ca.Sparsity.lower(NW))
    r_vec = ca.SX.sym("r", NW)
    q_vec = ca.SX.sym("q", nx)
    pc = ca.mtimes(_symmetric_from_lower(p_mat), c) + p_vec
    qu = r_vec + ca.mtimes(b.T, pc)
    qx = q_vec + ca.mtimes(a.T, pc)
    k_vec = -_cholesky_apply(low, qu)
    return ca.Function("riccati_backward_vector", [p_vec, p_mat, a, b, c, k_mat, low, r_vec, q_vec],
                       [qx + ca.mtimes(k_mat.T, qu), k_vec],
                       ["p", "P", "a", "b", "c", "K", "L", "r", "q"], ["p_prev", "k"])


def _reverse_blocks(m: ca.MX, width: int, n: int) -> ca.MX:
    """Columns of m in blocks of ``width``, block order reversed (one indexing node, any N)."""
    return m[:, [width * j + c for j in reversed(range(n)) for c in range(width)]]


def newton_functions(n_steps: int, fec_mode: FecMode) -> list[ca.Function]:
    """``newton_step``(x, lam_g, p, dgrad, dhess, delta) -> (dx, lam_g_new, min_pivot), N >= 2.

    dgrad, dhess (NW x N): shifts of the w-gradient and of the diagonal of the w-Hessian (the
    barrier terms of the gain bounds); delta: primal regularisation added to every Hessian
    diagonal.
    """
    n = n_steps
    if n < 2:
        raise ValueError("the Riccati Newton step needs N >= 2")
    fec_mode = FecMode(fec_mode)
    stage = newton_stage_function(fec_mode)
    backward, forward = riccati_steps(fec_mode)
    nx = state_size(fec_mode)
    v = ca.MX.sym("x", (NW + nx) * n)
    lam_g = ca.MX.sym("lam_g", nx * n)
    p = ca.MX.sym("p", global_size(fec_mode) + NP_STAGE * n)
    dgrad = ca.MX.sym("dgrad", NW, n)
    dhess = ca.MX.sym("dhess", NW, n)
    delta = ca.MX.sym("delta")
    sp = split_lifted(v, p, n, lam_g)
    blocks = stage.map(n)(sp.xp, sp.ws, sp.xs, sp.lam, sp.ps, sp.pg)
    step, lam_new, min_pivot = riccati_solve(n, stage, backward, forward, blocks, dgrad, dhess, delta)
    return [ca.Function("newton_step", [v, lam_g, p, dgrad, dhess, delta], [step, lam_new, min_pivot],
                        ["x", "lam_g", "p", "dgrad", "dhess", "delta"], ["dx", "lam_g_new", "min_pivot"])]


def riccati_solve(n: int, stage: ca.Function, backward: ca.Function, forward: ca.Function, blocks: list[ca.MX],
                  dgrad: ca.MX, dhess: ca.MX, delta: ca.MX) -> tuple[ca.MX, ca.MX, ca.MX]:
    """(dx, lam_g_new, min_pivot) of the quadratic subproblem from the mapped stage blocks
    (g, a, b, gw, gx, h_ww, h_wxp, h_xpxp, h_xx), each N blocks side by side."""
    dz, lam_new, min_pivot, _ = riccati_solve_factored(n, stage, backward, forward, blocks, dgrad, dhess, delta)
    return dz, lam_new, min_pivot


@dataclass(frozen=True)
class RiccatiFactor:
    """What a re-solve with new right-hand sides needs (MX): P_N, the backward outputs
    P_{N-1} .. P_1 (reversed order), the Cholesky factors L of Quu and the feedback K (reversed; L
    only with a ``with_factor`` backward), K, P_i, A and B in forward order, and A, B reversed."""

    p_n: ca.MX
    p_rev: ca.MX
    l_rev: ca.MX | None
    k_rev: ca.MX
    k_fw: ca.MX
    p_fw: ca.MX
    a: ca.MX
    b: ca.MX
    a_rev: ca.MX
    b_rev: ca.MX


def riccati_solve_factored(n: int, stage: ca.Function, backward: ca.Function, forward: ca.Function,
                           blocks: list[ca.MX], dgrad: ca.MX, dhess: ca.MX, delta: ca.MX
                           ) -> tuple[ca.MX, ca.MX, ca.MX, RiccatiFactor]:
    """:func:`riccati_solve` and the factorisation it used (:class:`RiccatiFactor`)."""
    g, a, b, gw, gx, h_ww, h_wxp, h_xpxp, h_xx = blocks
    nx = stage.size1_in(0)
    # Step i (1..N) of the backward pass: R_i, S_i, r_i of w_i; Q, q of x_{i-1} (unused for i = 1).
    h_xx_prev = ca.horzcat(ca.MX.zeros(stage.sparsity_out(8)), h_xx[:, : nx * (n - 1)])
    q_vecs = ca.horzcat(ca.MX.zeros(nx, 1), gx[:, : n - 1])
    p_n = h_xx[:, nx * (n - 1):] + delta * ca.MX.eye(nx)
    bw = backward.mapaccum("riccati_backward_pass", n, 2)
    a_rev, b_rev = _reverse_blocks(a, nx, n), _reverse_blocks(b, NW, n)
    outs = bw(
        p_n, gx[:, n - 1], a_rev, b_rev, _reverse_blocks(-g, 1, n),
        _reverse_blocks(h_ww, NW, n), _reverse_blocks(dhess, 1, n), delta, _reverse_blocks(h_wxp, nx, n),
        _reverse_blocks(gw + dgrad, 1, n), _reverse_blocks(h_xx_prev, nx, n), _reverse_blocks(h_xpxp, nx, n),
        _reverse_blocks(q_vecs, 1, n))
    p_all, pv_all, k_all, kv_all, piv = outs[:5]
    # Value function at x_i, i = 1..N: P_N, then the backward outputs P_{N-1} .. P_1 reversed.
    p_fw = ca.horzcat(_reverse_blocks(p_all[:, : nx * (n - 1)], nx, n - 1), p_n)
    pv_fw = ca.horzcat(_reverse_blocks(pv_all[:, : n - 1], 1, n - 1), gx[:, n - 1])
    fw = forward.mapaccum("riccati_forward_pass", n, 1)
    k_fw = _reverse_blocks(k_all, nx, n)
    dxs, dws, lam_new = fw(ca.MX.zeros(nx, 1), k_fw, _reverse_blocks(kv_all, 1, n), a, b, -g, p_fw, pv_fw)
    factor = RiccatiFactor(p_n, p_all, outs[5] if len(outs) > 5 else None, k_all, k_fw, p_fw, a, b, a_rev, b_rev)
    return ca.vec(ca.vertcat(dws, dxs)), ca.vec(lam_new), ca.mmin(piv), factor


def riccati_resolve(n: int, factor: RiccatiFactor, vector_step: ca.Function, forward: ca.Function, g: ca.MX,
                    gw: ca.MX, gx: ca.MX) -> tuple[ca.MX, ca.MX]:
    """(dz, lam) of the same quadratic subproblem (same matrices, same factorisation) with new
    defects g (NX x N) and gradients gw (NW x N, barrier shifts included), gx (NX x N): matrix-vector
    products only (:func:`riccati_vector_step`)."""
    if factor.l_rev is None:
        raise ValueError("a re-solve needs the Cholesky factors: build the backward pass with_factor")
    nx = factor.p_n.size1()
    q_vecs = ca.horzcat(ca.MX.zeros(nx, 1), gx[:, : n - 1])
    vb = vector_step.mapaccum("riccati_vector_pass", n, 1)
    p_in_rev = ca.horzcat(factor.p_n, factor.p_rev[:, : nx * (n - 1)])  # P of each backward stage's successor
    pv_all, kv_all = vb(gx[:, n - 1], p_in_rev, factor.a_rev, factor.b_rev, _reverse_blocks(-g, 1, n), factor.k_rev,
                        factor.l_rev, _reverse_blocks(gw, 1, n), _reverse_blocks(q_vecs, 1, n))
    pv_fw = ca.horzcat(_reverse_blocks(pv_all[:, : n - 1], 1, n - 1), gx[:, n - 1])
    fw = forward.mapaccum("riccati_forward_pass", n, 1)
    dxs, dws, lam_new = fw(ca.MX.zeros(nx, 1), factor.k_fw, _reverse_blocks(kv_all, 1, n), factor.a, factor.b, -g,
                           factor.p_fw, pv_fw)
    return ca.vec(ca.vertcat(dws, dxs)), ca.vec(lam_new)


def _fraction_to_boundary(s: ca.MX, ds: ca.MX, tau: float) -> ca.MX:
    """Largest alpha in (0, 1] with s + alpha ds >= (1 - tau) s (s > 0, possibly inf)."""
    neg = ds < 0
    ratio = -tau * s / ca.if_else(neg, ds, -1.0)
    return ca.fmin(1.0, ca.mmin(ca.if_else(neg, ratio, ca.inf)))


def ipm_iteration_function(n_steps: int, fec_mode: FecMode, newton_step: ca.Function,
                           kkt_point: ca.Function, tau: float = 0.995) -> ca.Function:
    """One primal-dual interior-point iteration on the gain bounds, with the Riccati Newton step.

    ``ipm_iteration``(x, lam_g, z_l, z_u, p, lb, ub, mu, delta) -> (x, lam_g, z_l, z_u, min_pivot,
    alpha_pr, alpha_du, g_inf, stationarity_inf, grad_f_inf, compl_inf, dx, lam_g_qp) where z_l, z_u, lb, ub
    (2 x N) belong to K_i and C_i (bounds may be infinite), the barrier parameter is mu, the step
    is cut by the fraction-to-boundary rule (tau) and the residuals are those of the new iterate;
    dx, lam_g_qp: the full Newton step and the multipliers of the quadratic subproblem.
    """
    n = n_steps
    nx = state_size(fec_mode)
    nz = NW + nx
    v = ca.MX.sym("x", nz * n)
    lam = ca.MX.sym("lam_g", nx * n)
    zl = ca.MX.sym("z_l", 2, n)
    zu = ca.MX.sym("z_u", 2, n)
    p = ca.MX.sym("p", newton_step.size1_in(2))
    lb = ca.MX.sym("lb", 2, n)
    ub = ca.MX.sym("ub", 2, n)
    mu = ca.MX.sym("mu")
    delta = ca.MX.sym("delta")
    z = ca.reshape(v, nz, n)
    sl = z[0:2, :] - lb
    su = ub - z[0:2, :]
    dhess = ca.vertcat(zl / sl + zu / su, ca.MX.zeros(NW - 2, n))
    dgrad = ca.vertcat(-mu / sl + mu / su, ca.MX.zeros(NW - 2, n))
    dx, lam_qp, min_pivot = newton_step(v, lam, p, dgrad, dhess, delta)
    dv = ca.reshape(dx, nz, n)[0:2, :]
    dzl = mu / sl - zl - zl / sl * dv
    dzu = mu / su - zu + zu / su * dv
    a_pr = ca.fmin(_fraction_to_boundary(ca.vec(sl), ca.vec(dv), tau),
                   _fraction_to_boundary(ca.vec(su), ca.vec(-dv), tau))
    a_du = ca.fmin(_fraction_to_boundary(ca.vec(zl), ca.vec(dzl), tau),
                   _fraction_to_boundary(ca.vec(zu), ca.vec(dzu), tau))
    v_new = v + a_pr * dx
    lam_new = lam + a_pr * (lam_qp - lam)
    zl_new = zl + a_du * dzl
    zu_new = zu + a_du * dzu
    lam_x = ca.vec(ca.vertcat(zu_new - zl_new, ca.MX.zeros(nz - 2, n)))
    g_inf, stat_inf, gf_inf = kkt_point(v_new, p, lam_new, lam_x)
    z_new = ca.reshape(v_new, nz, n)
    compl = ca.fmax(ca.mmax(ca.if_else(lb > -ca.inf, zl_new * (z_new[0:2, :] - lb), 0.0)),
                    ca.mmax(ca.if_else(ub < ca.inf, zu_new * (ub - z_new[0:2, :]), 0.0)))
    return ca.Function(
        "ipm_iteration", [v, lam, zl, zu, p, lb, ub, mu, delta],
        [v_new, lam_new, zl_new, zu_new, min_pivot, a_pr, a_du, g_inf, stat_inf, gf_inf, compl, dx, lam_qp],
        ["x", "lam_g", "z_l", "z_u", "p", "lb", "ub", "mu", "delta"],
        ["x_next", "lam_g_next", "z_l_next", "z_u_next", "min_pivot", "alpha_pr", "alpha_du",
         "g_inf", "stationarity_inf", "grad_f_inf", "compl_inf", "dx", "lam_g_qp"])
