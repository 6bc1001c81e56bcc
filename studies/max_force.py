"""Study: the largest hand force each controller withstands.

Every force event of the scenario is scaled by s (the preview knows the scaled force exactly, the
plant feels it); a run withstands s if the ZMP (Eq. 1 with the true transmitted force) stays inside
the support polygon (``scenario.support_polygon``, margin ``support_margin`` >= 0) for the whole
walk. Per controller, s is bracketed (1, 4, 16, ... until a failure) then bisected to a relative
tolerance; all controllers advance one bisection step per round, their runs going through one
sweep (in parallel with ``--workers``). Each run is written as it finishes; ``--resume`` replays
the bisection from the finished runs. A run that raises counts as not withstood (its error is
recorded). ``--constraints off on`` runs each controller also with the hard ZMP-in-support and
terminal DCM constraints in its previews; "withstood" then gains a feasibility meaning: a second
bracket per controller, on the same runs, finds the scale at which a preview is first reported
INFEASIBLE; every run records its failed previews, infeasible previews and fallbacks applied (the
preview controller's policy). The reduced plant has no arm: at large s the hand moves far beyond the arm's reach
(docs/formulation.md section 9); this measures the balance side only.

    ocp-preview study max-force --quick --out out/max_force
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ocp_preview import plots
from ocp_preview.io import json_safe, write_json_atomic
from ocp_preview.scenario.scenario import ForceEvent, Scenario
from ocp_preview.studies.robustness_common import (
    add_constraints_option,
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

    def record(self, scale: float, ok: bool) -> None:
        """One run's verdict at ``scale``."""
        if ok:
            self.ok = scale if self.ok is None else max(self.ok, scale)
        else:
            self.fail = scale if self.fail is None else min(self.fail, scale)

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
    """The measured ZMP stayed inside the support (and, in DART, the robot did not fall)."""
    return o.ok and o.result is not None and not o.result["zmp_left_support"]


def feasible(o: CaseOutcome) -> bool:
    """No preview of the run was reported infeasible (meaningful with the hard constraints)."""
    return o.ok and o.result is not None and o.result["infeasible_previews"] == 0


def build_parser():
    p = base_parser("ocp-preview study max-force", __doc__.splitlines()[0], "out/max_force")
    p.add_argument("--tol", type=float, default=None, help="relative bracket width to stop (default 0.05; quick 0.25)")
    p.add_argument("--max-rounds", type=positive_int, default=None, help="bisection rounds (default 10; quick 4)")
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    add_constraints_option(p)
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
    switches = tuple(dict.fromkeys(args.constraints))
    # per (controller, constraints): the withstood bracket and, with constraints, the feasibility one
    runs = [(c, on) for c in args.controllers for on in switches]
    brackets = {r: {"withstood": Bracket(), **({"feasible": Bracket()} if r[1] == "on" else {})} for r in runs}
    history: dict[tuple[str, str], list[dict]] = {r: [] for r in runs}
    cases_wall = 0.0
    t0 = time.perf_counter()
    for k in range(rounds):
        todo = {r: sorted({s for b in bs.values() if (s := b.next_scale(tol, 1.0 / 64)) is not None})
                for r, bs in brackets.items()}
        cases = {(r, s): Case(_key(r[0], s, r[1]), case_params(r[0], scaled(sc, s).to_dict(), robot,
                                                              n_steps=args.horizon, solver=args.solver,
                                                              constraints=r[1] == "on"))
                 for r, scales in todo.items() for s in scales}
        if not cases:
            break
        outcomes = sweep(list(cases.values()), args, f"max-force round {k + 1}")
        cases_wall += sum(o.wall_time_s for o in outcomes.values())
        for (r, s), case in cases.items():
            o = outcomes[case.key]
            entry = _history_entry(s, o)
            for criterion, b in brackets[r].items():
                b.record(s, entry[criterion])
            history[r].append(entry)
    wall = time.perf_counter() - t0
    peaks = np.array([e.peak_n for e in sc.force_events])
    rows = []
    for (c, on), bs in brackets.items():
        w, f = bs["withstood"], bs.get("feasible")
        s = w.ok or 0.0
        h = history[(c, on)]
        rows.append({"controller": c, "constraints": on,
                     "largest_scale_withstood": w.ok, "smallest_scale_failed": w.fail,
                     "largest_peaks_n": (s * peaks).tolist(),
                     "largest_scale_feasible": None if f is None else f.ok,
                     "smallest_scale_infeasible": None if f is None else f.fail,
                     "fallbacks_total": sum(e["fallbacks"] or 0 for e in h),
                     "infeasible_previews_total": sum(e["infeasible_previews"] or 0 for e in h),
                     "history": sorted(h, key=lambda e: e["scale"])})
    out = Path(args.out)
    fig = _figure(rows, out / "max_force.png", peaks)
    print(f"\nlargest force withstood (ZMP inside the support polygon), plant {args.plant}, N = {args.horizon}, "
          f"solver {args.solver}, tol {tol:g}, wall {wall:.1f} s")
    print("events (nominal peaks, N): "
          + "; ".join(f"t = {e.t_center_s:g} s: {[float(x) for x in e.peak_n]}" for e in sc.force_events))
    for r in rows:
        lo, hi = r["largest_scale_withstood"], r["smallest_scale_failed"]
        peak_txt = ", ".join(f"{np.linalg.norm(p):.1f} N" for p in r["largest_peaks_n"])
        feas = ""
        if r["constraints"] == "on":
            flo, fhi = r["largest_scale_feasible"], r["smallest_scale_infeasible"]
            feas = (f"; every preview feasible up to {flo if flo is not None else 0:g}, first INFEASIBLE at "
                    f"{fhi if fhi is not None else 'none tried'}")
        print(f"  {r['controller']} constraints {r['constraints']}: scale in [{lo if lo is not None else 0:g}, "
              f"{hi if hi is not None else 'inf'}] -> peaks {peak_txt}{feas}  ({len(r['history'])} runs)")
        for e in r["history"]:
            print(f"      x{e['scale']:<8.4g} {'withstood' if e['withstood'] else 'FAILED   '} margin "
                  f"{_mm(e['min_support_margin_m'])} failed previews {e['solver_failures']}, infeasible "
                  f"{e['infeasible_previews']}, fallbacks {e['fallbacks']}"
                  + (f", fell ({e['fall_reason']})" if e["fell"] else "")
                  + (f", error {e['error']}" if e["error"] else ""))
    write_json_atomic(out / "results.json", json_safe({"robot": args.robot,
        "plant": args.plant, "constraints": list(switches),
        "study": "max-force", "quick": args.quick, "n_steps": args.horizon, "solver": args.solver, "tol": tol,
        "nominal_events": [{"t_center_s": e.t_center_s, "duration_s": e.duration_s,
                            "peak_n": [float(x) for x in e.peak_n]}
                           for e in sc.force_events],
        "rows": rows, "figures": [str(fig)], "wall_time_s": wall,
        "code": {"start": code_start, "end": code_state()}, "cases_wall_time_s": cases_wall,
    }))
    print(f"wrote {out / 'results.json'} and {fig.name}")
    return 0


def _key(controller: str, scale: float, constraints: str) -> str:
    return f"{controller}_x{scale:.6g}" + ("_constraints=on" if constraints == "on" else "")


def _history_entry(scale: float, o: CaseOutcome) -> dict:
    """One run of the bisection: both criteria and every count (failed previews, infeasible ones,
    fallbacks applied) that decides them."""
    r = o.result

    def get(name: str):  # noqa: ANN202
        return None if r is None else r.get(name)

    return {"scale": scale, "withstood": withstood(o), "feasible": feasible(o), "status": o.status, "error": o.error,
            "fell": get("fell"), "fall_reason": get("fall_reason"), "solver_failures": get("solver_failures"),
            "infeasible_previews": get("infeasible_previews"), "fallbacks": get("fallbacks"),
            "min_support_margin_m": get("min_support_margin_m"), "min_margin_t_s": get("min_support_margin_t_s")}


def _mm(x: float | None) -> str:
    return "   -    " if x is None or x != x else f"{x * 1e3:+7.1f}mm"


def _figure(rows: list[dict], path: Path, peaks: np.ndarray) -> Path:
    from ocp_preview.plots import plt

    fig, ax = plt.subplots(figsize=(7, 4))
    names = [r["controller"] + (" + constraints" if r["constraints"] == "on" else "") for r in rows]
    lo = np.array([r["largest_scale_withstood"] or 0.0 for r in rows])
    hi = np.array([r["smallest_scale_failed"] if r["smallest_scale_failed"] is not None else np.nan for r in rows])
    ax.bar(names, lo, color="tab:green", alpha=0.7, label="largest scale withstood")
    ax.errorbar(names, lo, yerr=[np.zeros_like(lo), np.nan_to_num(hi - lo)], fmt="none", ecolor="k", capsize=6,
                label="bracket (up to the smallest scale that failed)")
    infeasible = [(n, r["smallest_scale_infeasible"]) for n, r in zip(names, rows, strict=True)
                  if r.get("smallest_scale_infeasible") is not None]
    if infeasible:
        ax.scatter([n for n, _ in infeasible], [s for _, s in infeasible], marker="x", color="tab:red", zorder=3,
                   label="smallest scale with an INFEASIBLE preview")
    norms = ", ".join(f"{np.linalg.norm(p):g} N" for p in peaks)
    ax.set(ylabel=f"force scale s (nominal peaks {norms})", title="largest hand force: ZMP inside the support polygon")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    return plots.save_figure(fig, path)


if __name__ == "__main__":
    raise SystemExit(main())
