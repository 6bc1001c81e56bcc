"""One interface over the preview OCP solvers: ``solve(instance, solver=...)`` -> SolveResult.

A solver is an object with ``name`` and ``solve(instance, warm_start=None) -> SolveResult``;
it may cache what it builds per (N, fec_mode) so that the receding-horizon loop re-solves
without rebuilding. Building a problem (``ocp_preview.problem``) is separate from solving it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ocp_preview.errors import InvalidInputError
from ocp_preview.problem.cost import evaluate_cost, gains_within_bounds
from ocp_preview.problem.instance import PreviewInstance


@dataclass(frozen=True)
class SolveResult:
    """Solution of one preview OCP.

    k_s2, c_s1: gains K_i (1/s^2), C_i (1/s), (N,); u_m_s3: CoM jerks (N x 2); cost: Eq. 13 at
    the solution; status: the solver's own status string; success: converged to its tolerance;
    iterations: solver iterations (Nelder-Mead: simplex iterations); evaluations: cost evaluations
    (0 where not counted); solve_time_s: wall-clock time of the solve; kkt_residual: the final
    optimality residual the solver reports (inf where not defined); extra: solver-specific data
    used for warm starts (e.g. multipliers), not part of the solution file.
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
    extra: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """Solution file content (FORMULATION section 8)."""
        return {
            "K": self.k_s2.tolist(), "C": self.c_s1.tolist(), "u": self.u_m_s3.tolist(),
            "cost": self.cost, "solver": self.solver, "status": self.status,
            "success": self.success, "iterations": self.iterations,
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


class Solver(Protocol):
    """What every preview OCP solver provides."""

    name: str

    def solve(self, instance: PreviewInstance, warm_start: SolveResult | None = None) -> SolveResult:
        ...


def shift_solution(result: SolveResult, n_steps: int | None = None) -> SolveResult:
    """The previous solution shifted by one step, the last step repeated (FORMULATION section 5).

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
                       float("nan"), "shifted", False, 0, 0.0, extra=extra)


class Timer:
    """Wall-clock timer for solve_time_s (perf_counter)."""

    def __enter__(self) -> Timer:
        self.start = time.perf_counter()
        self.elapsed_s = 0.0
        return self

    def __exit__(self, *exc: object) -> None:
        self.elapsed_s = time.perf_counter() - self.start


def check_warm_start(instance: PreviewInstance, warm_start: SolveResult | None) -> None:
    """Reject a warm start whose horizon does not match the instance."""
    if warm_start is not None and warm_start.k_s2.shape[0] != instance.n_steps:
        raise InvalidInputError(
            "warm_start", f"horizon {warm_start.k_s2.shape[0]} != instance N = {instance.n_steps}"
        )
