"""Does the reduced closed loop still diverge at short horizons with the hard constraints?

Runs controllers on the reduced plant (default 7 s walk, iCub reduced terms, fast solver) at the
given horizons with the constraints off and on (``PreviewSettings.constraints``: the
support polygons of the horizon shrunk by 5 mm and the terminal DCM), and reports per run the
largest ZMP error, the smallest signed distance of the measured ZMP to the real support polygon
(< 0: outside), the steps outside, the failed previews and those reported infeasible.

    python -m ocp_preview.studies.constrained_horizon --controllers C3,C4 --horizons 50,100 --out out/ch
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from ocp_preview.control.controllers import controller
from ocp_preview.control.preview import PreviewSettings
from ocp_preview.io import write_json_atomic
from ocp_preview.problem.constraints import edge_distances
from ocp_preview.robots.icub import icub_reduced_terms
from ocp_preview.runs.reduced_loop import run_reduced
from ocp_preview.scenario.scenario import Scenario, support_polygon
from ocp_preview.solvers.fast import FastSolver
from ocp_preview.studies.common import paper_scenario


def run_case(name: str, n_steps: int, constrained: bool, scenario: Scenario) -> dict:
    terms = icub_reduced_terms()
    st = PreviewSettings(n_steps=n_steps, mass_kg=terms.mass_kg, com_height_m=scenario.com_height_m,
                         constraints=constrained)
    t0 = time.perf_counter()
    log, _ = run_reduced(controller(name), scenario, st, FastSolver(), terms.me_kg, terms.g_s1)
    margins = np.array([np.min(edge_distances(support_polygon(scenario, min(t, scenario.t_end_s)), p))
                        for t, p in zip(log.t_s, log.zmp_m, strict=True)])
    outside = margins < 0
    return {
        "max_zmp_error_m": float(np.nanmax(log.zmp_error_m)),
        "min_support_margin_m": float(np.nanmin(margins)),
        "steps_outside_support": int(outside.sum()),
        "first_outside_s": float(log.t_s[np.argmax(outside)]) if outside.any() else None,
        "failed_previews": int((~log.success).sum()),
        "infeasible_previews": int(sum("infeasible" in s for s in log.status)),
        "wall_time_s": time.perf_counter() - t0,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m ocp_preview.studies.constrained_horizon",
                                description=__doc__.splitlines()[0])
    p.add_argument("--controllers", default="C3,C4")
    p.add_argument("--horizons", default="50,100")
    p.add_argument("--quick", action="store_true", help="the quick scenario")
    p.add_argument("--out", default="out/constrained_horizon")
    args = p.parse_args(argv)
    sc = paper_scenario("icub", args.quick)
    results = {}
    with threadpool_limits(1):
        for n in (int(x) for x in args.horizons.split(",")):
            for name in args.controllers.split(","):
                for label in ("off", "on"):
                    r = run_case(name, n, label == "on", sc)
                    results[f"{name}_N={n}_constraints={label}"] = r
                    print(f"{name} N={n} constraints {label}: max ZMP error {r['max_zmp_error_m']:.3g} m, "
                          f"min support margin {r['min_support_margin_m']:.3g} m, "
                          f"{r['steps_outside_support']} steps outside, {r['failed_previews']} failed previews "
                          f"({r['infeasible_previews']} infeasible)", flush=True)
    write_json_atomic(f"{args.out}/results.json", {"results": results, "quick": args.quick})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
