"""Benchmark of the 1 kHz whole-body control + DART loop (issue 3 targets: QP <= 0.5 ms median,
RTF >= 1).

Two measurements on the robot (``--robot``, default the iCub) standing with a 5 N lateral hand bump (K = 50 s^-2):

- ``lean``: only state read, QP build, QP solve and DART step per step, each timed;
- ``logged``: the study's closed loop (:func:`ocp_preview.sim.standing.run_standing`), which
  also measures contacts, ZMP, fall criteria and logs every step.

Prints a table and writes JSON (``--out``). Timings depend on the machine load (2 shared cores).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from ocp_preview.robots import DEFAULT_ROBOT, ROBOT_NAMES, load_robot
from ocp_preview.scenario.scenario import ForceEvent
from ocp_preview.sim.dart import DartSimulator
from ocp_preview.sim.standing import StandingRunConfig, run_standing
from ocp_preview.wbc.qp import WbcInput, WholeBodyQP
from ocp_preview.wbc.tasks import ComReference, HandReference


def build_parser() -> argparse.ArgumentParser:
    """Command-line options."""
    parser = argparse.ArgumentParser(prog="wbc-bench", description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=2.0,
                        help="simulated seconds per measurement (default: %(default)s)")
    parser.add_argument("--quick", action="store_true", help="0.5 s per measurement")
    parser.add_argument("--out", type=Path, default=Path("results/wbc_bench.json"),
                        help="JSON output (default: %(default)s)")
    parser.add_argument("--robot", choices=ROBOT_NAMES, default=DEFAULT_ROBOT, help="robot (default %(default)s)")
    return parser


def _stats(x_s: np.ndarray) -> dict[str, float]:
    x = np.asarray(x_s) * 1e3
    return {"median_ms": float(np.median(x)), "p90_ms": float(np.percentile(x, 90)),
            "max_ms": float(np.max(x)), "mean_ms": float(np.mean(x))}


def _lean_loop(duration_s: float, robot_name: str = DEFAULT_ROBOT) -> dict:
    robot = load_robot(robot_name)
    model = robot.model
    sim = DartSimulator(robot.urdf_xml, model, robot.hand_frame)
    wbc = WholeBodyQP(model, robot.wbc)
    data = model.createData()
    pin.framesForwardKinematics(model, data, robot.q_nominal)
    zero = np.zeros(3)
    hand0 = data.oMf[model.getFrameId(robot.hand_frame)].translation.copy()
    inp = WbcInput(
        com=ComReference(pin.centerOfMass(model, data, robot.q_nominal), zero, zero),
        hand=HandReference(hand0, zero, zero, 50.0, 2.0 * np.sqrt(50.0)),
        contacts=robot.sole_frames,
    )
    bump = ForceEvent(0.5 * duration_s, 0.5, (0.0, 5.0, 0.0))
    n = int(round(duration_s / sim.dt_s))
    t_state, t_build, t_solve, t_sim, t_step = (np.empty(n) for _ in range(5))
    sim.reset(robot.q_nominal, np.zeros(model.nv))
    t_start = time.perf_counter()
    for k in range(n):
        t0 = time.perf_counter()
        state = sim.state()
        t1 = time.perf_counter()
        result = wbc.solve(state.q, state.v, inp)
        t2 = time.perf_counter()
        sim.step(result.tau, bump.value(state.t_s))
        t3 = time.perf_counter()
        t_state[k], t_build[k], t_solve[k] = t1 - t0, result.build_time_s, result.solve_time_s
        t_sim[k], t_step[k] = t3 - t2, t3 - t0
    wall = time.perf_counter() - t_start
    return {
        "steps": n,
        "state_read": _stats(t_state),
        "qp_build": _stats(t_build),
        "qp_solve": _stats(t_solve),
        "qp_total": _stats(t_build + t_solve),
        "dart_step": _stats(t_sim),
        "control_plus_sim_step": _stats(t_step),
        "real_time_factor": n * sim.dt_s / wall,
    }


def _logged_loop(duration_s: float, robot_name: str = DEFAULT_ROBOT) -> dict:
    robot = load_robot(robot_name)
    sim = DartSimulator(robot.urdf_xml, robot.model, robot.hand_frame)
    config = StandingRunConfig(duration_s=duration_s,
                               force_events=(ForceEvent(0.5 * duration_s, 0.5, (0.0, 5.0, 0.0)),))
    log = run_standing(robot.model, sim, robot.wbc, robot.q_nominal,
                       robot.sole_frames, robot.root_frame, config)
    return {
        "steps": len(log.t_s),
        "qp_build": _stats(log.qp_build_s),
        "qp_solve": _stats(log.qp_solve_s),
        "dart_step": _stats(log.sim_step_s),
        "real_time_factor": log.real_time_factor,
        "fell": log.fell,
    }


def format_table(results: dict) -> str:
    """Text table of the per-step timings (ms) and RTFs."""
    lines = [f"{'loop':8s} {'component':22s} {'median':>8s} {'p90':>8s} {'max':>8s}"]
    for loop in ("lean", "logged"):
        res = results[loop]
        for key, value in res.items():
            if isinstance(value, dict):
                lines.append(f"{loop:8s} {key:22s} {value['median_ms']:8.3f} "
                             f"{value['p90_ms']:8.3f} {value['max_ms']:8.3f}")
        lines.append(f"{loop:8s} {'real-time factor':22s} {res['real_time_factor']:8.2f}")
    qp = results["lean"]["qp_total"]["median_ms"]
    rtf = results["lean"]["real_time_factor"]
    lines.append(f"targets: QP <= 0.5 ms median: {'met' if qp <= 0.5 else 'MISSED'} "
                 f"({qp:.3f} ms); RTF >= 1: {'met' if rtf >= 1 else 'MISSED'} ({rtf:.2f})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print the table, write JSON; returns 0."""
    args = build_parser().parse_args(argv)
    duration = 0.5 if args.quick else args.duration
    results = {
        "robot": args.robot,
        "duration_s": duration,
        "machine": {"python": platform.python_version(), "processor": platform.processor(),
                    "node": platform.node()},
        "lean": _lean_loop(duration, args.robot),
        "logged": _logged_loop(duration, args.robot),
    }
    print(format_table(results))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
