"""Starting point of the fast solver's interior-point iteration, shared by its unconstrained and
constrained engines: the first barrier parameter and the gain-bound multipliers (docs/solvers.md)."""

from __future__ import annotations

from typing import Any

import numpy as np

#: Cold-start barrier parameter at most this fraction of the initial cost (problems of small cost scale).
MU_COLD_COST_FRACTION = 1e-3


def initial_barrier(nlp_f: Any, v: np.ndarray, p: np.ndarray, options: Any, warm: bool) -> float:
    """mu_0: ``options.mu_init`` from a warm start; cold, ``mu_init_cold`` but at most
    MU_COLD_COST_FRACTION of the cost at ``v`` (never below 1e-3 mu_min). ``nlp_f``: the buffered
    cost function (args: variables, parameters)."""
    if warm:
        return float(options.mu_init)
    nlp_f.args[0][:] = v
    nlp_f.args[1][:] = p
    nlp_f()
    f0 = float(nlp_f.res[0][0])
    mu = min(options.mu_init_cold, MU_COLD_COST_FRACTION * f0) if np.isfinite(f0) else options.mu_init_cold
    return max(mu, 1e-3 * options.mu_min)


def initial_bound_multipliers(gains: np.ndarray, lb2: np.ndarray, ub2: np.ndarray, lam_x0: Any, mu: float,
                              free: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(z_lower, z_upper), (N, 2) each, of the gain bounds: the warm start's multipliers (from the
    stage-wise lam_x, sign split) raised to at least mu / distance to the bound; 0 on an infinite
    bound and on a fixed gain (``free`` False)."""
    n = gains.shape[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        sl, su = gains - lb2, ub2 - gains
        if lam_x0 is not None:
            lx = np.asarray(lam_x0)[:, :2]
            zl0, zu0 = np.maximum(-lx, 0.0), np.maximum(lx, 0.0)
        else:
            zl0 = zu0 = np.zeros((n, 2))
        ok = np.ones((n, 2), dtype=bool) if free is None else np.broadcast_to(free, (n, 2))
        zl = np.where(np.isfinite(sl) & ok, np.maximum(zl0, mu / sl), 0.0)
        zu = np.where(np.isfinite(su) & ok, np.maximum(zu0, mu / su), 0.0)
    return zl, zu
