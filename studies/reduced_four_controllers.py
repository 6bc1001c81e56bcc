"""Study: the paper's four controllers (C1-C4) on the reduced plant over the default walk.

Runs each controller in the receding-horizon loop (N = 150, dt = 0.01 s by default), writes each
run as it finishes (``runs/<name>.npz``; ``--resume`` skips finished runs with the same config),
prints the table of normalised cumulated errors (docs/formulation.md section 7) and the check of each of
the paper's claims (section 6), and writes results.json and Figs. 2-5 as PNG files.

    python -m ocp_preview.studies.reduced_four_controllers --quick --out out/reduced
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import asdict
from pathlib import Path

from threadpoolctl import threadpool_limits
from tqdm import tqdm

from ocp_preview import plots
from ocp_preview.argparsing import OneLineParser, positive_int
from ocp_preview.claims import ClaimRules
from ocp_preview.control.controllers import DEFAULT_CONTROLLERS, PAPER_CONTROLLERS, controller
from ocp_preview.control.preview import PreviewSettings
from ocp_preview.io import json_safe, write_json_atomic
from ocp_preview.metrics import horizon_prediction, summarise
from ocp_preview.robots import DEFAULT_ROBOT, load_robot
from ocp_preview.runs.reduced_loop import RunLog, run_reduced
from ocp_preview.scenario.scenario import Scenario, check_vertical_force, support_y_limits
from ocp_preview.scenario.scenario import load_scenario as read_scenario
from ocp_preview.solvers.ipopt import IpoptOptions
from ocp_preview.solvers.nelder_mead import NelderMeadOptions
from ocp_preview.solvers.registry import SOLVER_NAMES, make_solver
from ocp_preview.studies.common import (
    add_robot_option,
    check_resumed_controller,
    out_folder,
    paper_scenario,
    prepare_out_dir,
    same_config,
)


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="ocp-preview study reduced", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="short walk (2 steps, 2.4 s) for smoke tests")
    p.add_argument("--out", type=out_folder, default="out/reduced_four_controllers", help="output folder")
    p.add_argument("--horizon", type=positive_int, default=150,
                   help="preview steps N (default 150; C4 needs N >= 150 to be stable)")
    p.add_argument("--solver", default="ipopt", choices=SOLVER_NAMES, help="solver for C3, C4")
    p.add_argument("--nm-budget", type=positive_int, default=2000, help="Nelder-Mead evaluations per solve")
    p.add_argument("--baselines", action="store_true",
                   help="run the baselines C1-wp1e7, C2-wp1e7 too (the default; kept for older command lines)")
    p.add_argument("--no-baselines", action="store_true",
                   help="only the paper's C1-C4 (C4's 'gains on both' against the baselines is then not judged)")
    p.add_argument("--scenario", type=Path, help="scenario JSON (default: the paper's experiment)")
    p.add_argument("--constraints", action="store_true",
                   help="hard ZMP-in-support (margin 5 mm) and terminal DCM constraints in every preview "
                        "(C1, C2 then solve their fixed-gain problem with --solver)")
    p.add_argument("--resume", action="store_true", help="keep finished runs with the same config")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_robot_option(p)
    return p


def solver_for(name: str, nm_budget: int):
    if name == "nelder-mead":
        return make_solver(name, NelderMeadOptions(max_evaluations=nm_budget))
    if name == "ipopt":
        return make_solver(name, IpoptOptions())
    return make_solver(name)


def load_scenario(args: argparse.Namespace) -> Scenario:
    """--scenario FILE, else the quick or the default scenario on ``--robot`` (its geometry; the
    paper's numbers scaled from the iCub to the robot by ``Scenario.for_robot``'s rules)."""
    if args.scenario is not None:  # the robot's geometry where the file says nothing
        return read_scenario(args.scenario, load_robot(getattr(args, "robot", DEFAULT_ROBOT)).geometry)
    return paper_scenario(getattr(args, "robot", DEFAULT_ROBOT), quick=args.quick)


def print_table(summary: dict) -> None:
    """The normalised errors (also inside the force windows), worst errors, the measured ZMP's
    smallest distance to the real support (margin, < 0: outside), mean K under the force, solve
    time, failed and infeasible previews and the fallbacks applied."""
    print(f"{'controller':<10} {'hand':>8} {'balance':>8} {'bal(F)':>8} {'max|e-e*|':>10} {'max|p-pbar|':>12} "
          f"{'margin':>9} {'mean K(F)':>10} {'solve med':>10} {'fails':>6} {'infeas':>6} {'fallbk':>6}")
    for k, r in summary["rows"].items():
        print(f"{k:<10} {r['hand_normalised']:8.3f} {r['balance_normalised']:8.3f} "
              f"{r['balance_in_force_normalised']:8.3f} "
              f"{r['max_hand_error_m'] * 1e3:8.1f}mm {r['max_zmp_error_m'] * 1e3:10.1f}mm "
              f"{r['min_support_margin_m'] * 1e3:7.1f}mm "
              f"{r['mean_K_under_force']:10.1f} {r['solve_time_median_s'] * 1e3:8.2f}ms "
              f"{r['solver_failures']:6d} {r['infeasible_previews']:6d} {r['fallbacks']:6d}")
        undefined = r.get("balance_undefined_samples", 0) + r.get("hand_undefined_samples", 0)
        if undefined:
            print(f"{'':<10} {undefined} undefined error samples (e.g. no contact: no measured ZMP): "
                  "the cumulated errors are undefined (nan)")
    if summary["claims"]:
        print(f"\npaper's claims (docs/formulation.md section 6; 'better' = at least "
              f"{ClaimRules().better_margin:.0%} lower; the margin measured beside each):")
        for c in summary["claims"]:
            print(f"  {c['text']}")
        print(f"  {sum(c['holds'] for c in summary['claims'])} of {len(summary['claims'])} hold; "
              "bal(F): balance in the force windows only (C1 = 1)")


def print_horizon_table(horizon: dict[str, dict], plant: str) -> None:
    """The horizon-long prediction check per controller (``ocp_preview.metrics.horizon_prediction``)."""
    steps = list(next(iter(horizon.values()))) if horizon else []
    print(f"\nhorizon-long prediction: rms of (previewed p_i, e_i of the applied plan - {plant} at t_k + i dt), mm")
    print(f"{'controller':<10} " + " ".join(f"{'ZMP i=' + i:>9}" for i in steps) + "  "
          + " ".join(f"{'hand i=' + i:>10}" for i in steps))
    for name, h in horizon.items():
        print(f"{name:<10} " + " ".join(f"{h[i]['zmp_rms_m'] * 1e3:9.3f}" for i in steps) + "  "
              + " ".join(f"{h[i]['hand_rms_m'] * 1e3:10.3f}" for i in steps))


#: The figures ``write_figures`` draws (Figs. 2-5), in order.
FIGURES = ("fig2_cumulated_errors.png", "fig3_hand_force.png", "fig4_gains.png", "fig5_lateral_zmp.png")


def write_figures(logs: dict[str, RunLog], summary: dict, scenario: Scenario, kbar_s2: float,
                  out: Path) -> list[Path]:
    t = logs["C1"].t_s
    f2, f3, f4, f5 = (out / f for f in FIGURES)
    return [
        plots.fig2_cumulated_errors(t[1:], {k: v.hand_m for k, v in logs.items()}, logs["C1"].hand_ref_m,
                                    summary["hand_norm"], summary["balance_norm"], f2),
        plots.fig3_hand_force(t, logs["C1"].force_n, f3),
        plots.fig4_gains(t[:-1], {k: v.k_s2 for k, v in logs.items()}, {k: v.c_s1 for k, v in logs.items()},
                         kbar_s2, f4),
        plots.fig5_lateral_zmp(t, {k: v.zmp_m[:, 1] for k, v in logs.items()}, logs["C1"].zmp_ref_m[:, 1],
                               support_y_limits(scenario, t), f5, [e.t_center_s for e in scenario.force_events]),
    ]


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    scenario = load_scenario(args)
    terms = load_robot(args.robot).reduced_terms()
    settings = PreviewSettings(n_steps=args.horizon, mass_kg=terms.mass_kg, com_height_m=scenario.com_height_m,
                               constraints=args.constraints)
    check_vertical_force(scenario, terms.mass_kg, horizon_s=settings.n_steps * scenario.dt_s)
    out = prepare_out_dir(args.out)
    names = list(PAPER_CONTROLLERS if args.no_baselines else DEFAULT_CONTROLLERS)
    solver = solver_for(args.solver, args.nm_budget)
    config = {"robot": args.robot, "scenario": scenario.to_dict(),
              "settings": {k: v for k, v in asdict(settings).items()},
              "solver": args.solver, "nm_budget": args.nm_budget, "me_kg": terms.me_kg.tolist(),
              "g_s1": terms.g_s1.tolist()}
    runs_dir = out / "runs"
    logs: dict[str, RunLog] = {}
    t_start = time.perf_counter()
    with threadpool_limits(1):
        for name in names:
            npz, cfg = runs_dir / f"{name}.npz", runs_dir / f"{name}.config.json"
            run_config = {**config, "controller": name}
            if args.resume and npz.is_file() and same_config(cfg, run_config):
                logs[name] = RunLog.load(npz)
                check_resumed_controller(npz, name, logs[name].controller)
                print(f"{name}: resumed from {npz}")
                continue
            bar = tqdm(total=scenario.n_control_steps, desc=name, disable=args.no_progress, file=sys.stderr)
            log, _ = run_reduced(controller(name), scenario, settings, solver, terms.me_kg, terms.g_s1,
                                 on_step=lambda _k, b=bar: b.update())
            bar.close()
            log.save(npz)
            write_json_atomic(cfg, run_config)
            logs[name] = log
    wall = time.perf_counter() - t_start
    summary = summarise(logs, scenario, settings.kbar_s2)
    print(f"\nreduced closed loop, N = {settings.n_steps}, dt = {scenario.dt_s} s, T_end = {scenario.t_end_s:g} s, "
          f"solver for C3/C4: {args.solver}, constraints {'on' if args.constraints else 'off'}, wall time {wall:.1f} s")
    print_table(summary)
    horizon = {name: horizon_prediction(log) for name, log in logs.items()}
    print_horizon_table(horizon, "the reduced plant (the model itself: errors come from re-planning only)")
    # results first: a figure that cannot be drawn (matplotlib set-up, full disk) loses no result
    write_json_atomic(out / "results.json", json_safe({"robot": args.robot, "constraints": args.constraints,
                                                       "rows": summary["rows"],
                                                       "claims": summary["claims"],
                                                       "horizon_prediction": horizon,
                                                       "config": config, "wall_time_s": wall,
                                                       "figures": [str(out / f) for f in FIGURES]}))
    print(f"\nwrote {out / 'results.json'} and runs/*.npz")
    figs = write_figures(logs, summary, scenario, settings.kbar_s2, out)
    print("wrote " + ", ".join(f.name for f in figs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
