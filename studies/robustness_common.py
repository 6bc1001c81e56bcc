"""What the robustness studies share: one closed-loop case, its metrics, the CLI options.

``closed_loop_case(params)`` runs one controller on the reduced plant (``reduced_case``,
``ocp_preview.runs.reduced_loop``) or on the iCub walking in DART (``dart_walk_case``, ``--plant dart``)
and returns JSON metrics; it is the picklable case function the sweeps hand to an executor
(``ocp_preview.sweeps``). Its parameters carry everything (scenario, robot terms, horizon, dt,
solver, force estimate, weights), so a case runs on any worker and its parameters are its
``--resume`` key.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from ocp_preview.argparsing import OneLineParser, positive_int  # noqa: F401 (studies import it from here)
from ocp_preview.errors import InvalidInputError
from ocp_preview.metrics import run_metrics
from ocp_preview.solvers.registry import SOLVER_NAMES
from ocp_preview.studies.common import add_robot_option, out_folder, paper_scenario
from ocp_preview.sweeps import Case, CaseOutcome, run_sweep

#: Default horizon (C4 needs N >= 150: docs/formulation.md section 6).
N_DEFAULT = 150
DEFAULT_SOLVER = "fast" if "fast" in SOLVER_NAMES else "ipopt"


def base_parser(prog: str, description: str, default_out: str) -> argparse.ArgumentParser:
    """Options every robustness study takes."""
    p = OneLineParser(prog=prog, description=description)
    p.add_argument("--quick", action="store_true", help="short walk and few cases (smoke test, < 60 s)")
    p.add_argument("--out", type=out_folder, default=default_out, help="output folder")
    p.add_argument("--resume", action="store_true", help="keep finished cases with the same parameters")
    p.add_argument("--workers", type=positive_int, default=1,
                   help="local processes (default 1: the machine is shared; see ocp_preview.sweeps for Dask/Ray)")
    p.add_argument("--solver", default=DEFAULT_SOLVER, choices=SOLVER_NAMES,
                   help=f"solver of C3/C4 (default {DEFAULT_SOLVER})")
    p.add_argument("--horizon", type=positive_int, default=N_DEFAULT, help="preview steps N (C4 needs N >= 150)")
    p.add_argument("--plant", choices=("reduced", "dart"), default="reduced",
                   help="reduced closed loop (default) or the iCub walking in DART (about 5 s of CPU per "
                        "simulated second with the fast solver)")
    p.add_argument("--dask", metavar="ADDRESS", default=None,
                   help="run the cases on a Dask cluster (scheduler address, e.g. tcp://host:8786; needs "
                        "'pip install distributed' and ocp-preview on the workers)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_robot_option(p)
    return p


#: ``--constraints`` values: the hard constraints off (the paper's problem) or on.
CONSTRAINT_SWITCH = ("off", "on")


def add_constraints_option(p: argparse.ArgumentParser) -> None:
    """``--constraints off on``: run every case without and/or with the hard ZMP-in-support and
    terminal DCM constraints (margin 5 mm, ``PreviewSettings.constraints``)."""
    p.add_argument("--constraints", nargs="+", choices=CONSTRAINT_SWITCH, default=["off"],
                   help="hard ZMP-in-support and terminal DCM constraints in the previews: off (default), on, "
                        "or both (off on)")


def scenario_for(args: argparse.Namespace) -> Any:
    """The paper's experiment (``--quick``: the short one) on ``--robot`` (``studies.common.paper_scenario``)."""
    return paper_scenario(args.robot, quick=args.quick)


def robot_params(name: str = "icub") -> dict[str, Any]:
    """A registered robot's name and reduced terms as JSON (mass, Me, G at the nominal posture)."""
    from ocp_preview.robots import load_robot

    t = load_robot(name).reduced_terms()
    return {"robot": name, "mass_kg": float(t.mass_kg), "me_kg": t.me_kg.tolist(), "g_s1": t.g_s1.tolist()}


def case_params(controller: str, scenario: Mapping[str, Any], robot: Mapping[str, Any], *, n_steps: int,
                solver: str, force_scale: float = 1.0, force_shift_s: float = 0.0,
                weights: Mapping[str, float] | None = None, plant: str = "reduced",
                constraints: bool = False) -> dict[str, Any]:
    """Parameters of one closed-loop case (JSON); ``plant`` 'reduced' or 'dart'; ``constraints``:
    the hard ZMP-in-support and terminal DCM constraints in every preview (``PreviewSettings.constraints``,
    default margin)."""
    d: dict[str, Any] = {"controller": controller, "scenario": dict(scenario), **robot, "n_steps": n_steps,
                         "solver": solver, "force_scale": force_scale, "force_shift_s": force_shift_s}
    if weights is not None:
        d["weights"] = dict(weights)
    if constraints:  # unconstrained cases keep their parameters (and their --resume files)
        d["constraints"] = True
    if plant != "reduced":  # reduced cases keep their parameters (and their --resume files)
        d["plant"] = plant
    return d


def closed_loop_case(params: Mapping[str, Any]) -> dict[str, Any]:
    """One case on its plant: ``params["plant"]`` 'reduced' (default) or 'dart' (the iCub walking
    in DART, ``ocp_preview.runs.walking``)."""
    plant = params.get("plant", "reduced")
    if plant == "dart":
        return dart_walk_case(params)
    if plant != "reduced":
        raise InvalidInputError("plant", f"expected 'reduced' or 'dart', got {plant!r}")
    return reduced_case(params)


def reduced_case(params: Mapping[str, Any]) -> dict[str, Any]:
    """Run one case; metrics in SI units (cumulated errors in m s, docs/formulation.md section 7)."""
    from ocp_preview.control.controllers import controller
    from ocp_preview.control.preview import PreviewSettings
    from ocp_preview.problem.instance import GainBounds, Weights
    from ocp_preview.runs.reduced_loop import run_reduced
    from ocp_preview.scenario.scenario import Scenario, check_vertical_force
    from ocp_preview.solvers.registry import make_solver

    sc = Scenario.from_dict(params["scenario"])
    cfg = controller(params["controller"])
    if "weights" in params:
        cfg = replace(cfg, weights=Weights(**params["weights"]))
    n = int(params["n_steps"])
    check_vertical_force(sc, params["mass_kg"], horizon_s=n * sc.dt_s)
    check_vertical_force(sc, params["mass_kg"], horizon_s=n * sc.dt_s, scale=params["force_scale"],
                         time_shift_s=params["force_shift_s"])
    settings = PreviewSettings(
        n_steps=n, mass_kg=params["mass_kg"], com_height_m=sc.com_height_m,
        bounds=GainBounds(c_max=min(100.0, 1.0 / sc.dt_s)),  # C dt <= 1 (Eq. 10)
        force_scale=params["force_scale"], force_shift_s=params["force_shift_s"],
        constraints=bool(params.get("constraints", False)),
    )
    log, _ = run_reduced(cfg, sc, settings, make_solver(params["solver"]), np.asarray(params["me_kg"]),
                         np.asarray(params["g_s1"]))
    return run_metrics(log, sc)


def dart_walk_case(params: Mapping[str, Any]) -> dict[str, Any]:
    """The same case on the iCub walking in DART (preview every dt, whole-body QP at 1 kHz); the
    ZMP is measured from the contact forces. Adds whether and why the robot fell (the run then
    stops: its cumulated errors cover a shorter walk). Robot terms come from the model."""
    from ocp_preview.control.controllers import controller
    from ocp_preview.control.preview import PreviewSettings
    from ocp_preview.problem.instance import GainBounds, Weights
    from ocp_preview.robots import load_robot
    from ocp_preview.runs.walking import WalkingParams, run_walking
    from ocp_preview.scenario.scenario import Scenario
    from ocp_preview.sim.dart import DartSimulator
    from ocp_preview.solvers.registry import make_solver

    sc = Scenario.from_dict(params["scenario"])
    cfg = controller(params["controller"])
    if "weights" in params:
        cfg = replace(cfg, weights=Weights(**params["weights"]))
    r = load_robot(params.get("robot", "icub"))
    settings = PreviewSettings.for_robot(
        r.geometry, n_steps=int(params["n_steps"]),
        bounds=GainBounds(c_max=min(100.0, 1.0 / sc.dt_s)),
        force_scale=params["force_scale"], force_shift_s=params["force_shift_s"],
        constraints=bool(params.get("constraints", False)),
    )
    log = run_walking(r, DartSimulator(r.urdf_xml, r.model, r.hand_frame), sc, cfg, settings,
                      make_solver(params["solver"]), WalkingParams())
    out = run_metrics(log.control, sc)
    out.update({"fell": bool(log.fell), "fall_reason": log.fall_reason,
                "simulated_s": float(log.t_s[-1]) if len(log.t_s) else 0.0,
                "zmp_left_support": bool(out["zmp_left_support"] or log.fell)})
    return out


def sweep(cases: list[Case], args: argparse.Namespace, desc: str, executor: Any = None) -> dict[str, CaseOutcome]:
    """Run the cases through ``ocp_preview.sweeps.run_sweep`` with a progress bar; print failures."""
    from tqdm import tqdm

    if getattr(args, "plant", "reduced") != "reduced":  # same cases on another plant (own --resume key)
        cases = [Case(c.key, {**c.params, "plant": args.plant}) for c in cases]
    bar = tqdm(total=len(cases), desc=desc, disable=args.no_progress, file=sys.stderr)

    def done(o: CaseOutcome) -> None:
        bar.update()
        if o.status == "error":
            tqdm.write(f"  case {o.key} failed: {o.error}", file=sys.stderr)

    client = None
    if executor is None and getattr(args, "dask", None):
        try:
            from distributed import Client
        except ImportError:
            raise InvalidInputError("--dask", "needs the optional dependency: pip install distributed") from None
        client = Client(args.dask)
        executor = client.get_executor()
    try:
        return run_sweep(cases, closed_loop_case, args.out, executor=executor, workers=args.workers,
                         resume=args.resume, on_done=done)
    finally:
        bar.close()
        if client is not None:
            client.close()


def code_state() -> dict[str, Any]:
    """Git commit and modified tracked files of the source tree, or {} outside a git checkout.

    Stored at the start and end of a study: DART results move with the walking code, so runs
    made on different code must not be compared.
    """
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return {}
    if head.returncode != 0:
        return {}
    return {"commit": head.stdout.strip(), "modified": sorted(line[3:] for line in dirty.stdout.splitlines())}


def fell(outcomes: Mapping[str, CaseOutcome], key: str) -> bool | None:
    """Whether a DART case fell (None for the reduced plant or a failed case)."""
    o = outcomes.get(key)
    return None if o is None or o.result is None else o.result.get("fell")


def metric(outcomes: Mapping[str, CaseOutcome], key: str, name: str) -> float:
    """One metric of a finished case (NaN if the case failed or is missing)."""
    o = outcomes.get(key)
    if o is None or not o.ok or o.result is None:
        return float("nan")
    return float(o.result[name])
