"""Closed loop: whole-body QP (1 kHz) + simulator, robot standing on both feet, a hand force.

The robot holds its initial CoM and its initial hand position (the hand impedance of Eq. 4 with
the given K, C) while a known force acts on the hand. The force is NOT fed to the QP
(docs/formulation.md section 3). Measured each step: state, contact forces, ZMP (raw and averaged over
``zmp_filter_s``), timings. A fall (CoM drop, base tilt, filtered ZMP pinned on the support
boundary, QP failure or loss of ground contact) ends the run cleanly; the log keeps the data.

Robot-agnostic: takes a Pinocchio model, the URDF text for the simulator, a
:class:`~ocp_preview.wbc.qp.WbcRobotConfig` and frame names.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ocp_preview.errors import InvalidInputError
from ocp_preview.scenario.scenario import ForceEvent
from ocp_preview.sim.base import Simulator
from ocp_preview.sim.zmp import ConvexPolygon, MovingAverage, convex_hull_2d, zmp_from_contacts
from ocp_preview.wbc.partial_com import partial_com_position
from ocp_preview.wbc.qp import WbcInput, WbcParams, WbcRobotConfig, WbcSolveError, WholeBodyQP
from ocp_preview.wbc.tasks import ComReference, HandReference


def default_force_events(lateral_peak_n: float = 5.0,
                         longitudinal_peak_n: float = 8.0) -> tuple[ForceEvent, ...]:
    """docs/formulation.md section 9: +y bump at t_c = 2.5 s, +x bump at t_c = 4.5 s, 0.5 s each."""
    return (ForceEvent(2.5, 0.5, (0.0, lateral_peak_n, 0.0)),
            ForceEvent(4.5, 0.5, (longitudinal_peak_n, 0.0, 0.0)))


@dataclass(frozen=True)
class FallCriteria:
    """When a standing run counts as a fall.

    Attributes:
        com_drop_m: CoM height below its initial value (m).
        base_tilt_rad: angle between the root z axis and the world z axis (rad).
        zmp_margin_m: filtered ZMP closer than this to the support-polygon boundary (m) ...
        zmp_edge_time_s: ... continuously for this long (s): the foot is rolling.
        min_normal_force_ratio: total normal force below this fraction of M g ...
        lift_off_time_s: ... continuously for this long (s).
    """

    com_drop_m: float = 0.05
    base_tilt_rad: float = 0.3
    zmp_margin_m: float = 0.002
    zmp_edge_time_s: float = 0.05
    min_normal_force_ratio: float = 0.2
    lift_off_time_s: float = 0.02


@dataclass(frozen=True)
class StandingRunConfig:
    """One standing run.

    Attributes:
        duration_s: simulated time (s).
        stiffness: hand K (s^-2).
        damping: hand C (s^-1); None gives 2 sqrt(K) (critical damping).
        force_events: hand force bumps (world frame).
        zmp_filter_s: moving-average window of the measured ZMP (s).
        params: whole-body QP parameters.
        fall: fall criteria.
    """

    duration_s: float = 6.0
    stiffness: float = 50.0
    damping: float | None = None
    force_events: tuple[ForceEvent, ...] = field(default_factory=default_force_events)
    zmp_filter_s: float = 0.01
    params: WbcParams = field(default_factory=WbcParams)
    fall: FallCriteria = field(default_factory=FallCriteria)

    def __post_init__(self) -> None:
        if not self.duration_s > 0:
            raise InvalidInputError("StandingRunConfig.duration_s", "must be > 0")
        if not self.stiffness >= 0:
            raise InvalidInputError("StandingRunConfig.stiffness", "must be >= 0")
        if self.damping is not None and not self.damping >= 0:
            raise InvalidInputError("StandingRunConfig.damping", "must be >= 0")

    @property
    def hand_damping(self) -> float:
        """C (s^-1)."""
        return 2.0 * np.sqrt(self.stiffness) if self.damping is None else float(self.damping)

    def hand_force(self, t_s: float) -> np.ndarray:
        """(3,) total hand force at t (N)."""
        total = np.zeros(3)
        for bump in self.force_events:
            total += bump.value(t_s)
        return total


@dataclass(frozen=True)
class StandingLog:
    """Per-step records of a standing run (n steps; world frame, SI units).

    Attributes:
        t_s: (n,) time at the end of each step.
        com: (n, 3) whole-body CoM; com_ref: (3,) the CoM task's reference (the CoM of the body
            without the excluded subtree if ``WbcParams.com_exclude_joint`` is set).
        q: (n, nq) configuration; ground_force: (n, 3) total measured contact force (N).
        hand: (n, 3) hand position; hand_ref: (3,) its reference.
        hand_force: (n, 3) applied hand force (N).
        zmp_raw, zmp_filtered: (n, 2) measured ZMP (m).
        zmp_margin: (n,) signed distance of the filtered ZMP to the support boundary (m).
        n_contacts: (n,) number of contact points DART reports.
        normal_force: (n,) total measured normal force (N).
        sole_slip: (n,) max horizontal displacement of the sole frames from their start (m).
        tau_ratio: (n,) max |tau_j| / tau_max_j.
        qp_build_s, qp_solve_s, sim_step_s: (n,) wall times (s).
        qp_iterations: (n,) proxsuite iterations.
        support_polygon: (k, 2) CCW support polygon of the initial stance.
        fell: whether a fall criterion triggered; fall_reason, fall_time_s describe it.
        wall_time_s: wall time of the loop (s).
    """

    t_s: np.ndarray
    com: np.ndarray
    com_ref: np.ndarray
    q: np.ndarray
    ground_force: np.ndarray
    hand: np.ndarray
    hand_ref: np.ndarray
    hand_force: np.ndarray
    zmp_raw: np.ndarray
    zmp_filtered: np.ndarray
    zmp_margin: np.ndarray
    n_contacts: np.ndarray
    normal_force: np.ndarray
    sole_slip: np.ndarray
    tau_ratio: np.ndarray
    qp_build_s: np.ndarray
    qp_solve_s: np.ndarray
    sim_step_s: np.ndarray
    qp_iterations: np.ndarray
    support_polygon: np.ndarray
    fell: bool
    fall_reason: str
    fall_time_s: float
    wall_time_s: float

    @property
    def simulated_s(self) -> float:
        """Simulated time covered (s)."""
        return float(self.t_s[-1]) if len(self.t_s) else 0.0

    @property
    def real_time_factor(self) -> float:
        """Simulated time / wall time."""
        return self.simulated_s / self.wall_time_s if self.wall_time_s > 0 else float("nan")

    @property
    def hand_error(self) -> np.ndarray:
        """(n,) |e - e*| (m)."""
        return np.linalg.norm(self.hand - self.hand_ref, axis=1)

    def as_arrays(self) -> dict[str, np.ndarray]:
        """All fields as numpy arrays (for np.savez)."""
        out = {}
        for name in self.__dataclass_fields__:
            out[name] = np.asarray(getattr(self, name))
        return out


def run_standing(
    model: pin.Model,
    simulator: Simulator,
    robot: WbcRobotConfig,
    q0: np.ndarray,
    sole_frames: Sequence[str],
    root_frame: str,
    config: StandingRunConfig,
    on_step: Callable[[int], None] | None = None,
) -> StandingLog:
    """Run the standing closed loop (module docstring). ``on_step(k)`` is called after step k."""
    dt = simulator.dt_s
    n_steps = int(round(config.duration_s / dt))
    data = model.createData()
    q0 = np.array(q0, dtype=float)
    pin.framesForwardKinematics(model, data, q0)
    com_ref = pin.centerOfMass(model, data, q0).copy()
    if config.params.com_exclude_joint is not None:
        com_ref = partial_com_position(model, q0, config.params.com_exclude_joint)
    hand_id = model.getFrameId(robot.hand_frame)
    sole_ids = [model.getFrameId(f) for f in sole_frames]
    root_id = model.getFrameId(root_frame)
    hand_ref = data.oMf[hand_id].translation.copy()
    sole_xy0 = np.array([data.oMf[i].translation[:2] for i in sole_ids])
    corners = [(data.oMf[model.getFrameId(f)].act(np.asarray(p)))[:2]
               for f in sole_frames for p in robot.contact_points[f]]
    hull = convex_hull_2d(np.array(corners))
    support = ConvexPolygon(hull)
    mass = float(sum(inertia.mass for inertia in model.inertias))
    weight = mass * 9.81

    wbc = WholeBodyQP(model, robot, config.params)
    zero3 = np.zeros(3)
    inp = WbcInput(
        com=ComReference(com_ref, zero3, zero3),
        hand=HandReference(hand_ref, zero3, zero3, config.stiffness, config.hand_damping),
        contacts=tuple(sole_frames),
    )
    inv_tau_max = 1.0 / np.asarray(robot.torque_limits_nm, dtype=float)
    zmp_filter = MovingAverage(max(1, int(round(config.zmp_filter_s / dt))), 2)
    rec = {name: np.full((n_steps, dim), np.nan) for name, dim in (
        ("com", 3), ("hand", 3), ("hand_force", 3), ("zmp_raw", 2), ("zmp_filtered", 2),
        ("q", model.nq), ("ground_force", 3))}
    scal = {name: np.full(n_steps, np.nan) for name in (
        "t_s", "zmp_margin", "n_contacts", "normal_force", "sole_slip", "tau_ratio",
        "qp_build_s", "qp_solve_s", "sim_step_s", "qp_iterations")}
    fall = config.fall
    edge_steps = max(1, int(round(fall.zmp_edge_time_s / dt)))
    lift_steps = max(1, int(round(fall.lift_off_time_s / dt)))
    edge_count = lift_count = 0
    fell, reason, fall_time = False, "", float("nan")
    simulator.reset(q0, np.zeros(model.nv))
    state = simulator.state()
    n_done = 0
    com_log, hand_log, force_log = rec["com"], rec["hand"], rec["hand_force"]
    zmp_log, zmpf_log = rec["zmp_raw"], rec["zmp_filtered"]
    t_log, margin_log, nc_log = scal["t_s"], scal["zmp_margin"], scal["n_contacts"]
    fz_log, slip_log, tau_log = scal["normal_force"], scal["sole_slip"], scal["tau_ratio"]
    build_log, solve_log, step_log = scal["qp_build_s"], scal["qp_solve_s"], scal["sim_step_s"]
    iter_log = scal["qp_iterations"]
    t_start = time.perf_counter()
    for k in range(n_steps):
        try:
            result = wbc.solve(state.q, state.v, inp)
        except WbcSolveError as err:
            fell, reason, fall_time = True, f"QP failure: {err}", state.t_s
            break
        force = config.hand_force(state.t_s)
        t0 = time.perf_counter()
        simulator.step(result.tau, force)
        t1 = time.perf_counter()
        state = simulator.state()
        contacts = simulator.contacts()
        com = pin.centerOfMass(model, data, state.q)  # also the joint placements
        pin.updateFramePlacements(model, data)
        zmp = zmp_from_contacts(contacts.points, contacts.forces)
        zmp_f = zmp_filter(zmp)
        margin = support.margin(zmp_f)
        fz = contacts.forces[:, 2].sum()
        com_log[k] = com
        rec["q"][k] = state.q
        rec["ground_force"][k] = contacts.forces.sum(axis=0)
        hand_log[k] = data.oMf[hand_id].translation
        force_log[k] = force
        zmp_log[k] = zmp
        zmpf_log[k] = zmp_f
        t_log[k] = state.t_s
        margin_log[k] = margin
        nc_log[k] = contacts.count
        fz_log[k] = fz
        slip = 0.0
        for i, fid in enumerate(sole_ids):
            d = data.oMf[fid].translation[:2] - sole_xy0[i]
            slip = max(slip, float(np.hypot(d[0], d[1])))
        slip_log[k] = slip
        tau_log[k] = np.max(np.abs(result.tau) * inv_tau_max)
        build_log[k] = result.build_time_s
        solve_log[k] = result.solve_time_s
        step_log[k] = t1 - t0
        iter_log[k] = result.iterations
        n_done = k + 1
        if on_step is not None:
            on_step(k)
        # fall detection
        tilt = np.arccos(np.clip(data.oMf[root_id].rotation[2, 2], -1.0, 1.0))
        edge_count = edge_count + 1 if not margin > fall.zmp_margin_m else 0
        lift_count = lift_count + 1 if fz < fall.min_normal_force_ratio * weight else 0
        if com[2] < com_ref[2] - fall.com_drop_m:
            reason = f"CoM dropped {com_ref[2] - com[2]:.3f} m"
        elif tilt > fall.base_tilt_rad:
            reason = f"base tilted {tilt:.2f} rad"
        elif edge_count >= edge_steps:
            reason = f"ZMP on the support boundary for {fall.zmp_edge_time_s} s"
        elif lift_count >= lift_steps:
            reason = f"normal force below {fall.min_normal_force_ratio} M g"
        if reason:
            fell, fall_time = True, state.t_s
            break
    wall = time.perf_counter() - t_start
    return StandingLog(
        **{name: arr[:n_done] for name, arr in rec.items()},
        **{name: arr[:n_done] for name, arr in scal.items()},
        com_ref=com_ref,
        hand_ref=hand_ref,
        support_polygon=hull,
        fell=fell,
        fall_reason=reason,
        fall_time_s=fall_time,
        wall_time_s=wall,
    )
