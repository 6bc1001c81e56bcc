"""``bench-fast --constraints``: fast solver vs IPOPT with the hard constraints off and on.

Instances: the receding chain of ``ocp_preview.bench.fast_solver`` (C3 in the reduced closed loop
at N = max(150, largest horizon), consecutive control steps from ``t_start_s``), truncated per
horizon; "on" adds, per instance and horizon, the scenario's support polygons of the horizon
shrunk by ``zmp_margin_m`` (Eq. C1) and the terminal DCM constraint on the support at t + N dt
(Eq. C3). Variants, interleaved per
instance: IPOPT cold (reference cost), IPOPT warm, fast cold, fast warm (previous solution of the
same variant shifted; the chain's first instance is left out of the warm rows). Times are the wall
clock of the whole ``solve`` call (perf_counter around it: data preparation, warm-start rollout,
every iteration, the result and the fallback if any; the libraries are built before timing).
Cost gap = cost / IPOPT cold cost - 1 (same constraints); active = edge rows (Eqs. C1, C3) with
|slack| <= 1e-6 m at the solution, by the numpy check of Eq. 1 (median and largest over the chain;
"zmp st": median count of previewed steps with an active ZMP row; "term": solutions with the terminal
DCM row active). With the default 5 mm margin the ZMP rows of the default chain are inactive; a
margin near the sole's lateral half-width (e.g. ``--zmp-margin 0.024`` on the iCub: 25 mm) makes
some active.
"""

from __future__ import annotations

import platform
import time
from dataclasses import asdict, dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from ocp_preview.bench.chain import run_interleaved
from ocp_preview.io import write_json_atomic
from ocp_preview.problem.constraints import ACTIVE_TOL_M, check_constraints
from ocp_preview.problem.instance import PreviewInstance
from ocp_preview.solvers.base import SolveResult
from ocp_preview.solvers.fast import FastSolver
from ocp_preview.solvers.ipopt import IpoptSolver

VARIANTS = ("ipopt cold", "ipopt warm", "fast cold", "fast warm")


@dataclass(frozen=True)
class ConstrainedBenchRow:
    """One (N, constraints, variant) line; times in s."""

    n_steps: int
    constraints: str  # "off" or "on"
    variant: str
    median_time_s: float
    p95_time_s: float
    median_iterations: float
    median_cost_gap: float
    max_abs_cost_gap: float
    max_kkt_residual: float
    median_active: float
    max_active: int
    median_active_zmp_steps: float  # previewed steps whose ZMP sits on an edge of its shrunk polygon (Eq. C1)
    terminal_active: int  # solutions whose terminal DCM row is active (Eq. C3)
    min_slack_m: float  # smallest constraint slack at the solutions (numpy check; nan when off)
    successes: int
    samples: int


def with_constraints(chain: list[PreviewInstance], times_s: list[float], n: int, margin_m: float,
                     scenario) -> list[PreviewInstance]:  # noqa: ANN001
    from ocp_preview.scenario.support import preview_constraints

    return [inst.truncated(n).with_changes(constraints=preview_constraints(scenario, t, n, inst.dt_s, margin_m))
            for inst, t in zip(chain, times_s, strict=True)]


def measure(chain: list[PreviewInstance]) -> dict[str, list[SolveResult]]:
    ipopt, fast = IpoptSolver(), FastSolver()
    ipopt.solve(chain[0])  # build (and compile) outside the timings
    fast.solve(chain[0])
    return run_interleaved(chain, {"ipopt cold": (ipopt, False), "ipopt warm": (ipopt, True),
                                   "fast cold": (fast, False), "fast warm": (fast, True)})


def rows_for(n: int, label: str, chain: list[PreviewInstance], results: dict[str, list[SolveResult]]
             ) -> list[ConstrainedBenchRow]:
    ref = [r.cost for r in results["ipopt cold"]]
    rows = []
    for name, res in results.items():
        idx = list(range(1 if "warm" in name else 0, len(res)))
        t = np.array([res[i].extra['call_time_s'] for i in idx])
        gaps = np.array([res[i].cost / ref[i] - 1.0 for i in idx])
        if chain[0].constraints is not None:
            checks = [check_constraints(chain[i], res[i].k_s2, res[i].c_s1, res[i].u_m_s3) for i in idx]
            active, slack = float(np.median([c.n_active for c in checks])), min(c.worst_m for c in checks)
            most = max(c.n_active for c in checks)
            zmp_steps = float(np.median([np.count_nonzero(np.abs(c.zmp_slack_m) <= ACTIVE_TOL_M) for c in checks]))
            terminal = sum(bool(abs(c.dcm_slack_m) <= ACTIVE_TOL_M) for c in checks)
        else:
            active, slack, most, zmp_steps, terminal = 0.0, float("nan"), 0, 0.0, 0
        rows.append(ConstrainedBenchRow(
            n, label, name, float(np.median(t)), float(np.percentile(t, 95)),
            float(np.median([res[i].iterations for i in idx])), float(np.median(gaps)),
            float(np.max(np.abs(gaps))), float(max(res[i].kkt_residual for i in idx)), active, most, zmp_steps,
            terminal, slack,
            sum(res[i].success for i in idx), len(idx)))
    return rows


def format_header() -> str:
    return (f"{'N':>4} {'cons':<4} {'variant':<11} {'median':>9} {'p95':>9} {'iter':>5} {'gap med':>10} "
            f"{'|gap| max':>10} {'kkt max':>9} {'active':>6} {'max':>4} {'zmp st':>6} {'term':>4} {'min slack':>10} "
            f"{'ok':>6}")


def format_row(r: ConstrainedBenchRow) -> str:
    return (f"{r.n_steps:4d} {r.constraints:<4} {r.variant:<11} {r.median_time_s * 1e3:7.2f}ms "
            f"{r.p95_time_s * 1e3:7.2f}ms {r.median_iterations:5.0f} {r.median_cost_gap:10.2e} "
            f"{r.max_abs_cost_gap:10.2e} {r.max_kkt_residual:9.1e} {r.median_active:6.0f} {r.max_active:4d} "
            f"{r.median_active_zmp_steps:6.0f} {r.terminal_active:4d} {r.min_slack_m:10.2e} "
            f"{r.successes:3d}/{r.samples}")


def main_constrained(horizons: list[int], length: int, t_start_s: float, quick: bool, margin_m: float,
                     output: str) -> int:
    from ocp_preview.bench.fast_solver import receding_chain
    from ocp_preview.robots import DEFAULT_ROBOT, load_robot
    from ocp_preview.scenario.scenario import Scenario

    robot = load_robot(DEFAULT_ROBOT)
    terms = robot.reduced_terms()
    sc = Scenario.for_robot(robot.geometry, quick=quick)
    rows: list[ConstrainedBenchRow] = []
    with threadpool_limits(1):
        # captured at N >= 150: the loop itself diverges at shorter horizons (then every constrained preview
        # of the chain is infeasible: its DCM has left the support)
        full = receding_chain(terms.me_kg, terms.g_s1, terms.mass_kg, max(*horizons, 150), length, t_start_s,
                              quick)
        times = [t_start_s + k * sc.dt_s for k in range(length)]
        print(format_header(), flush=True)
        for n in horizons:
            for label in ("off", "on"):
                chain = ([inst.truncated(n) for inst in full] if label == "off"
                         else with_constraints(full, times, n, margin_m, sc))
                for r in rows_for(n, label, chain, measure(chain)):
                    rows.append(r)
                    print(format_row(r), flush=True)
    speedup = {}
    for n in horizons:
        for label in ("off", "on"):
            med = {r.variant: r.median_time_s for r in rows if r.n_steps == n and r.constraints == label}
            speedup[f"{n}/{label}"] = {"ipopt_warm_over_fast_warm": med["ipopt warm"] / med["fast warm"],
                                       "ipopt_cold_over_fast_cold": med["ipopt cold"] / med["fast cold"]}
    print("\nIPOPT / fast (median time): " + ", ".join(
        f"N={k}: warm {v['ipopt_warm_over_fast_warm']:.0f}x, cold {v['ipopt_cold_over_fast_cold']:.0f}x"
        for k, v in speedup.items()))
    write_json_atomic(output, {
        "rows": [{k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in asdict(r).items()}
                 for r in rows], "speedup": speedup, "zmp_margin_m": margin_m,
        "chain_length": length, "t_start_s": t_start_s, "quick": quick,
        "machine": platform.platform(), "python": platform.python_version(),
        "date": time.strftime("%Y-%m-%dT%H:%M:%S"),
    })
    print(f"\nwrote {output}")
    return 0
