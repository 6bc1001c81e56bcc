"""Study: the paper's full experiment, a robot (``--robot``, default the iCub) walking in DART with C1-C4 in the loop.

Every 10 ms the controller's preview solves its OCP from the measured state; the whole-body QP
and DART run at 1 kHz in between (``ocp_preview.runs.walking``). Each controller's run is written
as soon as it ends (``runs/<name>.npz``; a fall ends a run cleanly and keeps its data;
``--resume`` keeps finished runs with the same config), runs may go in parallel processes
(``--workers``). Prints the normalised cumulated errors (ZMP measured from the contact forces,
10 ms average), the walking quality per controller (CoM height, foot slip, ZMP tracking, landing
peaks, real-time factor, preview solve time), the paper's claims, and the consistency of the
reduced models with the simulation (Eq. 1's first-step ZMP and the previewed hand vs measured).

On another robot than the paper's, the experiment is scaled (``studies.common.paper_scenario``):
geometry from the robot, step length by the leg-length ratio, hand path amplitude by the
arm-length ratio, force peaks by the mass ratio; the swing clearance and the fall criterion's CoM
drop scale with the leg length too (``walking_params``), the preview horizon with the LIP time
constant (``horizon_for``).

    python -m ocp_preview.studies.walk_four_controllers --quick --out out/icub_walk
    ocp-preview study walk --robot talos --out out/talos_walk     (``study icub``: the iCub alias)
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from ocp_preview import plots
from ocp_preview.argparsing import OneLineParser, positive_float, positive_int
from ocp_preview.control.controllers import DEFAULT_CONTROLLERS, controller
from ocp_preview.control.preview import Fallback, PreviewSettings
from ocp_preview.io import json_safe, write_json_atomic
from ocp_preview.metrics import horizon_prediction, summarise
from ocp_preview.models.body_reaction import BodyReaction
from ocp_preview.robot import Robot
from ocp_preview.runs.modes import (
    BALANCE_MODELS,
    BODY_REACTION_SOURCES,
    MODES,
    body_reaction_filter,
    mode_controller,
    mode_settings,
    mode_walking_params,
    qp_params,
    uses_body_reaction,
)
from ocp_preview.runs.reduced_loop import RunLog
from ocp_preview.runs.walking import COM_FEEDBACK, WalkingParams, WalkLog, run_walking
from ocp_preview.scenario.scenario import Scenario, check_vertical_force
from ocp_preview.solvers.base import Solver, SolveStatus
from ocp_preview.solvers.fast import FastOptions
from ocp_preview.solvers.registry import SOLVER_NAMES, make_solver
from ocp_preview.studies.common import (
    PAPER_ROBOT,
    add_robot_option,
    check_resumed_controller,
    load_body_reaction,
    out_folder,
    prepare_out_dir,
    same_config,
)
from ocp_preview.studies.reduced_four_controllers import (
    FIGURES,
    load_scenario,
    print_horizon_table,
    solver_for,
    write_figures,
)


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="ocp-preview study walk", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="short walk (2 steps, 2.4 s) for smoke tests")
    p.add_argument("--out", type=out_folder, default=None,
                   help="output folder (default out/<robot>_walk_four_controllers)")
    p.add_argument("--horizon", type=positive_int, default=None,
                   help="preview steps N (default: 150 on the iCub, scaled by the LIP time constant, horizon_for)")
    p.add_argument("--solver", default="fast", choices=SOLVER_NAMES, help="solver for C3, C4 (default fast)")
    p.add_argument("--rescue", choices=("ipopt", "none"), default="ipopt",
                   help="solver tried on the same instance when the main one fails (before the shifted fallback)")
    p.add_argument("--nm-budget", type=positive_int, default=300, help="Nelder-Mead evaluations per solve")
    p.add_argument("--newton-budget", type=positive_int, default=None,
                   help="fast solver: at most this many compiled Newton-step calls (iterations and "
                   "inertia-correction retries) per warm-started update, then the better of its best iterate "
                   "and the shifted plan (status budget; default: off)")
    p.add_argument("--controllers", nargs="+", default=list(DEFAULT_CONTROLLERS),
                   help="controllers to run (default: C1-C4 and the w_p = 1e7 baselines C1-wp1e7, C2-wp1e7)")
    p.add_argument("--com-feedback", choices=COM_FEEDBACK, default="measured-pv",
                   help="CoM state the preview reads (see ocp_preview.runs.walking)")
    p.add_argument("--mode", choices=MODES, default="paper",
                   help="paper: the paper's QP and models; consistent: the QP on the CoM without the arm, C3/C4 "
                        "with the rigid-arm model and the constrained hand mass, C1/C2 unchanged "
                        "(ocp_preview.runs.modes)")
    p.add_argument("--balance-model", choices=BALANCE_MODELS, default=BALANCE_MODELS[0],
                   help="consistent mode: the balance model C3/C4 preview with (default rigid-arm; body-reaction: "
                   "plus the body-reaction filter identified from the consistent QP's linear closed loop of the "
                   "standing robot; body-reaction-walking: the filter identified on the rigid walking loop, "
                   "about 1.5 min; docs/formulation.md section 11)")
    p.add_argument("--body-reaction-filter", metavar="FILE", type=Path,
                   help="with a body-reaction balance model: this filter (JSON, e.g. a previous run's "
                   "body_reaction_filter.json) instead of identifying it")
    p.add_argument("--duration", type=positive_float, help="simulated time (s), default the whole scenario")
    p.add_argument("--scenario", type=Path, help="scenario JSON (default: the paper's experiment)")
    p.add_argument("--constraints", action="store_true",
                   help="hard ZMP-in-support (margin 5 mm) and terminal DCM constraints in every preview")
    p.add_argument("--reduced-dir", type=Path, help="a reduced study's --out, for side-by-side figures")
    p.add_argument("--workers", type=positive_int, default=1, help="controllers run in this many processes")
    p.add_argument("--resume", action="store_true", help="keep finished runs with the same config")
    p.add_argument("--no-progress", action="store_true")
    add_robot_option(p)
    return p


#: The paper's horizon on the paper's robot (C4 needs N >= 150 there: docs/formulation.md section 6).
PAPER_HORIZON = 150


def horizon_for(robot: Robot) -> int:
    """The preview horizon on ``robot``: the paper's N scaled by the LIP time constant sqrt(z / g)
    ratio, to 10 steps (the iCub: 150; Talos: 210). Measured on Talos: C4 with N = 150 drifts
    forward from t = 0 and falls at 1.8 s of the 7 s walk; with N = 210 it walks."""
    from ocp_preview.robots import load_robot

    ratio = (robot.geometry.com_height_m / load_robot(PAPER_ROBOT).geometry.com_height_m) ** 0.5
    return int(round(PAPER_HORIZON * ratio / 10.0)) * 10


def walking_params(robot: Robot, com_feedback: str) -> WalkingParams:
    """The walking loop's parameters on ``robot``: swing clearance and the fall criterion's CoM drop
    scaled from the paper's robot by the leg-length ratio (to the mm; the identity on it)."""
    from ocp_preview.robots import load_robot

    base = WalkingParams(com_feedback=com_feedback)
    ratio = robot.geometry.leg_length_m / load_robot(PAPER_ROBOT).geometry.leg_length_m
    return replace(base, swing_clearance_m=round(base.swing_clearance_m * ratio, 3),
                   com_drop_m=round(base.com_drop_m * ratio, 3))


def _setup(robot_name: str):
    from ocp_preview.robots import load_robot
    from ocp_preview.sim.dart import DartSimulator

    r = load_robot(robot_name)
    return r, DartSimulator(r.urdf_xml, r.model, r.hand_frame), r.geometry.com_height_m


def run_one(name: str, scenario: Scenario, args: argparse.Namespace, out_npz: Path, progress: bool) -> dict:
    """One controller's walk; writes its npz and returns its walking-quality row."""
    with threadpool_limits(1):
        robot, sim, z0 = _setup(args.robot)
        balance = getattr(args, "balance_model", BALANCE_MODELS[0])
        config = mode_controller(name, args.mode, balance)
        settings = mode_settings(PreviewSettings.for_robot(robot.geometry, n_steps=args.horizon,
                                                           constraints=args.constraints), args.mode, robot,
                                 balance if config.fec_mode.uses_arm else BALANCE_MODELS[0],
                                 getattr(args, "body_reaction", None))
        n = int(round((args.duration or scenario.t_end_s) / scenario.dt_s))
        bar = tqdm(total=n, desc=name, disable=not progress, file=sys.stderr)
        log = run_walking(robot, sim, scenario, config, settings,
                          walk_solver(args),
                          mode_walking_params(walking_params(robot, args.com_feedback), args.mode, robot),
                          duration_s=args.duration,
                          rescue=None if args.rescue == "none" or args.solver == "ipopt" else make_solver("ipopt"),
                          on_update=lambda _k, _d: bar.update())
        bar.close()
        log.save(out_npz)
    return quality(log, scenario, robot.mass_kg, z0)


def identify_filter(robot: Robot, source: str) -> BodyReaction:
    """The body-reaction filter identified on the standing robot (``standing``) or on the walking one
    (``walking``: :func:`ocp_preview.studies.consistency_walking.walking_body_reaction`)."""
    if source == "walking":
        from ocp_preview.studies.consistency_walking import walking_body_reaction  # it imports this module

        return walking_body_reaction(robot, qp_params("consistent", robot.arm_joints))
    return body_reaction_filter(robot)


def walk_solver(args: argparse.Namespace) -> Solver:
    """The preview solver of C3, C4: ``--solver``, the fast one with ``--newton-budget`` if given."""
    if args.solver == "fast" and getattr(args, "newton_budget", None):
        return make_solver("fast", FastOptions(newton_budget=args.newton_budget))
    return solver_for(args.solver, args.nm_budget)


def quality(log: WalkLog, scenario: Scenario, mass_kg: float, z0_m: float) -> dict:
    """Acceptance figures of one walk: CoM height, slip, ZMP tracking, landings, RTF."""
    mg = mass_kg * 9.81
    walking = log.t_s >= scenario.t_first_s
    err = np.linalg.norm(log.zmp_filtered - log.zmp_ref, axis=1)
    ok = walking & np.isfinite(err)
    c = log.control
    pz = np.linalg.norm(c.predicted_zmp_m - c.zmp_m[1:], axis=1)
    ph = np.linalg.norm(log.predicted_hand_m - c.hand_m[1:], axis=1)
    return {
        "fell": bool(log.fell), "fall_reason": log.fall_reason,
        "simulated_s": float(log.t_s[-1]) if len(log.t_s) else 0.0,
        "com_height_min_m": float(np.nanmin(log.com[:, 2]) - z0_m),
        "com_height_max_m": float(np.nanmax(log.com[:, 2]) - z0_m),
        "max_stance_slip_m": float(np.nanmax(log.stance_slip_m)),
        "zmp_rms_walking_m": float(np.sqrt(np.mean(err[ok] ** 2))) if ok.any() else float("nan"),
        "zmp_samples_without_contact": int((~np.isfinite(err)).sum()),
        "landing_peak_max_mg": float(log.landing_peaks_n.max() / mg) if log.landing_peaks_n.size else float("nan"),
        "landings": int(log.landing_peaks_n.size),
        "max_tau_ratio": float(np.nanmax(log.tau_ratio)),
        "preview_rescued": int((c.fallback == Fallback.RESCUE).sum()),
        "preview_shifted_or_closed_form": int(np.isin(c.fallback, [Fallback.SHIFTED, Fallback.CLOSED_FORM]).sum()),
        "preview_budget_limited": int((c.status.astype(str) == SolveStatus.BUDGET.value).sum()),
        "real_time_factor": log.real_time_factor,
        **timing_stats(log),
        "qp_step_median_s": float(np.nanmedian(log.qp_build_s + log.qp_solve_s)),
        "sim_step_median_s": float(np.nanmedian(log.sim_step_s)),
        "consistency_zmp_first_step_rms_m": float(np.sqrt(np.nanmean(pz**2))),
        "consistency_zmp_first_step_max_m": float(np.nanmax(pz)),
        "consistency_hand_first_step_rms_m": float(np.sqrt(np.nanmean(ph**2))),
        "consistency_hand_first_step_max_m": float(np.nanmax(ph)),
    }


def timing_stats(log: WalkLog) -> dict[str, float]:
    """p50 / p99 / max (s) of the preview update and of the whole 1 kHz step (its update included),
    the first update excluded (it builds or loads the solvers; reported as ``solver_build_s``)."""
    upd = np.asarray(log.preview_solve_s, dtype=float)
    step = np.asarray(log.step_wall_s, dtype=float)[1:]
    out: dict[str, float] = {"solver_build_s": float(upd[0]) if upd.size else float("nan")}
    for name, x in (("preview_update", upd[1:]), ("step", step[np.isfinite(step)])):
        for label, q in (("median", 50.0), ("p99", 99.0)):
            out[f"{name}_{label}_s"] = float(np.percentile(x, q)) if x.size else float("nan")
        out[f"{name}_max_s"] = float(np.max(x)) if x.size else float("nan")
    return out


def print_quality(rows: dict[str, dict]) -> None:
    print(f"\n{'ctrl':<9} {'fell':<5} {'CoM z (mm)':>14} {'slip':>7} {'ZMP rms':>8} {'land/mg':>8} {'RTF':>5} "
          f"{'preview':>9} {'QP':>7} {'DART':>7} {'dZMP_1':>7} {'de_1':>7}")
    for k, r in rows.items():
        print(f"{k:<9} {str(r['fell']):<5} {r['com_height_min_m'] * 1e3:+6.1f}/{r['com_height_max_m'] * 1e3:+6.1f} "
              f"{r['max_stance_slip_m'] * 1e3:5.2f}mm {r['zmp_rms_walking_m'] * 1e3:6.1f}mm "
              f"{r['landing_peak_max_mg']:8.2f} {r['real_time_factor']:5.2f} "
              f"{r['preview_update_median_s'] * 1e3:7.2f}ms {r['qp_step_median_s'] * 1e3:5.2f}ms "
              f"{r['sim_step_median_s'] * 1e3:5.2f}ms {r['consistency_zmp_first_step_rms_m'] * 1e3:5.1f}mm "
              f"{r['consistency_hand_first_step_rms_m'] * 1e3:5.2f}mm")
        if r["preview_rescued"] or r["preview_shifted_or_closed_form"] or r.get("preview_budget_limited"):
            print(f"      previews rescued by IPOPT: {r['preview_rescued']}, "
                  f"shifted/closed-form fallbacks: {r['preview_shifted_or_closed_form']}, "
                  f"stopped by the Newton budget: {r.get('preview_budget_limited', 0)}")
        if r["fell"]:
            print(f"      fell: {r['fall_reason']}")
    print("acceptance: CoM z within +-10 mm, slip < 1 mm, ZMP rms < 15 mm, landing peaks < 2 mg; "
          "dZMP_1, de_1: rms of (Eq. 1 / Eqs. 10-12 first-step prediction - measured)")
    print(f"\n{'ctrl':<9} {'RTF':>5} {'update p50':>10} {'p99':>8} {'max':>8} {'step p50':>9} {'p99':>8} {'max':>8} "
          f"{'build':>7}  (ms; the first update, which builds or loads the solvers, excluded and shown as build)")
    for k, r in rows.items():
        print(f"{k:<9} {r['real_time_factor']:5.2f} {r['preview_update_median_s'] * 1e3:10.2f} "
              f"{r['preview_update_p99_s'] * 1e3:8.2f} {r['preview_update_max_s'] * 1e3:8.2f} "
              f"{r['step_median_s'] * 1e3:9.3f} {r['step_p99_s'] * 1e3:8.2f} {r['step_max_s'] * 1e3:8.2f} "
              f"{r['solver_build_s'] * 1e3:7.0f}")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.newton_budget is not None and (args.solver != "fast" or args.constraints):
        parser.error("--newton-budget: only with --solver fast and without --constraints (the constrained "
                     "engine has no admissible early iterate)")
    if args.balance_model != BALANCE_MODELS[0] and args.mode != "consistent":
        parser.error(f"--balance-model: only with --mode consistent (the {args.mode} mode's C3, C4 preview "
                     "with Eq. 1)")
    if args.body_reaction_filter is not None and not uses_body_reaction(args.mode, args.balance_model):
        parser.error("--body-reaction-filter: only with --mode consistent and a body-reaction --balance-model")
    scenario = load_scenario(args)
    given = None if args.body_reaction_filter is None else load_body_reaction(args.body_reaction_filter,
                                                                               "--body-reaction-filter")
    from ocp_preview.robots import load_robot

    if args.horizon is None:
        args.horizon = horizon_for(load_robot(args.robot))

    check_vertical_force(scenario, load_robot(args.robot).mass_kg, horizon_s=args.horizon * scenario.dt_s)
    out = prepare_out_dir(args.out or f"out/{args.robot}_walk_four_controllers")
    runs_dir = out / "runs"
    config = {"robot": args.robot, "scenario": scenario.to_dict(),
              "horizon": args.horizon, "solver": args.solver, "rescue": args.rescue,
              "nm_budget": args.nm_budget, "newton_budget": args.newton_budget,
              "com_feedback": args.com_feedback, "duration": args.duration,
              "mode": args.mode, "constraints": args.constraints}
    if args.balance_model != BALANCE_MODELS[0]:  # configs of the default stay as before (--resume)
        config["balance_model"] = args.balance_model
    if given is not None:
        config["body_reaction_filter"] = given.to_dict()
    for name in args.controllers:
        controller(name)  # unknown names fail before any run
    todo, rows = [], {}
    for name in args.controllers:
        npz, cfg = runs_dir / f"{name}.npz", runs_dir / f"{name}.config.json"
        if args.resume and npz.is_file() and same_config(cfg, {**config, "controller": name}):
            check_resumed_controller(npz, name, WalkLog.load(npz).control.controller)
            print(f"{name}: resumed from {npz}")
        else:
            todo.append(name)
    t0 = time.perf_counter()
    args.body_reaction = None
    if uses_body_reaction(args.mode, args.balance_model) and any(
            mode_controller(n, args.mode, args.balance_model).fec_mode.uses_arm for n in todo):
        source = BODY_REACTION_SOURCES[args.balance_model]
        if given is not None:
            args.body_reaction = given
            print(f"body-reaction filter from {args.body_reaction_filter}", flush=True)
        else:
            args.body_reaction = identify_filter(load_robot(args.robot), source)
            write_json_atomic(out / "body_reaction_filter.json", {**args.body_reaction.to_dict(), "source": source,
                                                                   "identification_s": time.perf_counter() - t0})
            print(f"body-reaction filter ({source}) identified in {time.perf_counter() - t0:.1f} s, written to "
                  f"{out / 'body_reaction_filter.json'}", flush=True)
    progress = not args.no_progress and args.workers <= 1
    if args.workers > 1 and len(todo) > 1:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            futures = {pool.submit(run_one, n, scenario, args, runs_dir / f"{n}.npz", False): n for n in todo}
            for fut in as_completed(futures):
                name = futures[fut]
                fut.result()
                write_json_atomic(runs_dir / f"{name}.config.json", {**config, "controller": name})
                print(f"{name}: done", flush=True)
    else:
        for name in todo:
            run_one(name, scenario, args, runs_dir / f"{name}.npz", progress)
            write_json_atomic(runs_dir / f"{name}.config.json", {**config, "controller": name})
    wall = time.perf_counter() - t0
    robot, _, z0 = _setup(args.robot)
    kbar_s2 = PreviewSettings.for_robot(robot.geometry, n_steps=args.horizon).kbar_s2  # as run_one
    logs = {name: WalkLog.load(runs_dir / f"{name}.npz") for name in args.controllers}
    rows = {name: quality(log, scenario, robot.mass_kg, z0) for name, log in logs.items()}
    control = _common_length({k: v.control for k, v in logs.items()})
    print(f"\n{args.robot} in DART, N = {args.horizon}, solver for C3/C4: {args.solver}, "
          f"CoM feedback: {args.com_feedback}, mode: {args.mode}"
          f"{f' ({args.balance_model})' if args.mode == 'consistent' else ''}, wall time {wall:.1f} s")
    summary = None
    if "C1" in control:
        summary = summarise(control, scenario, kbar_s2)
        from ocp_preview.studies.reduced_four_controllers import print_table

        print_table(summary)
    print_quality(rows)
    horizon = {name: horizon_prediction(log.control) for name, log in logs.items()}
    print_horizon_table(horizon, "DART (filtered ZMP; hand from the model at the simulated q)")
    planned = [] if summary is None else [*FIGURES, *(["fig2_reduced_vs_dart.png"] if args.reduced_dir else [])]
    # results first: a figure that cannot be drawn (matplotlib set-up, full disk) loses no result
    write_json_atomic(out / "results.json", json_safe({
        "robot": args.robot, "mode": args.mode, "balance_model": args.balance_model, "constraints": args.constraints,
        "quality": rows, "config": config,
        "kbar_s2": kbar_s2, "wall_time_s": wall, "figures": [str(out / f) for f in planned],
        "horizon_prediction": horizon,
        **({"rows": summary["rows"], "claims": summary["claims"]} if summary else {}),
    }))
    print(f"\nwrote {out / 'results.json'}, runs/*.npz")
    if summary is not None:
        figs = write_figures(control, summary, scenario, kbar_s2, out)
        if args.reduced_dir is not None:
            figs.append(_compare_with_reduced(summary, args.reduced_dir, out, args.robot))
        print("wrote " + ", ".join(f.name for f in figs))
    return 0


def _common_length(logs: dict[str, RunLog]) -> dict[str, RunLog]:
    """Cut every control log to the shortest one (a fall ends a run early), for comparable metrics."""
    from dataclasses import fields, replace

    n = min(len(v.t_s) for v in logs.values())
    out = {}
    for k, v in logs.items():
        cut = {}
        for f in fields(RunLog):
            a = getattr(v, f.name)
            if isinstance(a, np.ndarray) and a.ndim and f.name != "controller":
                cut[f.name] = a[: n if len(a) == len(v.t_s) else n - 1]
        out[k] = replace(v, **cut)
    return out


def _compare_with_reduced(summary: dict, reduced_dir: Path, out: Path, robot: str) -> Path:
    """Bar chart of the final normalised errors, reduced closed loop vs full simulation."""
    import json

    from ocp_preview.plots import plt

    red = json.loads((reduced_dir / "results.json").read_text())["rows"]
    names = [n for n in summary["rows"] if n in red]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    x = np.arange(len(names))
    for a, key, title in ((ax[0], "hand_normalised", "hand"), (ax[1], "balance_normalised", "balance (ZMP)")):
        a.bar(x - 0.2, [red[n][key] for n in names], 0.4, label="reduced plant")
        a.bar(x + 0.2, [summary["rows"][n][key] for n in names], 0.4, label=f"{robot} in DART")
        a.set_xticks(x, names)
        a.set(title=f"normalised cumulated {title} error at T_end")
        a.grid(alpha=0.3, axis="y")
    ax[0].legend()
    return plots.save_figure(fig, out / "fig2_reduced_vs_dart.png")


if __name__ == "__main__":
    raise SystemExit(main())
