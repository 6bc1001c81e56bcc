"""Study: the preview's force estimate is wrong.

The reduced plant feels the scenario's true hand force; the preview of C2, C3 and C4 knows it
scaled by ``force_scale`` (0.5 .. 1.5) or shifted in time by ``force_shift_s`` (-0.2 .. +0.2 s; > 0:
the preview expects every event later than it comes). C1 ignores the force (Fec = 0), so it is run
once, as the normalisation reference (docs/formulation.md section 7: C1 = 1). Each case writes
``<out>/cases/<key>.json`` as it finishes (``--resume`` skips finished cases); results.json and
figures at the end.

    ocp-preview study force-estimate --quick --out out/force_estimate
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ocp_preview import plots
from ocp_preview.io import write_json_atomic
from ocp_preview.studies.robustness_common import (
    base_parser,
    case_params,
    code_state,
    fell,
    metric,
    robot_params,
    scenario_for,
    sweep,
)
from ocp_preview.sweeps import Case

CONTROLLERS = ("C2", "C3", "C4")
SCALES = (0.5, 0.75, 1.0, 1.25, 1.5)
SHIFTS_S = (-0.2, -0.1, 0.0, 0.1, 0.2)
QUICK_SCALES = (0.5, 1.0, 1.5)
QUICK_SHIFTS_S = (-0.2, 0.0, 0.2)


def build_parser():
    p = base_parser("ocp-preview study force-estimate", __doc__.splitlines()[0], "out/robustness_force_estimate")
    p.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS),
                   help="controllers whose estimate is wrong (C1, blind to the force, is always the reference)")
    return p


def _key(ctrl: str, scale: float, shift: float) -> str:
    return f"{ctrl}_scale={scale:g}_shift={shift:+g}"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    code_start = code_state()
    sc = scenario_for(args)
    scales, shifts = (QUICK_SCALES, QUICK_SHIFTS_S) if args.quick else (SCALES, SHIFTS_S)
    robot = robot_params(args.robot)
    common = {"scenario": sc.to_dict(), "robot": robot}
    cases = [Case("C1_reference", case_params("C1", common["scenario"], robot, n_steps=args.horizon,
                                               solver=args.solver))]
    grid: list[tuple[str, float, float]] = []
    for ctrl in args.controllers:
        grid += [(ctrl, s, 0.0) for s in scales]
        grid += [(ctrl, 1.0, sh) for sh in shifts if sh != 0.0]
    for ctrl, s, sh in grid:
        cases.append(Case(_key(ctrl, s, sh), case_params(ctrl, common["scenario"], robot, n_steps=args.horizon,
                                                        solver=args.solver, force_scale=s, force_shift_s=sh)))
    t0 = time.perf_counter()
    outcomes = sweep(cases, args, "force estimate")
    wall = time.perf_counter() - t0
    ref_hand = metric(outcomes, "C1_reference", "hand_cumulated_m_s")
    ref_bal = metric(outcomes, "C1_reference", "balance_cumulated_m_s")
    rows = []
    for ctrl, s, sh in grid:
        k = _key(ctrl, s, sh)
        rows.append({"key": k, "controller": ctrl, "force_scale": s, "force_shift_s": sh,
                     "status": outcomes[k].status, "error": outcomes[k].error,
                     "hand_normalised": metric(outcomes, k, "hand_cumulated_m_s") / ref_hand,
                     "balance_normalised": metric(outcomes, k, "balance_cumulated_m_s") / ref_bal,
                     "min_support_margin_m": metric(outcomes, k, "min_support_margin_m"),
                     "max_zmp_error_m": metric(outcomes, k, "max_zmp_error_m"),
                     "mean_K_under_force": metric(outcomes, k, "mean_K_under_force"),
                     "fell": fell(outcomes, k),
                     "solver_failures": metric(outcomes, k, "solver_failures")})
    out = Path(args.out)
    figs = _figures(rows, scales, shifts, args.controllers, out)
    print(f"\nforce mis-estimate, N = {args.horizon}, solver {args.solver}, {len(cases)} cases, wall {wall:.1f} s")
    print(f"C1 reference: hand {ref_hand:.4f} m s, balance {ref_bal:.4f} m s (normalisation)")
    print(f"{'controller':<6} {'scale':>6} {'shift':>6} {'hand':>7} {'balance':>8} {'margin':>9} {'fails':>6} "
          f"{'status':>7}")
    for r in rows:
        print(f"{r['controller']:<6} {r['force_scale']:6.2f} {r['force_shift_s']:+6.2f} {r['hand_normalised']:7.3f} "
              f"{r['balance_normalised']:8.3f} {r['min_support_margin_m'] * 1e3:7.1f}mm {r['solver_failures']:6.0f} "
              f"{r['status']:>7}{' FELL' if r['fell'] else ''}")
    write_json_atomic(out / "results.json", {"robot": args.robot,
        "plant": args.plant,
        "study": "force-estimate", "quick": args.quick, "n_steps": args.horizon, "solver": args.solver,
        "reference": {"hand_cumulated_m_s": ref_hand, "balance_cumulated_m_s": ref_bal},
        "rows": [_finite(r) for r in rows], "figures": [str(f) for f in figs], "wall_time_s": wall,
        "code": {"start": code_start, "end": code_state()},
        "cases_wall_time_s": sum(o.wall_time_s for o in outcomes.values()),
        "failed_cases": [k for k, o in outcomes.items() if not o.ok],
    })
    print(f"wrote {out / 'results.json'} and " + ", ".join(f.name for f in figs))
    return 0 if all(o.ok for o in outcomes.values()) else 1


def _finite(row: dict) -> dict:
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in row.items()}


def _figures(rows: list[dict], scales: tuple, shifts: tuple, controllers: list[str], out: Path) -> list[Path]:
    figs = []
    for axis, values, label, fixed in (("force_scale", scales, "force estimate scale (true = 1)", "force_shift_s"),
                                       ("force_shift_s", shifts, "force estimate time shift (s)", "force_scale")):
        base = 0.0 if fixed == "force_shift_s" else 1.0
        for metric_name, ylabel in (("balance_normalised", "normalised cumulated ZMP error (C1 = 1)"),
                                    ("hand_normalised", "normalised cumulated hand error (C1 = 1)")):
            series = {}
            for ctrl in controllers:
                by = {r[axis]: r[metric_name] for r in rows if r["controller"] == ctrl and r[fixed] == base}
                series[ctrl] = np.array([by.get(v, np.nan) for v in values])
            name = f"force_{'scale' if axis == 'force_scale' else 'shift'}_{metric_name.split('_')[0]}.png"
            figs.append(plots.line_plot(np.asarray(values), series, label, ylabel,
                                        f"{metric_name.split('_')[0]} error vs force estimate", out / name))
    return figs


if __name__ == "__main__":
    raise SystemExit(main())
