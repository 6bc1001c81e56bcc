"""Study: what in the formulation would make C4 lower K below Kbar under the hand force?

The paper says C4 (balance first, w_p = 1e7) softens the hand while the force acts; measured, it
does not (mean K under the force above Kbar). Each counterfactual is one closed-loop C4 run on the
reduced plant with one change: (a) a larger force (x2, x4), (b) other weights (w_eh, w_p, w_e),
(c) a velocity term in the hand error (w_vel), (d) force feed-forward in the hand task (the
hand's Me^-1 F of Eq. 12 compensated in the plant and in the preview: the hand no longer yields,
the body receives all of F), (e) what the first-order conditions point to: a CoM whose
compensation of the force is costly (jerk weight w_ph up), with and without a small w_e. C1 runs
at each force give the normalisation (C1 = 1). The first-order conditions: at instants inside the
force windows of the C4 runs, the derivative of the cost along a uniform change of K at K = Kbar
(u re-optimised, Eq. 14), split into the hand part w_e dH/dK and the balance part dB*/dK
(w_p |p - pbar|^2 + w_ph |u|^2 after the CoM re-plans), against the gradient of Eq. 13
(``ocp_preview.problem.gradient``) at the same point (equal by the envelope theorem).
A negative total says the optimum raises K. Each case is written as it finishes (``--resume``).

    ocp-preview study c4-counterfactuals --quick --out out/c4_counterfactuals
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ocp_preview.argparsing import OneLineParser, positive_int
from ocp_preview.claims import ClaimRules
from ocp_preview.errors import InvalidInputError
from ocp_preview.io import json_safe, write_json_atomic
from ocp_preview.solvers.registry import SOLVER_NAMES
from ocp_preview.studies.common import add_robot_option, out_folder
from ocp_preview.studies.robustness_common import (
    DEFAULT_SOLVER,
    N_DEFAULT,
    case_params,
    code_state,
    robot_params,
    scenario_for,
)
from ocp_preview.sweeps import Case, run_sweep


@dataclass(frozen=True)
class Counterfactual:
    """One change to C4: force_factor scales every hand force event (1); weights: Eq. 13 weights
    replaced (e.g. {"w_eh": 1.0}); force_feedforward: the hand task compensates Me^-1 F."""

    key: str
    what: str
    force_factor: float = 1.0
    weights: Mapping[str, float] = field(default_factory=dict)
    force_feedforward: bool = False


COUNTERFACTUALS = (
    Counterfactual("C4", "C4 as in the paper (w_e 1e6, w_p 1e7, w_eh 10, w_ph 1)"),
    Counterfactual("force-x2", "(a) hand force x2", force_factor=2.0),
    Counterfactual("force-x4", "(a) hand force x4", force_factor=4.0),
    Counterfactual("w_eh-1", "(b) gain regularisation w_eh 10 -> 1", weights={"w_eh": 1.0}),
    Counterfactual("w_eh-0.1", "(b) gain regularisation w_eh 10 -> 0.1", weights={"w_eh": 0.1}),
    Counterfactual("w_p-1e8", "(b) ZMP weight w_p 1e7 -> 1e8", weights={"w_p": 1e8}),
    Counterfactual("w_e-1e5", "(b) hand weight w_e 1e6 -> 1e5", weights={"w_e": 1e5}),
    Counterfactual("w_e-1e4", "(b) hand weight w_e 1e6 -> 1e4", weights={"w_e": 1e4}),
    Counterfactual("w_vel-0.1", "(c) hand velocity error in de, w_vel 0.1 s^2", weights={"w_vel": 0.1}),
    Counterfactual("w_vel-1", "(c) hand velocity error in de, w_vel 1 s^2", weights={"w_vel": 1.0}),
    Counterfactual("w_ph-1e5", "(e) CoM compensation made costly: jerk weight w_ph 1 -> 1e5", weights={"w_ph": 1e5}),
    Counterfactual("w_ph-1e5-w_e-1e3", "(e) w_ph 1e5 and hand weight w_e 1e3", weights={"w_ph": 1e5, "w_e": 1e3}),
    Counterfactual("w_e-1e3", "(b) hand weight w_e 1e6 -> 1e3", weights={"w_e": 1e3}),
    Counterfactual("feed-forward", "(d) force feed-forward in the hand task", force_feedforward=True),
    Counterfactual("feed-forward-w_e-1e4", "(d) feed-forward and w_e 1e4", weights={"w_e": 1e4},
                   force_feedforward=True),
)
QUICK = ("C4", "w_ph-1e5-w_e-1e3")
#: Quick form: the quick walk into its first force event (0.85-1.35 s), first-order analysis at
#: its centre, horizon QUICK_HORIZON unless --horizon is given.
QUICK_DURATION_S = 1.15
QUICK_HORIZON = 100


def build_parser() -> OneLineParser:
    p = OneLineParser(prog="ocp-preview study c4-counterfactuals", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true",
                   help=f"C4 and one counterfactual into the quick walk's first force event (N = {QUICK_HORIZON})")
    p.add_argument("--out", type=out_folder, default="out/c4_counterfactuals", help="output folder")
    p.add_argument("--resume", action="store_true", help="keep finished cases with the same parameters")
    p.add_argument("--workers", type=positive_int, default=1, help="local processes (default 1: the machine is shared)")
    p.add_argument("--solver", default=DEFAULT_SOLVER, choices=SOLVER_NAMES,
                   help=f"solver of C4 (default {DEFAULT_SOLVER})")
    p.add_argument("--horizon", type=positive_int, default=None,
                   help=f"preview steps N (default {N_DEFAULT}; --quick {QUICK_HORIZON})")
    p.add_argument("--dart", nargs="+", default=[], metavar="CASE",
                   help="also walk these counterfactuals (and C4) in DART, 7 s each (a few minutes per case); "
                        f"one of {[c.key for c in COUNTERFACTUALS if not c.force_feedforward]}")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_robot_option(p)
    return p


# ------------------------------------------------------------------ the changed problem
def scaled_scenario(scenario_dict: Mapping[str, Any], factor: float) -> dict[str, Any]:
    """The scenario (JSON) with every force event's peak multiplied by ``factor``."""
    d = dict(scenario_dict)
    d["force_events"] = [{**ev, "peak_n": [factor * float(x) for x in ev["peak_n"]]} for ev in d["force_events"]]
    return d


def feedforward_instance(instance: Any) -> Any:
    """The preview instance of a hand task that compensates the known force: Eq. 12 without
    Me^-1 F (F = 0 in the hand model, F0 = 0 in its offset b) while the body still receives F,
    moved into the ZMP reference: p = p(Fec = -Me edd) + z F_xy / (M g - Fec_z) is written
    |p(-Me edd) - (pbar - z F_xy / (M g))|^2 (exact to O(Me edd_z / M g); the forces must be
    horizontal)."""
    f = np.asarray(instance.f_n)
    if np.any(np.abs(f[:, 2]) > 1e-12) or abs(float(instance.f0_n[2])) > 1e-12:
        raise InvalidInputError("F", "the feed-forward counterfactual needs horizontal hand forces")
    shift = instance.com_height_m * f[:, :2] / (instance.mass_kg * instance.gravity_m_s2)
    return replace(instance, f_n=np.zeros_like(f), f0_n=np.zeros(3), pref_m=instance.pref_m - shift)


class FeedForwardSolver:
    """A solver that solves ``feedforward_instance`` of every instance it is given."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.name = f"{inner.name}+feed-forward"

    def solve(self, instance: Any, warm_start: Any = None) -> Any:
        return self.inner.solve(feedforward_instance(instance), warm_start=warm_start)


# ------------------------------------------------------------------ one case
def counterfactual_case(params: Mapping[str, Any]) -> dict[str, Any]:
    """One closed-loop run on the reduced plant (picklable): the metrics of ``run_metrics``, the
    K under the force (mean, min, max) and, for ``first_order_at_s``, the first-order analysis."""
    from threadpoolctl import threadpool_limits

    if params.get("plant") == "dart":
        from ocp_preview.studies.robustness_common import dart_walk_case

        with threadpool_limits(1):
            return dart_walk_case(params)

    from ocp_preview.control.controllers import controller
    from ocp_preview.control.preview import PreviewSettings
    from ocp_preview.metrics import force_on, run_metrics
    from ocp_preview.problem.instance import Weights
    from ocp_preview.runs.reduced_loop import run_reduced
    from ocp_preview.scenario.scenario import Scenario, check_vertical_force
    from ocp_preview.sim.reduced_plant import ReducedPlant
    from ocp_preview.solvers.registry import make_solver

    sc = Scenario.from_dict(params["scenario"])
    cfg = controller(params["controller"])
    if params.get("weights"):
        cfg = replace(cfg, weights=Weights(**{**cfg.weights.to_dict(), **params["weights"]}))
    settings = PreviewSettings(n_steps=int(params["n_steps"]), mass_kg=params["mass_kg"],
                               com_height_m=sc.com_height_m)
    check_vertical_force(sc, params["mass_kg"], horizon_s=settings.n_steps * sc.dt_s)
    me, g = np.asarray(params["me_kg"]), np.asarray(params["g_s1"])
    ff = bool(params.get("force_feedforward", False))
    solver = make_solver(params["solver"])
    if ff:
        solver = FeedForwardSolver(solver)
    n = int(round(params["duration_s"] / sc.dt_s))

    def plant() -> ReducedPlant:
        return ReducedPlant(sc, settings.mass_kg, settings.com_height_m, me, g, settings.gravity_m_s2,
                            force_feedforward=ff)

    times = params.get("first_order_at_s", [])
    with threadpool_limits(1):
        log, captured = run_reduced(cfg, sc, settings, solver, me, g, n_control_steps=n, plant=plant(),
                                    capture_times_s=times, stop_after_capture=False)
        out = run_metrics(log, sc)
        on = force_on(sc, log.t_s)
        out["min_K_under_force"] = float(log.k_s2[on].min()) if on.any() else float("nan")
        out["max_K_under_force"] = float(log.k_s2[on].max()) if on.any() else float("nan")
        out["kbar_s2"] = settings.kbar_s2
        if times:
            out["first_order"] = [dict(first_order(feedforward_instance(i) if ff else i, make_solver(params["solver"])),
                                       t_s=float(t)) for i, t in zip(captured, times, strict=False)]
    return out


def first_order(instance: Any, solver: Any, rel_step: float = 1e-4) -> dict[str, float]:
    """d cost / dK at K = Kbar (C = Cbar) along a uniform change of every K_i, u re-optimised by
    Eq. 14 (central differences of the reduced cost), split into the hand part w_e dH/dK and the
    balance part dB*/dK; the gradient of Eq. 13 at (Kbar, Cbar, u*(Kbar)) summed over i (equal by the
    envelope theorem) and its first component d/dK_1; and the optimum the solver finds here
    (K_1, mean K over the horizon). Units: cost per s^-2."""
    from ocp_preview.problem.cost import constant_gains, hand_error_terms, preview_hand_for
    from ocp_preview.problem.gradient import cost_and_gradient
    from ocp_preview.problem.optimal_jerks import reduced_cost

    w = instance.weights
    k0, c0 = constant_gains(instance)
    h = rel_step * instance.kbar_s2

    def parts(dk: float) -> tuple[float, float]:
        k = k0 + dk
        hand = w.w_e * float(np.sum(hand_error_terms(instance, preview_hand_for(instance, k, c0))))
        total = reduced_cost(instance, k, c0).cost
        reg = w.w_eh * float(np.sum((k - instance.kbar_s2) ** 2 + (c0 - instance.cbar_s1) ** 2))
        return hand, total - hand - reg

    (hp, bp), (hm, bm) = parts(h), parts(-h)
    d_hand, d_balance = (hp - hm) / (2 * h), (bp - bm) / (2 * h)
    u_star = reduced_cost(instance, k0, c0).u_m_s3
    _, grad = cost_and_gradient(instance, k0, c0, u_star)
    sol = solver.solve(instance)
    return {"d_hand_dK": d_hand, "d_balance_dK": d_balance, "d_cost_dK": d_hand + d_balance,
            "gradient_sum_dK": float(grad[:, 0].sum()), "gradient_dK1": float(grad[0, 0]),
            "optimum_K1": float(sol.k_s2[0]), "optimum_K_mean": float(np.mean(sol.k_s2)),
            "optimum_status": str(sol.status.value)}


# ------------------------------------------------------------------ the study
def _first_order_times(scenario: Any, duration_s: float) -> list[float]:
    """Instants inside the force windows: each event's centre and centre -+ a quarter of its length."""
    ts = [ev.t_center_s + f * ev.duration_s for ev in scenario.force_events for f in (-0.25, 0.0, 0.25)]
    return [round(t, 6) for t in ts if t < duration_s - scenario.dt_s]


def cases_for(args: Any) -> tuple[list[Case], list[Counterfactual]]:
    sc = scenario_for(args)
    duration = min(QUICK_DURATION_S, sc.t_end_s) if args.quick else sc.t_end_s
    chosen = [c for c in COUNTERFACTUALS if not args.quick or c.key in QUICK]
    robot = robot_params(args.robot)
    base = {**robot, "n_steps": args.horizon, "solver": args.solver, "duration_s": duration}
    cases = []
    for factor in sorted({c.force_factor for c in chosen}):
        cases.append(Case(f"C1-force-x{factor:g}", {**base, "controller": "C1",
                                                    "scenario": scaled_scenario(sc.to_dict(), factor)}))
    for c in chosen:
        params = {**base, "controller": "C4", "scenario": scaled_scenario(sc.to_dict(), c.force_factor),
                  "weights": dict(c.weights), "force_feedforward": c.force_feedforward}
        if c.key in ("C4", "feed-forward", "w_ph-1e5", "w_ph-1e5-w_e-1e3"):
            params["first_order_at_s"] = _first_order_times(sc, duration)
        cases.append(Case(c.key, params))
    by_key = {c.key: c for c in COUNTERFACTUALS}
    for key in dict.fromkeys(["C4", *args.dart]) if args.dart else []:
        c = by_key.get(key)
        if c is None or c.force_feedforward:
            raise InvalidInputError("--dart", f"expected counterfactuals without feed-forward, one of "
                                    f"{[k for k, v in by_key.items() if not v.force_feedforward]}, got {key!r}")
        from ocp_preview.control.controllers import controller

        weights = {**controller("C4").weights.to_dict(), **c.weights}
        cases.append(Case(f"dart-{key}", case_params("C4", scaled_scenario(sc.to_dict(), c.force_factor), robot,
                                                     n_steps=args.horizon, solver=args.solver, weights=weights,
                                                     plant="dart")))
    return cases, chosen


def main(argv: list[str] | None = None) -> int:
    import sys

    from tqdm import tqdm

    args = build_parser().parse_args(argv)
    if args.horizon is None:
        args.horizon = QUICK_HORIZON if args.quick else N_DEFAULT
    code_start = code_state()
    cases, chosen = cases_for(args)
    bar = tqdm(total=len(cases), desc="C4 counterfactuals", disable=args.no_progress, file=sys.stderr)
    t0 = time.perf_counter()
    try:
        outcomes = run_sweep(cases, counterfactual_case, args.out, workers=args.workers, resume=args.resume,
                             on_done=lambda _o: bar.update())
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    res = {k: o.result if o.ok else None for k, o in outcomes.items()}
    rows = []
    for c in chosen:
        r, ref = res.get(c.key), res.get(f"C1-force-x{c.force_factor:g}")
        if r is None or ref is None:
            rows.append({"key": c.key, "what": c.what, "error": outcomes[c.key].error})
            continue
        kbar = r["kbar_s2"]
        rows.append({"key": c.key, "what": c.what,
                     "hand_normalised": r["hand_cumulated_m_s"] / ref["hand_cumulated_m_s"],
                     "balance_normalised": r["balance_cumulated_m_s"] / ref["balance_cumulated_m_s"],
                     "mean_K_under_force": r["mean_K_under_force"], "min_K_under_force": r["min_K_under_force"],
                     "max_K_under_force": r["max_K_under_force"], "kbar_s2": kbar,
                     "lowers_K": bool(r["mean_K_under_force"] <= (1.0 - ClaimRules().better_margin) * kbar),
                     "first_order": r.get("first_order", [])})
    dart = {k[5:]: {name: (float("nan") if r.get(name) is None else r[name]) for name in (
        "hand_cumulated_m_s", "balance_cumulated_m_s", "balance_in_force_cumulated_m_s", "mean_K_under_force",
        "simulated_s")} | {"K_range": r["K_range"], "fell": r["fell"], "fall_reason": r["fall_reason"]}
        for k, r in res.items() if k.startswith("dart-") and r is not None}
    print_tables(rows, wall)
    if dart:
        print("\nin DART (iCub walking, 7 s): absolute cumulated errors (m s)")
        print(f"{'case':<22} {'hand':>8} {'balance':>8} {'bal(F)':>8} {'mean K(F)':>10} {'walked':>7}")
        for k, r in dart.items():
            print(f"{k:<22} {r['hand_cumulated_m_s']:8.4f} {r['balance_cumulated_m_s']:8.4f} "
                  f"{r['balance_in_force_cumulated_m_s']:8.4f} {r['mean_K_under_force']:10.2f} "
                  f"{r['simulated_s']:6.2f}s" + (f"  fell: {r['fall_reason']}" if r["fell"] else ""))
    out = Path(args.out)
    write_json_atomic(out / "results.json", json_safe({
        "study": "c4-counterfactuals", "robot": args.robot, "quick": args.quick, "n_steps": args.horizon,
        "solver": args.solver, "rows": rows, "dart": dart, "wall_time_s": wall,
        "normalisation": "cumulated errors / C1's with the same force (feed-forward: C1 of the paper's plant)",
        "code": {"start": code_start, "end": code_state()},
        "failed_cases": [k for k, o in outcomes.items() if not o.ok]}))
    print(f"wrote {out / 'results.json'}")
    return 0 if all(o.ok for o in outcomes.values()) else 1


def print_tables(rows: list[dict], wall_s: float) -> None:
    print(f"\nC4 counterfactuals on the reduced plant, wall {wall_s:.1f} s (C1 with the same force = 1)")
    print(f"{'case':<22} {'hand':>7} {'balance':>8} {'mean K(F)':>10} {'min K(F)':>9} {'max K(F)':>9}  lowers K")
    for r in rows:
        if "error" in r:
            print(f"{r['key']:<22} failed: {r['error']}")
            continue
        print(f"{r['key']:<22} {r['hand_normalised']:7.3f} {r['balance_normalised']:8.3f} "
              f"{r['mean_K_under_force']:10.2f} {r['min_K_under_force']:9.2f} {r['max_K_under_force']:9.2f}  "
              f"{'yes' if r['lowers_K'] else 'no'}")
    fo = [(r["key"], f) for r in rows if "error" not in r for f in r["first_order"]]
    if fo:
        print("\nfirst-order conditions at K = Kbar (uniform dK, u re-optimised; cost per s^-2):")
        print(f"{'case':<14} {'t (s)':>6} {'w_e dH/dK':>11} {'dB*/dK':>11} {'dJ/dK':>11} {'grad sum':>11} "
              f"{'dJ/dK_1':>10} {'opt K_1':>8} {'opt mean K':>10}")
        for key, f in fo:
            print(f"{key:<14} {f['t_s']:6.3f} {f['d_hand_dK']:11.4g} {f['d_balance_dK']:11.4g} {f['d_cost_dK']:11.4g} "
                  f"{f['gradient_sum_dK']:11.4g} {f['gradient_dK1']:10.3g} {f['optimum_K1']:8.2f} "
                  f"{f['optimum_K_mean']:10.2f}")
        print("a negative dJ/dK: raising K lowers the cost, the optimum lies above Kbar")


if __name__ == "__main__":
    raise SystemExit(main())
