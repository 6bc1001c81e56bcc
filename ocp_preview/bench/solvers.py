"""Benchmark of the preview OCP solvers on instances of the default closed loop.

For each horizon N, the instances are a receding chain that C3 faces during the lateral force
event (consecutive control steps of the reduced closed loop). Measured: IPOPT cold (from
K = Kbar, C = Cbar, u = 0), IPOPT warm (previous solution of the chain shifted by one step),
and Nelder-Mead (the paper's scheme, cold, with its evaluation budget), as median wall times
(single BLAS thread) and costs relative to IPOPT's optimum on the same instance.
"""

from __future__ import annotations

import platform
import time
from dataclasses import asdict, dataclass

import numpy as np

from ocp_preview.control.controllers import controller
from ocp_preview.control.preview import PreviewSettings
from ocp_preview.io import write_json_atomic
from ocp_preview.problem.instance import PreviewInstance
from ocp_preview.runs.reduced_loop import run_reduced
from ocp_preview.scenario.scenario import Scenario
from ocp_preview.solvers.base import Solver, SolveResult, shift_solution
from ocp_preview.solvers.ipopt import IpoptSolver
from ocp_preview.solvers.nelder_mead import NelderMeadOptions, NelderMeadSolver


@dataclass(frozen=True)
class BenchRow:
    """One (N, solver) line: times in s, cost gap = cost / IPOPT's cost - 1 (median, max)."""

    n_steps: int
    solver: str
    median_time_s: float
    p95_time_s: float
    median_iterations: float
    median_evaluations: float
    median_cost_gap: float
    max_cost_gap: float
    successes: int
    samples: int


def default_scenario(robot: str = "icub", quick: bool = False) -> Scenario:
    """The paper's experiment (or the quick one) on a registered robot's geometry."""
    from ocp_preview.robots import load_robot

    return Scenario.for_robot(load_robot(robot).geometry, quick=quick)


def instance_chain(n_steps: int, me_kg: np.ndarray, g_s1: np.ndarray, mass_kg: float,
                   t_start_s: float, length: int, scenario: Scenario | None = None,
                   solver: Solver | None = None) -> list[PreviewInstance]:
    """``length`` consecutive instances that C3 (``solver``, default IPOPT, horizon ``n_steps``)
    faces from ``t_start_s``.

    Truncate them (``PreviewInstance.truncated``) for shorter horizons at the same states: the
    closed loop itself needs N >= 150 to be stable, so short-horizon loops would give other states.
    """
    sc = scenario if scenario is not None else default_scenario()
    settings = PreviewSettings(n_steps=n_steps, mass_kg=mass_kg, com_height_m=sc.com_height_m)
    times = [t_start_s + k * sc.dt_s for k in range(length)]
    _, chain = run_reduced(controller("C3"), sc, settings, solver or IpoptSolver(), me_kg, g_s1,
                           capture_times_s=times)
    return chain


def _row(n: int, name: str, results: list[SolveResult], ref_costs: list[float]) -> BenchRow:
    t = np.array([r.solve_time_s for r in results])
    gaps = np.array([r.cost / c - 1.0 for r, c in zip(results, ref_costs, strict=False)])
    return BenchRow(n, name, float(np.median(t)), float(np.percentile(t, 95)),
                    float(np.median([r.iterations for r in results])),
                    float(np.median([r.evaluations for r in results])),
                    float(np.median(gaps)), float(np.max(gaps)), sum(r.success for r in results), len(results))


def run(me_kg: np.ndarray, g_s1: np.ndarray, mass_kg: float, horizons: tuple[int, ...] = (25, 50, 100, 150),
        chain_length: int = 8, nm_budget: int = 2000, nm_samples: int = 2, t_start_s: float = 2.3,
        progress: bool = True, scenario: Scenario | None = None) -> list[BenchRow]:
    """Measure every solver on every horizon (on ``scenario``, default the iCub's); returns the table rows."""
    rows: list[BenchRow] = []
    full = instance_chain(max(max(horizons), 150), me_kg, g_s1, mass_kg, t_start_s, chain_length, scenario)
    for n in horizons:
        chain = [inst.truncated(n) for inst in full]
        ipopt = IpoptSolver()
        ipopt.solve(chain[0])  # build the solver once outside the timings
        cold = [ipopt.solve(inst) for inst in chain]
        ref = [r.cost for r in cold]
        warm: list[SolveResult] = []
        prev = cold[0]
        for inst in chain[1:]:
            r = ipopt.solve(inst, warm_start=shift_solution(prev))
            warm.append(r)
            prev = r
        rows.append(_row(n, "ipopt cold", cold, ref))
        rows.append(_row(n, "ipopt warm", warm, ref[1:]))
        nm = NelderMeadSolver(NelderMeadOptions(max_evaluations=nm_budget))
        nm_res = [nm.solve(inst) for inst in chain[:nm_samples]]
        rows.append(_row(n, f"nelder-mead ({nm_budget} evals)", nm_res, ref[:nm_samples]))
        if progress:
            for r in rows[-3:]:
                print(format_row(r), flush=True)
    return rows


def format_header() -> str:
    return (f"{'N':>4} {'solver':<26} {'median':>10} {'p95':>10} {'iter':>6} {'evals':>7} "
            f"{'cost gap med':>13} {'max':>10} {'ok':>5}")


def format_row(r: BenchRow) -> str:
    return (f"{r.n_steps:4d} {r.solver:<26} {r.median_time_s * 1e3:8.2f}ms {r.p95_time_s * 1e3:8.2f}ms "
            f"{r.median_iterations:6.0f} {r.median_evaluations:7.0f} {r.median_cost_gap:13.3e} "
            f"{r.max_cost_gap:10.3e} {r.successes:2d}/{r.samples}")


def write(rows: list[BenchRow], path: str, extra: dict | None = None) -> None:
    write_json_atomic(path, {
        "rows": [asdict(r) for r in rows], "machine": platform.platform(), "python": platform.python_version(),
        "date": time.strftime("%Y-%m-%dT%H:%M:%S"), **(extra or {}),
    })
