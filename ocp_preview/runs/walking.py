"""Walking with a preview controller in the loop (paper Fig. 1): preview every dt, QP + simulator at 1 kHz.

Every ``scenario.dt_s`` the preview reads the MEASURED state (CoM position and velocity from the
model at the simulated (q, v); CoM acceleration from Newton's law on the measured contact forces
and the known hand force, averaged over the preview period; hand e, ed from the model and edd
from the last simulated acceleration; Me, G = Jd J+ of the hand at the current state), solves
its OCP, and hands u_1 (CoM jerk) and K_1, C_1 (hand impedance) to the whole-body QP. Between
updates the CoM reference is Eq. 2 integrated from the measured state under u_1. The hand force
acts on the simulated robot but is never fed to the QP (FORMULATION section 3).

Walking: contacts follow the scenario's footstep plan; a swinging foot tracks the swing
reference of ``ocp_preview.scenario.swing``; landing is contact-triggered: after its nominal
touch-down time the foot keeps descending at ``landing_descent_m_s`` and becomes a contact of the
QP only when the simulator reports at least ``landing_min_contacts`` points on it.

Robot-agnostic: takes a Pinocchio model, a simulator behind ``ocp_preview.sim.base.Simulator``,
the QP's robot description and frame names. The simulator's contact bodies must carry the sole
frames' names (the sole links).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields

import numpy as np
import pinocchio as pin

from ocp_preview.control.controllers import ControllerConfig
from ocp_preview.control.preview import PreviewController, PreviewDecision, PreviewSettings, PreviewState
from ocp_preview.errors import InvalidInputError
from ocp_preview.io import load_npz, save_npz_atomic
from ocp_preview.models.balance import com_step
from ocp_preview.runs.reduced_loop import RunLog, decision_row, predicted_first_step, required_field
from ocp_preview.scenario.scenario import Scenario, hand_force, hand_reference, zmp_reference
from ocp_preview.scenario.swing import foot_reference
from ocp_preview.sim.base import Simulator
from ocp_preview.sim.zmp import MovingAverage, zmp_from_contacts
from ocp_preview.solvers.base import Solver
from ocp_preview.wbc.operational_space import hand_operational_space
from ocp_preview.wbc.qp import WbcInput, WbcParams, WbcRobotConfig, WbcSolveError, WholeBodyQP
from ocp_preview.wbc.tasks import ComReference, FrameReference, HandReference, TaskGains

#: What the preview reads as its CoM state chat_k: "measured" (c, cd from the model at the
#: simulated state, cdd from the contact forces), "measured-pv" (measured c, cd; cdd of the CoM
#: reference), "measured-pv-filtered" (the same with c, cd averaged over the preview period),
#: "reference" (the CoM reference integrated by Eq. 2, tracked by the QP's PD).
COM_FEEDBACK = ("measured", "measured-pv", "measured-pv-filtered", "reference")


@dataclass(frozen=True)
class WalkingParams:
    """swing_clearance_m: swing-foot apex height (m); landing_descent_m_s: descent speed after
    the nominal touch-down until contact (m/s); landing_min_contacts: simulator contact points on
    a landing foot that switch it to a QP contact; zmp_filter_s: averaging window of the measured
    ZMP (s); com_drop_m, base_tilt_rad: fall criteria (CoM below its initial height by, base
    tilt above); com_feedback: see COM_FEEDBACK; wbc: whole-body QP parameters. The CoM task
    weight is 100 here (10 in WbcParams' default): with the preview reading the measured CoM, the
    QP must realise the commanded CoM motion closely (measured on the default walk with C1:
    ZMP error 19-22 mm rms with weight 10, 10 mm with 100, 11.7 mm with 1000). The hand task
    weight is 10 (1 in WbcParams): the preview's hand model assumes the QP realises Eq. 4, and the
    measured mismatch enters the instance as the offset b of Eq. 12. With C3 on the default walk
    (fast solver): hand weight 1 gave |b| 3.6 m/s^2 median, 140 unsolved previews and a fall;
    10 gave |b| 0.87, 20 unsolved (IPOPT solves them in 120-140 iterations), ZMP 10.2 mm rms;
    100 gave |b| 0.23, none unsolved, ZMP 14.9 mm rms."""

    swing_clearance_m: float = 0.025
    landing_descent_m_s: float = 0.05
    landing_min_contacts: int = 2
    zmp_filter_s: float = 0.01
    com_drop_m: float = 0.05
    base_tilt_rad: float = 0.3
    com_feedback: str = "measured-pv"
    wbc: WbcParams = field(default_factory=lambda: WbcParams(com=TaskGains(100.0, 20.0, 100.0), hand_weight=10.0))

    def __post_init__(self) -> None:
        if self.com_feedback not in COM_FEEDBACK:
            raise InvalidInputError("com_feedback", f"expected one of {COM_FEEDBACK}, got {self.com_feedback!r}")


@dataclass(frozen=True)
class WalkingRobot:
    """What the walking loop needs of a robot: model, QP description, frames, initial state."""

    model: pin.Model
    wbc: WbcRobotConfig
    right_sole_frame: str
    left_sole_frame: str
    root_frame: str
    q0: np.ndarray

    @property
    def sole_frames(self) -> dict[str, str]:
        return {"right": self.right_sole_frame, "left": self.left_sole_frame}


@dataclass(frozen=True)
class WalkLog:
    """A walking run. ``control`` holds the preview-rate log (the reduced study's format, ZMP
    measured from the contact forces and averaged over zmp_filter_s); the rest is at the
    simulator's rate (n steps; world frame, SI units)."""

    control: RunLog
    predicted_hand_m: np.ndarray  # (K, 3) the preview's e_1 for each update
    t_s: np.ndarray
    q: np.ndarray  # (n, nq) simulated configuration after each step (Pinocchio order), for replays
    hand_force: np.ndarray  # (n, 3) hand force applied during each step (N)
    com: np.ndarray
    zmp_raw: np.ndarray
    zmp_filtered: np.ndarray
    zmp_ref: np.ndarray
    normal_force_n: np.ndarray
    n_contacts: np.ndarray
    qp_contacts: np.ndarray  # (n, 2) bool: right, left sole is a QP contact
    stance_slip_m: np.ndarray  # (n,) max horizontal drift of the soles in QP contact since landing
    tau_ratio: np.ndarray
    landing_peaks_n: np.ndarray  # (landings,) max normal force within 50 ms after each landing
    qp_build_s: np.ndarray
    qp_solve_s: np.ndarray
    sim_step_s: np.ndarray
    preview_solve_s: np.ndarray  # (K,) wall time of each preview update (build + solve)
    fell: bool
    fall_reason: str
    wall_time_s: float  # wall time of the loop after the first preview update (solver builds excluded)

    @property
    def real_time_factor(self) -> float:
        return float(self.t_s[-1]) / self.wall_time_s if len(self.t_s) and self.wall_time_s > 0 else float("nan")

    def save(self, path: str | os.PathLike) -> None:
        """npz (atomic): the control log under ``control_*`` keys, the rest as is."""
        arrays = {f"control_{f.name}": getattr(self.control, f.name) for f in fields(RunLog)}
        arrays.update({f.name: getattr(self, f.name) for f in fields(self) if f.name != "control"})
        save_npz_atomic(path, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> WalkLog:
        """Read a walk written by ``save``; errors name the file (missing, corrupt, missing key)."""
        keys = [f"control_{f.name}" for f in fields(RunLog) if required_field(f)]
        d = load_npz(path, "walk log", keys + [f.name for f in fields(cls) if f.name != "control"])
        ctrl = {f.name: d[f"control_{f.name}"] for f in fields(RunLog) if f"control_{f.name}" in d}
        ctrl["controller"] = str(ctrl["controller"])
        rest = {f.name: d[f.name] for f in fields(cls) if f.name != "control"}
        rest["fell"] = bool(rest["fell"])
        rest["fall_reason"] = str(rest["fall_reason"])
        rest["wall_time_s"] = float(rest["wall_time_s"])
        return cls(control=RunLog(**ctrl), **rest)


def _com_reference(chat: np.ndarray, u: np.ndarray, tau_s: float, z_m: float) -> ComReference:
    """Eq. 2 integrated from chat (3 x 2) over tau_s under jerk u (2,), constant height z."""
    s = com_step(chat, u, tau_s)
    return ComReference(np.array([s[0, 0], s[0, 1], z_m]), np.array([s[1, 0], s[1, 1], 0.0]),
                        np.array([s[2, 0], s[2, 1], 0.0]))


def run_walking(
    robot: WalkingRobot,
    simulator: Simulator,
    scenario: Scenario,
    config: ControllerConfig,
    settings: PreviewSettings,
    solver: Solver,
    params: WalkingParams | None = None,
    *,
    duration_s: float | None = None,
    rescue: Solver | None = None,
    on_update: Callable[[int, PreviewDecision], None] | None = None,
) -> WalkLog:
    """Walk the scenario with the preview controller ``config`` in the loop (module docstring).

    ``on_update(k, decision)`` is called after the k-th preview update (progress bars, or to keep
    the instances the controller faced).
    """
    p = WalkingParams() if params is None else params
    model = robot.model
    data = model.createData()
    dt_sim = simulator.dt_s
    n_sub = int(round(scenario.dt_s / dt_sim))
    if n_sub < 1 or abs(n_sub * dt_sim - scenario.dt_s) > 1e-9:
        raise InvalidInputError("scenario.dt_s", f"must be a multiple of the simulator step {dt_sim} s")
    t_run = scenario.t_end_s if duration_s is None else duration_s
    n_updates = int(round(t_run / scenario.dt_s))
    n_steps = n_updates * n_sub
    mass = float(sum(inertia.mass for inertia in model.inertias))
    gravity = settings.gravity_m_s2
    hand_frame = robot.wbc.hand_frame
    sole_ids = {side: model.getFrameId(f) for side, f in robot.sole_frames.items()}
    root_id = model.getFrameId(robot.root_frame)
    q0 = np.array(robot.q0, dtype=float)
    pin.framesForwardKinematics(model, data, q0)
    com0 = pin.centerOfMass(model, data, q0).copy()
    sole_rot = {side: data.oMf[i].rotation.copy() for side, i in sole_ids.items()}
    sole_xy0 = {side: data.oMf[i].translation[:2].copy() for side, i in sole_ids.items()}
    for side, xy in sole_xy0.items():
        plan = foot_reference(scenario, side, np.array([0.0])).position_m[0, :2]
        if np.abs(xy - plan).max() > 5e-3:
            raise InvalidInputError("q0", f"{side} sole at {xy} m, the scenario plans it at {plan} m")

    wbc = WholeBodyQP(model, robot.wbc, p.wbc)
    ctrl = PreviewController(config, scenario, settings, solver, rescue)
    zmp_avg = MovingAverage(max(1, int(round(p.zmp_filter_s / dt_sim))), 2)
    force_avg = MovingAverage(n_sub, 3)
    com_pv_filter = MovingAverage(n_sub, 4)  # horizontal CoM position and velocity
    t_grid = dt_sim * np.arange(1, n_steps + 1)
    t_start = t_grid - dt_sim  # time at the start of each simulator step
    hand_ref_grid = hand_reference(scenario, t_start)  # the references and the force, once for the run
    hand_force_grid = hand_force(scenario, t_start)
    feet = {side: foot_reference(scenario, side, t_grid, p.swing_clearance_m) for side in ("right", "left")}
    t_land = {side: [] for side in feet}  # nominal touch-down instants per foot
    for side, ref in feet.items():
        pc = ref.planned_contact
        t_land[side] = list(t_grid[1:][pc[1:] & ~pc[:-1]])

    rec = {name: np.full((n_steps, dim), np.nan) for name, dim in (("com", 3), ("zmp_raw", 2), ("zmp_filtered", 2),
                                                                    ("q", model.nq), ("hand_force", 3))}
    scal = {name: np.full(n_steps, np.nan) for name in ("normal_force_n", "n_contacts", "stance_slip_m",
                                                         "tau_ratio", "qp_build_s", "qp_solve_s", "sim_step_s")}
    qp_contacts = np.zeros((n_steps, 2), dtype=bool)
    ctl_rows: list[tuple] = []
    ctl_states: list[tuple] = []
    pred_hand: list[np.ndarray] = []
    preview_times: list[float] = []
    landing_peaks: list[float] = []
    landing_windows: list[int] = []  # remaining steps of the current landing window
    tau_max = np.asarray(robot.wbc.torque_limits_nm, dtype=float)

    simulator.reset(q0, np.zeros(model.nv))
    in_contact = {"right": True, "left": True}
    stance_anchor = {side: sole_xy0[side].copy() for side in feet}
    v_prev = np.zeros(model.nv)
    k_now, c_now = settings.kbar_s2, settings.cbar_s1
    chat = np.zeros((3, 2))
    chat_anchor, t_anchor = chat, 0.0  # the CoM state the current reference starts from
    u1 = np.zeros(2)
    fell, reason = False, ""
    meas = None  # contacts of the last simulator step
    after = None  # state after the last simulator step
    f_ext_avg = np.zeros(3)  # sum of external forces on the robot averaged over a preview period (N)
    zmp_f = np.full(2, np.nan)
    com_pv_avg = np.full(4, np.nan)
    n_done = 0
    t_wall0 = time.perf_counter()
    zero3 = np.zeros(3)
    for step in range(n_steps):
        state = after if after is not None else simulator.state()
        q, v, t = state.q, state.v, state.t_s
        vdot_meas = (v - v_prev) / dt_sim if step else np.zeros(model.nv)
        if step % n_sub == 0:  # ---------------------------------------------- preview update
            tp0 = time.perf_counter()
            pin.computeAllTerms(model, data, q, v)
            pin.updateFramePlacements(model, data)
            com = data.com[0].copy()
            vcom = data.vcom[0].copy()
            if p.com_feedback == "measured" or step == 0:
                cdd = f_ext_avg[:2] / mass if step else np.zeros(2)  # Newton: M cdd = sum f + F_hand + M g
                chat = np.vstack([com[:2], vcom[:2], cdd])
            else:
                chat_ref = com_step(chat_anchor, u1, t - t_anchor)
                if p.com_feedback == "reference":
                    chat = chat_ref
                elif p.com_feedback == "measured-pv":
                    chat = np.vstack([com[:2], vcom[:2], chat_ref[2]])
                else:
                    chat = np.vstack([com_pv_avg[:2], com_pv_avg[2:], chat_ref[2]])
            hand = hand_operational_space(model, data, q, v, hand_frame)
            edd = hand.J @ vdot_meas + hand.Jdot_v
            f_now = hand_force_grid[step]
            pstate = PreviewState(t, chat, hand.position, hand.velocity, edd, f_now, k_now, c_now, hand.Me, hand.G)
            d = ctrl.update(pstate)
            u1, k_now, c_now = d.u_m_s3, d.k_s2, d.c_s1
            preview_times.append(time.perf_counter() - tp0)
            pred, pred_e1 = predicted_first_step(d.instance, d.k_s2, d.c_s1, d.u_m_s3)
            pred_hand.append(pred_e1)
            ctl_rows.append(decision_row(d, pred))
            ctl_states.append((t, chat.copy(), hand.position.copy(), f_now,
                               f_now - hand.Me @ edd, zmp_f.copy()))
            chat_anchor, t_anchor = chat.copy(), t
            if on_update is not None:
                on_update(step // n_sub, d)
            if step == 0:  # the first update builds or loads the solvers: not part of the loop's timing
                t_wall0 = time.perf_counter()
        # ------------------------------------------------------------------ 1 kHz whole-body step
        com_ref = _com_reference(chat_anchor, u1, t - t_anchor, com0[2])
        e_ref, ed_ref, edd_ref = (x[step] for x in hand_ref_grid)
        contacts, swing = [], {}
        for side, ref in feet.items():
            frame = robot.sole_frames[side]
            idx = min(step, n_steps - 1)
            planned = bool(ref.planned_contact[idx])
            if in_contact[side] and not planned:
                in_contact[side] = False  # lift-off at the planned instant
            elif not in_contact[side] and planned:
                touching = meas.bodies.count(frame) if meas is not None and meas.bodies is not None else 0
                if touching >= p.landing_min_contacts:
                    in_contact[side] = True
                    pin.framesForwardKinematics(model, data, q)
                    stance_anchor[side] = data.oMf[sole_ids[side]].translation[:2].copy()
                    landing_windows.append(int(round(0.05 / dt_sim)))
                    landing_peaks.append(0.0)
            if in_contact[side]:
                contacts.append(frame)
            else:
                pos = ref.position_m[idx].copy()
                vel6 = np.concatenate([ref.velocity_m_s[idx], zero3])
                acc6 = np.concatenate([ref.acceleration_m_s2[idx], zero3])
                late = [t - tl for tl in t_land[side] if 0.0 <= t - tl < 0.3]
                if planned and late:  # past the nominal touch-down: keep descending
                    pos[2] = -p.landing_descent_m_s * late[0]
                    vel6[2] = -p.landing_descent_m_s
                swing[frame] = FrameReference(pin.SE3(sole_rot[side], pos), vel6, acc6)
        inp = WbcInput(com=com_ref, hand=HandReference(e_ref, ed_ref, edd_ref, k_now, c_now),
                       contacts=tuple(contacts), swing=swing)
        try:
            res = wbc.solve(q, v, inp)
        except WbcSolveError as err:
            fell, reason = True, f"QP failure at t = {t:.3f} s: {err}"
            break
        f_hand = hand_force_grid[step]
        ts0 = time.perf_counter()
        simulator.step(res.tau, f_hand)
        ts1 = time.perf_counter()
        v_prev = v
        after = simulator.state()
        meas = simulator.contacts(with_bodies=not all(in_contact.values()))  # names only to detect landings
        f_contact = meas.total_force()
        f_ext_avg = force_avg(f_contact + f_hand + np.array([0.0, 0.0, -mass * gravity]))
        zmp_raw = zmp_from_contacts(meas.points, meas.forces)
        zmp_f = zmp_avg(zmp_raw)
        pin.framesForwardKinematics(model, data, after.q)
        com = pin.centerOfMass(model, data, after.q, after.v)
        com_pv_avg = com_pv_filter(np.concatenate([com[:2], data.vcom[0][:2]]))
        rec["com"][step], rec["zmp_raw"][step], rec["zmp_filtered"][step] = com, zmp_raw, zmp_f
        rec["q"][step], rec["hand_force"][step] = after.q, f_hand
        slip = max((np.linalg.norm(data.oMf[sole_ids[s]].translation[:2] - stance_anchor[s])
                    for s in feet if in_contact[s]), default=0.0)
        for i in range(len(landing_windows)):
            if landing_windows[i] > 0:
                landing_windows[i] -= 1
                landing_peaks[i] = max(landing_peaks[i], float(f_contact[2]))
        for name, value in (("normal_force_n", f_contact[2]), ("n_contacts", meas.count), ("stance_slip_m", slip),
                            ("tau_ratio", np.max(np.abs(res.tau) / tau_max)), ("qp_build_s", res.build_time_s),
                            ("qp_solve_s", res.solve_time_s), ("sim_step_s", ts1 - ts0)):
            scal[name][step] = value
        qp_contacts[step] = in_contact["right"], in_contact["left"]
        n_done = step + 1
        tilt = np.arccos(np.clip(data.oMf[root_id].rotation[2, 2], -1.0, 1.0))
        if com[2] < com0[2] - p.com_drop_m:
            fell, reason = True, f"CoM dropped {com0[2] - com[2]:.3f} m at t = {after.t_s:.3f} s"
        elif tilt > p.base_tilt_rad:
            fell, reason = True, f"base tilted {tilt:.2f} rad at t = {after.t_s:.3f} s"
        if fell:
            break
    wall = time.perf_counter() - t_wall0

    # preview-rate log: state at each update (index 0 = t_0), decisions between
    n_ctl = len(ctl_rows)
    n_dec = max(n_ctl - 1, 0)  # decisions followed by a measured state
    ts = np.array([s[0] for s in ctl_states])
    zmp_ctl = np.array([s[5] for s in ctl_states]).reshape(-1, 2)
    # the ZMP "after" update k is the filtered ZMP measured at the next update
    cols = list(zip(*ctl_rows, strict=True)) if ctl_rows else [()] * 12
    control = RunLog(
        controller=config.name, t_s=ts, com=np.array([s[1] for s in ctl_states]).reshape(-1, 3, 2),
        hand_m=np.array([s[2] for s in ctl_states]).reshape(-1, 3), hand_ref_m=hand_reference(scenario, ts)[0],
        zmp_m=zmp_ctl, zmp_ref_m=zmp_reference(scenario, ts),
        force_n=np.array([s[3] for s in ctl_states]).reshape(-1, 3),
        fec_n=np.array([s[4] for s in ctl_states]).reshape(-1, 3),
        k_s2=np.array(cols[0], dtype=float)[:n_dec], c_s1=np.array(cols[1], dtype=float)[:n_dec],
        u_m_s3=np.array(cols[2], dtype=float).reshape(-1, 2)[:n_dec],
        predicted_zmp_m=np.array(cols[3], dtype=float).reshape(-1, 2)[:n_dec],
        cost=np.array(cols[4], dtype=float)[:n_dec],
        solve_time_s=np.array(cols[5], dtype=float)[:n_dec],
        iterations=np.array(cols[6], dtype=int)[:n_dec],
        success=np.array(cols[7], dtype=bool)[:n_dec],
        fallback=np.array(cols[8], dtype=str)[:n_dec],
        status=np.array(cols[9], dtype=str)[:n_dec],
        rescue_status=np.array(cols[10], dtype=str)[:n_dec],
        rescue_time_s=np.array(cols[11], dtype=float)[:n_dec],
    )
    n = n_done
    return WalkLog(
        control=control, predicted_hand_m=np.array(pred_hand).reshape(-1, 3)[:n_dec],
        t_s=t_grid[:n], q=rec["q"][:n], hand_force=rec["hand_force"][:n],
        com=rec["com"][:n], zmp_raw=rec["zmp_raw"][:n], zmp_filtered=rec["zmp_filtered"][:n],
        zmp_ref=zmp_reference(scenario, t_grid[:n]), normal_force_n=scal["normal_force_n"][:n],
        n_contacts=scal["n_contacts"][:n], qp_contacts=qp_contacts[:n], stance_slip_m=scal["stance_slip_m"][:n],
        tau_ratio=scal["tau_ratio"][:n], landing_peaks_n=np.array(landing_peaks), qp_build_s=scal["qp_build_s"][:n],
        qp_solve_s=scal["qp_solve_s"][:n], sim_step_s=scal["sim_step_s"][:n],
        preview_solve_s=np.array(preview_times), fell=fell, fall_reason=reason, wall_time_s=wall,
    )
