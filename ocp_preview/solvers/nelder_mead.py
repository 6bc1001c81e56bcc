"""The paper's scheme (Sec. 3.2): Nelder-Mead over the 2N gains, u from Eq. 14 inside.

scipy's ``adaptive`` Nelder-Mead (Gao and Han 2012) is used: measured far better than the
classic coefficients in 2N = 50 dimensions. Bounds are honoured by scipy (clipping of the
simplex). The evaluation budget, a wall-time limit and the tolerances are explicit options; on
the time limit the best vertex seen is returned (TIME_LIMIT). Ctrl-C raises KeyboardInterrupt.
Unconstrained by design (the paper's scheme): an instance with hard constraints is
refused with ``InvalidInputError`` on the field ``constraints``; solve it with ipopt or fast.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from ocp_preview.errors import InfeasibleModelError, InvalidInputError
from ocp_preview.problem.constraints import refuse_constraints
from ocp_preview.problem.cost import constant_gains
from ocp_preview.problem.instance import PreviewInstance
from ocp_preview.problem.optimal_jerks import reduced_cost
from ocp_preview.solvers.base import SolveResult, SolveStatus, Timer, check_warm_start


@dataclass(frozen=True)
class NelderMeadOptions:
    """max_evaluations: budget of reduced-cost evaluations; xatol (gain units) and fatol
    (cost units): scipy's convergence tolerances; adaptive: dimension-dependent coefficients;
    initial_step: relative size of the initial simplex around the start; max_wall_time_s:
    wall-time limit of one solve."""

    max_evaluations: int = 2000
    xatol: float = 1e-4
    fatol: float = 1e-6
    adaptive: bool = True
    initial_step: float = 0.05
    max_wall_time_s: float = 300.0

    def __post_init__(self) -> None:
        if not self.max_wall_time_s > 0:
            raise InvalidInputError("max_wall_time_s", f"must be > 0, got {self.max_wall_time_s}")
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
        with Timer() as timer:
            return self._solve(instance, warm_start, timer)

    def _solve(self, instance: PreviewInstance, warm_start: SolveResult | None, timer: Timer) -> SolveResult:
        check_warm_start(instance, warm_start)
        refuse_constraints(instance, "nelder-mead")  # unconstrained by design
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

        best: list = [float("inf"), x0.copy(), 0]  # cost, x, evaluations

        def fun(x: np.ndarray) -> float:
            if timer.now_s() > opts.max_wall_time_s:
                raise _TimeUp
            best[2] += 1
            try:
                f = reduced_cost(instance, x[0::2], x[1::2]).cost
            except InfeasibleModelError:  # M g - Fec_z <= 0 for these gains: outside the model
                return float("inf")
            if f < best[0]:
                best[0], best[1] = f, x.copy()
            return f

        try:
            res = scipy.optimize.minimize(
                fun, x0, method="Nelder-Mead", bounds=bounds,
                options={"maxfev": opts.max_evaluations, "maxiter": 10 * opts.max_evaluations,
                         "xatol": opts.xatol, "fatol": opts.fatol, "adaptive": opts.adaptive,
                         "initial_simplex": simplex},
            )
            x, nit, nfev = res.x, int(res.nit), int(res.nfev)
            status = {0: SolveStatus.CONVERGED, 1: SolveStatus.MAX_ITERATIONS,
                      2: SolveStatus.MAX_ITERATIONS}.get(res.status, SolveStatus.NUMERICAL_FAILURE)
            detail = str(res.message)
        except _TimeUp:
            x, nit, nfev = best[1], -1, best[2]
            status, detail = SolveStatus.TIME_LIMIT, f"wall-time limit {opts.max_wall_time_s} s, best vertex"
        k, c = x[0::2].copy(), x[1::2].copy()
        ev = reduced_cost(instance, k, c)
        return SolveResult(self.name, k, c, ev.u_m_s3, ev.cost, status, status is SolveStatus.CONVERGED,
                           nit, timer.now_s(), evaluations=nfev, detail=detail)


class _TimeUp(Exception):
    """Raised inside the cost function when the wall-time limit is reached."""
