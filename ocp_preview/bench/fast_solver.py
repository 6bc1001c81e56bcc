"""Benchmark of the fast solver: time and cost gap to IPOPT, cold / warm / real-time iteration.

Instances: a receding chain of the default closed loop (C3 on the reduced plant, consecutive
control steps from ``t_start_s``, inside the lateral force event), captured at the largest
horizon and truncated for the shorter ones (same states; the loop itself needs N >= 150). On every
instance, interleaved: IPOPT cold (its optimum is the reference cost), IPOPT warm (previous IPOPT
solution shifted), fast cold, fast warm (previous fast solution shifted), fatrop warm (the fast
solver's fatrop engine, the solver it replaced) and the real-time iteration (RTI: previous
RTI result shifted, one Newton iteration); each warm / RTI chain starts with a cold solve of the
first instance, which the table leaves out. Times are wall clock of ``solve`` (single BLAS thread);
the compiled library is built before timing. The exponent of time vs N is a least-squares fit of
log(median time) on log N.

``--closed-loop`` adds the reduced four-controller study (studies/reduced_four_controllers) run
with IPOPT, with the fast solver and with its RTI variant for C3 and C4, and compares the
normalised cumulated errors (target: fast vs IPOPT within 1 %). The RTI iterate is applied as is
(that is what a real-time iteration means), although it does not report convergence.

    python -m ocp_preview.bench.fast_solver [--quick] [--closed-loop] [-o out/bench_fast_solver.json]
"""

from __future__ import annotations

import argparse
import platform
import time
from dataclasses import asdict, dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from ocp_preview.argparsing import OneLineParser, positive_float, positive_int, positive_int_list
from ocp_preview.bench.chain import run_interleaved
from ocp_preview.bench.solvers import default_scenario, instance_chain
from ocp_preview.io import checked_output, write_json_atomic
from ocp_preview.problem.instance import PreviewInstance
from ocp_preview.solvers.base import SolveResult
from ocp_preview.solvers.fast import FastOptions, FastSolver
from ocp_preview.solvers.ipopt import IpoptSolver

VARIANTS = ("ipopt cold", "ipopt warm", "fast cold", "fast warm", "fatrop warm", "fast rti")


@dataclass(frozen=True)
class FastBenchRow:
    """One (N, variant) line: times in s; cost gap = cost / IPOPT cold cost - 1 (median, max |.|)."""

    n_steps: int
    variant: str
    median_time_s: float
    p95_time_s: float
    median_iterations: float
    median_cost_gap: float
    max_abs_cost_gap: float
    max_kkt_residual: float
    successes: int
    samples: int
    engines: str  # how many solves each engine finished (fast solver variants), e.g. "newton:15"


def receding_chain(me_kg: np.ndarray, g_s1: np.ndarray, mass_kg: float, n_steps: int, length: int,
                   t_start_s: float = 2.3, quick: bool = False, robot: str = "icub") -> list[PreviewInstance]:
    """``length`` consecutive instances C3 (fast solver) faces in the reduced closed loop."""
    return instance_chain(n_steps, me_kg, g_s1, mass_kg, t_start_s, length,
                          default_scenario(robot, quick), solver=FastSolver())


def measure(chain: list[PreviewInstance]) -> dict[str, list[SolveResult]]:
    """Every variant on every instance of the chain, interleaved; results per variant."""
    ipopt = IpoptSolver()
    fast = FastSolver()
    fatrop = FastSolver(FastOptions(engine="fatrop"))
    rti = FastSolver(FastOptions(real_time_iteration=True))
    for s in (fast, fatrop, rti):  # build (and compile) outside the timings
        s.problem(chain[0].n_steps, chain[0].fec_mode)
    ipopt.solve(chain[0])
    # Every chain starts cold (a warm or RTI solver without a warm start converges from cold).
    return run_interleaved(chain, {"ipopt cold": (ipopt, False), "ipopt warm": (ipopt, True),
                                   "fast cold": (fast, False), "fast warm": (fast, True),
                                   "fatrop warm": (fatrop, True), "fast rti": (rti, True)})


def rows_for(n: int, results: dict[str, list[SolveResult]], skip_first: bool = True) -> list[FastBenchRow]:
    """Table rows; warm variants skip the chain's first instance (it has no predecessor)."""
    ref = [r.cost for r in results["ipopt cold"]]
    rows = []
    for name, res in results.items():
        idx = list(range(1 if skip_first and ("warm" in name or "rti" in name) else 0, len(res)))
        t = np.array([res[i].extra['call_time_s'] for i in idx])  # the whole solve() call
        gaps = np.array([res[i].cost / ref[i] - 1.0 for i in idx])
        rows.append(FastBenchRow(
            n, name, float(np.median(t)), float(np.percentile(t, 95)),
            float(np.median([res[i].iterations for i in idx])), float(np.median(gaps)),
            float(np.max(np.abs(gaps))), float(max(res[i].kkt_residual for i in idx)),
            sum(res[i].status.applicable for i in idx), len(idx), _engines([res[i] for i in idx])))
    return rows


def _engines(results: list[SolveResult]) -> str:
    names = [str(r.extra.get("engine", "-")) if r.status.applicable else str(r.status) for r in results]
    return " ".join(f"{e}:{names.count(e)}" for e in sorted(set(names)))


def fit_exponent(ns: list[int], times_s: list[float]) -> float:
    """Slope of log(time) vs log(N) (least squares)."""
    return float(np.polyfit(np.log(np.asarray(ns, dtype=float)), np.log(np.asarray(times_s)), 1)[0])


def format_header() -> str:
    return (f"{'N':>4} {'variant':<12} {'median':>9} {'p95':>9} {'iter':>5} {'gap med':>10} "
            f"{'|gap| max':>10} {'kkt max':>9} {'ok':>6}")


def format_row(r: FastBenchRow) -> str:
    return (f"{r.n_steps:4d} {r.variant:<12} {r.median_time_s * 1e3:7.2f}ms {r.p95_time_s * 1e3:7.2f}ms "
            f"{r.median_iterations:5.0f} {r.median_cost_gap:10.2e} {r.max_abs_cost_gap:10.2e} "
            f"{r.max_kkt_residual:9.1e} {r.successes:3d}/{r.samples} {r.engines}")


# ---------------------------------------------------------------------- closed loop
def closed_loop(me_kg: np.ndarray, g_s1: np.ndarray, mass_kg: float, quick: bool, horizon: int = 150,
                robot: str = "icub") -> dict:
    """Normalised errors of C1-C4 with IPOPT, fast and fast-RTI for C3, C4 (C1, C2 need no solver)."""
    from ocp_preview.control.controllers import PAPER_CONTROLLERS, controller
    from ocp_preview.control.preview import PreviewSettings
    from ocp_preview.metrics import summarise
    from ocp_preview.runs.reduced_loop import run_reduced

    sc = default_scenario(robot, quick)
    settings = PreviewSettings(n_steps=horizon, mass_kg=mass_kg, com_height_m=sc.com_height_m)
    solvers = {"ipopt": IpoptSolver(), "fast": FastSolver(),
               "fast-rti": FastSolver(FastOptions(real_time_iteration=True))}
    base = {}
    for name in ("C1", "C2"):
        base[name], _ = run_reduced(controller(name), sc, settings, solvers["ipopt"], me_kg, g_s1)
    out: dict = {"horizon": horizon, "quick": quick, "solvers": {}}
    for sname, solver in solvers.items():
        logs = dict(base)
        wall = time.perf_counter()
        for name in PAPER_CONTROLLERS[2:]:
            logs[name], _ = run_reduced(controller(name), sc, settings, solver, me_kg, g_s1)
        wall = time.perf_counter() - wall
        summary = summarise(logs, sc, settings.kbar_s2)
        out["solvers"][sname] = {
            "rows": summary["rows"], "claims": summary["claims"], "wall_time_s_C3_C4": wall,
            "solve_time_median_s": {k: summary["rows"][k]["solve_time_median_s"] for k in ("C3", "C4")},
        }
    ref = out["solvers"]["ipopt"]["rows"]
    for sname in ("fast", "fast-rti"):
        rows = out["solvers"][sname]["rows"]
        out[f"{sname}_vs_ipopt_rel_diff"] = {
            k: {m: abs(rows[k][m] / ref[k][m] - 1.0) for m in ("hand_normalised", "balance_normalised")}
            for k in ("C3", "C4")}
    out["fast_within_1pct"] = all(v < 0.01 for d in out["fast_vs_ipopt_rel_diff"].values() for v in d.values())
    return out


def print_closed_loop(cl: dict) -> None:
    print(f"\nclosed loop (reduced plant, N = {cl['horizon']}{', quick scenario' if cl['quick'] else ''}): "
          "normalised cumulated errors (C1 = 1)")
    print(f"{'ctrl':<5} {'solver':<9} {'hand':>8} {'balance':>8} {'solve med':>10} {'fails':>6}")
    for sname, d in cl["solvers"].items():
        for k in ("C3", "C4"):
            r = d["rows"][k]
            print(f"{k:<5} {sname:<9} {r['hand_normalised']:8.4f} {r['balance_normalised']:8.4f} "
                  f"{r['solve_time_median_s'] * 1e3:8.2f}ms {r['solver_failures']:6d}")
    for sname in ("fast", "fast-rti"):
        diffs = cl[f"{sname}_vs_ipopt_rel_diff"]
        worst = max(v for d in diffs.values() for v in d.values())
        print(f"{sname} vs ipopt: largest relative difference of a normalised error {worst:.2e}")
    print(f"fast within 1 % of IPOPT: {cl['fast_within_1pct']}")


# ---------------------------------------------------------------------- entry point
def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="ocp-preview bench-fast", description=__doc__.splitlines()[0])
    p.add_argument("--horizons", type=positive_int_list, default=[25, 50, 100, 150, 300],
                   help="comma-separated N values (default 25,50,100,150,300)")
    p.add_argument("--chain", type=positive_int, default=16, help="instances per chain (default 16)")
    p.add_argument("--t-start", type=positive_float, default=2.3, help="first captured control time (s)")
    p.add_argument("--quick", action="store_true", help="N in {25, 50}, 5 instances, quick scenario")
    p.add_argument("--closed-loop", action="store_true", help="add the four-controller closed-loop comparison")
    p.add_argument("--constraints", action="store_true",
                   help="fast vs IPOPT with the hard ZMP / terminal DCM constraints off and on "
                        "(ocp_preview.bench.constrained; default horizons 50,100,150,300)")
    p.add_argument("--zmp-margin", type=float, default=0.005, help="margin (m) of the constraints")
    p.add_argument("-o", "--output", default=None, help="JSON output (default out/bench_fast_solver.json, "
                   "with --constraints out/bench_fast_constrained.json)")
    from ocp_preview.robots import DEFAULT_ROBOT, ROBOT_NAMES

    p.add_argument("--robot", choices=ROBOT_NAMES, default=DEFAULT_ROBOT, help="robot (default %(default)s)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    checked_output(args.output)
    horizons = [25, 50] if args.quick else list(args.horizons)
    length = 5 if args.quick else args.chain
    t_start = 1.0 if args.quick else args.t_start
    if args.constraints:
        from ocp_preview.bench.constrained import main_constrained

        if not args.quick and args.horizons == build_parser().get_default("horizons"):
            horizons = [50, 100, 150, 300]
        return main_constrained(horizons, length, t_start, args.quick, args.zmp_margin,
                                args.output or "out/bench_fast_constrained.json")
    args.output = args.output or "out/bench_fast_solver.json"
    rows: list[FastBenchRow] = []
    from ocp_preview.robots import load_robot  # the entry point picks the robot, as the CLI does

    terms = load_robot(args.robot).reduced_terms()
    with threadpool_limits(1):
        full = receding_chain(terms.me_kg, terms.g_s1, terms.mass_kg, max(horizons), length, t_start, args.quick,
                              args.robot)
        print(format_header(), flush=True)
        for n in horizons:
            res = measure([inst.truncated(n) for inst in full])
            for r in rows_for(n, res):
                rows.append(r)
                print(format_row(r), flush=True)
        med = {v: [next(r.median_time_s for r in rows if r.n_steps == n and r.variant == v) for n in horizons]
               for v in VARIANTS}
        exponents = {v: fit_exponent(horizons, t) for v, t in med.items()} if len(horizons) > 1 else {}
        speedup = {n: med["ipopt warm"][i] / med["fast warm"][i] for i, n in enumerate(horizons)}
        print("\nexponent of median time vs N: " + ", ".join(f"{v} {e:.2f}" for v, e in exponents.items()))
        print("IPOPT warm / fast warm: " + ", ".join(f"N={n}: {s:.0f}x" for n, s in speedup.items()))
        cl = None
        if args.closed_loop:
            cl = closed_loop(terms.me_kg, terms.g_s1, terms.mass_kg, args.quick, robot=args.robot)
            print_closed_loop(cl)
    write_json_atomic(args.output, {
        "robot": args.robot, "rows": [asdict(r) for r in rows], "exponents": exponents,
        "speedup_ipopt_warm_over_fast_warm": {str(k): v for k, v in speedup.items()},
        "closed_loop": cl, "chain_length": length, "t_start_s": t_start, "quick": args.quick,
        "machine": platform.platform(), "python": platform.python_version(),
        "date": time.strftime("%Y-%m-%dT%H:%M:%S"),
    })
    print(f"\nwrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
