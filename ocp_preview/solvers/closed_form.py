"""Eq. 14 alone for fixed gains: the CoM jerks of C1 and C2 (paper Sec. 3.2, 4).

The jerks are exact for the gains held (Eq. 14), the gains are not optimised: status
NOT_OPTIMISED, ``kkt_residual`` the inf-norm of the projected gradient of Eq. 13 over the gains
at that point (cost units per gain unit; the u-part is zero at Eq. 14; NaN when
``gain_gradient=False``: the gradient then is not evaluated, half the call's time), success when the cost is
finite and the held gains lie within the instance's bounds. Its work is one N x N Cholesky
factorisation (no iterations, no time limit needed). Gains that leave Eq. 1 undefined
(M g - Fec_z <= 0) raise ``InfeasibleModelError``: the closed form has no other point to offer.
Unconstrained by design (the paper's scheme): an instance with hard constraints is
refused with ``InvalidInputError`` on the field ``constraints``; solve it with ipopt or fast.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocp_preview.problem.constraints import refuse_constraints
from ocp_preview.problem.cost import constant_gains, gains_within_bounds
from ocp_preview.problem.gradient import projected_gradient
from ocp_preview.problem.instance import PreviewInstance
from ocp_preview.problem.optimal_jerks import reduced_cost
from ocp_preview.solvers.base import SolveResult, SolveStatus, Timer, check_warm_start


@dataclass(frozen=True)
class ClosedFormOptions:
    """Gains held over the horizon: K (1/s^2) and C (1/s); None takes the instance's Kbar, Cbar.
    gain_gradient: evaluate the projected gain gradient reported as ``kkt_residual`` (False: NaN;
    the preview controller's loops never read it)."""

    k_s2: float | None = None
    c_s1: float | None = None
    gain_gradient: bool = True


class ClosedFormSolver:
    """u = Eq. 14 for K_i = K, C_i = C (default Kbar, Cbar); exact in u, gains not optimised."""

    name = "closed-form"

    def __init__(self, options: ClosedFormOptions | None = None) -> None:
        self.options = options or ClosedFormOptions()

    def solve(self, instance: PreviewInstance, warm_start: SolveResult | None = None) -> SolveResult:
        refuse_constraints(instance, "closed-form")  # unconstrained by design
        with Timer() as timer:
            check_warm_start(instance, warm_start)
            k, c = constant_gains(instance, self.options.k_s2, self.options.c_s1)
            ev = reduced_cost(instance, k, c)
            finite = bool(np.isfinite(ev.cost))
            if not self.options.gain_gradient:
                kkt = float("nan")
            elif finite:
                kkt = float(np.max(np.abs(projected_gradient(instance, k, c, ev.u_m_s3)[:, :2])))
            else:
                kkt = float("inf")
            inside = gains_within_bounds(instance, k, c)
        detail = f"Eq. 14 for K = {k[0]:.6g}, C = {c[0]:.6g} (gains not optimised)"
        if not self.options.gain_gradient:
            detail += "; gain gradient not evaluated"
        if not inside:
            detail += "; the gains lie outside the bounds"
        return SolveResult(self.name, k, c, ev.u_m_s3, ev.cost, SolveStatus.NOT_OPTIMISED, finite and inside,
                           0, timer.elapsed_s, evaluations=1, kkt_residual=kkt, detail=detail)
