"""Reference solver: IPOPT on the lifted (multiple-shooting) NLP with the exact Hessian.

Same optimum as the condensed 4N problem of the paper (docs/formulation.md section 5) but sparse and
banded. One ``nlpsol`` is built per (N, fec_mode) and cached; instance data are parameters.
Warm start: a previous result (usually shifted by one step) gives the gains and jerks; the states
are re-simulated from them (dynamically consistent) and the multipliers, when the previous
result carries them, are shifted alongside.

The reported cost is IPOPT's own objective at its final iterate. Work is bounded by ``max_iter``
and ``max_wall_time_s`` (IPOPT's max_wall_time); Ctrl-C stops IPOPT and raises KeyboardInterrupt
in the caller. Statuses: IPOPT's return status mapped to :class:`SolveStatus` (its own words in
``detail``); a final iterate with M g - Fec_z <= 0 somewhere (the pole of Eq. 1, which the NLP
does not exclude) is INFEASIBLE, not converged.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ocp_preview.errors import InvalidInputError
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.constraints import N_ROWS, N_ZMP_ROWS, check_constraints
from ocp_preview.problem.cost import constant_gains
from ocp_preview.problem.instance import PreviewInstance
from ocp_preview.problem.symbolic import NW, lifted_nlp, parameter_vector, state_rollout
from ocp_preview.problem.symbolic_constraints import (
    constrained_nlp,
    constraint_vector,
    inequality_bounds,
    nlp_rows,
    stagewise_rows,
)
from ocp_preview.solvers.base import (
    SolveResult,
    SolveStatus,
    Timer,
    check_warm_start,
    reraise_interrupt,
    support_margin_n,
)


@dataclass(frozen=True)
class IpoptOptions:
    """tol: IPOPT's (scaled) convergence tolerance; max_iter: iteration limit; mu_init_warm:
    initial barrier parameter when warm-started (cold starts use IPOPT's default 0.1);
    print_level: IPOPT verbosity (0 silent); linear_solver: IPOPT's sparse linear solver;
    max_wall_time_s: wall-time limit of one solve (IPOPT's max_wall_time)."""

    tol: float = 1e-9
    max_iter: int = 300
    mu_init_warm: float = 1e-6
    print_level: int = 0
    linear_solver: str = "mumps"
    max_wall_time_s: float = 300.0

    def __post_init__(self) -> None:
        if not self.tol > 0:
            raise InvalidInputError("tol", f"must be > 0, got {self.tol}")
        if self.max_iter < 1:
            raise InvalidInputError("max_iter", f"must be >= 1, got {self.max_iter}")
        if not self.max_wall_time_s > 0:
            raise InvalidInputError("max_wall_time_s", f"must be > 0, got {self.max_wall_time_s}")


#: IPOPT's return status -> SolveStatus (anything else: NUMERICAL_FAILURE).
_IPOPT_STATUS = {
    "Solve_Succeeded": SolveStatus.CONVERGED,
    "Solved_To_Acceptable_Level": SolveStatus.CONVERGED,
    "Maximum_Iterations_Exceeded": SolveStatus.MAX_ITERATIONS,
    "Maximum_CpuTime_Exceeded": SolveStatus.TIME_LIMIT,
    "Maximum_WallTime_Exceeded": SolveStatus.TIME_LIMIT,
    "Infeasible_Problem_Detected": SolveStatus.INFEASIBLE,
    "User_Requested_Stop": SolveStatus.INTERRUPTED,
}


#: IPOPT outcomes that mean "no feasible point found" (with constraints: status INFEASIBLE).
_INFEASIBLE_STATUSES = ("Infeasible_Problem_Detected", "Restoration_Failed", "Search_Direction_Becomes_Too_Small")


class IpoptSolver:
    """IPOPT (CasADi nlpsol) on the lifted NLP of Eq. 13; honours the gain bounds and, when the
    instance has them, the hard constraints of Eqs. C1, C3 as general inequalities.

    With constraints, the result's ``extra`` holds ``stagewise_lam_h`` (N x N_ROWS multipliers,
    warm start), ``constraint_slack_m`` (smallest slack, numpy check) and ``active_constraints``;
    an IPOPT outcome meaning infeasibility (Infeasible_Problem_Detected, Restoration_Failed,
    Search_Direction_Becomes_Too_Small) is reported as status INFEASIBLE with ``success=False``,
    IPOPT's words in ``detail`` (iterations bounded by ``max_iter``, time by ``max_wall_time_s``).
    """

    name = "ipopt"

    def __init__(self, options: IpoptOptions | None = None) -> None:
        self.options = options or IpoptOptions()
        self._solvers: dict[tuple[int, FecMode, bool, bool], ca.Function] = {}

    def _solver(self, n_steps: int, fec_mode: FecMode, warm: bool, constrained: bool = False) -> ca.Function:
        key = (n_steps, fec_mode, warm, constrained)
        if key not in self._solvers:
            # with constraints: the stage inequalities of Eqs. C1, C3 appended to g
            nlp = constrained_nlp(n_steps, fec_mode) if constrained else lifted_nlp(n_steps, fec_mode)
            o = self.options
            ipopt_opts = {
                "tol": o.tol, "max_iter": o.max_iter, "print_level": o.print_level,
                "linear_solver": o.linear_solver, "sb": "yes", "max_wall_time": o.max_wall_time_s,
                # the gain bounds are hard (C dt <= 1): no relaxation of the box
                "bound_relax_factor": 0.0,
            }
            if warm:
                ipopt_opts.update({
                    "mu_init": o.mu_init_warm, "warm_start_init_point": "yes",
                    "warm_start_bound_push": 1e-9, "warm_start_bound_frac": 1e-9,
                    "warm_start_slack_bound_push": 1e-9, "warm_start_slack_bound_frac": 1e-9,
                    "warm_start_mult_bound_push": 1e-9,
                })
            self._solvers[key] = ca.nlpsol(
                f"ipopt_{n_steps}_{fec_mode.name.lower()}{'_constrained' if constrained else ''}", "ipopt",
                {"x": nlp.x, "p": nlp.p, "f": nlp.f, "g": nlp.g},
                {"ipopt": ipopt_opts, "print_time": False, "error_on_fail": False},
            )
        return self._solvers[key]

    def solve(self, instance: PreviewInstance, warm_start: SolveResult | None = None) -> SolveResult:
        with Timer() as timer:
            check_warm_start(instance, warm_start)
            n = instance.n_steps
            nlp = lifted_nlp(n, instance.fec_mode)
            warm = warm_start is not None and "stagewise_lam_x" in warm_start.extra
            constrained = instance.constraints is not None
            solver = self._solver(n, instance.fec_mode, warm, constrained)  # built once per key
            build_time_s = timer.now_s()
            if warm_start is not None:
                k0, c0, u0 = warm_start.k_s2, warm_start.c_s1, warm_start.u_m_s3
            else:
                k0, c0 = constant_gains(instance)
                u0 = np.zeros((n, 2))
            lbx = np.full(nlp.n_var, -np.inf)
            ubx = np.full(nlp.n_var, np.inf)
            ki, ci = nlp.gain_indices()
            b = instance.bounds
            if b is not None:
                lbx[ki], ubx[ki], lbx[ci], ubx[ci] = b.k_min, b.k_max, b.c_min, b.c_max
                k0, c0 = np.clip(k0, b.k_min, b.k_max), np.clip(c0, b.c_min, b.c_max)
            w0 = np.column_stack([k0, c0, u0])
            x0 = np.hstack([w0, state_rollout(instance, k0, c0, u0)]).ravel()
            p = parameter_vector(instance)
            args = {"x0": x0, "p": p, "lbx": lbx, "ubx": ubx, "lbg": 0.0, "ubg": 0.0}
            if constrained:
                lbh, ubh = inequality_bounds(instance)
                args.update(p=np.concatenate([p, constraint_vector(instance)]),
                            lbg=np.concatenate([np.zeros(n * nlp.nx), lbh]),
                            ubg=np.concatenate([np.zeros(n * nlp.nx), ubh]))
            if warm:
                args["lam_x0"] = warm_start.extra["stagewise_lam_x"].ravel()
                args["lam_g0"] = warm_start.extra["stagewise_lam_g"].ravel()
                if constrained:
                    lam_h = warm_start.extra.get("stagewise_lam_h")
                    lam_h = np.zeros(n * N_ZMP_ROWS + N_ROWS - N_ZMP_ROWS) if lam_h is None else nlp_rows(lam_h)
                    args["lam_g0"] = np.concatenate([args["lam_g0"], lam_h])
            with reraise_interrupt():
                sol = solver(**args)
            stats = solver.stats()
            x = np.asarray(sol["x"]).ravel()
            blocks = x.reshape(n, NW + nlp.nx)
            k, c, u = blocks[:, 0].copy(), blocks[:, 1].copy(), blocks[:, 2:4].copy()
            iters = stats.get("iterations", {})
            inf_pr = iters.get("inf_pr", [np.inf])[-1] if iters else np.inf
            inf_du = iters.get("inf_du", [np.inf])[-1] if iters else np.inf
            lam_g = np.asarray(sol["lam_g"]).ravel()
            extra = {
                "stagewise_lam_x": np.asarray(sol["lam_x"]).reshape(n, NW + nlp.nx),
                "stagewise_lam_g": lam_g[: n * nlp.nx].reshape(n, nlp.nx),
                "lifted_x": blocks, "build_time_s": build_time_s,
                "inf_pr": float(inf_pr), "inf_du": float(inf_du),
            }
            detail = str(stats["return_status"])
            status = _IPOPT_STATUS.get(detail, SolveStatus.NUMERICAL_FAILURE)
            if constrained:
                # CasADi's sign convention (lam <= 0 on an active lower bound h >= 0), as the fast solver's
                extra["stagewise_lam_h"] = stagewise_rows(lam_g[n * nlp.nx:], n)
                chk = check_constraints(instance, k, c, u)
                extra.update(constraint_slack_m=chk.worst_m, active_constraints=chk.n_active)
                if detail in _INFEASIBLE_STATUSES:
                    status = SolveStatus.INFEASIBLE
            success = bool(stats["success"]) and status is SolveStatus.CONVERGED
            margin = support_margin_n(instance, blocks[:, NW:])
            if status is SolveStatus.CONVERGED and not margin > 0.0:
                status, success = SolveStatus.INFEASIBLE, False
                detail += f"; M g - Fec_z = {margin:.3g} N <= 0 at IPOPT's point (Eq. 1 undefined)"
        return SolveResult(self.name, k, c, u, float(sol["f"]), status, success,
                           int(stats.get("iter_count", -1)), timer.elapsed_s,
                           evaluations=int(stats.get("n_call_nlp_f", 0)),
                           kkt_residual=float(max(inf_pr, inf_du)), detail=detail, extra=extra)
