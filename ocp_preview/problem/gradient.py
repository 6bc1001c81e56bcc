"""Gradient of Eq. 13 over the decision (K, C, u) and the projected-gradient optimality measure.

Single shooting over the stage functions of :mod:`ocp_preview.problem.symbolic` with one
``mapaccum`` (build time and size independent of N), reverse-mode derivative. At a first-order
(KKT) point of the bounded problem the projected gradient vanishes: components of the gradient
that push a gain out through an active bound are dropped. The u-part of the gradient is zero at
Eq. 14 (the jerks are optimal for the gains), so at the closed form the measure is the gradient
over the gains.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from ocp_preview.models.hand import FecMode
from ocp_preview.problem.instance import PreviewInstance
from ocp_preview.problem.symbolic import (
    NP_STAGE,
    NW,
    global_parameters,
    global_size,
    stage_functions,
    stage_parameters,
    state_size,
)


@lru_cache(maxsize=64)
def _cost_gradient_function(n_steps: int, fec_mode: FecMode) -> ca.Function:
    dyn, cost = stage_functions(FecMode(fec_mode))
    w = ca.MX.sym("w", NW, n_steps)
    ps = ca.MX.sym("p_stage", NP_STAGE, n_steps)
    n_global = global_size(fec_mode)
    pg = ca.MX.sym("p_global", n_global)
    x0 = pg[n_global - state_size(fec_mode):]
    xs = dyn.mapaccum("rollout", n_steps)(x0, w, ps, pg)
    f = ca.sum2(cost.map(n_steps)(xs, w, ps, pg)[0])
    return ca.Function("cost_gradient", [w, ps, pg], [f, ca.gradient(f, w)])


def cost_and_gradient(instance: PreviewInstance, k_s2: np.ndarray, c_s1: np.ndarray, u_m_s3: np.ndarray
                      ) -> tuple[float, np.ndarray]:
    """Eq. 13 and its gradient (N x 4: d/dK_i, d/dC_i, d/du_ix, d/du_iy) at a decision."""
    fn = _cost_gradient_function(instance.n_steps, instance.fec_mode)
    w = np.vstack([k_s2, c_s1, np.asarray(u_m_s3).T])
    f, g = fn(w, stage_parameters(instance).T, global_parameters(instance))
    return float(f), np.asarray(g).T


def projected_gradient(instance: PreviewInstance, k_s2: np.ndarray, c_s1: np.ndarray, u_m_s3: np.ndarray,
                       active_tol: float = 1e-6) -> np.ndarray:
    """The gradient (N x 4) with the components that push a gain out through a bound it sits on
    (within ``active_tol`` times the bound range) set to zero: zero at a KKT point."""
    _, g = cost_and_gradient(instance, k_s2, c_s1, u_m_s3)
    b = instance.bounds
    if b is None:
        return g
    g = g.copy()
    for col, (v, lo, hi) in enumerate(((k_s2, b.k_min, b.k_max), (c_s1, b.c_min, b.c_max))):
        tol = active_tol * max(1.0, hi - lo)
        at_lo = np.asarray(v) <= lo + tol
        at_hi = np.asarray(v) >= hi - tol
        gc = g[:, col]
        gc[at_lo & (gc > 0)] = 0.0  # descent direction -g points below the lower bound
        gc[at_hi & (gc < 0)] = 0.0
    return g
