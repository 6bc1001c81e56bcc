"""Eqs. C1 and C3 as CasADi stage functions and the constrained lifted NLP.

Per step i the stage inequality h_i(x_i) >= 0 has ``N_ROWS`` rows (``ocp_preview.problem.constraints``):
h_i = b_i - A_i q_i with q_i = p_i (the ZMP of Eq. 1, the same expression as the cost's, so nonlinear
in the hand state and, through the dynamics, in K, C in the coupled mode) for the first
``N_ZMP_ROWS`` rows and q_i = xi_i (the DCM of Eq. C2) for the last ``N_DCM_ROWS`` rows. A_i, b_i
are parameters (``constraint_parameters``: margin subtracted, unused rows 0 q <= 1), so one graph
serves every instance of the same (N, fec_mode). Only the last step carries DCM rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, lru_cache

import casadi as ca
import numpy as np

from ocp_preview.models.hand import FecMode
from ocp_preview.problem.constraints import (
    N_DCM_ROWS,
    N_ROWS,
    N_ZMP_ROWS,
    NP_CONSTRAINT_STAGE,
    active_rows,
    constraint_parameters,
)
from ocp_preview.problem.instance import PreviewInstance
from ocp_preview.problem.symbolic import (
    NP_STAGE,
    NW,
    _unpack_global,
    global_size,
    lifted_nlp,
    stage_functions,
    state_size,
)


@cache
def stage_constraint_function(fec_mode: FecMode) -> ca.Function:
    """h_i(x_i, p_stage, p_constraint, p_global) (N_ROWS,): Eq. C1 rows, then Eq. C3 rows (>= 0 holds)."""
    fec_mode = FecMode(fec_mode)
    _, cost = stage_functions(fec_mode)
    x = ca.SX.sym("x", state_size(fec_mode))
    ps = ca.SX.sym("p_stage", NP_STAGE)
    pc = ca.SX.sym("p_constraint", NP_CONSTRAINT_STAGE)
    pg = ca.SX.sym("p_global", global_size(fec_mode))
    g = _unpack_global(pg, fec_mode)
    zmp = cost(x, ca.SX.zeros(NW), ps, pg)[1]  # Eq. 1 (the ZMP does not depend on w_i)
    omega = ca.sqrt(g["g"] / g["z"])  # Eq. C2
    xi = ca.vertcat(x[9] + x[10] / omega, x[12] + x[13] / omega)
    normals = ca.reshape(pc[: 2 * N_ROWS], 2, N_ROWS).T  # stored row-major (N_ROWS x 2)
    offsets = pc[2 * N_ROWS:]
    q = ca.vertcat(ca.mtimes(normals[:N_ZMP_ROWS, :], zmp), ca.mtimes(normals[N_ZMP_ROWS:, :], xi))
    return ca.Function("stage_constraints", [x, ps, pc, pg], [offsets - q],
                       ["x", "p_stage", "p_constraint", "p_global"], ["h"])


@dataclass(frozen=True)
class ConstrainedNlp:
    """The lifted NLP with the stage inequalities appended: g = [defects (N NX); h_1[:N_ZMP_ROWS], ...,
    h_{N-1}[:N_ZMP_ROWS], h_N (N_ROWS)] (the DCM rows of Eq. C3 at step N only)."""

    n_steps: int
    fec_mode: FecMode
    x: ca.SX
    p: ca.SX  # [p of lifted_nlp; vec(p_constraint) (N NP_CONSTRAINT_STAGE)]
    f: ca.SX
    g: ca.SX

    @property
    def n_eq(self) -> int:
        return self.n_steps * state_size(self.fec_mode)


@lru_cache(maxsize=16)
def constrained_nlp(n_steps: int, fec_mode: FecMode) -> ConstrainedNlp:
    """Build (once) the constrained lifted NLP for horizon ``n_steps`` and ``fec_mode``."""
    fec_mode = FecMode(fec_mode)
    base = lifted_nlp(n_steps, fec_mode)
    h_fn = stage_constraint_function(fec_mode)
    pc = ca.SX.sym("p_constraint", NP_CONSTRAINT_STAGE, n_steps)
    n_global = global_size(fec_mode)
    pg = base.p[:n_global]
    ps = ca.reshape(base.p[n_global:], NP_STAGE, n_steps)
    xs = ca.reshape(base.x, NW + state_size(fec_mode), n_steps)[NW:, :]
    h = [h_fn(xs[:, i], ps[:, i], pc[:, i], pg) for i in range(n_steps)]
    # the DCM rows only where they can be real (step N): no free padding rows for the NLP solver
    h = [hi[:N_ZMP_ROWS] for hi in h[:-1]] + [h[-1]]
    return ConstrainedNlp(n_steps, fec_mode, base.x, ca.vertcat(base.p, ca.vec(pc)), base.f,
                          ca.vertcat(base.g, *h))


def constraint_vector(inst: PreviewInstance) -> np.ndarray:
    """vec of the (N, NP_CONSTRAINT_STAGE) constraint parameters, step by step."""
    assert inst.constraints is not None
    return constraint_parameters(inst.constraints).ravel()


def inequality_bounds(inst: PreviewInstance) -> tuple[np.ndarray, np.ndarray]:
    """(lbh, ubh) (N N_ROWS,) of the stage inequalities: [0, inf) on real rows, free on padding."""
    assert inst.constraints is not None
    real = nlp_rows(active_rows(inst.constraints))
    return np.where(real, 0.0, -np.inf), np.full(real.size, np.inf)


def nlp_rows(stagewise: np.ndarray) -> np.ndarray:
    """The (N, N_ROWS) stage-wise layout -> the NLP's row order (ZMP rows of every step, then the DCM
    rows of step N)."""
    a = np.asarray(stagewise)
    return np.concatenate([a[:, :N_ZMP_ROWS].ravel(), a[-1, N_ZMP_ROWS:].ravel()])


def stagewise_rows(rows: np.ndarray, n_steps: int) -> np.ndarray:
    """Inverse of :func:`nlp_rows`: (N, N_ROWS), zeros in the DCM columns of steps 1..N-1."""
    out = np.zeros((n_steps, N_ROWS))
    out[:, :N_ZMP_ROWS] = np.asarray(rows[: n_steps * N_ZMP_ROWS]).reshape(n_steps, N_ZMP_ROWS)
    out[-1, N_ZMP_ROWS:] = rows[n_steps * N_ZMP_ROWS:]
    return out


__all__ = ["N_DCM_ROWS", "N_ROWS", "N_ZMP_ROWS", "ConstrainedNlp", "constrained_nlp", "constraint_vector",
           "inequality_bounds", "nlp_rows", "stage_constraint_function", "stagewise_rows"]
