"""The paper's scheme (Sec. 3.2): Nelder-Mead over the 2N gains, u from Eq. 14 inside.

scipy's ``adaptive`` Nelder-Mead (Gao and Han 2012) is used: measured far better than the
classic coefficients in 2N = 50 dimensions. Bounds are honoured by scipy (clipping of the
simplex). The evaluation budget and the tolerances are explicit options.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from ocp_preview.errors import InfeasibleModelError, InvalidInputError
from ocp_preview.problem.cost import constant_gains
from ocp_preview.problem.instance import PreviewInstance
from ocp_preview.problem.optimal_jerks import reduced_cost
from ocp_preview.solvers.base import SolveResult, Timer, check_warm_start


@dataclass(frozen=True)
class NelderMeadOptions:
    """max_evaluations: budget of reduced-cost evaluations; xatol (gain units) and fatol
    (cost units): scipy's convergence tolerances; adaptive: dimension-dependent coefficients;
    initial_step: relative size of the initial simplex around the start."""

    max_evaluations: int = 2000
    xatol: float = 1e-4
    fatol: float = 1e-6
    adaptive: bool = True
    initial_step: float = 0.05

    def __post_init__(self) -> None:
        if self.max_evaluations < 1:
            raise InvalidInputError("max_evaluations", f"must be >= 1, got {self.max_evaluations}")
        if not self.initial_step > 0:
            raise InvalidInputError("initial_step", f"must be > 0, got {self.initial_step}")


class NelderMeadSolver:
    """Minimise f(K, C, U(K, C)) (Eq. 13 with Eq. 14 inside) over (K_1, C_1, ..., K_N, C_N)."""

    name = "nelder-mead"

    def __init__(self, options: NelderMeadOptions | None = None) -> None:
        self.options = options or NelderMeadOptions()

    def solve(self, instance: PreviewInstance, warm_start: SolveResult | None = None) -> SolveResult:
        check_warm_start(instance, warm_start)
        n = instance.n_steps
        opts = self.options
        if warm_start is not None:
            k0, c0 = warm_start.k_s2, warm_start.c_s1
        else:
            k0, c0 = constant_gains(instance)
        b = instance.bounds
        bounds = None
        x0 = np.column_stack([k0, c0]).ravel()
        if b is not None:
            lo = np.tile([b.k_min, b.c_min], n)
            hi = np.tile([b.k_max, b.c_max], n)
            x0 = np.clip(x0, lo, hi)
            bounds = scipy.optimize.Bounds(lo, hi)
        step = opts.initial_step * np.where(np.abs(x0) > 1e-8, np.abs(x0), 1.0)
        simplex = np.vstack([x0, x0 + np.diag(step)])
        if b is not None:  # keep the initial simplex feasible: step inwards at an upper bound
            over = simplex > hi
            simplex[over] = np.vstack([x0, x0 - np.diag(step)])[over]

        def fun(x: np.ndarray) -> float:
            try:
                return reduced_cost(instance, x[0::2], x[1::2]).cost
            except InfeasibleModelError:  # M g - Fec_z <= 0 for these gains: outside the model
                return float("inf")

        with Timer() as timer:
            res = scipy.optimize.minimize(
                fun, x0, method="Nelder-Mead", bounds=bounds,
                options={"maxfev": opts.max_evaluations, "maxiter": 10 * opts.max_evaluations,
                         "xatol": opts.xatol, "fatol": opts.fatol, "adaptive": opts.adaptive,
                         "initial_simplex": simplex},
            )
            k, c = res.x[0::2].copy(), res.x[1::2].copy()
            ev = reduced_cost(instance, k, c)
        status = "converged" if res.status == 0 else ("budget_exhausted" if res.status in (1, 2) else
                                                    f"failed: {res.message}")
        return SolveResult(self.name, k, c, ev.u_m_s3, ev.cost, status, res.status == 0,
                           int(res.nit), timer.elapsed_s, evaluations=int(res.nfev))
