"""Study: a robot (``--robot``, default the iCub) standing in DART under the whole-body QP, its hand pushed.

1. Default run: the robot stands while its right hand holds its nominal point in front of the
   body with K = 50 s^-2, C = 2 sqrt(K); the default hand force events of docs/formulation.md
   section 9 are applied (5 N +y bump at t = 2.5 s, 8 N +x bump at t = 4.5 s, 0.5 s each). The
   force is not fed to the QP (docs/formulation.md section 3).
2. K sweep: the same events for several K: hand deviation vs ZMP shift.
3. Force sweep: one bump (lateral, then longitudinal) of growing peak until the run fails; the
   largest peak that passes is bracketed by bisection, for two criteria:
   ``balance`` (the paper's: the measured ZMP never sits on the support-polygon boundary for
   50 ms, i.e. no foot roll) and ``upright`` (no CoM drop > 5 cm, base tilt > 0.3 rad, lift-off
   or QP failure; the feet may roll and recover).

Writes to ``--out``: ``results.json`` (rewritten after every run), ``default_run.npz``,
``k_sweep_K<K>.npz`` (per-step logs of :class:`~ocp_preview.sim.standing.StandingLog`), and the
figures hand_error.png, com.png, zmp.png, zmp_support_polygon.png, k_sweep.png,
force_sweep.png. Headless (matplotlib Agg). ``--quick``: about 1 s simulated per part.

On another robot than the paper's, every force (the events and the sweep's start and largest
peak) is scaled by the mass ratio to the paper's robot. ``study icub-standing`` is the alias of
``study standing --robot icub``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ocp_preview.argparsing import OneLineParser, positive_float, positive_int
from ocp_preview.io import json_safe, save_npz_atomic, write_json_atomic
from ocp_preview.plots import save_figure
from ocp_preview.robot import Robot
from ocp_preview.robots import load_robot
from ocp_preview.scenario.scenario import ForceEvent
from ocp_preview.sim.dart import DartSimulator
from ocp_preview.sim.standing import (
    FallCriteria,
    StandingLog,
    StandingRunConfig,
    default_force_events,
    run_standing,
)
from ocp_preview.studies.common import PAPER_ROBOT, add_robot_option, out_folder, prepare_out_dir


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of the study."""
    parser = OneLineParser(
        prog="ocp-preview study standing",
        description="A robot standing in DART, hand impedance under hand force events.",
    )
    parser.add_argument("--out", type=out_folder, default=None,
                        help="output directory (default: results/<robot>_standing)")
    parser.add_argument("--quick", action="store_true",
                        help="about 1 s simulated per part (CI smoke run)")
    parser.add_argument("--stiffness", type=positive_float, default=50.0,
                        help="hand stiffness K of the default run, s^-2 (default: %(default)s)")
    parser.add_argument("--duration", type=positive_float, default=6.0,
                        help="default run length, s (default: %(default)s)")
    parser.add_argument("--k-values", type=positive_float, nargs="+",
                        default=[20.0, 50.0, 100.0, 200.0, 500.0],
                        help="stiffness values of the K sweep, s^-2")
    parser.add_argument("--force-start", type=positive_float, default=10.0,
                        help="first peak of the force sweep, N (default: %(default)s)")
    parser.add_argument("--force-max", type=positive_float, default=160.0,
                        help="largest peak tried by the force sweep, N (default: %(default)s)")
    parser.add_argument("--bisections", type=positive_int, default=3,
                        help="bisection steps bracketing the largest survived force")
    parser.add_argument("--skip-sweeps", action="store_true", help="only the default run")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_robot_option(parser)
    return parser


def _run(robot: Robot, sim: DartSimulator, config: StandingRunConfig, label: str,
         progress: bool) -> StandingLog:
    n_steps = int(round(config.duration_s / sim.dt_s))
    with tqdm(total=n_steps, desc=label, disable=not progress, leave=False,
              mininterval=0.5) as bar:
        def on_step(k: int) -> None:
            if (k + 1) % 100 == 0:
                bar.update(100)

        log = run_standing(robot.model, sim, robot.wbc, robot.q_nominal,
                           robot.sole_frames, robot.root_frame, config, on_step=on_step)
    status = f"FELL at {log.fall_time_s:.3f} s ({log.fall_reason})" if log.fell else "stood"
    print(f"  {label}: {log.simulated_s:.2f} s simulated, {status}, "
          f"RTF {log.real_time_factor:.2f}")
    return log


def summarise(log: StandingLog, baseline_window_s: tuple[float, float]) -> dict:
    """Scalar metrics of a run (SI units); the ZMP shift is relative to its mean over the
    quiet ``baseline_window_s``."""
    t = log.t_s
    base = (t >= baseline_window_s[0]) & (t < baseline_window_s[1])
    zmp_f = log.zmp_filtered
    zmp0 = np.nanmean(zmp_f[base], axis=0) if base.any() else np.nanmean(zmp_f[:1], axis=0)
    shift = np.linalg.norm(zmp_f - zmp0, axis=1)
    settled = t > 0.02

    def nanmax(x: np.ndarray) -> float:
        return float(np.nanmax(x)) if np.any(np.isfinite(x)) else float("nan")

    return {
        "simulated_s": log.simulated_s,
        "fell": log.fell,
        "fall_reason": log.fall_reason,
        "fall_time_s": None if not log.fell else log.fall_time_s,
        "hand_error_max_m": nanmax(log.hand_error),
        "hand_error_rms_m": float(np.sqrt(np.nanmean(log.hand_error**2))),
        "com_deviation_max_m": nanmax(np.linalg.norm(log.com - log.com_ref, axis=1)),
        "zmp_shift_max_m": nanmax(shift[settled]),
        "zmp_margin_min_m": float(np.nanmin(log.zmp_margin[settled]))
        if settled.any() else float("nan"),
        "sole_slip_max_m": nanmax(log.sole_slip),
        "tau_ratio_max": nanmax(log.tau_ratio),
        "qp_build_median_ms": float(np.median(log.qp_build_s) * 1e3),
        "qp_solve_median_ms": float(np.median(log.qp_solve_s) * 1e3),
        "sim_step_median_ms": float(np.median(log.sim_step_s) * 1e3),
        "real_time_factor": log.real_time_factor,
    }


def _plot_default(log: StandingLog, out: Path) -> None:
    from ocp_preview.plots import plt

    t = log.t_s
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, log.hand_error * 100, label="|e - e*|")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("hand error [cm]")
    ax2 = ax.twinx()
    ax2.plot(t, np.linalg.norm(log.hand_force, axis=1), "k--", lw=0.8, label="|F|")
    ax2.set_ylabel("hand force [N]")
    ax.set_title("Right-hand position error")
    save_figure(fig, out / "hand_error.png")

    fig, axes = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
    for i, name in enumerate("xyz"):
        axes[i].plot(t, (log.com[:, i] - log.com_ref[i]) * 1e3)
        axes[i].set_ylabel(f"c_{name} - c*_{name} [mm]")
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title("CoM deviation from its reference")
    save_figure(fig, out / "com.png")

    hull = log.support_polygon
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for i, name in enumerate("xy"):
        axes[i].plot(t, log.zmp_raw[:, i] * 100, color="0.7", lw=0.5, label="raw")
        axes[i].plot(t, log.zmp_filtered[:, i] * 100, label="10 ms average")
        axes[i].plot(t, log.com[:, i] * 100, "--", label="CoM")
        for bound in (hull[:, i].min(), hull[:, i].max()):
            axes[i].axhline(bound * 100, color="r", lw=0.8)
        axes[i].set_ylabel(f"{name} [cm]")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title("Measured ZMP (contact forces) and support polygon bounds")
    axes[-1].set_xlabel("t [s]")
    save_figure(fig, out / "zmp.png")

    fig, ax = plt.subplots(figsize=(5, 5))
    closed = np.vstack([hull, hull[:1]])
    settled = t > 0.02  # first steps: spheres exactly tangent, DART sees 4 contacts
    ax.plot(closed[:, 0] * 100, closed[:, 1] * 100, "r-", label="support polygon")
    ax.plot(log.zmp_filtered[settled, 0] * 100, log.zmp_filtered[settled, 1] * 100, lw=0.8,
            label="ZMP (10 ms, t > 20 ms)")
    ax.plot(log.com[:, 0] * 100, log.com[:, 1] * 100, "k.", ms=1, label="CoM")
    ax.set_aspect("equal")
    ax.set_xlabel("x [cm]")
    ax.set_ylabel("y [cm]")
    ax.legend(fontsize=8)
    ax.set_title("Top view")
    save_figure(fig, out / "zmp_support_polygon.png")


def _plot_sweeps(results: dict, out: Path) -> None:
    from ocp_preview.plots import plt

    ks = results.get("k_sweep", [])
    if ks:
        K = [r["stiffness"] for r in ks]
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.plot(K, [r["hand_error_max_m"] * 100 for r in ks], "o-", label="max hand error [cm]")
        ax.plot(K, [r["zmp_shift_max_m"] * 1000 for r in ks], "s-", label="max ZMP shift [mm]")
        ax.set_xscale("log")
        ax.set_xlabel("K [s^-2] (C = 2 sqrt K)")
        ax.legend()
        ax.set_title("K sweep, default force events")
        save_figure(fig, out / "k_sweep.png")
    fs = results.get("force_sweep", {})
    if fs:
        fig, ax = plt.subplots(figsize=(6, 4))
        for direction, runs in fs.get("runs", {}).items():
            runs = sorted(runs, key=lambda r: r["peak_n"])
            F = [r["peak_n"] for r in runs]
            ax.plot(F, [r["zmp_shift_max_m"] * 1000 for r in runs], "o-", label=direction)
            fell = [r for r in runs if r["fell"]]
            ax.plot([r["peak_n"] for r in fell], [r["zmp_shift_max_m"] * 1000 for r in fell],
                    "rx", ms=10)
        ax.set_xlabel("bump peak [N]")
        ax.set_ylabel("max ZMP shift [mm]")
        ax.set_title("Force sweep (x: fall)")
        ax.legend()
        save_figure(fig, out / "force_sweep.png")


def _write(results: dict, out: Path) -> None:
    write_json_atomic(out / "results.json", json_safe(results))


#: Fall criteria of the force sweep: the paper's balance criterion, and staying upright.
SWEEP_CRITERIA = {
    "balance": FallCriteria(),
    "upright": FallCriteria(zmp_margin_m=-1.0),
}


def _force_sweep(robot: Robot, sim: DartSimulator, base: StandingRunConfig,
                 direction: int, criterion: str, start_n: float, args: argparse.Namespace,
                 quick: bool, progress: bool, record: list) -> float | None:
    """Largest peak (N) of one bump along ``direction`` (0: x, 1: y) that passes
    ``criterion`` (a key of SWEEP_CRITERIA), or None."""
    t_c, duration = (0.3, 0.6) if quick else (1.0, 2.5)

    def trial(peak: float) -> bool:
        vec = [0.0, 0.0, 0.0]
        vec[direction] = peak
        config = replace(base, duration_s=duration, force_events=(ForceEvent(t_c, 0.5, tuple(vec)),),
                         fall=SWEEP_CRITERIA[criterion])
        label = f"{criterion} {'xy'[direction]} {peak:.1f} N"
        log = _run(robot, sim, config, label, progress)
        summary = summarise(log, (0.05, 0.25) if quick else (0.3, 0.7))
        summary["peak_n"] = peak
        summary["criterion"] = criterion
        record.append(summary)
        return not log.fell

    peaks = [start_n * 2.0**i for i in range(2)] if quick else []
    if not quick:
        peak = start_n
        while peak <= args.force_max:
            peaks.append(peak)
            peak *= 2.0
    survived, failed = None, None
    for peak in peaks:
        if trial(peak):
            survived = peak
        else:
            failed = peak
            break
    if survived is not None and failed is not None and not quick:
        for _ in range(args.bisections):
            mid = 0.5 * (survived + failed)
            if trial(mid):
                survived = mid
            else:
                failed = mid
    return survived


def main(argv: list[str] | None = None) -> int:
    """Run the study; returns 0 on success."""
    args = build_parser().parse_args(argv)
    out: Path = prepare_out_dir(args.out if args.out is not None else Path(f"results/{args.robot}_standing"))
    progress = not args.no_progress
    robot = load_robot(args.robot)
    sim = DartSimulator(robot.urdf_xml, robot.model, robot.hand_frame)
    t_wall = time.perf_counter()
    scale = robot.mass_kg / load_robot(PAPER_ROBOT).mass_kg if robot.name != PAPER_ROBOT else 1.0
    if scale != 1.0:  # forces proportional to the mass (to 0.01 N)
        args.force_start, args.force_max = round(args.force_start * scale, 2), round(args.force_max * scale, 2)

    if args.quick:
        events = (ForceEvent(0.5, 0.5, (0.0, round(5.0 * scale, 2), 0.0)),)
        base = StandingRunConfig(duration_s=1.0, stiffness=args.stiffness, force_events=events)
        baseline = (0.05, 0.25)
    else:
        base = StandingRunConfig(duration_s=args.duration, stiffness=args.stiffness,
                                 force_events=default_force_events(round(5.0 * scale, 2), round(8.0 * scale, 2)))
        baseline = (0.5, 2.0)
    results: dict = {
        "robot": robot.name,
        "robot_model": {"mass_kg": robot.mass_kg, "nv": robot.model.nv, "force_scale": scale},
        "events": [{"t_center_s": b.t_center_s, "peak_n": list(b.peak_n),
                    "duration_s": b.duration_s} for b in base.force_events],
        "quick": args.quick,
    }
    print(f"default run: K = {base.stiffness} s^-2, C = {base.hand_damping:.2f} s^-1")
    log = _run(robot, sim, base, "default", progress)
    results["default_run"] = {"stiffness": base.stiffness, "damping": base.hand_damping,
                              **summarise(log, baseline)}
    save_npz_atomic(out / "default_run.npz", log.as_arrays())
    _write(results, out)
    _plot_default(log, out)
    print(f"  real-time factor {log.real_time_factor:.2f}; QP build/solve median "
          f"{results['default_run']['qp_build_median_ms']:.3f}/"
          f"{results['default_run']['qp_solve_median_ms']:.3f} ms, DART "
          f"{results['default_run']['sim_step_median_ms']:.3f} ms")

    if not args.skip_sweeps:
        k_values = [args.k_values[0], args.k_values[-1]] if args.quick else args.k_values
        results["k_sweep"] = []
        for K in k_values:
            config = replace(base, stiffness=float(K), damping=None)
            k_log = _run(robot, sim, config, f"K={K:g}", progress)
            save_npz_atomic(out / f"k_sweep_K{K:g}.npz", k_log.as_arrays())
            results["k_sweep"].append({"stiffness": float(K), **summarise(k_log, baseline)})
            _write(results, out)
        sweep: dict = {"stiffness": base.stiffness, "runs": {}, "largest_survived_n": {}}
        results["force_sweep"] = sweep
        for criterion in SWEEP_CRITERIA:
            for direction, name in ((1, "lateral_y"), (0, "longitudinal_x")):
                key = f"{criterion}_{name}"
                record: list = []
                sweep["runs"][key] = record
                # the upright sweep starts from the largest force that kept the balance
                start = sweep["largest_survived_n"].get(f"balance_{name}") or args.force_start
                best = _force_sweep(robot, sim, base, direction, criterion, start, args,
                                    args.quick, progress, record)
                sweep["largest_survived_n"][key] = best
                _write(results, out)
                print(f"  largest {name} peak passing '{criterion}': {best} N")
        _plot_sweeps(results, out)

    results["wall_time_s"] = time.perf_counter() - t_wall
    _write(results, out)
    print(f"wrote {out / 'results.json'} ({results['wall_time_s']:.1f} s wall)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
