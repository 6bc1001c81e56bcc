"""Benchmark of the 1 kHz whole-body control + DART loop (targets: QP <= 0.5 ms median, RTF >= 1)
and the per-stage profile of the walking loop.

Two measurements on the robot (``--robot``, default the iCub) standing with a 5 N lateral hand bump (K = 50 s^-2):

- ``lean``: only state read, QP build, QP solve and DART step per step, each timed;
- ``logged``: the study's closed loop (:func:`ocp_preview.sim.standing.run_standing`), which
  also measures contacts, ZMP, fall criteria and logs every step.

And ``walk``: the walking loop of :func:`ocp_preview.runs.walking.run_walking` (iCub in DART,
controller C3 with the fast solver and the IPOPT rescue by default), every stage timed from
outside the loop (timing proxies around the simulator and the solvers, timed wrappers around the
QP, the hand operational-space terms, the instance build and the scenario references), p50 / p99
/ max per stage:

- per 1 kHz step: QP build, QP solve, QP result (post-processing), DART step, state read-out,
  contact read-out, and ``loop_other``: what the loop does around them (CoM and hand references,
  swing references, ZMP and filters, fall criteria, logging), the step's wall time minus the
  timed stages; ``step_total``: the wall time between two DART steps, preview updates excluded;
- per preview update (every 10 ms): Me / G (hand operational space), instance build (of which
  the scenario references and the rest: validation, Eq. 4 now), preview solve, rescue,
  ``update_total`` as the loop logs it (``WalkLog.preview_solve_s``), and ``after_update``: the
  update step's ``loop_other`` (the preview-rate logging on top of the ordinary loop work).

And the walk's compiled work per simulated ms (the DART step, the QP solve call, every Pinocchio
call of the loop, the fast solver's generated C functions): ``real_time_factor_bound_compiled_only``
is the real-time factor the loop would reach if all of its Python cost nothing.

The first update (solver build or load) is excluded. Each stage's p50 is also given relative to
the DART step's p50 (C++ work this code does not change), a figure that survives a loaded
machine better than milliseconds. ``--cprofile FILE`` also writes a cProfile
of the walk (proportions are meaningful on a loaded machine, absolute times are not).

Prints a table and writes JSON (``--out``). Timings depend on the machine load (2 shared cores).
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import platform
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ocp_preview.argparsing import OneLineParser, non_negative_float, positive_float, positive_int
from ocp_preview.control.controllers import CONTROLLERS
from ocp_preview.control.preview import Fallback
from ocp_preview.io import checked_output, json_safe, write_json_atomic
from ocp_preview.robots import DEFAULT_ROBOT, ROBOT_NAMES, load_robot
from ocp_preview.scenario.scenario import ForceEvent
from ocp_preview.sim.dart import DartSimulator
from ocp_preview.sim.standing import StandingRunConfig, run_standing
from ocp_preview.solvers.registry import SOLVER_NAMES
from ocp_preview.wbc.qp import WbcInput, WholeBodyQP
from ocp_preview.wbc.tasks import ComReference, HandReference


def build_parser() -> argparse.ArgumentParser:
    """Command-line options."""
    parser = OneLineParser(prog="ocp-preview bench-wbc", description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=positive_float, default=2.0,
                        help="simulated seconds per measurement (default: %(default)s)")
    parser.add_argument("--quick", action="store_true", help="0.5 s per measurement")
    parser.add_argument("--out", type=Path, default=Path("results/wbc_bench.json"),
                        help="JSON output (default: %(default)s)")
    parser.add_argument("--robot", choices=ROBOT_NAMES, default=DEFAULT_ROBOT, help="robot (default %(default)s)")
    parser.add_argument("--walk-duration", type=non_negative_float, default=2.0,
                        help="simulated seconds of the walking profile (default: %(default)s; "
                             "--quick: 0.3; 0 skips it)")
    parser.add_argument("--walk-controller", default="C3", choices=[c.name for c in CONTROLLERS],
                        help="controller of the walking profile (default: %(default)s)")
    parser.add_argument("--walk-solver", default="fast", choices=SOLVER_NAMES,
                        help="preview solver of the walking profile (default: %(default)s)")
    parser.add_argument("--walk-newton-budget", type=positive_int, default=None, metavar="N",
                        help="fast solver of the walking profile with at most N compiled Newton-step calls "
                             "per update (`study walk --newton-budget`)")
    parser.add_argument("--walk-quick-scenario", action="store_true",
                        help="walk Scenario.quick() (first lift-off at 0.4 s) instead of the paper's")
    parser.add_argument("--cprofile", type=Path, help="also write a cProfile (pstats) of the walk here")
    return parser


def _stats(x_s: np.ndarray) -> dict[str, float]:
    x = np.asarray(x_s, dtype=float) * 1e3
    x = x[np.isfinite(x)]
    if not x.size:
        return {k: float("nan") for k in ("median_ms", "p50_ms", "p90_ms", "p99_ms", "max_ms", "mean_ms")}
    return {"median_ms": float(np.median(x)), "p50_ms": float(np.median(x)),
            "p90_ms": float(np.percentile(x, 90)), "p99_ms": float(np.percentile(x, 99)),
            "max_ms": float(np.max(x)), "mean_ms": float(np.mean(x)), "n": int(x.size)}


# ---------------------------------------------------------------------- walking profile
class _Timed:
    """Durations (s) of the calls of one wrapped function."""

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.fn = fn
        self.durations: list[float] = []

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.durations.append(time.perf_counter() - t0)


class _TimedSimulator:
    """Simulator proxy timing ``state``, ``step`` and ``contacts``; stamps the end of each step."""

    def __init__(self, sim: Any) -> None:
        self._sim = sim
        self.state = _Timed(sim.state)
        self.contacts = _Timed(sim.contacts)
        self.step_durations: list[float] = []
        self.step_ends: list[float] = []

    @property
    def dt_s(self) -> float:
        return self._sim.dt_s

    def reset(self, q: np.ndarray, v: np.ndarray) -> None:
        self._sim.reset(q, v)

    def step(self, tau: np.ndarray, hand_force: np.ndarray) -> None:
        t0 = time.perf_counter()
        self._sim.step(tau, hand_force)
        t1 = time.perf_counter()
        self.step_durations.append(t1 - t0)
        self.step_ends.append(t1)


class _TimedSolver:
    """Preview solver proxy timing every whole ``solve()`` call, with the step index it served."""

    def __init__(self, solver: Any, clock: Callable[[], int]) -> None:
        self._solver = solver
        self._clock = clock
        self.name = solver.name
        self.calls: list[tuple[int, float]] = []

    def solve(self, instance: Any, warm_start: Any = None) -> Any:
        t0 = time.perf_counter()
        try:
            return self._solver.solve(instance, warm_start=warm_start)
        finally:
            self.calls.append((self._clock(), time.perf_counter() - t0))


@contextlib.contextmanager
def _patched(targets: dict[tuple[Any, str], Callable[..., Any]]) -> Iterator[None]:
    """Temporarily replace module attributes (the walking loop is timed from outside)."""
    saved = {key: getattr(*key) for key in targets}
    try:
        for (module, name), value in targets.items():
            setattr(module, name, value)
        yield
    finally:
        for (module, name), value in saved.items():
            setattr(module, name, value)


#: The Pinocchio algorithms the walking loop calls (QP build, hand operational space, partial CoM,
#: state conversion): their time is compiled work this code does not write.
PINOCCHIO_CALLS = ("computeAllTerms", "centerOfMass", "updateFramePlacements", "framesForwardKinematics",
                   "forwardKinematics", "crba", "computeJointJacobians", "getFrameJacobian", "getJointJacobian",
                   "getFrameClassicalAcceleration", "getFrameJacobianTimeVariation",
                   "computeJointJacobiansTimeVariation", "computeCentroidalMap")


class _Tally:
    """Total time (s) and count of the calls of several wrapped callables, tagged with the preview
    update in progress (``clock``), so the first update (solver build) can be left out."""

    def __init__(self, clock: Callable[[], int]) -> None:
        self._clock = clock
        self.calls: list[tuple[int, float]] = []

    def wrap(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.calls.append((self._clock(), time.perf_counter() - t0))
        return timed

    def total_s(self, first_update: int = 1) -> float:
        return float(sum(d for k, d in self.calls if k >= first_update))


def _per_update(calls: list[tuple[int, float]], n_updates: int) -> np.ndarray:
    """Sum the durations of calls made during each preview update (index: step // n_sub)."""
    out = np.zeros(n_updates)
    for k, d in calls:
        if 0 <= k < n_updates:
            out[k] += d
    return out


def _walk_profile(duration_s: float, controller_name: str, solver_name: str, quick_scenario: bool,
                  cprofile_path: Path | None, robot_name: str = DEFAULT_ROBOT,
                  newton_budget: int | None = None) -> dict:
    from ocp_preview.control import preview as preview_module
    from ocp_preview.control.controllers import controller
    from ocp_preview.control.preview import PreviewSettings
    from ocp_preview.runs import walking as walking_module
    from ocp_preview.runs.walking import run_walking
    from ocp_preview.scenario import Scenario
    from ocp_preview.solvers.registry import make_solver

    robot = load_robot(robot_name)
    scenario = Scenario.for_robot(robot.geometry, reference=load_robot(DEFAULT_ROBOT).geometry, quick=quick_scenario)
    settings = PreviewSettings.for_robot(robot.geometry, n_steps=150)
    sim = _TimedSimulator(DartSimulator(robot.urdf_xml, robot.model, robot.hand_frame))
    n_sub = int(round(scenario.dt_s / sim.dt_s))
    update = {"k": -1}  # index of the preview update in progress

    def clock() -> int:
        return update["k"]

    from ocp_preview.solvers.fast import FastOptions

    primary = (make_solver(solver_name, FastOptions(newton_budget=newton_budget)) if newton_budget
               else make_solver(solver_name))
    solver = _TimedSolver(primary, clock)
    rescue = _TimedSolver(make_solver("ipopt"), clock) if solver_name != "ipopt" else None
    qp_total: list[float] = []
    qp_build: list[float] = []
    qp_solve: list[float] = []

    class TimedQP(WholeBodyQP):
        def solve(self, q: np.ndarray, v: np.ndarray, inp: WbcInput) -> Any:
            t0 = time.perf_counter()
            res = super().solve(q, v, inp)
            qp_total.append(time.perf_counter() - t0)
            qp_build.append(res.build_time_s)
            qp_solve.append(res.solve_time_s)
            return res

    hand_os = _Timed(walking_module.hand_operational_space)
    timed_build = _Timed(preview_module.build_instance)
    refs = {name: _Timed(getattr(preview_module, name)) for name in ("hand_reference", "zmp_reference", "hand_force")}
    ref_calls: list[tuple[int, float]] = []
    me_calls: list[tuple[int, float]] = []
    build_calls: list[tuple[int, float]] = []

    def hand_os_hook(*args: Any, **kwargs: Any) -> Any:
        update["k"] += 1  # the loop computes Me, G first in every update
        out = hand_os(*args, **kwargs)
        me_calls.append((update["k"], hand_os.durations[-1]))
        return out

    def build_hook(*args: Any, **kwargs: Any) -> Any:
        out = timed_build(*args, **kwargs)
        build_calls.append((update["k"], timed_build.durations[-1]))
        return out

    def ref_hook(name: str) -> Callable[..., Any]:
        def hook(*args: Any, **kwargs: Any) -> Any:
            out = refs[name](*args, **kwargs)
            ref_calls.append((update["k"], refs[name].durations[-1]))
            return out
        return hook

    targets: dict[tuple[Any, str], Callable[..., Any]] = {
        (walking_module, "WholeBodyQP"): TimedQP,
        (walking_module, "hand_operational_space"): hand_os_hook,
        (preview_module, "build_instance"): build_hook,
    }
    targets.update({(preview_module, name): ref_hook(name) for name in refs})
    # compiled work: every Pinocchio call of the loop, and the fast solver's compiled calls
    # (``_Buffered`` wraps each generated C function it calls on preallocated buffers)
    from ocp_preview.solvers import fast as fast_module
    pinocchio_tally, compiled_tally = _Tally(clock), _Tally(clock)
    targets.update({(pin, name): pinocchio_tally.wrap(getattr(pin, name)) for name in PINOCCHIO_CALLS})
    buffered_call = fast_module._Buffered.__call__
    targets[(fast_module._Buffered, "__call__")] = compiled_tally.wrap(buffered_call)
    profiler = cProfile.Profile() if cprofile_path is not None else None
    t0 = time.perf_counter()
    with _patched(targets):
        if profiler is not None:
            profiler.enable()
        log = run_walking(robot, sim, scenario, controller(controller_name), settings, solver,
                          duration_s=duration_s, rescue=rescue)
        if profiler is not None:
            profiler.disable()
    wall = time.perf_counter() - t0
    if profiler is not None:
        cprofile_path.parent.mkdir(parents=True, exist_ok=True)
        profiler.dump_stats(str(cprofile_path))

    n = len(sim.step_durations)
    n_up = len(log.preview_solve_s)
    # stage arrays per step (index = step); state read-out k+1 follows step k, contacts k follow step k
    state_t = np.asarray(sim.state.durations)
    contacts_t = np.asarray(sim.contacts.durations)
    dart = np.asarray(sim.step_durations)
    qp_tot, qp_b, qp_s = (np.asarray(x)[:n] for x in (qp_total, qp_build, qp_solve))
    qp_result = qp_tot - qp_b - qp_s
    update_total = np.asarray(log.preview_solve_s)
    ends = np.asarray(sim.step_ends)
    # wall time of step k (k >= 1): end of DART step k-1 -> end of DART step k
    steps = np.arange(1, n)
    total = np.diff(ends)
    after_prev = state_t[steps] + contacts_t[steps - 1]  # read-outs right after step k-1
    is_update = steps % n_sub == 0
    upd = np.zeros(steps.size)
    idx = steps // n_sub
    has_update = is_update & (idx < n_up)
    upd[has_update] = update_total[idx[has_update]]
    other = total - after_prev - qp_tot[steps] - dart[steps] - upd
    plain = ~is_update

    me = _per_update(me_calls, n_up)
    build = _per_update(build_calls, n_up)
    references = _per_update(ref_calls, n_up)
    main_solve = _per_update(solver.calls, n_up)
    rescue_solve = _per_update(rescue.calls, n_up) if rescue is not None else np.zeros(n_up)
    up = slice(1, n_up)  # the first update builds or loads the solvers
    per_step = {
        "qp_build": _stats(qp_b[1:]),
        "qp_solve": _stats(qp_s[1:]),
        "qp_result": _stats(qp_result[1:]),
        "dart_step": _stats(dart[1:]),
        "state_readout": _stats(state_t[1:n]),
        "contact_readout": _stats(contacts_t[: n - 1]),
        "loop_other": _stats(other[plain]),
        "step_total": _stats(total[plain]),
    }
    per_update = {
        "me_g": _stats(me[up]),
        "instance_build": _stats(build[up]),
        "references": _stats(references[up]),
        "instance_rest": _stats((build - references)[up]),
        "preview_solve": _stats(main_solve[up]),
        "rescue_solve": _stats(rescue_solve[up][rescue_solve[up] > 0]),
        "update_other": _stats((update_total - me - build - main_solve - rescue_solve)[up]),
        # an update step's loop_other: the preview-rate logging (predicted horizon, log rows) on
        # top of the step's ordinary loop work (compare with the per-step loop_other)
        "after_update": _stats(other[has_update]),
        "update_total": _stats(update_total[up]),
    }
    # DART's step is C++ work this project does not change: stage p50 / DART p50 is a
    # load-robust figure to compare runs on a shared machine
    dart_p50 = per_step["dart_step"]["p50_ms"]
    relative = {f"{group}.{key}": value["p50_ms"] / dart_p50
                for group, stages in (("step", per_step), ("update", per_update)) for key, value in stages.items()}
    simulated = float(log.t_s[-1]) if len(log.t_s) else 0.0
    # the loop's compiled work per simulated ms, first update (and its steps) left out: the
    # real-time factor the loop would reach if all its Python cost nothing
    n_after = max(n - n_sub, 1)
    compiled = {
        "dart_step": float(np.sum(dart[n_sub:]) / n_after * 1e3),
        "qp_solve": float(np.sum(qp_s[n_sub:]) / n_after * 1e3),
        "pinocchio": pinocchio_tally.total_s() / n_after * 1e3,
        "preview_compiled": compiled_tally.total_s() / n_after * 1e3,
    }
    compiled["total"] = float(sum(compiled.values()))
    return {
        "controller": controller_name, "solver": solver_name, "newton_budget": newton_budget,
        "scenario": "quick" if quick_scenario else "paper", "steps": n, "updates": n_up,
        "simulated_s": simulated, "fell": bool(log.fell), "fall_reason": log.fall_reason,
        "rescues": int(sum(1 for f in log.control.fallback if f == Fallback.RESCUE)),
        "shifted": int(sum(1 for f in log.control.fallback if f == Fallback.SHIFTED)),
        "real_time_factor": log.real_time_factor, "wall_s": wall,
        "per_step": per_step, "per_update": per_update, "p50_relative_to_dart_step": relative,
        "mean_ms_per_simulated_ms": {
            "qp": float(np.mean(qp_tot[1:]) * 1e3), "dart": float(np.mean(dart[1:]) * 1e3),
            "readout": float((np.mean(state_t[1:n]) + np.mean(contacts_t[: n - 1])) * 1e3),
            "loop_other": float(np.mean(other) * 1e3),
            "preview": float(np.sum(update_total[up]) / max(n - n_sub, 1) * 1e3),
        },
        "compiled_ms_per_simulated_ms": compiled,
        "real_time_factor_bound_compiled_only": 1.0 / compiled["total"] if compiled["total"] > 0 else float("nan"),
    }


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


def format_walk_table(walk: dict) -> str:
    """Text table of the walking profile (ms): p50, p99, max per stage."""
    lines = [f"walk {walk['controller']} ({walk['solver']}, {walk['scenario']} scenario, "
             f"{walk['simulated_s']:.2f} s, {walk['updates']} updates, rescues {walk['rescues']}, "
             f"shifted {walk['shifted']}, fell {walk['fell']})",
             f"{'':8s} {'stage':22s} {'p50':>8s} {'p99':>8s} {'max':>8s} {'p50/dart':>9s}"]
    relative = walk["p50_relative_to_dart_step"]
    for group in ("per_step", "per_update"):
        for key, value in walk[group].items():
            lines.append(f"{group[4:]:8s} {key:22s} {value['p50_ms']:8.3f} "
                         f"{value['p99_ms']:8.3f} {value['max_ms']:8.3f} {relative[f'{group[4:]}.{key}']:9.2f}")
    share = walk["mean_ms_per_simulated_ms"]
    lines.append("mean wall ms per simulated ms: " + ", ".join(f"{k} {v:.3f}" for k, v in share.items()))
    lines.append(f"walk real-time factor {walk['real_time_factor']:.2f}")
    floor = walk["compiled_ms_per_simulated_ms"]
    lines.append("compiled work per simulated ms (ms): " + ", ".join(f"{k} {v:.3f}" for k, v in floor.items())
                 + f"; real-time factor if all Python cost nothing: {walk['real_time_factor_bound_compiled_only']:.2f}")
    return "\n".join(lines)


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
    if "walk" in results:
        lines.append(format_walk_table(results["walk"]))
    qp = results["lean"]["qp_total"]["median_ms"]
    rtf = results["lean"]["real_time_factor"]
    lines.append(f"targets: QP <= 0.5 ms median: {'met' if qp <= 0.5 else 'MISSED'} "
                 f"({qp:.3f} ms); RTF >= 1: {'met' if rtf >= 1 else 'MISSED'} ({rtf:.2f})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print the table, write JSON; returns 0."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.walk_newton_budget is not None and args.walk_solver != "fast":
        parser.error("--walk-newton-budget: only with --walk-solver fast (the budget is the fast solver's)")
    checked_output(args.out)
    duration = 0.5 if args.quick else args.duration
    results = {
        "robot": args.robot,
        "duration_s": duration,
        "machine": {"python": platform.python_version(), "processor": platform.processor(),
                    "node": platform.node()},
        "lean": _lean_loop(duration, args.robot),
        "logged": _logged_loop(duration, args.robot),
    }
    walk_s = 0.3 if args.quick else args.walk_duration
    if walk_s > 0:
        results["walk"] = _walk_profile(walk_s, args.walk_controller, args.walk_solver,
                                        args.walk_quick_scenario, args.cprofile, args.robot,
                                        args.walk_newton_budget)
    print(format_table(results))
    write_json_atomic(args.out, json_safe(results))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
