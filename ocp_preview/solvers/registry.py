"""Solver names -> solver objects, and the one-call ``solve`` entry point."""

from __future__ import annotations

from ocp_preview.errors import InvalidInputError
from ocp_preview.problem.instance import PreviewInstance
from ocp_preview.solvers.base import Solver, SolveResult
from ocp_preview.solvers.closed_form import ClosedFormOptions, ClosedFormSolver
from ocp_preview.solvers.fast import FastOptions, FastSolver
from ocp_preview.solvers.ipopt import IpoptOptions, IpoptSolver
from ocp_preview.solvers.nelder_mead import NelderMeadOptions, NelderMeadSolver

SOLVER_NAMES = ("ipopt", "nelder-mead", "closed-form", "fast")

SolverOptions = IpoptOptions | NelderMeadOptions | ClosedFormOptions | FastOptions


def make_solver(name: str, options: SolverOptions | None = None) -> Solver:
    """A solver by name; ``options`` must be that solver's options dataclass (or None)."""
    table = {
        "ipopt": (IpoptSolver, IpoptOptions),
        "nelder-mead": (NelderMeadSolver, NelderMeadOptions),
        "closed-form": (ClosedFormSolver, ClosedFormOptions),
        "fast": (FastSolver, FastOptions),
    }
    try:
        cls, opt_cls = table[name]
    except KeyError:
        raise InvalidInputError(
            "solver", f"unknown solver {name!r}, expected one of {sorted(table)}"
        ) from None
    if options is not None and not isinstance(options, opt_cls):
        raise InvalidInputError("options", f"{name} takes {opt_cls.__name__}, got {type(options).__name__}")
    return cls(options)


def solve(instance: PreviewInstance, solver: str = "ipopt", options: SolverOptions | None = None,
          warm_start: SolveResult | None = None) -> SolveResult:
    """Solve one preview OCP with the named solver."""
    return make_solver(solver, options).solve(instance, warm_start)
