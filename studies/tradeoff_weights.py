"""Study: the hand vs balance trade-off as the weight ratio r = w_e / w_p sweeps.

The coupled, gain-optimising preview (C3 / C4's form) with w_e = sqrt(1e13 r), w_p = sqrt(1e13 / r)
(w_eh = 10, w_ph = 1): r = 10 is exactly C3 (1e7, 1e6), r = 0.1 exactly C4 (1e6, 1e7); the sweep
goes from r = 100 (hand first, beyond C3) to r = 0.01 (balance first, beyond C4). Each point is one
closed-loop run on the reduced plant; C1, C2 and their w_p = 1e7 variants are the fixed-gain
baselines. The figure draws normalised cumulated hand error against normalised cumulated ZMP error
(C1 = 1) and marks the Pareto front (points no other point beats on both). Each case is written
as it finishes (``--resume``).

    ocp-preview study tradeoff --quick --out out/tradeoff
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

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

RATIOS = (100.0, 30.0, 10.0, 3.0, 1.0, 0.3, 0.1, 0.03, 0.01)
QUICK_RATIOS = (10.0, 1.0, 0.1)
BASELINES = ("C1", "C2", "C1-wp1e7", "C2-wp1e7")
QUICK_BASELINES = ("C1", "C2")
PRODUCT = 1e13  # w_e w_p of both C3 and C4


def ratio_weights(r: float) -> dict[str, float]:
    """Eq. 13 weights with w_e / w_p = r and w_e w_p = 1e13 (C3 at r = 10, C4 at r = 0.1)."""
    return {"w_e": math.sqrt(PRODUCT * r), "w_p": math.sqrt(PRODUCT / r), "w_eh": 10.0, "w_ph": 1.0,
            "w_pos": 1.0, "w_vel": 0.0, "w_acc": 0.0}


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points not dominated (both coordinates <=, one <) by another finite point."""
    idx = []
    for i, (a, b) in enumerate(points):
        if not (np.isfinite(a) and np.isfinite(b)):
            continue
        dominated = any((c <= a and d <= b and (c < a or d < b)) for j, (c, d) in enumerate(points)
                        if j != i and np.isfinite(c) and np.isfinite(d))
        if not dominated:
            idx.append(i)
    return idx


def build_parser():
    return base_parser("ocp-preview study tradeoff", __doc__.splitlines()[0], "out/tradeoff_weights")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    code_start = code_state()
    sc = scenario_for(args)
    ratios = QUICK_RATIOS if args.quick else RATIOS
    baselines = QUICK_BASELINES if args.quick else BASELINES
    robot = robot_params(args.robot)
    cases = [Case(name, case_params(name, sc.to_dict(), robot, n_steps=args.horizon, solver=args.solver))
             for name in baselines]
    cases += [Case(f"r={r:g}", case_params("C3", sc.to_dict(), robot, n_steps=args.horizon, solver=args.solver,
                                            weights=ratio_weights(r))) for r in ratios]
    t0 = time.perf_counter()
    outcomes = sweep(cases, args, "trade-off")
    wall = time.perf_counter() - t0
    ref_hand = metric(outcomes, "C1", "hand_cumulated_m_s")
    ref_bal = metric(outcomes, "C1", "balance_cumulated_m_s")
    rows = []
    for c in cases:
        r = None if not c.key.startswith("r=") else float(c.key[2:])
        label = c.key if r is None else {10.0: "r=10 (C3)", 0.1: "r=0.1 (C4)"}.get(r, c.key)
        rows.append({"key": c.key, "label": label, "ratio_we_wp": r, "status": outcomes[c.key].status,
                     "error": outcomes[c.key].error,
                     "hand_normalised": metric(outcomes, c.key, "hand_cumulated_m_s") / ref_hand,
                     "balance_normalised": metric(outcomes, c.key, "balance_cumulated_m_s") / ref_bal,
                     "min_support_margin_m": metric(outcomes, c.key, "min_support_margin_m"),
                     "mean_K_under_force": metric(outcomes, c.key, "mean_K_under_force"),
                     "fell": fell(outcomes, c.key),
                     "solver_failures": metric(outcomes, c.key, "solver_failures")})
    # a run that fell covers a shorter walk: not comparable, kept out of the front
    front = pareto_front([(np.nan, np.nan) if r["fell"] else (r["balance_normalised"], r["hand_normalised"])
                          for r in rows])
    for i, r in enumerate(rows):
        r["pareto"] = i in front
    out = Path(args.out)
    fig = _figure(rows, out / "tradeoff_pareto.png")
    print(f"\nweight trade-off, N = {args.horizon}, solver {args.solver}, {len(cases)} cases, wall {wall:.1f} s")
    print(f"{'case':<14} {'hand':>7} {'balance':>8} {'mean K(F)':>10} {'margin':>9} {'fails':>6} pareto")
    for r in rows:
        note = " FELL" if r["fell"] else ""
        print(f"{r['label']:<14} {r['hand_normalised']:7.3f} {r['balance_normalised']:8.3f} "
              f"{r['mean_K_under_force']:10.1f} {r['min_support_margin_m'] * 1e3:7.1f}mm {r['solver_failures']:6.0f} "
              f"{'*' if r['pareto'] else ''}{note}")
    write_json_atomic(out / "results.json", {"robot": args.robot,
        "plant": args.plant, "study": "tradeoff", "quick": args.quick, "n_steps": args.horizon, "solver": args.solver,
        "weights_rule": "w_e = sqrt(1e13 r), w_p = sqrt(1e13 / r), w_eh = 10, w_ph = 1",
        "rows": [{k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in r.items()}
                 for r in rows],
        "pareto": [rows[i]["key"] for i in front], "figures": [str(fig)], "wall_time_s": wall,
        "code": {"start": code_start, "end": code_state()},
        "cases_wall_time_s": sum(o.wall_time_s for o in outcomes.values()),
        "failed_cases": [k for k, o in outcomes.items() if not o.ok],
    })
    print(f"wrote {out / 'results.json'} and {fig.name}")
    return 0 if all(o.ok for o in outcomes.values()) else 1


def _figure(rows: list[dict], path: Path) -> Path:
    from ocp_preview import plots
    from ocp_preview.plots import plt  # Agg backend set there

    fig, ax = plt.subplots(figsize=(7, 5))
    fallen = [r for r in rows if r["fell"]]
    if fallen:
        ax.plot([r["balance_normalised"] for r in fallen], [r["hand_normalised"] for r in fallen], "kx", ms=10,
                label="fell (shorter walk, not comparable)")
    sweep_rows = [r for r in rows if r["ratio_we_wp"] is not None and not r["fell"]]
    x = np.array([r["balance_normalised"] for r in sweep_rows])
    y = np.array([r["hand_normalised"] for r in sweep_rows])
    ax.plot(x, y, "-o", color="tab:red", label="coupled preview, r = w_e / w_p")
    for r, xi, yi in zip(sweep_rows, x, y, strict=True):
        if np.isfinite(xi) and np.isfinite(yi):
            ax.annotate(r["label"], (xi, yi), textcoords="offset points", xytext=(5, 4), fontsize=8)
    for r in fallen:
        ax.annotate(r["label"], (r["balance_normalised"], r["hand_normalised"]), textcoords="offset points",
                    xytext=(5, -10), fontsize=7, color="0.3")
    for r in rows:
        if r["ratio_we_wp"] is None and np.isfinite(r["balance_normalised"]):
            ax.plot(r["balance_normalised"], r["hand_normalised"], "s", label=r["label"])
    front = sorted((r for r in rows if r["pareto"]), key=lambda r: r["balance_normalised"])
    ax.plot([r["balance_normalised"] for r in front], [r["hand_normalised"] for r in front], "--", color="0.4",
            lw=1, label="Pareto front")
    ax.set(xlabel="normalised cumulated ZMP error (C1 = 1)", ylabel="normalised cumulated hand error (C1 = 1)",
           title="hand vs balance trade-off")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return plots.save_figure(fig, path)


if __name__ == "__main__":
    raise SystemExit(main())
