"""Preview OCP solvers behind one interface (see ``registry.solve``)."""

from ocp_preview.solvers.base import Solver, SolveResult, shift_solution
from ocp_preview.solvers.registry import SOLVER_NAMES, make_solver, solve

__all__ = ["SOLVER_NAMES", "SolveResult", "Solver", "make_solver", "shift_solution", "solve"]
