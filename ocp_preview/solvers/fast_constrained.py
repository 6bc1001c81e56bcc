"""The fast solver on instances with hard constraints (Eqs. C1, C3).

``FastSolver.solve`` hands an instance with ``constraints`` to :func:`solve_constrained`: the same
primal-dual interior-point Newton method as the unconstrained engine (compiled, one call per
iteration, Riccati recursion for the step), with the stage inequalities h_i(x_i) >= 0 held by
slacks under the same log barrier (:mod:`ocp_preview.solvers.riccati_constrained`), the same
step-length barrier update (:func:`ocp_preview.solvers.ipm_schedule.step_length_barrier`; the
unconstrained engine's default monotone update is not used here, it was not measured on
constrained walks), the same inertia correction and the same convergence test:
KKT residual <= tol at the final barrier, the residual now including the inequality multipliers
(stationarity with -J_h' y, |h - s| in the primal part, s y in the complementarity).

Once the iterates stall at the final barrier (a KKT residual not cut tenfold by a step), the Newton
steps are refined (``riccati_constrained`` docstring; ``FastOptions.constrained_refinement``): the
precision floor of the condensed step with strongly active rows, docs/solvers.md section 12. Solves
that do not stall run the unrefined step (one skipped conditional call per iteration; same iterations,
costs equal to a few ulp, measured).

Differences from the unconstrained path, documented: no fatrop safety net (its oracle has no
inequalities), no projected rescue step and no real-time iteration (a constrained solve always
iterates to convergence or ``constrained_max_iter``); gains fixed by equal bounds (C1, C2 with
constraints) are pinned in the Newton step instead of handed to Eq. 14 (which cannot hold the
constraints). Warm start: the previous solution shifted, with the equality, bound and inequality
multipliers (``stagewise_lam_h``, CasADi's sign: -y, the layout IPOPT's results use). A solve
that does not converge in ``constrained_max_iter`` iterations or ``max_wall_time_s`` is reported
(MAX_ITERATIONS, TIME_LIMIT, NUMERICAL_FAILURE; the controller decides the fallback); when its
last finite iterate still violates the constraints the status is INFEASIBLE and the detail reads
"infeasible: constraint violation ... m" (a preview that no u, K, C can balance, e.g. a hopeless
force). The library is built with gcc
(once per (N, fec_mode), cached like the unconstrained oracle); without a compiler a
constrained instance is refused with ``SolverError``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from ocp_preview.errors import InvalidInputError, SolverError
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.constraints import N_ROWS, active_rows, constraint_parameters
from ocp_preview.problem.instance import PreviewInstance
from ocp_preview.problem.symbolic import parameter_vector
from ocp_preview.solvers.barrier_start import initial_barrier, initial_bound_multipliers
from ocp_preview.solvers.base import SolveResult, SolveStatus, Timer, check_warm_start
from ocp_preview.solvers.codegen import BuildError, cached_library, compiler
from ocp_preview.solvers.ipm_schedule import InertiaCorrection, step_length_barrier
from ocp_preview.solvers.riccati_constrained import constrained_functions

if TYPE_CHECKING:
    from ocp_preview.solvers.fast import FastSolver

_VIOLATION_TOL_M = 1e-6  # a failed solve whose last iterate violates a row by more is reported "infeasible"
# Iterative refinement of the Newton step (docs/solvers.md section 4): on once an iterate at the final
# barrier has a KKT residual above STALL_RATIO times the previous one's (also at the final barrier);
# then a step whose own residual exceeds REFINE_ABOVE_TOL tol is refined.
STALL_RATIO = 0.1
REFINE_ABOVE_TOL = 0.1


@dataclass(frozen=True)
class ConstrainedLibrary:
    """Compiled ``constrained_ipm_iteration`` and ``constraint_values`` of one (N, fec_mode)."""

    path: Path
    note: str
    build_time_s: float

    def function(self, name: str) -> ca.Function:
        return ca.external(name, str(self.path))


_LIBRARIES: dict[tuple[int, FecMode], ConstrainedLibrary] = {}


def constrained_library(n_steps: int, fec_mode: FecMode, kkt_stationarity: ca.Function) -> ConstrainedLibrary:
    """Generate and compile (once per code hash, cached on disk) the constrained iteration."""
    key = (n_steps, FecMode(fec_mode))
    if key in _LIBRARIES:
        return _LIBRARIES[key]
    t0 = time.perf_counter()
    fns = constrained_functions(n_steps, key[1], kkt_stationarity)
    cc = compiler()
    if cc is None:
        raise SolverError("the fast solver's constrained engine needs a C compiler (gcc); none found")
    stem = f"preview_constrained_{key[1].name.lower()}_{n_steps}"
    try:
        build = cached_library(stem, fns, cc)
    except BuildError as exc:
        raise SolverError(f"compiling the constrained engine failed: {exc}") from exc
    target = build.path
    note = f"compiled ({'built' if build.built else 'cached'} {target})"
    lib = ConstrainedLibrary(target, note, time.perf_counter() - t0)
    _LIBRARIES[key] = lib
    return lib


class _Engine:
    """The buffered compiled calls of one (N, fec_mode) (not re-entrant)."""

    def __init__(self, lib: ConstrainedLibrary) -> None:
        from ocp_preview.solvers.fast import _Buffered

        self.library = lib
        self.iteration = _Buffered(lib.function("constrained_ipm_iteration"))
        self.values = _Buffered(lib.function("constraint_values"))


def solve_constrained(solver: FastSolver, instance: PreviewInstance, warm_start: SolveResult | None,
                      timer: Timer) -> SolveResult:
    """The fast solver's answer on an instance with constraints (module docstring)."""

    check_warm_start(instance, warm_start)
    n = instance.n_steps
    if n < 2:
        raise InvalidInputError("N", "the fast solver's constrained engine needs N >= 2")
    ignored = None
    if warm_start is not None:
        arrays = [warm_start.k_s2, warm_start.c_s1, warm_start.u_m_s3]
        arrays += [v for key, v in warm_start.extra.items() if key.startswith("stagewise_")]
        if not all(np.all(np.isfinite(a)) for a in arrays):
            ignored, warm_start = "non-finite warm start ignored (cold start)", None
    prob = solver.problem(n, instance.fec_mode)
    if not prob.oracle.compiled:
        raise SolverError(f"the fast solver's constrained engine needs the compiled library ({prob.oracle.note})")
    key = (n, instance.fec_mode)
    engines = solver.__dict__.setdefault("_constrained_engines", {})
    if key not in engines:
        engines[key] = _Engine(constrained_library(n, instance.fec_mode, prob.oracle.functions["kkt_stationarity"]))
    engine: _Engine = engines[key]
    build_time_s = timer.now_s()
    out = _newton(solver, prob, engine, instance, warm_start, timer, build_time_s + solver.options.max_wall_time_s)
    if ignored:
        out.info["warm_start_ignored"] = ignored
    out.info["build_time_s"] = build_time_s
    return solver._finish(instance, warm_start, prob, out, timer)


def _newton(solver: FastSolver, prob, engine: _Engine, instance: PreviewInstance,  # noqa: ANN001
            warm_start: SolveResult | None, timer: Timer, deadline_s: float):  # noqa: ANN202
    from ocp_preview.solvers.fast import _Outcome

    o = solver.options
    n = instance.n_steps
    it = engine.iteration
    v, lam, zl, zu, s, y, p_arg, pc_arg, lb, ub, fixed, mu_arg, delta_arg, refine_arg = it.args
    refine_arg[0] = np.inf  # no refinement until the iterates stall at the final barrier
    res = it.res
    p = parameter_vector(instance)
    pc = constraint_parameters(instance.constraints)
    p_arg[:] = p
    pc_arg[:] = pc.ravel()
    w0 = solver._initial_decision(instance, warm_start)
    ws = prob.warm_start_buffered
    ws.args[0][:] = w0.T.ravel()
    ws.args[1][:] = p
    ws()
    v[:] = ws.res[0]
    extra = warm_start.extra if warm_start is not None else {}
    lam_g0 = extra.get("stagewise_lam_g")
    lam[:] = np.asarray(lam_g0).ravel() if lam_g0 is not None else 0.0
    b = instance.bounds
    lb2, ub2, fx2 = lb.reshape(n, 2), ub.reshape(n, 2), fixed.reshape(n, 2)
    if b is None:
        lb2[:], ub2[:], fx2[:] = -np.inf, np.inf, 0.0
    else:
        lb2[:], ub2[:] = (b.k_min, b.c_min), (b.k_max, b.c_max)
        fx2[:] = (float(b.k_min == b.k_max), float(b.c_min == b.c_max))
    warm = warm_start is not None
    mu = initial_barrier(prob.nlp_f_buffered, v, p, o, warm)
    mu_max = mu
    # gain-bound multipliers, as the unconstrained engine (none on a fixed gain)
    zl2, zu2 = initial_bound_multipliers(w0[:2].T, lb2, ub2, extra.get("stagewise_lam_x"), mu, fx2 == 0.0)
    zl.reshape(n, 2)[:] = zl2
    zu.reshape(n, 2)[:] = zu2
    # slacks and inequality multipliers
    vals = engine.values
    vals.args[0][:] = v
    vals.args[1][:] = p
    vals.args[2][:] = pc.ravel()
    vals()
    h0 = vals.res[0].reshape(n, N_ROWS)
    s_floor = o.constrained_slack_floor_warm_m if warm else o.constrained_slack_floor_cold_m
    s2, y2 = s.reshape(n, N_ROWS), y.reshape(n, N_ROWS)
    s2[:] = np.maximum(h0, s_floor)
    lam_h0 = extra.get("stagewise_lam_h")
    y_warm = np.maximum(-np.asarray(lam_h0), 0.0) if lam_h0 is not None else np.zeros((n, N_ROWS))
    y2[:] = np.maximum(y_warm, mu / s2)

    iters, kkt, status, converged = 0, float("inf"), "max_iter", False
    inertia = InertiaCorrection()
    violation = float(np.max(np.maximum(-h0, 0.0)))  # of the last finite iterate
    history: list[tuple[float, float, float, float]] = []
    refined = 0  # Newton steps whose residual was reduced by iterative refinement
    refine_from = None  # first iteration with refinement on
    kkt_final_prev = float("inf")  # KKT residual of the previous iterate if it was at the final barrier
    while iters < o.constrained_max_iter:
        if timer.now_s() > deadline_s:
            status = "time_limit"
            break
        mu_arg[0], delta_arg[0] = mu, inertia.delta
        it()
        if not res[6][0] > 0.0:  # wrong inertia (or nan): regularise and retry this step
            if not inertia.wrong_inertia():
                status = "wrong inertia after regularisation"
                break
            continue
        iters += 1
        scale = max(1.0, res[11][0])
        kkt_new = max(res[9][0], res[10][0] / scale, res[12][0] / scale)
        if not (np.isfinite(kkt_new) and all(np.all(np.isfinite(r)) for r in res[:6])):
            status = "non-finite iterate"  # the iterate before it is returned
            break
        v[:], lam[:], zl[:], zu[:], s[:], y[:] = res[0], res[1], res[2], res[3], res[4], res[5]
        kkt, violation = kkt_new, float(res[13][0])
        history.append((kkt, mu, res[7][0], res[8][0]))
        refined += int(res[15][0] < res[14][0])
        # Final barrier: 0.1 tol max(1, |grad f|), what the complementarity test needs, without the
        # unconstrained engine's mu_min cap: slacks s = mu / y of strongly active rows (y ~ 1e4-1e5)
        # would fall below the resolution of the states (1e-17 m) and the condensed multipliers
        # y+ = mu / s - Sigma ds (Sigma = y / s ~ 1e17) would be rounding noise (measured: stalls at
        # a relative stationarity of 3.6e-7 with mu = 1e-9).
        mu_target = 0.1 * o.tol * max(1.0, res[11][0])
        at_final = mu <= mu_target * (1 + 1e-12)
        if kkt <= o.tol and at_final:
            converged, status = True, "converged"
            break
        # A stall at the final barrier (the residual not cut tenfold by a step) is the precision floor of
        # the condensed step with strongly active rows: refine the steps from now on (docs/solvers.md s. 4).
        if o.constrained_refinement and refine_from is None and at_final and kkt > STALL_RATIO * kkt_final_prev:
            refine_arg[0], refine_from = REFINE_ABOVE_TOL * o.tol, iters + 1
        kkt_final_prev = kkt if at_final else float("inf")
        mu = step_length_barrier(mu, min(res[7][0], res[8][0]), mu_target, mu_max)
        inertia.accepted()
    typed = {"converged": SolveStatus.CONVERGED, "max_iter": SolveStatus.MAX_ITERATIONS,
             "time_limit": SolveStatus.TIME_LIMIT}.get(status, SolveStatus.NUMERICAL_FAILURE)
    if not converged and np.isfinite(violation) and violation > _VIOLATION_TOL_M:
        typed = SolveStatus.INFEASIBLE
        status = f"infeasible: constraint violation {violation:.3g} m after {iters} iterations ({status})"
    x = v.reshape(n, prob.nz).copy()
    lam_x = np.zeros((n, prob.nz))
    lam_x[:, :2] = (zu - zl).reshape(n, 2)
    nf = prob.nlp_f_buffered
    nf.args[0][:] = v
    nf.args[1][:] = p
    nf()
    real = active_rows(instance.constraints, pc)
    vals.args[0][:] = v
    vals()
    h = vals.res[0].reshape(n, N_ROWS)
    info = {"newton_regularisations": inertia.retries, "mu_final": mu, "newton_history": history,
            "stagewise_lam_h": -y.reshape(n, N_ROWS).copy(), "constraint_violation_m": violation,
            "active_constraints": int(np.count_nonzero(real & (np.abs(h) <= 1e-6))),
            "constrained": True, "refined_steps": refined, "refinement_from_iteration": refine_from}
    return _Outcome("newton", x, lam.reshape(n, prob.nx).copy(), lam_x, float(nf.res[0][0]), converged, iters, kkt,
                    typed, f"{status} (constrained)", info)
