"""Real-time solver of the coupled preview OCP: exact-Hessian Newton on the lifted NLP, compiled.

Same optimum as the reference (IPOPT on the lifted NLP, docs/formulation.md section 5). Two engines share
one compiled library per (N, fec_mode) (:mod:`ocp_preview.solvers.fatrop_oracle`, built with gcc
on first use and cached):

- ``newton`` (default): a primal-dual interior-point method on the gain bounds whose every
  iteration is one compiled call (:mod:`ocp_preview.solvers.riccati`): the stage-wise exact
  Lagrangian Hessian, a Riccati recursion for the Newton step, the fraction-to-boundary rule and
  the KKT residuals of the new iterate, called on preallocated numpy buffers (no conversions).
  Warm start: the previous solution shifted (gains, jerks, equality multipliers
  ``stagewise_lam_g``, bound multipliers ``stagewise_lam_x``; IPOPT's results use the same
  layout), states re-simulated in the library (``warm_start_x``). The barrier parameter starts at
  ``mu_init`` (cold: ``mu_init_cold``) and decreases monotonically once the barrier problem is
  solved (``mu_update``; :mod:`ocp_preview.solvers.ipm_schedule`). No line search: from a
  shifted solution the full Newton steps converge quadratically (2-4 iterations). When a
  warm-started step is cut below ``projected_rescue_below`` by the fraction-to-boundary rule (a
  gain wants to cross its bound: the iterate sticks to the boundary), the full Newton step is
  taken instead with the gains projected into the bounds (measured on a receding chain at N = 50:
  5-13 iterations -> 4). When the inertia is wrong (a Cholesky pivot of the Riccati recursion
  <= 0) the step is retried with a primal regularisation (IPOPT's inertia-correction rule,
  :class:`ocp_preview.solvers.ipm_schedule.InertiaCorrection`).
- ``fatrop``: CasADi's fatrop plugin on the same compiled oracle, with its own line search and
  inertia correction. It runs only where the Newton engine cannot, a choice made before solving
  and never after a failure: ``engine="fatrop"``, N = 1, a gain fixed by equal bounds (no
  interior), or no compiled library (no C compiler, ``compile_oracle=False``: fatrop on the
  interpreted problem). The engine used is ``extra["engine"]`` and starts ``detail``.

Why no hand-over from a failed Newton solve to fatrop (as before): one solve, one engine, one
answer; what to do after a failure is the controller's single policy
(:class:`ocp_preview.control.preview.PreviewController`: rescue solver, shifted plan, closed
form). fatrop 1.1.8 has no time limit and CasADi's plugin calls no iteration callback, and it was
measured to loop forever from a non-finite start (dt = 1 s): it gets only finite starts, runs in
a worker thread that the caller waits for with the wall-time limit (CasADi releases the GIL), so
Ctrl-C and the limit reach the caller; an abandoned run keeps its thread until fatrop returns,
and its cached problem is dropped.

``real_time_iteration=True`` (with a warm start) performs exactly one Newton iteration at
mu = mu_init from the shifted primal-dual point and returns it with status REAL_TIME_ITERATION
(not converged by design, ``success`` False, applicable by the controller), with the cost of its
decision evaluated on the re-simulated states and the KKT residual of that iterate.
``rti_step="projected"`` (default) takes the full Newton step with the gains projected into the
bounds, "interior" the fraction-to-boundary step (measured on a receding chain at N = 50: median
cost gap to the optimum 5e-7 projected vs 2e-2 interior, whose cut steps stall at the bounds;
identical at N >= 100). Without a warm start the solve converges (the first call of a real-time
loop).

``newton_budget=n`` (n >= 1, with a warm start, not with RTI) bounds the work of a real-time update:
if the Newton iterations have not converged after n compiled Newton-step calls (accepted
iterations plus inertia-correction retries, each about the same work), the call returns the better by Eq. 13 of
two admissible decisions, the iterate of smallest KKT residual so far and the warm start (the
previous plan shifted), each with its states re-simulated (so both are dynamically consistent
and inside the gain bounds), with status BUDGET (applicable, not converged, ``success`` False;
``extra["budget_choice"]`` says which was kept). Cold starts and converging calls are unchanged.

Instances with hard ZMP / terminal DCM constraints are solved by the constrained
variant of the Newton engine, :mod:`ocp_preview.solvers.fast_constrained` (no fatrop, no RTI).

Honest status. ``kkt_residual`` = max(|g|_inf (defects of the dynamics), |grad f + J' lam_g +
lam_x|_inf / max(1, |grad f|_inf), complementarity / max(1, |grad f|_inf)) at the returned
primal-dual point (for fatrop: the sign and the complementarity |lam| distance of its bound
multipliers in place of the complementarity term). CONVERGED means kkt_residual <= tol (fatrop:
its own scaled test at ``tol``). Otherwise the status says why (MAX_ITERATIONS, TIME_LIMIT,
NUMERICAL_FAILURE; INFEASIBLE for gains outside the bounds or a point across the pole of Eq. 1,
M g - Fec_z <= 0, which the rational NLP does not exclude) and the result is the engine's last
iterate, not a substitute. Gains fixed by equal bounds on both: Eq. 14 (closed form with those
gains) is the exact solution (CONVERGED). Work is bounded by ``newton_max_iter`` / ``max_iter``
and ``max_wall_time_s``; Ctrl-C raises KeyboardInterrupt in the caller.
"""

from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ocp_preview.errors import InvalidInputError
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.cost import constant_gains
from ocp_preview.problem.gradient import projected_gradient
from ocp_preview.problem.instance import GainBounds, PreviewInstance
from ocp_preview.problem.symbolic import NW, lifted_nlp, parameter_vector, state_size
from ocp_preview.solvers.barrier_start import initial_barrier, initial_bound_multipliers
from ocp_preview.solvers.base import SolveResult, SolveStatus, Timer, check_warm_start, support_margin_n
from ocp_preview.solvers.closed_form import ClosedFormOptions, ClosedFormSolver
from ocp_preview.solvers.fatrop_oracle import MAX_COMPILED_N, OracleLibrary, fatrop_structure, oracle_library
from ocp_preview.solvers.ipm_schedule import InertiaCorrection, monotone_barrier, step_length_barrier

_BOUND_ACTIVE = 1e-6  # relative distance below which a gain counts as sitting on its bound


@dataclass(frozen=True)
class FastOptions:
    """Options of the fast solver.

    tol: convergence tolerance on the KKT residual (module docstring; fatrop: its own scaled
    test); max_iter: fatrop's iteration limit; newton_max_iter: Newton iterations before handing
    over to fatrop; mu_init: initial barrier parameter of a warm start (Newton and fatrop, cost
    units); mu_min: final barrier parameter of the Newton engine; mu_update: "monotone" or
    "step-length" (docs/solvers.md section 4); mu_init_cold: Newton's initial
    barrier parameter without a warm start (large: keeps the first iterates central; capped at
    1e-3 of the initial cost for problems of small cost scale);
    fatrop_mu_init_cold: fatrop's one; engine: "newton" (fatrop only where Newton cannot run, module
    docstring) or "fatrop"; newton_cold: use Newton for cold starts too (else fatrop);
    real_time_iteration: one Newton iteration per warm-started call (module docstring);
    newton_budget: 0 (off) or the compiled Newton-step calls (iterations and inertia-correction
    retries) a warm-started call may make before it returns the better of its best iterate and the
    warm start, status BUDGET (module docstring; without
    constraints only: the constrained engine's early iterates need not satisfy them);
    rti_step: "projected" or "interior" RTI step; projected_rescue_below: warm-started Newton steps
    cut below this fraction are replaced by the projected full step (0 disables); bound_push:
    the initial gains are kept this fraction of the bound range inside the bounds;
    compile_oracle: build the compiled library (False: fatrop on the interpreted SX problem,
    several times slower); max_wall_time_s: wall-time limit of one solve (a first call's build
    excluded); print_level: fatrop verbosity (0 silent). With constraints (
    :mod:`ocp_preview.solvers.fast_constrained`): constrained_max_iter: Newton iterations;
    constrained_slack_floor_cold_m / _warm_m: initial slacks are at least this (m);
    constrained_refinement: once the iterates stall at the final barrier, iterative refinement of
    every Newton step whose residual (uncondensed system) exceeds 0.1 tol (False: never; for
    comparisons).
    """

    tol: float = 1e-9
    max_iter: int = 100
    newton_max_iter: int = 200
    mu_init: float = 1e-6
    mu_min: float = 1e-9
    mu_init_cold: float = 1e3
    fatrop_mu_init_cold: float = 1e-1
    bound_push: float = 1e-9
    rti_step: str = "projected"
    projected_rescue_below: float = 0.5
    engine: str = "newton"
    newton_cold: bool = True
    real_time_iteration: bool = False
    newton_budget: int = 0
    compile_oracle: bool = True
    max_wall_time_s: float = 300.0
    print_level: int = 0
    constrained_max_iter: int = 100
    mu_update: str = "monotone"
    constrained_slack_floor_cold_m: float = 1e-2
    constrained_slack_floor_warm_m: float = 1e-6
    constrained_refinement: bool = True

    def __post_init__(self) -> None:
        if not self.tol > 0:
            raise InvalidInputError("tol", f"must be > 0, got {self.tol}")
        for name in ("max_iter", "newton_max_iter", "constrained_max_iter"):
            if getattr(self, name) < 1:
                raise InvalidInputError(name, f"must be >= 1, got {getattr(self, name)}")
        if self.newton_budget < 0:
            raise InvalidInputError("newton_budget", f"must be >= 0 (0: off), got {self.newton_budget}")
        for name in ("mu_init", "mu_min", "mu_init_cold", "fatrop_mu_init_cold", "max_wall_time_s",
                     "constrained_slack_floor_cold_m", "constrained_slack_floor_warm_m"):
            if not getattr(self, name) > 0:
                raise InvalidInputError(name, f"must be > 0, got {getattr(self, name)}")
        if self.mu_min > self.mu_init:
            raise InvalidInputError("mu_min", f"must be <= mu_init = {self.mu_init}, got {self.mu_min}")
        if self.rti_step not in ("projected", "interior"):
            raise InvalidInputError("rti_step", f"expected 'projected' or 'interior', got {self.rti_step!r}")
        if self.mu_update not in ("monotone", "step-length"):
            raise InvalidInputError("mu_update", f"expected 'monotone' or 'step-length', got {self.mu_update!r}")
        if self.engine not in ("newton", "fatrop"):
            raise InvalidInputError("engine", f"expected 'newton' or 'fatrop', got {self.engine!r}")


def _bound_multiplier_violation(v: np.ndarray, lam: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> float:
    """Largest violation of the bound multipliers' optimality conditions: sign (CasADi: lam <= 0
    towards the lower bound, >= 0 towards the upper one) and complementarity |lam| times the
    distance to the nearer bound (cost units)."""
    with np.errstate(invalid="ignore"):
        d_lo, d_up = v - lb, ub - v
        lower = d_lo <= d_up
        dist = np.where(lower, d_lo, d_up)
        sign = np.where(lower, np.maximum(lam, 0.0), np.maximum(-lam, 0.0))
        compl = np.where(np.isfinite(dist), np.abs(lam) * np.maximum(dist, 0.0), np.abs(lam))
    return float(np.max(np.maximum(sign, compl))) if lam.size else 0.0


def _complementarity_error(v: np.ndarray, zl: np.ndarray, zu: np.ndarray, lb2: np.ndarray, ub2: np.ndarray,
                           mu: float) -> float:
    """max |z s - mu| over the finite gain bounds (s: distance of the gain to its bound)."""
    n = lb2.shape[0]
    gains = v.reshape(n, -1)[:, :2]
    with np.errstate(invalid="ignore"):
        cl = np.where(np.isfinite(lb2), np.abs(zl.reshape(n, 2) * (gains - lb2) - mu), 0.0)
        cu = np.where(np.isfinite(ub2), np.abs(zu.reshape(n, 2) * (ub2 - gains) - mu), 0.0)
    return float(max(cl.max(), cu.max()))


class _Buffered:
    """Zero-copy calls of a CasADi Function on preallocated numpy arrays (``Function.buffer``).

    Dense inputs and outputs only; a matrix argument is stored column-major, i.e. a (rows x cols)
    CasADi matrix is the C-ordered numpy array of shape (cols, rows). Not re-entrant.
    """

    def __init__(self, f: ca.Function) -> None:
        self.function = f
        self._buf, self._call = f.buffer()
        self.args = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self.res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self) -> None:
        self._call()


@dataclass(frozen=True)
class _Problem:
    """Everything built once per (N, fec_mode): the library's functions and the fatrop solvers."""

    oracle: OracleLibrary
    warm_start_x: ca.Function
    kkt_stationarity: ca.Function
    nlp_f: ca.Function
    ipm_iteration: _Buffered | None
    warm_start_buffered: _Buffered
    nlp_f_buffered: _Buffered
    kkt_point_buffered: _Buffered | None
    fatrop_warm: ca.Function
    fatrop_cold: ca.Function
    interpreted_note: str | None

    @property
    def nx(self) -> int:
        """State entries per step of the problem's fec_mode."""
        return state_size(self.oracle.fec_mode)

    @property
    def nz(self) -> int:
        """Lifted variables per step (w_i, x_i)."""
        return NW + self.nx


@dataclass
class _Outcome:
    """One engine's answer (numpy), before the status checks of ``_finish``."""

    engine: str
    x: np.ndarray  # (N, NZ) lifted w_i, x_i
    lam_g: np.ndarray  # (N, NX)
    lam_x: np.ndarray  # (N, NZ)
    cost: float
    converged: bool
    iterations: int
    kkt: float
    status: SolveStatus
    detail: str
    info: dict[str, Any] = field(default_factory=dict)
    states: np.ndarray | None = None  # (N, NX) states of the returned decision if not x[:, NW:]


def _resimulated(prob: _Problem, p: np.ndarray, w: np.ndarray) -> tuple[float, np.ndarray]:
    """Eq. 13 of the decision ``w`` (N x NW) on its re-simulated states, and the lifted point (N x NZ)."""
    ws, nf = prob.warm_start_buffered, prob.nlp_f_buffered
    ws.args[0][:] = w.ravel()
    ws.args[1][:] = p
    ws()
    nf.args[0][:] = ws.res[0]
    nf.args[1][:] = p
    nf()
    return float(nf.res[0][0]), ws.res[0].reshape(w.shape[0], -1).copy()


class FastSolver:
    """Compiled Newton / fatrop on the lifted NLP of Eq. 13; honours the gain bounds.

    Caches per (N, fec_mode) what it builds, including the work buffers of the compiled calls:
    one instance must not be used from several threads at once.
    """

    name = "fast"

    def __init__(self, options: FastOptions | None = None) -> None:
        self.options = options or FastOptions()
        self._problems: dict[tuple[int, FecMode], _Problem] = {}
        self._bounds: dict[tuple[int, int, GainBounds | None], tuple[ca.DM, ca.DM, ca.DM, ca.DM]] = {}

    # ------------------------------------------------------------------ building
    def _nlpsol(self, name: str, oracle: OracleLibrary, n: int, fec_mode: FecMode, mu_init: float
                ) -> ca.Function:
        o = self.options
        opts: dict[str, Any] = {
            "print_time": False, "calc_lam_p": False, "error_on_fail": False,
            "fatrop": {"print_level": o.print_level, "tol": o.tol, "max_iter": o.max_iter, "mu_init": mu_init},
            **fatrop_structure(n, state_size(fec_mode)),
        }
        if oracle.compiled:
            return ca.nlpsol(name, "fatrop", str(oracle.path), opts)
        nlp = lifted_nlp(n, fec_mode)
        return ca.nlpsol(name, "fatrop", {"x": nlp.x, "p": nlp.p, "f": nlp.f, "g": nlp.g}, opts)

    def problem(self, n_steps: int, fec_mode: FecMode) -> _Problem:
        """The cached problem of (n_steps, fec_mode), built (and compiled) on first use."""
        key = (n_steps, FecMode(fec_mode))
        if n_steps > MAX_COMPILED_N:
            raise InvalidInputError(
                "N", f"the fast solver builds horizons up to N = {MAX_COMPILED_N} (its compiled code grows with N, "
                f"about 2 min to build at N = 1000); got N = {n_steps}: use the ipopt solver")
        if key not in self._problems:
            oracle = oracle_library(n_steps, key[1], self.options.compile_oracle)
            stem = f"fast_{n_steps}_{key[1].name.lower()}"
            ipm = _Buffered(oracle.function("ipm_iteration")) if oracle.compiled and n_steps >= 2 else None
            warm_start_x, nlp_f = oracle.function("warm_start_x"), oracle.function("nlp_f")
            self._problems[key] = _Problem(
                oracle, warm_start_x, oracle.function("kkt_stationarity"), nlp_f, ipm,
                _Buffered(warm_start_x), _Buffered(nlp_f),
                _Buffered(oracle.function("kkt_point")) if oracle.compiled else None,
                self._nlpsol(stem + "_warm", oracle, n_steps, key[1], self.options.mu_init),
                self._nlpsol(stem + "_cold", oracle, n_steps, key[1], self.options.fatrop_mu_init_cold),
                None if oracle.compiled else oracle.note,
            )
        return self._problems[key]

    def _variable_bounds(self, n: int, nz: int, bounds: GainBounds | None) -> tuple[ca.DM, ca.DM, ca.DM, ca.DM]:
        """(lbx, ubx) over the lifted variables (``nz`` per step) and (lb, ub) (2 x N) of K_i, C_i, as DM."""
        key = (n, nz, bounds)
        if key not in self._bounds:
            lb = np.full((2, n), -np.inf)
            ub = np.full((2, n), np.inf)
            if bounds is not None:
                lb[0], ub[0], lb[1], ub[1] = bounds.k_min, bounds.k_max, bounds.c_min, bounds.c_max
            lbx = np.full((n, nz), -np.inf)
            ubx = np.full((n, nz), np.inf)
            lbx[:, :2], ubx[:, :2] = lb.T, ub.T
            self._bounds[key] = (ca.DM(lbx.ravel()), ca.DM(ubx.ravel()), ca.DM(lb), ca.DM(ub))
        return self._bounds[key]

    # ------------------------------------------------------------------ solving
    def solve(self, instance: PreviewInstance, warm_start: SolveResult | None = None) -> SolveResult:
        with Timer() as timer:
            return self._solve(instance, warm_start, timer)

    def _engine(self, prob: _Problem, instance: PreviewInstance, warm: bool) -> tuple[str, str]:
        """The engine of this solve, chosen before solving, and why."""
        o = self.options
        b = instance.bounds
        if o.engine == "fatrop":
            return "fatrop", "engine='fatrop'"
        if prob.ipm_iteration is None:
            why = "N = 1" if instance.n_steps < 2 else "no compiled library"
            return "fatrop", f"{why}: no Newton engine"
        if b is not None and (b.k_max == b.k_min or b.c_max == b.c_min):
            return "fatrop", "a gain fixed by equal bounds: no interior for the Newton engine"
        if not warm and not o.newton_cold:
            return "fatrop", "cold start with newton_cold=False"
        return "newton", ""

    def _solve(self, instance: PreviewInstance, warm_start: SolveResult | None, timer: Timer) -> SolveResult:
        check_warm_start(instance, warm_start)
        if instance.constraints is not None:  # hard ZMP / DCM constraints: the constrained engine
            if self.options.newton_budget:
                raise InvalidInputError("newton_budget", "must be 0 for instances with constraints (the "
                                        "constrained engine's early iterates need not satisfy them)")
            from ocp_preview.solvers.fast_constrained import solve_constrained

            return solve_constrained(self, instance, warm_start, timer)
        ignored = None
        if warm_start is not None:
            arrays = [warm_start.k_s2, warm_start.c_s1, warm_start.u_m_s3]
            arrays += [v for key, v in warm_start.extra.items() if key.startswith("stagewise_")]
            if not all(np.all(np.isfinite(a)) for a in arrays):
                ignored, warm_start = "non-finite warm start ignored (cold start)", None
        b = instance.bounds
        if b is not None and b.k_min == b.k_max and b.c_min == b.c_max:
            # Both gains fixed: Eq. 14 is the exact minimiser over u (docs/formulation.md section 5).
            r = ClosedFormSolver(ClosedFormOptions(b.k_min, b.c_min)).solve(instance)
            u_grad = float(np.max(np.abs(projected_gradient(instance, r.k_s2, r.c_s1, r.u_m_s3)[:, 2:])))
            return dataclasses.replace(
                r, solver=self.name, status=SolveStatus.CONVERGED, success=r.success, kkt_residual=u_grad,
                solve_time_s=timer.now_s(), detail="closed-form: both gains fixed by the bounds, Eq. 14 is exact",
                extra={"engine": "closed-form", "warm": warm_start is not None})
        n = instance.n_steps
        prob = self.problem(n, instance.fec_mode)
        build_time_s = timer.now_s()
        bounds = self._variable_bounds(n, prob.nz, instance.bounds)
        p_np = parameter_vector(instance)
        w0 = self._initial_decision(instance, warm_start)
        engine, why = self._engine(prob, instance, warm_start is not None)
        rti = self.options.real_time_iteration and warm_start is not None and engine == "newton"
        deadline_s = build_time_s + self.options.max_wall_time_s
        if engine == "newton":
            out = self._solve_newton(prob, p_np, w0, warm_start, instance.bounds, rti, timer, deadline_s)
        else:
            out = self._solve_fatrop(instance, prob, ca.DM(p_np), w0, warm_start is not None, bounds, timer,
                                     deadline_s)
            if why:
                out.info["engine_reason"] = why
        if ignored:
            out.info["warm_start_ignored"] = ignored
        out.info["build_time_s"] = build_time_s
        return self._finish(instance, warm_start, prob, out, timer)

    def _initial_decision(self, instance: PreviewInstance, warm_start: SolveResult | None) -> np.ndarray:
        """w_0 (NW x N): the warm start's gains and jerks (default Kbar, Cbar, 0), inside the bounds."""
        if warm_start is not None:
            k0, c0, u0 = warm_start.k_s2, warm_start.c_s1, warm_start.u_m_s3
        else:
            k0, c0 = constant_gains(instance)
            u0 = np.zeros((instance.n_steps, 2))
        b = instance.bounds
        if b is not None:
            # Strictly inside, as the interior-point iterations need.
            push = self.options.bound_push
            ek, ec = push * (b.k_max - b.k_min), push * (b.c_max - b.c_min)
            k0 = np.clip(k0, b.k_min + ek, b.k_max - ek) if b.k_max > b.k_min else np.full_like(k0, b.k_min)
            c0 = np.clip(c0, b.c_min + ec, b.c_max - ec) if b.c_max > b.c_min else np.full_like(c0, b.c_min)
        return np.vstack([k0, c0, np.asarray(u0).T])

    def _solve_newton(self, prob: _Problem, p: np.ndarray, w0: np.ndarray, warm_start: SolveResult | None,
                      bounds: GainBounds | None, rti: bool, timer: Timer, deadline_s: float) -> _Outcome:
        o = self.options
        n = w0.shape[1]
        ipm = prob.ipm_iteration
        assert ipm is not None
        v, lam, zl, zu, p_arg, lb, ub, mu_arg, delta_arg = ipm.args
        v_new, lam_new, zl_new, zu_new = ipm.res[:4]
        p_arg[:] = p
        ws = prob.warm_start_buffered
        ws.args[0][:] = w0.T.ravel()
        ws.args[1][:] = p
        ws()
        v[:] = ws.res[0]
        extra = warm_start.extra if warm_start is not None else {}
        lam_g0 = extra.get("stagewise_lam_g")
        lam[:] = np.asarray(lam_g0).ravel() if lam_g0 is not None else 0.0
        lb2, ub2 = lb.reshape(n, 2), ub.reshape(n, 2)
        if bounds is None:
            lb2[:], ub2[:] = -np.inf, np.inf
        else:
            lb2[:] = (bounds.k_min, bounds.c_min)
            ub2[:] = (bounds.k_max, bounds.c_max)
        mu = initial_barrier(prob.nlp_f_buffered, v, p, o, warm_start is not None)
        mu_max = mu
        zl2, zu2 = initial_bound_multipliers(w0[:2].T, lb2, ub2, extra.get("stagewise_lam_x"), mu)
        zl.reshape(n, 2)[:] = zl2
        zu.reshape(n, 2)[:] = zu2
        warm = warm_start is not None
        iters, kkt, converged = 0, float("inf"), False
        status, detail = SolveStatus.MAX_ITERATIONS, f"newton_max_iter = {o.newton_max_iter} reached"
        budget = o.newton_budget if warm and not rti else 0
        calls = 0  # compiled Newton-step calls, inertia-correction retries included
        max_iter = 1 if rti else (budget or o.newton_max_iter)
        if budget:
            status, detail = SolveStatus.MAX_ITERATIONS, f"newton_budget = {budget} Newton-step calls reached"
            start = (v.copy(), lam.copy(), zl.copy(), zu.copy())
            best_kkt, best = float("inf"), start
        inertia = InertiaCorrection()
        res = ipm.res
        history: list[tuple[float, float, float, float]] = []  # (kkt, mu, alpha_pr, alpha_du)
        if not np.all(np.isfinite(v)):
            iters = max_iter  # no iteration from a non-finite start
            status, detail = SolveStatus.NUMERICAL_FAILURE, "the initial rollout is not finite"
        while iters < max_iter:
            if timer.now_s() > deadline_s:
                status, detail = SolveStatus.TIME_LIMIT, f"max_wall_time_s = {o.max_wall_time_s} s reached"
                break
            if budget and calls >= budget:
                break
            mu_arg[0], delta_arg[0] = mu, inertia.delta
            ipm()
            calls += 1
            if not res[4][0] > 0.0:  # wrong inertia (or nan): regularise and retry this step
                if not inertia.wrong_inertia():
                    status, detail = SolveStatus.NUMERICAL_FAILURE, "wrong inertia after regularisation"
                    break
                continue
            iters += 1
            if res[5][0] < 1.0 and ((rti and o.rti_step == "projected")
                                    or (not rti and warm and res[5][0] < o.projected_rescue_below)):
                kkt = kkt_mu = self._projected_step(prob, v, lam, zl, zu, lb2, ub2, mu)
            else:
                v[:], lam[:], zl[:], zu[:] = v_new, lam_new, zl_new, zu_new
                scale = max(1.0, res[9][0])
                kkt = float(np.max([res[7][0], res[8][0] / scale, res[10][0] / scale]))  # nan propagates
                kkt_mu = max(res[7][0], res[8][0] / scale)  # the barrier problem's error without complementarity
            history.append((kkt, mu, res[5][0], res[6][0]))
            if not (np.isfinite(kkt) and np.all(np.isfinite(v))):  # CasADi's norm_inf skips nan
                status, detail = SolveStatus.NUMERICAL_FAILURE, "non-finite iterate"
                break
            if budget and kkt < best_kkt:
                best_kkt, best = kkt, (v.copy(), lam.copy(), zl.copy(), zu.copy())
            # Final barrier: mu_min, lower if the gradient scale is small (its complementarity
            # counts in the KKT residual relative to max(1, |grad f|)).
            mu_target = min(o.mu_min, 0.1 * o.tol * max(1.0, res[9][0]))
            if kkt <= o.tol and mu <= mu_target * (1 + 1e-12):
                converged, status, detail = True, SolveStatus.CONVERGED, f"kkt {kkt:.2g} <= tol"
                break
            if o.mu_update == "monotone":
                scale = max(1.0, res[9][0])
                mu = monotone_barrier(mu, lambda m, e=kkt_mu, s=scale: max(
                    e, _complementarity_error(v, zl, zu, lb2, ub2, m) / s), mu_target)
            else:
                mu = step_length_barrier(mu, min(res[5][0], res[6][0]), mu_target, mu_max)
            inertia.accepted()
        if rti and iters == 1 and status is SolveStatus.MAX_ITERATIONS:
            status, detail = SolveStatus.REAL_TIME_ITERATION, f"one Newton iteration, kkt {kkt:.2g}"
        if budget and not converged and status is not SolveStatus.TIME_LIMIT:
            return self._budget_outcome(prob, p, n, start, best, best_kkt, iters, status, detail, inertia.retries,
                                        history, calls)
        x = v.reshape(n, prob.nz).copy()
        lam_x = np.zeros((n, prob.nz))
        lam_x[:, :2] = (zu - zl).reshape(n, 2)
        states = None
        if rti:  # the cost of the decision itself, on its re-simulated states
            cost, lifted = _resimulated(prob, p, x[:, :NW])
            states = lifted[:, NW:]
        else:
            nf = prob.nlp_f_buffered
            nf.args[0][:] = v
            nf.args[1][:] = p
            nf()
            cost = float(nf.res[0][0])
        return _Outcome("newton", x, lam.reshape(n, prob.nx).copy(), lam_x, cost, converged, iters,
                        kkt, status, detail,
                        {"newton_regularisations": inertia.retries, "mu_final": mu, "newton_history": history}, states)

    def _budget_outcome(self, prob: _Problem, p: np.ndarray, n: int, start: tuple, best: tuple, best_kkt: float,
                        iters: int, status: SolveStatus, detail: str, retries: int, history: list,
                        calls: int) -> _Outcome:
        """The better by Eq. 13 of the warm start and the best iterate, each re-simulated (status BUDGET)."""
        candidates = {"warm start": start} if best is start else {"best iterate": best, "warm start": start}
        scored = {}
        for name, (v, lam, zl, zu) in candidates.items():
            scored[name] = (*_resimulated(prob, p, v.reshape(n, prob.nz)[:, :NW]), lam, zl, zu)
        finite = {k: sc for k, sc in scored.items() if np.isfinite(sc[0]) and np.all(np.isfinite(sc[1]))}
        if not finite:
            return _Outcome("newton", start[0].reshape(n, prob.nz).copy(), start[1].reshape(n, prob.nx).copy(),
                            np.zeros((n, prob.nz)), float("nan"), False, iters, float("inf"),
                            SolveStatus.NUMERICAL_FAILURE, f"{detail}; no finite candidate",
                            {"newton_regularisations": retries, "newton_history": history})
        choice = min(finite, key=lambda k: finite[k][0])
        cost, x, lam, zl, zu = finite[choice]
        lam_x = np.zeros((n, prob.nz))
        lam_x[:, :2] = (zu - zl).reshape(n, 2)
        costs = ", ".join(f"{k} {sc[0]:.6g}" for k, sc in scored.items())
        why = f"{detail} ({status.value}); kept the {choice} (Eq. 13: {costs}; best kkt {best_kkt:.2g})"
        return _Outcome("newton", x, lam.reshape(n, prob.nx).copy(), lam_x, cost, False, iters, best_kkt
                        if choice == "best iterate" else float("inf"), SolveStatus.BUDGET, why,
                        {"newton_regularisations": retries, "newton_history": history, "budget_choice": choice,
                         "newton_step_calls": calls},
                        x[:, NW:].copy())

    def _projected_step(self, prob: _Problem, v: np.ndarray, lam: np.ndarray, zl: np.ndarray, zu: np.ndarray,
                        lb2: np.ndarray, ub2: np.ndarray, mu: float) -> float:
        """Full Newton step with the gains projected into the bounds (in place); its KKT residual."""
        ipm = prob.ipm_iteration
        assert ipm is not None
        n = lb2.shape[0]
        dx, lam_qp = ipm.res[11], ipm.res[12]
        z = v.reshape(n, prob.nz)
        sl, su = z[:, :2] - lb2, ub2 - z[:, :2]
        dv = dx.reshape(n, prob.nz)[:, :2]
        with np.errstate(divide="ignore", invalid="ignore"):
            dzl = np.where(np.isfinite(sl), mu / sl - zl.reshape(n, 2) - zl.reshape(n, 2) / sl * dv, 0.0)
            dzu = np.where(np.isfinite(su), mu / su - zu.reshape(n, 2) + zu.reshape(n, 2) / su * dv, 0.0)
            v += dx
            rng = ub2 - lb2
            margin = np.where(np.isfinite(rng), 1e-9 * rng, 0.0)
            z[:, :2] = np.clip(z[:, :2], lb2 + margin, ub2 - margin)
            sl, su = z[:, :2] - lb2, ub2 - z[:, :2]
            zl.reshape(n, 2)[:] = np.where(np.isfinite(sl), np.maximum(zl.reshape(n, 2) + dzl, mu / sl), 0.0)
            zu.reshape(n, 2)[:] = np.where(np.isfinite(su), np.maximum(zu.reshape(n, 2) + dzu, mu / su), 0.0)
        lam[:] = lam_qp
        kp = prob.kkt_point_buffered
        kp.args[0][:] = v
        kp.args[1][:] = ipm.args[4]
        kp.args[2][:] = lam
        lx = kp.args[3].reshape(n, prob.nz)
        lx[:, :2] = (zu - zl).reshape(n, 2)
        kp()
        return float(np.max([kp.res[0][0], kp.res[1][0] / max(1.0, kp.res[2][0])]))  # nan propagates

    def _solve_fatrop(self, instance: PreviewInstance, prob: _Problem, p: ca.DM, w0: np.ndarray, warm: bool,
                      bounds: tuple[ca.DM, ca.DM, ca.DM, ca.DM], timer: Timer, deadline_s: float) -> _Outcome:
        n = w0.shape[1]
        lbx, ubx, _, _ = bounds
        x0 = prob.warm_start_x(ca.DM(w0), p)
        nan = np.full((n, prob.nz), np.nan)
        f0 = float(prob.nlp_f(x0, p)) if np.all(np.isfinite(np.asarray(x0))) else float("nan")
        if not np.isfinite(f0):  # fatrop was measured to loop forever from a nan cost (dt = 1 s)
            return _Outcome("fatrop", np.asarray(x0).reshape(n, prob.nz), np.zeros((n, prob.nx)),
                            np.zeros((n, prob.nz)), f0, False, 0, float("inf"), SolveStatus.NUMERICAL_FAILURE,
                            "the initial rollout or its cost is not finite (fatrop not started)")
        solver = prob.fatrop_warm if warm else prob.fatrop_cold
        box: dict[str, Any] = {}

        def run() -> None:
            try:
                box["sol"] = solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
                box["stats"] = solver.stats()
            except BaseException as exc:  # handed to the caller's thread
                box["error"] = exc

        worker = threading.Thread(target=run, name="fatrop", daemon=True)
        worker.start()
        try:  # short joins: a process-directed SIGINT delivered to another thread still reaches us
            while worker.is_alive() and timer.now_s() < deadline_s:
                worker.join(min(0.05, max(0.0, deadline_s - timer.now_s())))
        except KeyboardInterrupt:
            self._abandon(instance)
            raise
        if worker.is_alive():
            self._abandon(instance)
            return _Outcome("fatrop", nan, np.zeros((n, prob.nx)), np.zeros((n, prob.nz)), float("nan"), False, -1,
                            float("inf"), SolveStatus.TIME_LIMIT,
                            f"max_wall_time_s = {self.options.max_wall_time_s} s reached (fatrop abandoned)")
        if "error" in box:
            raise box["error"]
        sol, stats = box["sol"], box["stats"]
        x = np.asarray(sol["x"]).ravel()
        lam_x = np.asarray(sol["lam_x"]).ravel()
        prim, dual = self._fatrop_kkt(prob, x, p, sol, np.asarray(lbx).ravel(), np.asarray(ubx).ravel())
        detail = str(stats.get("unified_return_status", "?"))
        converged = bool(stats.get("success", False))
        if converged:
            status = SolveStatus.CONVERGED
        elif "MAX_ITER" in detail.upper():
            status = SolveStatus.MAX_ITERATIONS
        else:
            status = SolveStatus.NUMERICAL_FAILURE
        info = {"fatrop_return_flag": stats.get("fatrop", {}).get("return_flag")}
        return _Outcome("fatrop", x.reshape(n, prob.nz), np.asarray(sol["lam_g"]).reshape(n, prob.nx),
                        lam_x.reshape(n, prob.nz), float(sol["f"]), converged,
                        int(stats.get("iter_count", -1)), max(prim, dual), status, detail, info)

    def _abandon(self, instance: PreviewInstance) -> None:
        """Forget the problem whose fatrop run is still going (its solver object is busy)."""
        self._problems.pop((instance.n_steps, FecMode(instance.fec_mode)), None)

    def _fatrop_kkt(self, prob: _Problem, x: np.ndarray, p: ca.DM, sol: dict[str, ca.DM],
                    lbx: np.ndarray, ubx: np.ndarray) -> tuple[float, float]:
        """(primal infeasibility, relative dual infeasibility) at fatrop's primal-dual point."""
        g = np.asarray(sol["g"]).ravel()
        lam_x = np.asarray(sol["lam_x"]).ravel()
        if not (np.all(np.isfinite(g)) and np.all(np.isfinite(lam_x)) and np.all(np.isfinite(x))):
            return float("inf"), float("inf")
        stat, grad_norm = prob.kkt_stationarity(sol["x"], p, sol["lam_g"], sol["lam_x"])
        dual = max(float(np.max(np.abs(np.asarray(stat)))), _bound_multiplier_violation(x, lam_x, lbx, ubx))
        return float(np.max(np.abs(g))), dual / max(1.0, float(grad_norm))

    def _finish(self, instance: PreviewInstance, warm_start: SolveResult | None, prob: _Problem,
                out: _Outcome, timer: Timer) -> SolveResult:
        k, c, u = out.x[:, 0].copy(), out.x[:, 1].copy(), out.x[:, 2:NW].copy()
        extra: dict[str, Any] = {
            "lifted_x": out.x, "stagewise_lam_g": out.lam_g, "stagewise_lam_x": out.lam_x,
            "engine": out.engine, "oracle": prob.oracle.note, "warm": warm_start is not None, **out.info,
        }
        suffix = "" if prob.interpreted_note is None else f" [{prob.interpreted_note}]"
        status, detail, cost = out.status, out.detail, out.cost
        finite = bool(np.all(np.isfinite(out.x)) and np.isfinite(out.cost))
        b = instance.bounds
        in_bounds = finite and (b is None or bool(
            np.all(k >= b.k_min - _BOUND_ACTIVE * (1 + abs(b.k_min)))
            and np.all(k <= b.k_max + _BOUND_ACTIVE * (1 + abs(b.k_max)))
            and np.all(c >= b.c_min - _BOUND_ACTIVE * (1 + abs(b.c_min)))
            and np.all(c <= b.c_max + _BOUND_ACTIVE * (1 + abs(b.c_max)))))
        margin = support_margin_n(instance, out.states if out.states is not None else out.x[:, NW:]) if finite \
            else float("nan")
        if status.applicable:
            if not finite:
                status, detail = SolveStatus.NUMERICAL_FAILURE, detail + "; non-finite iterate"
            elif not in_bounds:
                status, detail = SolveStatus.INFEASIBLE, detail + "; gains outside the bounds"
            elif not margin > 0.0:
                status = SolveStatus.INFEASIBLE
                detail += f"; M g - Fec_z = {margin:.3g} N <= 0 at the solution (Eq. 1 undefined)"
        if status.applicable and b is not None:
            # fatrop holds bounds through slacks: remove a marginal (<= 1e-6) excursion and
            # re-evaluate the cost of the projected decision on its re-simulated states.
            kp, cp = np.clip(k, b.k_min, b.k_max), np.clip(c, b.c_min, b.c_max)
            if np.any(kp != k) or np.any(cp != c):
                extra["projected_gains_by"] = float(max(np.max(np.abs(kp - k)), np.max(np.abs(cp - c))))
                k, c = kp, cp
                p = ca.DM(parameter_vector(instance))
                cost = float(prob.nlp_f(prob.warm_start_x(ca.DM(np.vstack([k, c, u.T])), p), p))
        return SolveResult(self.name, k, c, u, cost, status, status is SolveStatus.CONVERGED, out.iterations,
                           timer.now_s(), 0, out.kkt, f"{out.engine}: {detail}{suffix}", extra)
