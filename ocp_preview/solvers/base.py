"""One interface over the preview OCP solvers: ``solve(instance, solver=...)`` -> SolveResult.

A solver is an object with ``name`` and ``solve(instance, warm_start=None) -> SolveResult``;
it may cache what it builds per (N, fec_mode) so that the receding-horizon loop re-solves
without rebuilding. Building a problem (``ocp_preview.problem``) is separate from solving it.

Every result carries a typed :class:`SolveStatus` (what happened) and a free ``detail`` string
(the solver's own words). Every solver bounds its work (an iteration or evaluation limit and a
wall-time limit, ``max_wall_time_s``) and lets Ctrl-C (KeyboardInterrupt) reach its caller.
A solver never substitutes another answer for its own: the fallback policy belongs to the caller
(:class:`ocp_preview.control.preview.PreviewController`).
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from ocp_preview.errors import InvalidInputError
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.cost import evaluate_cost, gains_within_bounds
from ocp_preview.problem.instance import PreviewInstance


class SolveStatus(StrEnum):
    """What a solve did (the solution file's "status" is the value).

    CONVERGED: optimal to the solver's tolerance. REAL_TIME_ITERATION: one deliberate Newton
    iteration from a warm start (fast solver's RTI), not converged by design, applicable.
    BUDGET: a real-time update's iteration budget used up (fast solver's ``newton_budget``): the
    better of its best iterate and the warm start, re-simulated; not converged, applicable.
    NOT_OPTIMISED: the closed form: u exact (Eq. 14) for gains held at given values, the gains
    themselves not optimised. MAX_ITERATIONS: iteration or evaluation budget used up.
    TIME_LIMIT: wall-time limit reached. INFEASIBLE: the returned point is not admissible (gains
    outside the bounds, M g - Fec_z <= 0 somewhere so Eq. 1 is undefined) or the solver proved
    infeasibility. NUMERICAL_FAILURE: non-finite iterates, wrong inertia, failed step or
    restoration. INTERRUPTED: the solver was asked to stop. SHIFTED: not solved, the previous
    solution shifted by one step (warm starts, the controller's fallback).
    """

    CONVERGED = "converged"
    REAL_TIME_ITERATION = "real_time_iteration"
    NOT_OPTIMISED = "not_optimised"
    BUDGET = "budget"
    MAX_ITERATIONS = "max_iterations"
    TIME_LIMIT = "time_limit"
    INFEASIBLE = "infeasible"
    NUMERICAL_FAILURE = "numerical_failure"
    INTERRUPTED = "interrupted"
    SHIFTED = "shifted"

    @property
    def applicable(self) -> bool:
        """A solution a controller may apply: converged, a real-time iteration, a budgeted update or the
        closed form."""
        return self in (SolveStatus.CONVERGED, SolveStatus.REAL_TIME_ITERATION, SolveStatus.BUDGET,
                        SolveStatus.NOT_OPTIMISED)


@dataclass(frozen=True)
class SolveResult:
    """Solution of one preview OCP.

    k_s2, c_s1: gains K_i (1/s^2), C_i (1/s), (N,); u_m_s3: CoM jerks (N x 2); cost: Eq. 13 at
    the solution as the solver evaluates it; status: what happened (:class:`SolveStatus`);
    success: a valid answer to what was asked (converged; the closed form: finite and within the
    bounds); iterations: solver iterations (Nelder-Mead: simplex iterations); evaluations: cost
    evaluations (0 where not counted); solve_time_s: wall-clock time of the whole ``solve`` call
    (a first call includes building the problem, also in ``extra["build_time_s"]``);
    kkt_residual: the final optimality residual (inf where not defined); detail: the solver's own
    words (return status, reason of a failure, engine); extra: solver-specific data used for warm
    starts (e.g. multipliers), not part of the solution file.
    """

    solver: str
    k_s2: np.ndarray
    c_s1: np.ndarray
    u_m_s3: np.ndarray
    cost: float
    status: str
    success: bool
    iterations: int
    solve_time_s: float
    evaluations: int = 0
    kkt_residual: float = float("inf")
    detail: str = ""
    extra: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "status", SolveStatus(self.status))
        except ValueError:
            raise InvalidInputError(
                "status", f"expected one of {[s.value for s in SolveStatus]}, got {self.status!r}") from None

    def to_dict(self) -> dict[str, Any]:
        """Solution file content (docs/formulation.md section 8); non-finite numbers (a failed solve) as null."""
        return {
            "K": _finite_or_none_list(self.k_s2), "C": _finite_or_none_list(self.c_s1),
            "u": _finite_or_none_list(self.u_m_s3), "cost": _finite_or_none(self.cost), "solver": self.solver,
            "status": self.status.value,
            "detail": self.detail, "success": self.success, "iterations": self.iterations,
            "evaluations": self.evaluations, "kkt_residual": _finite_or_none(self.kkt_residual),
            "solve_time": self.solve_time_s,
        }

    def recomputed_cost(self, instance: PreviewInstance) -> float:
        """Eq. 13 recomputed independently (numpy) at this solution."""
        return evaluate_cost(instance, self.k_s2, self.c_s1, self.u_m_s3).total

    def respects_bounds(self, instance: PreviewInstance, tol: float = 1e-6) -> bool:
        return gains_within_bounds(instance, self.k_s2, self.c_s1, tol)


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _finite_or_none_list(a: np.ndarray) -> list:
    """Nested lists with non-finite entries as None (JSON null: a failed solve's iterate)."""
    a = np.asarray(a, dtype=float)
    return np.where(np.isfinite(a), a, None).tolist()


class Solver(Protocol):
    """What every preview OCP solver provides."""

    name: str

    def solve(self, instance: PreviewInstance, warm_start: SolveResult | None = None) -> SolveResult:
        ...


def shift_solution(result: SolveResult, n_steps: int | None = None) -> SolveResult:
    """The previous solution shifted by one step, the last step repeated (docs/formulation.md section 5).

    ``n_steps`` resizes the horizon (truncate, or repeat the last step).
    """
    n = result.k_s2.shape[0] if n_steps is None else n_steps

    def shift(a: np.ndarray) -> np.ndarray:
        s = np.concatenate([a[1:], a[-1:]], axis=0)
        if s.shape[0] >= n:
            return s[:n]
        return np.concatenate([s, np.repeat(s[-1:], n - s.shape[0], axis=0)], axis=0)

    extra = {k: v for k, v in result.extra.items() if k.startswith("stagewise_")}
    extra = {k: shift(v) for k, v in extra.items()}
    return SolveResult(result.solver, shift(result.k_s2), shift(result.c_s1), shift(result.u_m_s3),
                       float("nan"), SolveStatus.SHIFTED, False, 0, 0.0, detail=f"shifted {result.solver} solution",
                       extra=extra)


class Timer:
    """Wall-clock timer for solve_time_s (perf_counter); ``remaining_s(limit)`` for time limits."""

    def __enter__(self) -> Timer:
        self.start = time.perf_counter()
        self.elapsed_s = 0.0
        return self

    def __exit__(self, *exc: object) -> None:
        self.elapsed_s = time.perf_counter() - self.start

    def now_s(self) -> float:
        """Seconds since the timer started."""
        return time.perf_counter() - self.start


@contextmanager
def reraise_interrupt() -> Iterator[None]:
    """Let Ctrl-C reach the caller through solvers that swallow it (CasADi's IPOPT plugin turns a
    KeyboardInterrupt into the return status NonIpopt_Exception_Thrown): a SIGINT during the block
    is noted and KeyboardInterrupt raised when the block ends. Main thread only (elsewhere a no-op)."""
    previous = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or previous in (signal.SIG_IGN, None):
        yield
        return
    seen = []

    def handler(signum: int, frame: object) -> None:
        seen.append(signum)
        if callable(previous):
            previous(signum, frame)  # the default handler raises KeyboardInterrupt (CasADi stops)
        else:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if seen:
        raise KeyboardInterrupt


def support_margin_n(instance: PreviewInstance, states: np.ndarray) -> float:
    """min_i (M g - Fec_z,i) (N) along lifted states x_1..x_N (N x NX, edd in columns 6:9):
    Eq. 1 needs it > 0; the rational NLP itself does not exclude crossing the pole."""
    mode = instance.fec_mode
    f_z = instance.f_n[:, 2]
    if mode is FecMode.NONE:
        fec_z = np.zeros_like(f_z)
    elif mode is FecMode.DIRECT or mode.uses_arm:  # alpha of the full hand force
        fec_z = f_z
    else:  # Eq. 9: Fec = F - Me edd
        fec_z = f_z - np.asarray(states)[:, 6:9] @ instance.me_kg[2]
    with np.errstate(invalid="ignore"):
        return float(np.min(instance.mass_kg * instance.gravity_m_s2 - fec_z))


def check_warm_start(instance: PreviewInstance, warm_start: SolveResult | None) -> None:
    """Reject a warm start whose horizon does not match the instance."""
    if warm_start is not None and warm_start.k_s2.shape[0] != instance.n_steps:
        raise InvalidInputError(
            "warm_start", f"horizon {warm_start.k_s2.shape[0]} != instance N = {instance.n_steps}"
        )
