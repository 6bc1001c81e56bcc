"""Eq. 14 alone for fixed gains: the CoM jerks of C1 and C2 (paper Sec. 3.2, 4)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocp_preview.problem.cost import constant_gains
from ocp_preview.problem.instance import PreviewInstance
from ocp_preview.problem.optimal_jerks import reduced_cost
from ocp_preview.solvers.base import SolveResult, Timer, check_warm_start


@dataclass(frozen=True)
class ClosedFormOptions:
    """Gains held over the horizon: K (1/s^2) and C (1/s); None takes the instance's Kbar, Cbar."""

    k_s2: float | None = None
    c_s1: float | None = None


class ClosedFormSolver:
    """u = Eq. 14 for K_i = K, C_i = C (default Kbar, Cbar); exact, no iterations."""

    name = "closed-form"

    def __init__(self, options: ClosedFormOptions | None = None) -> None:
        self.options = options or ClosedFormOptions()

    def solve(self, instance: PreviewInstance, warm_start: SolveResult | None = None) -> SolveResult:
        check_warm_start(instance, warm_start)
        with Timer() as timer:
            k, c = constant_gains(instance, self.options.k_s2, self.options.c_s1)
            ev = reduced_cost(instance, k, c)
        return SolveResult(self.name, k, c, ev.u_m_s3, ev.cost, "closed_form", bool(np.isfinite(ev.cost)),
                           0, timer.elapsed_s, evaluations=1, kkt_residual=0.0)
