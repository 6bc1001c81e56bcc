"""Real-time solver of the coupled preview OCP: fatrop on the lifted NLP with a compiled oracle.

Same optimum as the reference (IPOPT on the lifted NLP, FORMULATION section 5), found by fatrop
(an interior-point method exploiting the stage structure with a Riccati recursion) fed by the
compiled per-step derivative oracle of :mod:`ocp_preview.solvers.fatrop_oracle`. Warm start: the
gains and jerks of a previous result (normally shifted by one step), clipped to the gain bounds,
the states re-simulated inside the compiled library (``warm_start_x``), and a small initial barrier
parameter (``mu_init``). fatrop 1.1.8 takes no multiplier warm start.

``real_time_iteration=True`` stops fatrop after ``rti_iterations`` iterations (fatrop's
``max_iter``; one iteration is two Newton steps) and returns that iterate: a real-time
iteration. Its ``status`` starts with "rti" and ``success`` is True only if it happens to meet the
tolerance. fatrop holds the bounds through slacks, so an iterate (in particular an early-stopped
one) can sit outside them: the gains are projected onto the bounds and the cost re-evaluated on
the re-simulated states (inside the timed solve).

Honest status. ``kkt_residual`` = max(primal infeasibility |g|_inf, dual infeasibility relative to
max(1, |grad f|_inf)), where the dual infeasibility is the stationarity |grad f + J' lam_g + lam_x|
of fatrop's own multipliers, plus the sign violation of lam_x at active bounds. On failure
(fatrop not converged in converged mode, any non-finite iterate, or gains outside the bounds by
more than 1e-6) the documented fallback is returned with ``success=False``:
"fallback:shifted (fatrop: <status>)" = the warm start itself (the previous solution, shifted by
the caller), or without a warm start "fallback:closed-form (fatrop: <status>)" = Eq. 14 with
constant Kbar, Cbar (the C2 closed form, ``ClosedFormSolver``). ``fallback=False`` raises
``SolverError`` instead.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ocp_preview.errors import InvalidInputError, SolverError
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.cost import constant_gains
from ocp_preview.problem.instance import GainBounds, PreviewInstance
from ocp_preview.problem.symbolic import NW, lifted_nlp, parameter_vector
from ocp_preview.solvers.base import SolveResult, Timer, check_warm_start
from ocp_preview.solvers.closed_form import ClosedFormSolver
from ocp_preview.solvers.fatrop_oracle import NZ, OracleLibrary, fatrop_structure, oracle_library

_BOUND_ACTIVE = 1e-6  # relative distance below which a gain counts as sitting on its bound


@dataclass(frozen=True)
class FastOptions:
    """Options of the fast solver.

    tol: fatrop's convergence tolerance (scaled KKT error, like IPOPT's tol); max_iter: iteration
    limit of a converged solve; mu_init: initial barrier parameter of a warm-started solve;
    mu_init_cold: the same without a warm start; real_time_iteration: stop after
    ``rti_iterations`` fatrop iterations and return the iterate (see module docstring);
    compile_oracle: compile the derivative oracle with the C compiler (False: interpreted SX
    problem, about 3-5x slower); fallback: on failure return the documented fallback instead of
    raising; print_level: fatrop verbosity (0 silent).
    """

    tol: float = 1e-9
    max_iter: int = 100
    mu_init: float = 1e-6
    mu_init_cold: float = 1e-1
    real_time_iteration: bool = False
    rti_iterations: int = 1
    compile_oracle: bool = True
    fallback: bool = True
    print_level: int = 0

    def __post_init__(self) -> None:
        if not self.tol > 0:
            raise InvalidInputError("tol", f"must be > 0, got {self.tol}")
        if self.max_iter < 1:
            raise InvalidInputError("max_iter", f"must be >= 1, got {self.max_iter}")
        if self.rti_iterations < 1:
            raise InvalidInputError("rti_iterations", f"must be >= 1, got {self.rti_iterations}")
        for name in ("mu_init", "mu_init_cold"):
            if not getattr(self, name) > 0:
                raise InvalidInputError(name, f"must be > 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class _Problem:
    """Everything built once per (N, fec_mode): the oracle and its fatrop solvers."""

    oracle: OracleLibrary
    warm_start_x: ca.Function
    kkt_stationarity: ca.Function
    nlp_f: ca.Function
    solver_warm: ca.Function
    solver_cold: ca.Function
    interpreted_note: str | None


class FastSolver:
    """fatrop + compiled stage-wise oracle on the lifted NLP of Eq. 13; honours the gain bounds."""

    name = "fast"

    def __init__(self, options: FastOptions | None = None) -> None:
        self.options = options or FastOptions()
        self._problems: dict[tuple[int, FecMode], _Problem] = {}
        self._bounds: dict[tuple[int, GainBounds | None], tuple[np.ndarray, np.ndarray]] = {}

    # ------------------------------------------------------------------ building
    def _nlpsol(self, name: str, oracle: OracleLibrary, n: int, fec_mode: FecMode, mu_init: float
                ) -> ca.Function:
        o = self.options
        iters = o.rti_iterations if o.real_time_iteration else o.max_iter
        opts: dict[str, Any] = {
            "print_time": False, "calc_lam_p": False, "error_on_fail": False,
            "fatrop": {"print_level": o.print_level, "tol": o.tol, "max_iter": iters, "mu_init": mu_init},
            **fatrop_structure(n),
        }
        if oracle.compiled:
            return ca.nlpsol(name, "fatrop", str(oracle.path), opts)
        nlp = lifted_nlp(n, fec_mode)
        return ca.nlpsol(name, "fatrop", {"x": nlp.x, "p": nlp.p, "f": nlp.f, "g": nlp.g}, opts)

    def problem(self, n_steps: int, fec_mode: FecMode) -> _Problem:
        """The cached problem of (n_steps, fec_mode), built (and compiled) on first use."""
        key = (n_steps, FecMode(fec_mode))
        if key not in self._problems:
            oracle = oracle_library(n_steps, key[1], self.options.compile_oracle)
            stem = f"fast_{n_steps}_{key[1].value}"
            self._problems[key] = _Problem(
                oracle, oracle.function("warm_start_x"), oracle.function("kkt_stationarity"),
                oracle.function("nlp_f"),
                self._nlpsol(stem + "_warm", oracle, n_steps, key[1], self.options.mu_init),
                self._nlpsol(stem + "_cold", oracle, n_steps, key[1], self.options.mu_init_cold),
                None if oracle.compiled else oracle.note,
            )
        return self._problems[key]

    def _variable_bounds(self, n: int, bounds: GainBounds | None) -> tuple[np.ndarray, np.ndarray]:
        key = (n, bounds)
        if key not in self._bounds:
            lbx = np.full(NZ * n, -np.inf)
            ubx = np.full(NZ * n, np.inf)
            if bounds is not None:
                lbx[0::NZ], ubx[0::NZ] = bounds.k_min, bounds.k_max
                lbx[1::NZ], ubx[1::NZ] = bounds.c_min, bounds.c_max
            self._bounds[key] = (lbx, ubx)
        return self._bounds[key]

    # ------------------------------------------------------------------ solving
    def solve(self, instance: PreviewInstance, warm_start: SolveResult | None = None) -> SolveResult:
        check_warm_start(instance, warm_start)
        n = instance.n_steps
        o = self.options
        prob = self.problem(n, instance.fec_mode)
        lbx, ubx = self._variable_bounds(n, instance.bounds)
        with Timer() as timer:
            if warm_start is not None:
                k0, c0, u0 = warm_start.k_s2, warm_start.c_s1, warm_start.u_m_s3
            else:
                k0, c0 = constant_gains(instance)
                u0 = np.zeros((n, 2))
            b = instance.bounds
            if b is not None:
                k0, c0 = np.clip(k0, b.k_min, b.k_max), np.clip(c0, b.c_min, b.c_max)
            p = parameter_vector(instance)
            w0 = np.vstack([k0, c0, np.asarray(u0).T])
            x0 = prob.warm_start_x(w0, p)
            solver = prob.solver_warm if warm_start is not None else prob.solver_cold
            sol = solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
            stats = solver.stats()
        x = np.asarray(sol["x"]).ravel()
        blocks = x.reshape(n, NZ)
        k, c, u = blocks[:, 0].copy(), blocks[:, 1].copy(), blocks[:, 2:NW].copy()
        cost = float(sol["f"])
        prim, dual = self._kkt(prob, x, p, sol, lbx, ubx)
        kkt = max(prim, dual)
        fatrop_status = f"{stats.get('unified_return_status', '?')}"
        converged = bool(stats.get("success", False))
        iters = int(stats.get("iter_count", -1))
        extra: dict[str, Any] = {
            "lifted_x": blocks, "primal_infeasibility": prim, "dual_infeasibility": dual,
            "oracle": prob.oracle.note, "fatrop_status": fatrop_status,
            "fatrop_return_flag": stats.get("fatrop", {}).get("return_flag"),
            "warm": warm_start is not None,
        }
        suffix = "" if prob.interpreted_note is None else f" [{prob.interpreted_note}]"
        finite = bool(np.all(np.isfinite(x)) and np.isfinite(cost))
        in_bounds = finite and bool(np.all(x >= lbx - _BOUND_ACTIVE * (1 + np.abs(lbx)))
                                    and np.all(x <= ubx + _BOUND_ACTIVE * (1 + np.abs(ubx))))
        rti_ok = o.real_time_iteration and finite
        if rti_ok or (converged and in_bounds):
            # fatrop's bounds hold through slacks, so an iterate may sit marginally (or, stopped early,
            # visibly) outside them: project the gains and re-evaluate the cost on the re-simulated states.
            t_proj = time.perf_counter()
            b = instance.bounds
            if b is not None:
                kp, cp = np.clip(k, b.k_min, b.k_max), np.clip(c, b.c_min, b.c_max)
                if np.any(kp != k) or np.any(cp != c):
                    extra["projected_gains_by"] = float(max(np.max(np.abs(kp - k)), np.max(np.abs(cp - c))))
                    k, c = kp, cp
                    cost = float(prob.nlp_f(prob.warm_start_x(np.vstack([k, c, u.T]), p), p))
            elapsed = timer.elapsed_s + time.perf_counter() - t_proj
            if o.real_time_iteration:
                success = converged and in_bounds
                status = f"rti:{fatrop_status}{suffix}"
            else:
                success, status = True, f"{fatrop_status}{suffix}"
            return SolveResult(self.name, k, c, u, cost, status, success, iters, elapsed,
                               int(stats.get("n_call_nlp_f", 0)), kkt, extra)
        reason = fatrop_status if finite else f"{fatrop_status}, non-finite iterate"
        if finite and not in_bounds:
            reason += ", gains outside bounds"
        if not o.fallback:
            raise SolverError(f"fast solver failed (fatrop: {reason})")
        return self._fallback(instance, warm_start, prob, reason + suffix, iters, timer.elapsed_s, kkt,
                              extra)

    def _kkt(self, prob: _Problem, x: np.ndarray, p: np.ndarray, sol: dict[str, ca.DM],
             lbx: np.ndarray, ubx: np.ndarray) -> tuple[float, float]:
        """(primal infeasibility, relative dual infeasibility) at fatrop's primal-dual point."""
        g = np.asarray(sol["g"]).ravel()
        lam_x = np.asarray(sol["lam_x"]).ravel()
        if not (np.all(np.isfinite(g)) and np.all(np.isfinite(lam_x)) and np.all(np.isfinite(x))):
            return float("inf"), float("inf")
        stat, grad_norm = prob.kkt_stationarity(x, p, sol["lam_g"], lam_x)
        # lam_x < 0 at an active lower bound, > 0 at an active upper bound (CasADi's convention),
        # 0 away from the bounds.
        at_lb = x - lbx <= _BOUND_ACTIVE * (1 + np.abs(lbx))
        at_ub = ubx - x <= _BOUND_ACTIVE * (1 + np.abs(ubx))
        wrong = np.where(at_lb, np.maximum(lam_x, 0.0), 0.0) + np.where(at_ub, np.maximum(-lam_x, 0.0), 0.0)
        wrong = np.where(at_lb | at_ub, wrong, np.abs(lam_x))
        dual = max(float(np.max(np.abs(np.asarray(stat)))), float(np.max(wrong)))
        return float(np.max(np.abs(g))), dual / max(1.0, float(grad_norm))

    def _fallback(self, instance: PreviewInstance, warm_start: SolveResult | None, prob: _Problem,
                  reason: str, iters: int, elapsed_s: float, kkt: float, extra: dict[str, Any]
                  ) -> SolveResult:
        with Timer() as timer:
            if warm_start is not None:
                k, c, u = warm_start.k_s2.copy(), warm_start.c_s1.copy(), warm_start.u_m_s3.copy()
                b = instance.bounds
                if b is not None:
                    k, c = np.clip(k, b.k_min, b.k_max), np.clip(c, b.c_min, b.c_max)
                kind = "shifted"
            else:
                cf = ClosedFormSolver().solve(instance)
                k, c, u = cf.k_s2, cf.c_s1, cf.u_m_s3
                kind = "closed-form"
            p = parameter_vector(instance)
            v = prob.warm_start_x(np.vstack([k, c, u.T]), p)
            cost = float(prob.nlp_f(v, p))
        extra = {**extra, "fallback": kind, "failed_kkt_residual": kkt}
        return SolveResult(self.name, k, c, u, cost, f"fallback:{kind} (fatrop: {reason})", False, iters,
                           elapsed_s + timer.elapsed_s, 0, float("inf"), extra)
