"""Eq. 13 as a CasADi expression graph, built once per (N, fec_mode) and re-solved many times.

The lifted (multiple-shooting) form is the reference NLP (docs/formulation.md section 5): per step i the
decision holds w_i = [K_i, C_i, u_ix, u_iy] and the state after the step
x_i = [e (3), ed (3), edd (3), chat_x (3), chat_y (3)] (NX = 15; the body-reaction mode appends the
filter states w_x (2), w_y (2) of Eq. B3, 19 in all: :func:`state_size`), with Eqs. 2, 10-12 (and B3) as equalities
x_i = f(x_{i-1}, w_i). Variables are ordered w_1, x_1, ..., w_N, x_N. All instance data enter as
parameters, so one graph serves every instance of the same (N, fec_mode). The condensed cost
f(chi) (single shooting over the same stage functions) is exposed for gradient checks.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, lru_cache

import casadi as ca
import numpy as np

from ocp_preview.models.body_reaction import (
    N_STEP_PARAMETERS,
    STATES_PER_AXIS,
    discretise,
    first_step_state,
    step_parameters,
)
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.instance import PreviewInstance

NX = 15  # state per step of every mode but body-reaction: e, ed, edd (hand), [c, cd, cdd] x and y (CoM)
NX_BODY = 2 * STATES_PER_AXIS  # body-reaction: the filter states w_x, w_y (Eq. B3) appended
NW = 4  # decision per step: K, C, u_x, u_y
NP_STAGE = 14  # eref, edref, eddref, F (3 each), pref (2)
#: dt, M z g, Me, Me^-1, G, b, weights, Kbar Cbar, Lc, Ll (rigid-arm model, zero otherwise), x0 (last:
#: the solvers read x0 as the last NX entries); body-reaction: the filter's 24 step parameters
#: (Ad, Bd, Cw, Dw per axis) before x0 of 19 (:func:`global_size`)
NP_GLOBAL = 1 + 3 + 9 + 9 + 9 + 3 + 7 + 2 + 9 + 9 + NX


def state_size(fec_mode: FecMode) -> int:
    """Entries of the OCP state x_i of ``fec_mode`` (15, 19 with the body-reaction filter)."""
    return NX + NX_BODY if FecMode(fec_mode) is FecMode.BODY_REACTION else NX


def global_size(fec_mode: FecMode) -> int:
    """Entries of the global parameters of ``fec_mode`` (x0 the last ``state_size`` of them)."""
    if FecMode(fec_mode) is FecMode.BODY_REACTION:
        return NP_GLOBAL - NX + N_STEP_PARAMETERS + state_size(fec_mode)
    return NP_GLOBAL


def global_parameters(inst: PreviewInstance) -> np.ndarray:
    """Instance data shared by all stages, in the order the stage functions read them."""
    w = inst.weights
    return np.concatenate([
        [inst.dt_s, inst.mass_kg, inst.com_height_m, inst.gravity_m_s2],
        inst.me_kg.ravel(), np.linalg.inv(inst.me_kg).ravel(), inst.g_s1.ravel(),
        inst.hand_offset_m_s2,
        [w.w_e, w.w_p, w.w_eh, w.w_ph, w.w_pos, w.w_vel, w.w_acc, inst.kbar_s2, inst.cbar_s1],
        np.zeros(18) if inst.arm is None else np.concatenate([inst.arm.com_per_hand.ravel(),
                                                              inst.arm.moment_per_hand_kg_m.ravel()]),
        [] if inst.body_reaction is None else step_parameters(discretise(inst.body_reaction, inst.dt_s)),
        initial_state(inst),
    ])


def stage_parameters(inst: PreviewInstance) -> np.ndarray:
    """Per-stage data (N x 14): eref, edref, eddref, F, pref."""
    return np.hstack([inst.eref_m, inst.edref_m_s, inst.eddref_m_s2, inst.f_n, inst.pref_m])


def initial_state(inst: PreviewInstance) -> np.ndarray:
    """x_0 = [e0, ed0, edd0, chat0_x, chat0_y] (body-reaction: then w_0 of Eq. B3, x and y)."""
    x0 = np.concatenate([inst.e0_m, inst.ed0_m_s, inst.edd0_m_s2, inst.chat0[:, 0], inst.chat0[:, 1]])
    if inst.body_reaction is None:
        return x0
    s0 = np.zeros((2, STATES_PER_AXIS)) if inst.body_state0_m is None else inst.body_state0_m
    w0 = first_step_state(discretise(inst.body_reaction, inst.dt_s), s0, inst.f0_n, inst.edd0_m_s2)
    return np.concatenate([x0, w0.ravel()])


def parameter_vector(inst: PreviewInstance) -> np.ndarray:
    """All parameters of the graph: global data, then stage data row by row."""
    return np.concatenate([global_parameters(inst), stage_parameters(inst).ravel()])


def _unpack_global(pg: ca.SX, fec_mode: FecMode) -> dict[str, ca.SX]:
    """The named global parameters of ``fec_mode``'s layout (:func:`global_size`)."""
    out: dict[str, ca.SX] = {}
    i = 0
    nx = state_size(fec_mode)
    body = (("Ad_x", 4), ("Bd_x", 4), ("Cw_x", 2), ("Dw_x", 2), ("Ad_y", 4), ("Bd_y", 4), ("Cw_y", 2),
            ("Dw_y", 2)) if FecMode(fec_mode) is FecMode.BODY_REACTION else ()
    for name, size in (("dt", 1), ("M", 1), ("z", 1), ("g", 1), ("Me", 9), ("Me_inv", 9),
                       ("G", 9), ("b", 3), ("w_e", 1), ("w_p", 1), ("w_eh", 1), ("w_ph", 1),
                       ("w_pos", 1), ("w_vel", 1), ("w_acc", 1), ("Kbar", 1), ("Cbar", 1),
                       ("Lc", 9), ("Ll", 9), *body, ("x0", nx)):
        v = pg[i:i + size]
        out[name] = ca.reshape(v, 3, 3).T if size == 9 else ca.reshape(v, 2, 2).T if size == 4 else v
        i += size
    assert i == pg.numel() == global_size(fec_mode)
    return out


@cache
def stage_functions(fec_mode: FecMode) -> tuple[ca.Function, ca.Function]:
    """(dynamics, cost): x_i = f(x_{i-1}, w_i, p_i, pg) and l_i(x_i, w_i, p_i, pg), SX."""
    fec_mode = FecMode(fec_mode)
    x = ca.SX.sym("x", state_size(fec_mode))
    w = ca.SX.sym("w", NW)
    ps = ca.SX.sym("p_stage", NP_STAGE)
    pg = ca.SX.sym("p_global", global_size(fec_mode))
    g = _unpack_global(pg, fec_mode)
    dt = g["dt"]
    k, c, u = w[0], w[1], w[2:4]
    eref, edref, eddref, f, pref = ps[0:3], ps[3:6], ps[6:9], ps[9:12], ps[12:14]

    e, ed, edd = x[0:3], x[3:6], x[6:9]
    e_n = e + dt * ed + dt**2 / 2 * edd  # Eq. 10
    ed_n = ed + dt * edd
    a_n = k * (eref - e_n) + c * (edref - ed_n) + eddref  # Eq. 4
    edd_n = g["b"] + ca.mtimes(g["Me_inv"], f) + a_n - ca.mtimes(g["G"], ed_n)  # Eq. 12
    a_com = ca.blockcat([[1, dt, dt**2 / 2], [0, 1, dt], [0, 0, 1]])
    b_com = ca.vertcat(dt**3 / 6, dt**2 / 2, dt)
    cx_n = ca.mtimes(a_com, x[9:12]) + b_com * u[0]  # Eq. 2
    cy_n = ca.mtimes(a_com, x[12:15]) + b_com * u[1]
    x_next = ca.vertcat(e_n, ed_n, edd_n, cx_n, cy_n)
    body = fec_mode is FecMode.BODY_REACTION
    if body:  # Eq. B3 per axis: w_i = Ad w_{i-1} + Bd (F_i, edd_i)
        x_next = ca.vertcat(x_next, *[ca.mtimes(g[f"Ad_{a}"], x[15 + 2 * j:17 + 2 * j])
                                      + ca.mtimes(g[f"Bd_{a}"], ca.vertcat(f[j], edd_n[j]))
                                      for j, a in enumerate("xy")])
    dynamics = ca.Function("stage_dynamics", [x, w, ps, pg], [x_next],
                           ["x_prev", "w", "p_stage", "p_global"], ["x"])

    # Stage cost on the state after the step.
    e_i, ed_i, edd_i = x[0:3], x[3:6], x[6:9]
    if fec_mode is FecMode.COUPLED:
        fec = f - ca.mtimes(g["Me"], edd_i)  # Eq. 9
    elif fec_mode is FecMode.DIRECT:
        fec = f
    elif fec_mode.uses_arm:
        fec = f  # the full hand force, applied at the hand (docs/formulation.md sections 10, 11)
    else:
        fec = ca.SX.zeros(3)
    alpha = 1 / (g["M"] * g["g"] - fec[2])
    c_xy = ca.vertcat(x[9], x[12])
    cdd_xy = ca.vertcat(x[11], x[14])
    if fec_mode.uses_arm:  # moment balance about the ground point below the CoM
        dl = ca.mtimes(g["Ll"], edd_i)
        moment = (-g["M"] * g["z"] * cdd_xy + e_i[2] * f[0:2] - (e_i[0:2] - c_xy) * f[2]
                  + g["M"] * g["g"] * ca.mtimes(g["Lc"][0:2, :], e_i - eref) + ca.vertcat(-dl[1], dl[0]))
        p = c_xy + alpha * moment
        if body:  # Eq. B4 per axis: y_i = Cw w_i + Dw (F_i, edd_i)
            p = p + ca.vertcat(*[ca.dot(g[f"Cw_{a}"], x[15 + 2 * j:17 + 2 * j])
                                 + ca.dot(g[f"Dw_{a}"], ca.vertcat(f[j], edd_i[j])) for j, a in enumerate("xy")])
    else:
        p = c_xy - g["M"] * g["z"] * alpha * cdd_xy + g["z"] * alpha * fec[0:2]  # Eq. 1
    de = (g["w_pos"] * ca.sumsqr(e_i - eref) + g["w_vel"] * ca.sumsqr(ed_i - edref)
          + g["w_acc"] * ca.sumsqr(edd_i - eddref))
    cost = (g["w_e"] * de + g["w_p"] * ca.sumsqr(p - pref)
            + g["w_eh"] * ((k - g["Kbar"]) ** 2 + (c - g["Cbar"]) ** 2) + g["w_ph"] * ca.sumsqr(u))
    stage_cost = ca.Function("stage_cost", [x, w, ps, pg], [cost, p, fec],
                             ["x", "w", "p_stage", "p_global"], ["l", "zmp", "fec"])
    return dynamics, stage_cost


@dataclass(frozen=True)
class LiftedSplit:
    """The lifted variables and parameters of an N-step horizon cut into their parts (MX):
    z (NW + NX, N) all variables, ws (NW, N) decisions w_i, xs (NX, N) states x_i, xp (NX, N)
    the previous states x_{i-1} (x_0 from the parameters), lam (NX, N) equality multipliers, ps
    (NP_STAGE, N) stage parameters, pg global parameters, x0 (NX,) the initial state (in pg)."""

    z: ca.MX
    ws: ca.MX
    xs: ca.MX
    xp: ca.MX
    x0: ca.MX
    lam: ca.MX | None
    ps: ca.MX
    pg: ca.MX


def split_lifted(v: ca.MX, p: ca.MX, n: int, lam_g: ca.MX | None = None) -> LiftedSplit:
    """``v`` (N (NW + NX)), ``p`` (parameter_vector layout) and ``lam_g`` (N NX) cut by step (NX
    read from the size of ``v``)."""
    nx = v.numel() // n - NW
    n_global = p.numel() - NP_STAGE * n
    z = ca.reshape(v, NW + nx, n)
    ws, xs = z[:NW, :], z[NW:, :]
    pg = p[:n_global]
    ps = ca.reshape(p[n_global:], NP_STAGE, n)
    x0 = pg[n_global - nx:]
    xp = ca.horzcat(x0, xs[:, : n - 1]) if n > 1 else x0
    return LiftedSplit(z, ws, xs, xp, x0, None if lam_g is None else ca.reshape(lam_g, nx, n), ps, pg)


@dataclass(frozen=True)
class LiftedNlp:
    """The lifted NLP of one (N, fec_mode): variables, cost, equality constraints, parameters."""

    n_steps: int
    fec_mode: FecMode
    x: ca.SX  # (N (NW + NX),) ordered w_1, x_1, ..., w_N, x_N
    p: ca.SX  # (NP_GLOBAL + N NP_STAGE,)
    f: ca.SX
    g: ca.SX  # (N NX,) x_i - f(x_{i-1}, w_i)

    @property
    def nx(self) -> int:
        """State entries per step (:func:`state_size`)."""
        return state_size(self.fec_mode)

    @property
    def n_var(self) -> int:
        return self.n_steps * (NW + self.nx)

    def gain_indices(self) -> tuple[np.ndarray, np.ndarray]:
        """Indices of K_i and C_i in the variable vector."""
        base = np.arange(self.n_steps) * (NW + self.nx)
        return base, base + 1

    def jerk_indices(self) -> np.ndarray:
        """(N, 2) indices of u_i in the variable vector."""
        base = np.arange(self.n_steps) * (NW + self.nx)
        return np.column_stack([base + 2, base + 3])

    def state_indices(self) -> np.ndarray:
        """(N, NX) indices of x_i in the variable vector."""
        base = np.arange(self.n_steps) * (NW + self.nx) + NW
        return base[:, None] + np.arange(self.nx)[None, :]


@lru_cache(maxsize=16)
def lifted_nlp(n_steps: int, fec_mode: FecMode) -> LiftedNlp:
    """Build (once) the lifted NLP graph for horizon ``n_steps`` and ``fec_mode``."""
    fec_mode = FecMode(fec_mode)
    dyn, cost = stage_functions(fec_mode)
    pg = ca.SX.sym("p_global", global_size(fec_mode))
    ps = ca.SX.sym("p_stage", NP_STAGE, n_steps)
    ws = ca.SX.sym("w", NW, n_steps)
    xs = ca.SX.sym("x", state_size(fec_mode), n_steps)
    x_prev = _unpack_global(pg, fec_mode)["x0"]
    f = 0
    g = []
    for i in range(n_steps):
        g.append(xs[:, i] - dyn(x_prev, ws[:, i], ps[:, i], pg))
        f += cost(xs[:, i], ws[:, i], ps[:, i], pg)[0]
        x_prev = xs[:, i]
    variables = ca.vec(ca.vertcat(ws, xs))
    params = ca.vertcat(pg, ca.vec(ps))
    return LiftedNlp(n_steps, fec_mode, variables, params, f, ca.vertcat(*g))


@lru_cache(maxsize=16)
def condensed_functions(n_steps: int, fec_mode: FecMode) -> tuple[ca.Function, ca.Function]:
    """(cost, gradient) of Eq. 13 over chi = [K_1, C_1, ..., K_N, C_N, u_1x, u_1y, ..., u_Ny].

    Single shooting through the same stage functions; ``cost(chi, p) -> f``,
    ``gradient(chi, p) -> df/dchi``. The paper's ordering of chi (Sec. 3.1).
    """
    fec_mode = FecMode(fec_mode)
    dyn, cost = stage_functions(fec_mode)
    chi = ca.SX.sym("chi", 4 * n_steps)
    n_global = global_size(fec_mode)
    p = ca.SX.sym("p", n_global + NP_STAGE * n_steps)
    pg = p[:n_global]
    x = _unpack_global(pg, fec_mode)["x0"]
    f = 0
    for i in range(n_steps):
        w = ca.vertcat(chi[2 * i], chi[2 * i + 1], chi[2 * n_steps + 2 * i], chi[2 * n_steps + 2 * i + 1])
        ps_i = p[n_global + NP_STAGE * i: n_global + NP_STAGE * (i + 1)]
        x = dyn(x, w, ps_i, pg)
        f += cost(x, w, ps_i, pg)[0]
    fn = ca.Function("condensed_cost", [chi, p], [f], ["chi", "p"], ["f"])
    grad = ca.Function("condensed_gradient", [chi, p], [ca.gradient(f, chi)], ["chi", "p"], ["grad"])
    return fn, grad


def pack_chi(k_s2: np.ndarray, c_s1: np.ndarray, u_m_s3: np.ndarray) -> np.ndarray:
    """chi = [K_1, C_1, ..., K_N, C_N, u_1x, u_1y, ..., u_Nx, u_Ny] (paper Sec. 3.1)."""
    return np.concatenate([np.column_stack([k_s2, c_s1]).ravel(), np.asarray(u_m_s3).ravel()])


def unpack_chi(chi: np.ndarray, n_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`pack_chi`."""
    kc = np.asarray(chi[: 2 * n_steps]).reshape(n_steps, 2)
    return kc[:, 0].copy(), kc[:, 1].copy(), np.asarray(chi[2 * n_steps:]).reshape(n_steps, 2).copy()


@lru_cache(maxsize=16)
def _rollout_function(n_steps: int, fec_mode: FecMode) -> ca.Function:
    dyn, _ = stage_functions(fec_mode)
    x0 = ca.MX.sym("x0", state_size(fec_mode))
    w = ca.MX.sym("w", NW, n_steps)
    ps = ca.MX.sym("p_stage", NP_STAGE, n_steps)
    pg = ca.MX.sym("p_global", global_size(fec_mode))
    acc = dyn.mapaccum("rollout", n_steps)
    xs = acc(x0, w, ps, ca.repmat(pg, 1, n_steps))
    return ca.Function("state_rollout", [x0, w, ps, pg], [xs])


def state_rollout(inst: PreviewInstance, k_s2: np.ndarray, c_s1: np.ndarray, u_m_s3: np.ndarray
                  ) -> np.ndarray:
    """States x_1..x_N (N x NX) for a decision (one CasADi mapaccum call)."""
    f = _rollout_function(inst.n_steps, inst.fec_mode)
    w = np.vstack([k_s2, c_s1, np.asarray(u_m_s3).T])
    xs = f(initial_state(inst), w, stage_parameters(inst).T, global_parameters(inst))
    return np.asarray(xs).T


def stage_zmp(inst: PreviewInstance, k_s2: np.ndarray, c_s1: np.ndarray, u_m_s3: np.ndarray) -> np.ndarray:
    """ZMP p_1..p_N (N x 2, m) of a decision by the CasADi stage cost function on its rollout (the
    twin of :func:`ocp_preview.problem.cost.evaluate_cost`'s ``zmp_m``)."""
    _, cost = stage_functions(inst.fec_mode)
    xs, ps, pg = state_rollout(inst, k_s2, c_s1, u_m_s3), stage_parameters(inst), global_parameters(inst)
    w = np.column_stack([k_s2, c_s1, u_m_s3])
    return np.array([np.asarray(cost(xs[i], w[i], ps[i], pg)[1]).ravel() for i in range(inst.n_steps)])
