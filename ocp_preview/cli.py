"""Command line: ``ocp-preview solve | compare | export-instance | study | bench | replay``.

Errors in user input print one line naming the field and exit with status 2; no output file is
written on error (files are written to a temporary name, then renamed), and no output ever goes
over an input of the command or onto a non-regular file (``ocp_preview.io.checked_output``, checked
before any work). Ctrl-C prints one line and exits with status 130 (finished results are kept). Robot-specific commands
(export-instance, study, bench) reach the robot models through ``ocp_preview.studies`` and
``ocp_preview.bench``, so the library itself stays robot-agnostic.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from threadpoolctl import threadpool_limits

from ocp_preview.argparsing import EXIT_INPUT_ERROR, EXIT_SOLVER_FAILED, OneLineParser, positive_int
from ocp_preview.errors import InvalidInputError, OcpPreviewError
from ocp_preview.io import checked_output, input_scope, write_json_atomic
from ocp_preview.problem.instance import load_instance, save_instance
from ocp_preview.solvers.base import SolveResult
from ocp_preview.solvers.nelder_mead import NelderMeadOptions
from ocp_preview.solvers.registry import SOLVER_NAMES, make_solver

#: Solvers of the paper's unconstrained scheme: they refuse instances with constraints.
UNCONSTRAINED_SOLVERS = ("closed-form", "nelder-mead")
#: Studies: name -> module with ``main(argv)`` (each parses its own options, --robot among them).
STUDIES = {
    "reduced": "ocp_preview.studies.reduced_four_controllers",
    "walk": "ocp_preview.studies.walk_four_controllers",
    "standing": "ocp_preview.studies.standing_push",
    "icub": "ocp_preview.studies.walk_four_controllers",  # alias: study walk --robot icub
    "icub-standing": "ocp_preview.studies.standing_push",  # alias: study standing --robot icub
    "force-estimate": "ocp_preview.studies.robustness_force_estimate",
    "horizon": "ocp_preview.studies.robustness_horizon",
    "tradeoff": "ocp_preview.studies.tradeoff_weights",
    "max-force": "ocp_preview.studies.max_force",
    "consistency": "ocp_preview.studies.consistency",
    "c4-counterfactuals": "ocp_preview.studies.c4_counterfactuals",
    "body-reaction": "ocp_preview.studies.body_reaction",
}
#: Aliases kept for the iCub commands of earlier versions: alias -> the study it runs.
STUDY_ALIASES = {"icub": "walk", "icub-standing": "standing"}


def _solver(name: str, nm_budget: int):
    if name == "nelder-mead":
        return make_solver(name, NelderMeadOptions(max_evaluations=nm_budget))
    return make_solver(name)


#: Exit status after Ctrl-C (128 + SIGINT, as shells report it).
EXIT_INTERRUPTED = 130


def cmd_solve(args: argparse.Namespace) -> int:
    checked_output(args.output, [args.instance])
    inst = load_instance(args.instance)
    res = _solver(args.solver, args.nm_budget).solve(inst)
    write_json_atomic(args.output, res.to_dict(), [args.instance])
    print(f"{res.solver}: cost {res.cost:.10g}, status {res.status}, {res.iterations} iterations, "
          f"{res.solve_time_s * 1e3:.1f} ms -> {args.output}")
    if not res.success:
        print(f"warning: {res.solver} did not converge (status {res.status}); solution written as is",
              file=sys.stderr)
        return EXIT_SOLVER_FAILED
    return 0


def _relative_gap(cost: float, best: float) -> float:
    """cost / best - 1, defined when the best cost is 0 (0 for the best itself, else inf)."""
    if cost == best:
        return 0.0
    return (cost - best) / abs(best) if best != 0.0 else float("inf")


def cmd_compare(args: argparse.Namespace) -> int:
    """The table; exit status 3 if any solver did not converge (its row says which)."""
    if args.output:
        checked_output(args.output, [args.instance])
    inst = load_instance(args.instance)
    results: list[SolveResult] = []
    refused = []
    for name in args.solvers:
        if inst.constraints is not None and name in UNCONSTRAINED_SOLVERS:
            refused.append(name)  # the paper's unconstrained scheme
            continue
        results.append(_solver(name, args.nm_budget).solve(inst))
    if not results:
        raise InvalidInputError("constraints", f"every requested solver ({', '.join(refused)}) is the paper's "
                                "unconstrained scheme; add ipopt or fast")
    finite = [r.cost for r in results if r.success and r.cost == r.cost] or [r.cost for r in results]
    best = min(finite)
    print(f"N = {inst.n_steps}, fec_mode = {inst.fec_mode.value}, bounds = "
          f"{'none' if inst.bounds is None else inst.bounds.to_dict()}"
          + ("" if inst.constraints is None else ", hard ZMP/DCM constraints"))
    for name in refused:
        print(f"{name}: skipped (the paper's unconstrained scheme does not hold the constraints)")
    print(f"{'solver':<14} {'cost':>16} {'cost/best-1':>12} {'status':<22} {'iter':>6} {'evals':>7} {'time':>10}")
    for r in results:
        print(f"{r.solver:<14} {r.cost:16.10g} {_relative_gap(r.cost, best):12.3e} {r.status:<22} "
              f"{r.iterations:6d} {r.evaluations:7d} {r.solve_time_s * 1e3:8.1f}ms")
    if args.output:
        write_json_atomic(args.output, {"results": [r.to_dict() for r in results]}, [args.instance])
    failed = [r for r in results if not r.success]
    if failed:
        print("warning: did not converge: " + ", ".join(f"{r.solver} (status {r.status})" for r in failed),
              file=sys.stderr)
        return EXIT_SOLVER_FAILED
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from ocp_preview.studies.export_instance import export_instance

    checked_output(args.output)
    inst = export_instance(args.controller, args.time, args.horizon, args.solver, quick=args.quick,
                           constraints=args.constraints, zmp_margin_m=args.zmp_margin, robot=args.robot)
    save_instance(inst, args.output)
    print(f"instance of {args.controller} at t = {args.time} s (N = {inst.n_steps}) -> {args.output}")
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    """Every argument after the study's name (``--help`` included) goes to the study's parser."""
    import importlib

    rest = list(args.study_args)
    if args.name in STUDY_ALIASES:
        rest = ["--robot", "icub", *rest]  # the aliases' robot (a later --robot would override it)
    return importlib.import_module(STUDIES[args.name]).main(rest)


def cmd_replay(args: argparse.Namespace) -> int:
    from ocp_preview.replay import Recording, load_urdf_models, replay_html
    from ocp_preview.robots import load_robot

    checked_output(args.html, [args.run] + ([args.urdf] if args.urdf else []))
    rec = Recording.load(args.run)
    urdf, packages = args.urdf, list(args.package_dir)
    robot = load_robot(args.robot)
    if urdf is None:  # the robot's visual URDF, with its meshes
        urdf, packages = robot.visual_urdf, [*(str(p) for p in robot.mesh_package_dirs), *packages]
    model, visual = load_urdf_models(urdf, packages, visuals=not args.stick)
    out = replay_html(rec, model, visual, args.html, max_frames=args.max_frames, title=f"replay of {args.run.name}",
                      hand_frame=robot.hand_frame)
    print(f"replay of {args.run} ({rec.t_s.size} samples, {rec.t_s[-1] - rec.t_s[0]:.2f} s) -> {out} "
          f"({out.stat().st_size / 1e6:.1f} MB, self-contained)")
    return 0


def cmd_bench_other(args: argparse.Namespace, rest: list[str]) -> int:
    """bench-fast / bench-wbc: every further argument goes to that benchmark's own parser."""
    if args.command == "bench-fast":
        from ocp_preview.bench.fast_solver import main as bench_main
    else:
        from ocp_preview.bench.wbc import main as bench_main
    return bench_main(rest)


def cmd_bench(args: argparse.Namespace) -> int:
    from ocp_preview.bench import solvers as bench
    from ocp_preview.robots import load_robot

    checked_output(args.output)
    terms = load_robot(args.robot).reduced_terms()
    horizons = (25, 50) if args.quick else tuple(args.horizons)
    print(bench.format_header())
    rows = bench.run(terms.me_kg, terms.g_s1, terms.mass_kg, horizons=horizons,
                     chain_length=3 if args.quick else args.chain, nm_budget=200 if args.quick else args.nm_budget,
                     nm_samples=1 if args.quick else 2, scenario=bench.default_scenario(args.robot))
    bench.write(rows, args.output, {"quick": args.quick, "robot": args.robot})
    print(f"-> {args.output}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="ocp-preview", description="Coupled ZMP preview and hand impedance "
                                "adaptation (Ibanez, Bidaud, Padois 2013).")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("solve", help="solve one instance file")
    s.add_argument("instance", type=Path)
    s.add_argument("--solver", choices=SOLVER_NAMES, default="ipopt")
    s.add_argument("-o", "--output", type=Path, required=True, help="solution JSON")
    s.add_argument("--nm-budget", type=positive_int, default=2000, help="Nelder-Mead evaluation budget")

    c = sub.add_parser("compare", help="solve one instance with several solvers, print a table")
    c.add_argument("instance", type=Path)
    c.add_argument("--solvers", nargs="+", choices=SOLVER_NAMES, default=list(SOLVER_NAMES))
    c.add_argument("--nm-budget", type=positive_int, default=2000, help="Nelder-Mead evaluation budget")
    c.add_argument("-o", "--output", type=Path)

    e = sub.add_parser("export-instance", help="the instance a controller faces at a time of the default loop")
    e.add_argument("--controller", default="C3")
    e.add_argument("--time", type=float, required=True, help="t_k (s)")
    e.add_argument("--horizon", type=positive_int, default=150)
    e.add_argument("--solver", default="ipopt", help="solver used in the loop up to that time")
    e.add_argument("--quick", action="store_true", help="use the quick scenario")
    e.add_argument("--constraints", action="store_true",
                   help="add the hard ZMP-in-support and terminal DCM constraints of the horizon")
    e.add_argument("--zmp-margin", type=float, default=0.005, help="margin (m) of the constraints")
    e.add_argument("-o", "--output", type=Path, required=True)
    _robot_option(e)

    st = sub.add_parser("study", help="run a study (ocp-preview study NAME --help: the study's options)")
    st.add_argument("name", choices=tuple(STUDIES))
    st.add_argument("study_args", nargs=argparse.REMAINDER, metavar="...", help="the study's options")

    r = sub.add_parser("replay", help="3D replay of a recorded DART run (npz with q) as a self-contained HTML file")
    r.add_argument("run", type=Path, help="recorded run (.npz: t_s, q, hand_force, com, zmp; see ocp_preview.replay)")
    r.add_argument("--html", type=Path, required=True, help="output HTML file")
    r.add_argument("--urdf", type=Path, help="robot URDF (default: the visual URDF of --robot)")
    _robot_option(r)
    r.add_argument("--package-dir", action="append", default=[], help="folder that resolves package:// meshes")
    r.add_argument("--stick", action="store_true", help="stick figure instead of the meshes (smaller file)")
    r.add_argument("--max-frames", type=positive_int, default=400, help="animation frames at most (even decimation)")

    for name, what in (("bench-fast", "the real-time solver vs IPOPT (arguments: bench-fast --help)"),
                       ("bench-wbc", "whole-body QP + DART step timings (arguments: bench-wbc --help)")):
        sub.add_parser(name, help=what, add_help=False)

    b = sub.add_parser("bench", help="IPOPT / Nelder-Mead benchmark table + JSON")
    b.add_argument("--quick", action="store_true", help="N in {25, 50}, short chain (smoke test)")
    b.add_argument("--horizons", type=positive_int, nargs="+", default=[25, 50, 100, 150])
    b.add_argument("--chain", type=positive_int, default=8, help="receding instances per N")
    b.add_argument("--nm-budget", type=positive_int, default=2000, help="Nelder-Mead evaluation budget")
    b.add_argument("-o", "--output", default="out/bench_solvers.json")
    _robot_option(b)
    return p


def _robot_option(p: argparse.ArgumentParser) -> None:
    from ocp_preview.robots import DEFAULT_ROBOT, ROBOT_NAMES

    p.add_argument("--robot", choices=ROBOT_NAMES, default=DEFAULT_ROBOT, help="robot (default %(default)s)")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    if rest and args.command not in ("bench-fast", "bench-wbc"):
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    try:
        with threadpool_limits(1), input_scope():
            if args.command == "solve":
                return cmd_solve(args)
            if args.command == "compare":
                return cmd_compare(args)
            if args.command == "export-instance":
                return cmd_export(args)
            if args.command == "study":
                return cmd_study(args)
            if args.command == "replay":
                return cmd_replay(args)
            if args.command in ("bench-fast", "bench-wbc"):
                return cmd_bench_other(args, rest)
            return cmd_bench(args)
    except OcpPreviewError as exc:
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_INPUT_ERROR
    except OSError as exc:  # a file the command could not read or write (full disk, permissions)
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"error: {where}{exc.strerror or _one_line(exc)}", file=sys.stderr)
        return EXIT_INPUT_ERROR
    except KeyboardInterrupt:
        print("error: interrupted (Ctrl-C); finished results are kept, --resume continues a study",
              file=sys.stderr)
        return EXIT_INTERRUPTED


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


if __name__ == "__main__":
    raise SystemExit(main())
