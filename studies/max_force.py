"""Study: the largest hand force each controller withstands.

Every force event of the scenario is scaled by s (the preview knows the scaled force exactly, the
plant feels it); a run withstands s if the ZMP (Eq. 1 with the true transmitted force) stays inside
the support polygon (``scenario.support_polygon``, margin ``support_margin`` >= 0) for the whole
walk. Per controller, s is bracketed (1, 4, 16, ... until a failure) then bisected to a relative
tolerance; all controllers advance one bisection step per round, their runs going through one
sweep (in parallel with ``--workers``). Each run is written as it finishes; ``--resume`` replays
the bisection from the finished runs. A run that raises counts as not withstood (its error is
recorded). The reduced plant has no arm: at large s the hand moves far beyond the arm's reach
(docs/formulation.md section 9); this measures the balance side only.

    ocp-preview study max-force --quick --out out/max_force
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ocp_preview import plots
from ocp_preview.io import write_json_atomic
from ocp_preview.scenario.scenario import ForceEvent, Scenario
from ocp_preview.studies.robustness_common import (
    base_parser,
    case_params,
    code_state,
    positive_int,
    robot_params,
    scenario_for,
    sweep,
)
from ocp_preview.sweeps import Case, CaseOutcome

CONTROLLERS = ("C1", "C2", "C3", "C4")


@dataclass
class Bracket:
    """Bisection state of one controller: largest scale withstood, smallest not withstood."""

    ok: float | None = None
    fail: float | None = None
    history: list[dict] = field(default_factory=list)

    def next_scale(self, tol: float, s_min: float, grow: float = 4.0) -> float | None:
        """The next scale to try (grow by ``grow`` until a failure, then bisect), or None when the
        bracket is tight enough."""
        if self.ok is None and self.fail is None:
            return 1.0
        if self.fail is None:
            return grow * self.ok
        if self.ok is None:
            return None if self.fail <= s_min else 0.5 * self.fail
        if self.fail - self.ok <= tol * self.fail:
            return None
        return 0.5 * (self.ok + self.fail)


def scaled(sc: Scenario, s: float) -> Scenario:
    """The scenario with every force event's peak multiplied by s."""
    return sc.with_changes(force_events=tuple(ForceEvent(e.t_center_s, e.duration_s, tuple(s * np.asarray(e.peak_n)))
                                              for e in sc.force_events))


def withstood(o: CaseOutcome) -> bool:
    return o.ok and o.result is not None and not o.result["zmp_left_support"]


def build_parser():
    p = base_parser("ocp-preview study max-force", __doc__.splitlines()[0], "out/max_force")
    p.add_argument("--tol", type=float, default=None, help="relative bracket width to stop (default 0.05; quick 0.25)")
    p.add_argument("--max-rounds", type=positive_int, default=None, help="bisection rounds (default 10; quick 4)")
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    code_start = code_state()
    if args.tol is not None and not 0.0 < args.tol < 1.0:
        parser.error(f"argument --tol: expected a relative width in (0, 1), got {args.tol}")
    tol = args.tol if args.tol is not None else (0.25 if args.quick else 0.05)
    rounds = args.max_rounds if args.max_rounds is not None else (4 if args.quick else 10)
    sc = scenario_for(args)
    robot = robot_params(args.robot)
    brackets = {c: Bracket() for c in args.controllers}
    cases_wall = 0.0
    t0 = time.perf_counter()
    for k in range(rounds):
        todo = {c: b.next_scale(tol, 1.0 / 64) for c, b in brackets.items()}
        todo = {c: s for c, s in todo.items() if s is not None}
        if not todo:
            break
        cases = [Case(f"{c}_x{s:.6g}", case_params(c, scaled(sc, s).to_dict(), robot, n_steps=args.horizon,
                                                    solver=args.solver)) for c, s in todo.items()]
        outcomes = sweep(cases, args, f"max-force round {k + 1}")
        cases_wall += sum(o.wall_time_s for o in outcomes.values())
        for (c, s), case in zip(todo.items(), cases, strict=True):
            o = outcomes[case.key]
            ok = withstood(o)
            b = brackets[c]
            if ok:
                b.ok = s if b.ok is None else max(b.ok, s)
            else:
                b.fail = s if b.fail is None else min(b.fail, s)
            b.history.append({"scale": s, "withstood": ok, "status": o.status, "error": o.error,
                              "fell": None if o.result is None else o.result.get("fell"),
                              "solver_failures": None if o.result is None else o.result["solver_failures"],
                              "min_support_margin_m": None if o.result is None else o.result["min_support_margin_m"],
                              "min_margin_t_s": None if o.result is None else o.result["min_support_margin_t_s"]})
    wall = time.perf_counter() - t0
    peaks = np.array([e.peak_n for e in sc.force_events])
    rows = []
    for c, b in brackets.items():
        s = b.ok or 0.0
        rows.append({"controller": c, "largest_scale_withstood": b.ok, "smallest_scale_failed": b.fail,
                     "largest_peaks_n": (s * peaks).tolist(), "history": b.history})
    out = Path(args.out)
    fig = _figure(rows, out / "max_force.png", peaks)
    print(f"\nlargest force withstood (ZMP inside the support polygon), N = {args.horizon}, solver {args.solver}, "
          f"tol {tol:g}, wall {wall:.1f} s")
    print("events (nominal peaks, N): "
          + "; ".join(f"t = {e.t_center_s:g} s: {[float(x) for x in e.peak_n]}" for e in sc.force_events))
    for r in rows:
        lo, hi = r["largest_scale_withstood"], r["smallest_scale_failed"]
        peak_txt = ", ".join(f"{np.linalg.norm(p):.1f} N" for p in r["largest_peaks_n"])
        print(f"  {r['controller']}: scale in [{lo if lo is not None else 0:g}, {hi if hi is not None else 'inf'}] "
              f"-> peaks {peak_txt}  ({len(r['history'])} runs)")
    write_json_atomic(out / "results.json", {"robot": args.robot,
        "plant": args.plant,
        "study": "max-force", "quick": args.quick, "n_steps": args.horizon, "solver": args.solver, "tol": tol,
        "nominal_events": [{"t_center_s": e.t_center_s, "duration_s": e.duration_s,
                            "peak_n": [float(x) for x in e.peak_n]}
                           for e in sc.force_events],
        "rows": rows, "figures": [str(fig)], "wall_time_s": wall,
        "code": {"start": code_start, "end": code_state()}, "cases_wall_time_s": cases_wall,
    })
    print(f"wrote {out / 'results.json'} and {fig.name}")
    return 0


def _figure(rows: list[dict], path: Path, peaks: np.ndarray) -> Path:
    from ocp_preview.plots import plt

    fig, ax = plt.subplots(figsize=(7, 4))
    names = [r["controller"] for r in rows]
    lo = np.array([r["largest_scale_withstood"] or 0.0 for r in rows])
    hi = np.array([r["smallest_scale_failed"] if r["smallest_scale_failed"] is not None else np.nan for r in rows])
    ax.bar(names, lo, color="tab:green", alpha=0.7, label="largest scale withstood")
    ax.errorbar(names, lo, yerr=[np.zeros_like(lo), np.nan_to_num(hi - lo)], fmt="none", ecolor="k", capsize=6,
                label="bracket (up to the smallest scale that failed)")
    norms = ", ".join(f"{np.linalg.norm(p):g} N" for p in peaks)
    ax.set(ylabel=f"force scale s (nominal peaks {norms})", title="largest hand force: ZMP inside the support polygon")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    return plots.save_figure(fig, path)


if __name__ == "__main__":
    raise SystemExit(main())
