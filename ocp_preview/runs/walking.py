"""Walking with a preview controller in the loop (paper Fig. 1): preview every dt, QP + simulator at 1 kHz.

Every ``scenario.dt_s`` the preview reads the MEASURED state (CoM position and velocity from the
model at the simulated (q, v); CoM acceleration from Newton's law on the measured contact forces
and the known hand force, averaged over the preview period; hand e, ed from the model and edd
from the last simulated acceleration; Me, G = Jd J+ of the hand at the current state), solves
its OCP, and hands u_1 (CoM jerk) and K_1, C_1 (hand impedance) to the whole-body QP. Between
updates the CoM reference is Eq. 2 integrated from the measured state under u_1. The hand force
acts on the simulated robot but is never fed to the QP (docs/formulation.md section 3).

Walking: contacts follow the scenario's footstep plan; a swinging foot tracks the swing
reference of ``ocp_preview.scenario.swing``; landing is contact-triggered: after its nominal
touch-down time the foot keeps descending at ``landing_descent_m_s`` and becomes a contact of the
QP only when the simulator reports at least ``landing_min_contacts`` points on it.

With ``WalkingParams.wbc.com_exclude_joint`` set (the consistent QP, ``ocp_preview.runs.modes``)
the QP tracks the CoM c_r of the body without the arm; the preview still plans the whole-body CoM
c of Eq. 1. Both are kept consistent through the constant offset d0 = c - c_r at the nominal
posture: the preview reads c = c_r + d0, cd = J_r v (the arm's excursion, which the QP lets
follow the hand impedance, does not enter the CoM state), and the QP gets the CoM reference
minus d0.

Robot-agnostic: takes an :class:`ocp_preview.robot.Robot` (model, QP description, frames, nominal
posture: the initial state) and a simulator behind ``ocp_preview.sim.base.Simulator``. The
simulator's contact bodies must carry the sole frames' names (the sole links). The loop is
:class:`WalkingLoop`, one method per stage; the preview-rate log is built by
:class:`~ocp_preview.runs.reduced_loop.RunLogBuilder`.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields

import numpy as np
import pinocchio as pin
from threadpoolctl import threadpool_limits

from ocp_preview.control.controllers import ControllerConfig
from ocp_preview.control.preview import PreviewController, PreviewDecision, PreviewSettings, PreviewState
from ocp_preview.errors import InfeasibleModelError, InvalidInputError
from ocp_preview.io import load_npz, save_npz_atomic
from ocp_preview.models.arm_zmp import constrained_hand_mass
from ocp_preview.models.balance import com_step
from ocp_preview.models.hand import acceleration_offset, desired_acceleration
from ocp_preview.robot import Robot
from ocp_preview.runs.reduced_loop import RunLog, RunLogBuilder, predicted_plan_points, required_field
from ocp_preview.scenario.scenario import Scenario, hand_force, hand_reference, zmp_reference
from ocp_preview.scenario.swing import foot_reference
from ocp_preview.sim.base import SimState, Simulator
from ocp_preview.sim.zmp import MovingAverage, zmp_from_contacts
from ocp_preview.solvers.base import Solver
from ocp_preview.wbc.operational_space import hand_operational_space
from ocp_preview.wbc.partial_com import PartialComModel, partial_com_position
from ocp_preview.wbc.qp import WbcInput, WbcParams, WbcResult, WbcSolveError, WholeBodyQP
from ocp_preview.wbc.tasks import ComReference, FrameReference, HandReference, TaskGains

#: What the preview reads as its CoM state chat_k: "measured" (c, cd from the model at the
#: simulated state, cdd from the contact forces), "measured-pv" (measured c, cd; cdd of the CoM
#: reference), "measured-pv-filtered" (the same with c, cd averaged over the preview period),
#: "reference" (the CoM reference integrated by Eq. 2, tracked by the QP's PD).
COM_FEEDBACK = ("measured", "measured-pv", "measured-pv-filtered", "reference")
#: The hand mass Me the preview reads: "fixed-base" (the actuated joints only, docs/formulation.md
#: section 3) or "constrained" (the floating-base robot with its QP contacts held still,
#: ``constrained_hand_mass``: what answers the hand force under the consistent QP, section 10).
HAND_MASSES = ("fixed-base", "constrained")
#: The hand acceleration edd0 the preview reads, hence the Eq. 12 offset b it holds over the
#: horizon (docs/formulation.md section 3): "measured" (the last 1 ms finite difference of the
#: velocities), "period-average" (the finite difference over the last preview period), "none"
#: (edd0 the model's own, a0 + Me^-1 F0 - G ed0, so b = 0).
HAND_OFFSETS = ("measured", "period-average", "none")
#: When the QP applies a plan's K_1, C_1: "immediate" (from the update on, the paper's loop) or
#: "preview-indexed" (one preview period later, as Eqs. 10-12 index them: edd0 holds over the
#: first period and K_1 acts from t_k + dt; over [t_k, t_k + dt] the previous plan's K_1).
GAIN_TIMINGS = ("immediate", "preview-indexed")


@dataclass(frozen=True)
class WalkingParams:
    """swing_clearance_m: swing-foot apex height (m); landing_descent_m_s: descent speed after
    the nominal touch-down until contact (m/s); landing_min_contacts: simulator contact points on
    a landing foot that switch it to a QP contact; zmp_filter_s: averaging window of the measured
    ZMP (s); com_drop_m, base_tilt_rad: fall criteria (CoM below its initial height by, base
    tilt above); com_feedback: see COM_FEEDBACK; hand_mass: see HAND_MASSES; hand_offset: see
    HAND_OFFSETS; gain_timing: see GAIN_TIMINGS; wbc: whole-body QP
    parameters, here with CoM task weight 100 and hand task weight 10 (10 and 1 in WbcParams'
    defaults) so that the QP realises the commanded CoM motion and Eq. 4 closely (measured:
    docs/whole_body.md section 13, rows 2-3)."""

    swing_clearance_m: float = 0.025
    landing_descent_m_s: float = 0.05
    landing_min_contacts: int = 2
    zmp_filter_s: float = 0.01
    com_drop_m: float = 0.05
    base_tilt_rad: float = 0.3
    com_feedback: str = "measured-pv"
    hand_mass: str = "fixed-base"
    hand_offset: str = "measured"
    gain_timing: str = "immediate"
    wbc: WbcParams = field(default_factory=lambda: WbcParams(com=TaskGains(100.0, 20.0, 100.0), hand_weight=10.0))

    def __post_init__(self) -> None:
        if self.com_feedback not in COM_FEEDBACK:
            raise InvalidInputError("com_feedback", f"expected one of {COM_FEEDBACK}, got {self.com_feedback!r}")
        if self.hand_mass not in HAND_MASSES:
            raise InvalidInputError("hand_mass", f"expected one of {HAND_MASSES}, got {self.hand_mass!r}")
        if self.hand_offset not in HAND_OFFSETS:
            raise InvalidInputError("hand_offset", f"expected one of {HAND_OFFSETS}, got {self.hand_offset!r}")
        if self.gain_timing not in GAIN_TIMINGS:
            raise InvalidInputError("gain_timing", f"expected one of {GAIN_TIMINGS}, got {self.gain_timing!r}")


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
    preview_solve_s: np.ndarray  # (K,) wall time of each preview update (build + solve); the first builds the solvers
    fell: bool
    fall_reason: str
    wall_time_s: float  # wall time of the loop after the first preview update (solver builds excluded)
    step_wall_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (n,) wall time of each 1 kHz step,
    # preview update included (step 0: the solver build); empty in logs written before it was recorded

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
        own = [f.name for f in fields(cls) if f.name != "control" and required_field(f)]
        d = load_npz(path, "walk log", keys + own)
        ctrl = {f.name: d[f"control_{f.name}"] for f in fields(RunLog) if f"control_{f.name}" in d}
        ctrl["controller"] = str(ctrl["controller"])
        rest = {f.name: d[f.name] for f in fields(cls) if f.name != "control" and f.name in d}
        rest["fell"] = bool(rest["fell"])
        rest["fall_reason"] = str(rest["fall_reason"])
        rest["wall_time_s"] = float(rest["wall_time_s"])
        return cls(control=RunLog(**ctrl), **rest)


@dataclass(frozen=True)
class QpInputRecord:
    """What the whole-body QP was given at each 1 kHz step of a walk (n steps): ``t_s`` (n,) the
    time at the start of the step (s), ``q`` (n, nq), ``v`` (n, nv) the simulated state it read
    (Pinocchio convention), ``inputs`` its :class:`WbcInput` (references, contact set, swing feet)."""

    t_s: np.ndarray
    q: np.ndarray
    v: np.ndarray
    inputs: tuple[WbcInput, ...]


class QpInputRecorder:
    """Optional recorder of a :class:`WalkingLoop`: keeps the state and the input of every QP
    solve (copies; the loop's behaviour and log are unchanged). :meth:`build` gives the record."""

    def __init__(self) -> None:
        self._t: list[float] = []
        self._q: list[np.ndarray] = []
        self._v: list[np.ndarray] = []
        self._inputs: list[WbcInput] = []

    def record(self, state: SimState, inp: WbcInput) -> None:
        self._t.append(float(state.t_s))
        self._q.append(np.array(state.q, dtype=float))
        self._v.append(np.array(state.v, dtype=float))
        self._inputs.append(inp)

    def build(self) -> QpInputRecord:
        return QpInputRecord(np.array(self._t), np.array(self._q), np.array(self._v), tuple(self._inputs))


def _com_reference(chat: np.ndarray, u: np.ndarray, tau_s: float, z_m: float) -> ComReference:
    """Eq. 2 integrated from chat (3 x 2) over tau_s under jerk u (2,), constant height z: the
    terms of ``com_step`` on Python floats (every 1 kHz step; numpy's per-call cost dominated)."""
    (cx, cy), (vx, vy), (ax, ay) = chat.tolist()
    ux, uy = u.tolist()
    h2, h3 = tau_s**2 / 2.0, tau_s**3 / 6.0
    return ComReference(np.array([cx + tau_s * vx + h2 * ax + h3 * ux, cy + tau_s * vy + h2 * ay + h3 * uy, z_m]),
                        np.array([vx + tau_s * ax + h2 * ux, vy + tau_s * ay + h2 * uy, 0.0]),
                        np.array([ax + tau_s * ux, ay + tau_s * uy, 0.0]))


class WalkingLoop:
    """One walk, stage by stage (module docstring). Each 1 kHz step: :meth:`read_state`; every
    ``scenario.dt_s`` :meth:`update_preview` (with :meth:`measured_acceleration`); then
    :meth:`qp_input` (CoM and hand references, feet in contact, landing detection, swing
    references), the whole-body QP, :meth:`step_simulator` and :meth:`log_step` (measured ZMP,
    slip, landing peaks, fall criteria). :meth:`run` runs them all and returns the
    :class:`WalkLog`; an optional ``recorder`` (:class:`QpInputRecorder`) keeps each QP's state
    and input. Holds the run's state; use once."""

    def __init__(self, robot: Robot, simulator: Simulator, scenario: Scenario, config: ControllerConfig,
                 settings: PreviewSettings, solver: Solver, params: WalkingParams | None = None, *,
                 duration_s: float | None = None, rescue: Solver | None = None,
                 recorder: QpInputRecorder | None = None) -> None:
        p = WalkingParams() if params is None else params
        self.recorder = recorder
        self.robot, self.simulator, self.scenario, self.config, self.settings, self.params = (
            robot, simulator, scenario, config, settings, p)
        model = self.model = robot.model
        data = self.data = model.createData()
        dt_sim = self.dt_sim = simulator.dt_s
        n_sub = self.n_sub = int(round(scenario.dt_s / dt_sim))
        if n_sub < 1 or abs(n_sub * dt_sim - scenario.dt_s) > 1e-9:
            raise InvalidInputError("scenario.dt_s", f"must be a multiple of the simulator step {dt_sim} s")
        t_run = scenario.t_end_s if duration_s is None else duration_s
        n_steps = self.n_steps = int(round(t_run / scenario.dt_s)) * n_sub
        self.mass = float(sum(inertia.mass for inertia in model.inertias))
        self.sole_frames = {"right": robot.right_sole_frame, "left": robot.left_sole_frame}
        self.sole_ids = {side: model.getFrameId(f) for side, f in self.sole_frames.items()}
        self.root_id = model.getFrameId(robot.root_frame)
        self.q0 = np.array(robot.q_nominal, dtype=float)
        pin.framesForwardKinematics(model, data, self.q0)
        self.com0 = pin.centerOfMass(model, data, self.q0).copy()
        self.sole_rot = {side: data.oMf[i].rotation.copy() for side, i in self.sole_ids.items()}
        sole_xy0 = {side: data.oMf[i].translation[:2].copy() for side, i in self.sole_ids.items()}
        for side, xy in sole_xy0.items():
            plan = foot_reference(scenario, side, np.array([0.0])).position_m[0, :2]
            if np.abs(xy - plan).max() > 5e-3:
                raise InvalidInputError("q0", f"{side} sole at {xy} m, the scenario plans it at {plan} m")

        self.wbc = WholeBodyQP(model, robot.wbc, p.wbc)
        # the CoM the QP tracks: the whole body, or the body without the arm (module docstring)
        self.partial_com = (None if p.wbc.com_exclude_joint is None
                            else PartialComModel(model, p.wbc.com_exclude_joint))
        self.com_offset0 = (np.zeros(3) if self.partial_com is None
                            else self.com0 - partial_com_position(model, self.q0, p.wbc.com_exclude_joint))
        self.ctrl = PreviewController(config, scenario, settings, solver, rescue)
        self.zmp_avg = MovingAverage(max(1, int(round(p.zmp_filter_s / dt_sim))), 2)
        self.force_avg = MovingAverage(n_sub, 3)
        self.com_pv_filter = MovingAverage(n_sub, 4)  # horizontal CoM position and velocity
        self.t_grid = dt_sim * np.arange(1, n_steps + 1)
        t_start = self.t_grid - dt_sim  # time at the start of each simulator step
        self.hand_ref_grid = hand_reference(scenario, t_start)  # the references and the force, once for the run
        self.hand_force_grid = hand_force(scenario, t_start)
        self.feet = {side: foot_reference(scenario, side, self.t_grid, p.swing_clearance_m)
                     for side in ("right", "left")}
        self.t_land = {}  # nominal touch-down instants per foot
        for side, ref in self.feet.items():
            pc = ref.planned_contact
            self.t_land[side] = list(self.t_grid[1:][pc[1:] & ~pc[:-1]])
        self.tau_max = np.asarray(robot.wbc.torque_limits_nm, dtype=float)
        self.weight_n = np.array([0.0, 0.0, -self.mass * settings.gravity_m_s2])

        # per-step records (simulator rate) and the preview-rate log
        self.rec = {name: np.full((n_steps, dim), np.nan) for name, dim in (
            ("com", 3), ("zmp_raw", 2), ("zmp_filtered", 2), ("q", model.nq), ("hand_force", 3))}
        self.scal = {name: np.full(n_steps, np.nan) for name in (
            "normal_force_n", "n_contacts", "stance_slip_m", "tau_ratio", "qp_build_s", "qp_solve_s", "sim_step_s",
            "step_wall_s")}
        self.qp_contacts = np.zeros((n_steps, 2), dtype=bool)
        self.control = RunLogBuilder(config.name, scenario)
        self.pred_hand: list[np.ndarray] = []
        self.preview_times: list[float] = []
        self.landing_peaks: list[float] = []
        self.landing_windows: list[int] = []  # remaining steps of each landing window

        # loop state
        self.in_contact = {"right": True, "left": True}
        self.stance_anchor = {side: sole_xy0[side].copy() for side in self.feet}
        self.v_prev = np.zeros(model.nv)
        self.k_now, self.c_now = settings.kbar_s2, settings.cbar_s1
        self.k_next, self.c_next = self.k_now, self.c_now  # gain_timing "preview-indexed": the next period's
        self.v_update = np.zeros(model.nv)  # velocities at the last preview update (hand_offset "period-average")
        self.chat = np.zeros((3, 2))
        self.chat_anchor, self.t_anchor = self.chat, 0.0  # the CoM state the current reference starts from
        self.u1 = np.zeros(2)
        self.fell, self.reason = False, ""
        self.meas = None  # contacts of the last simulator step
        self.after = None  # state after the last simulator step
        # sum of external forces on the robot averaged over a preview period (N; com_feedback "measured")
        self.f_ext_avg = np.zeros(3)
        self.zmp_f = np.full(2, np.nan)
        self.com_pv_avg = np.full(4, np.nan)  # com_feedback "measured-pv-filtered"
        self.n_done = 0
        self.t_wall0 = time.perf_counter()

    # ------------------------------------------------------------------ stages
    def preview_com(self) -> tuple[np.ndarray, np.ndarray]:
        """(c, cd) the preview reads (m, m/s), from ``self.data`` holding computeAllTerms or
        forwardKinematics and centerOfMass at (q, v): the whole-body CoM, or c_r + d0 and J_r v
        with the consistent QP (module docstring)."""
        if self.partial_com is None:
            return self.data.com[0].copy(), self.data.vcom[0].copy()
        c_r, cd_r = self.partial_com.position_velocity(self.data)
        return c_r + self.com_offset0, cd_r

    def read_state(self, step: int) -> SimState:
        """The simulated state at the start of ``step``."""
        return self.after if self.after is not None else self.simulator.state()

    def measured_acceleration(self, step: int, state: SimState) -> np.ndarray:
        """The acceleration over the last simulator step (finite difference; the preview's edd)."""
        return (state.v - self.v_prev) / self.dt_sim if step else np.zeros(self.model.nv)

    def update_preview(self, step: int, state: SimState, vdot_meas: np.ndarray) -> PreviewDecision:
        """Measured CoM and hand state -> the preview's OCP -> u_1, K_1, C_1 (and the preview-rate log)."""
        model, data, p = self.model, self.data, self.params
        q, v, t = state.q, state.v, state.t_s
        tp0 = time.perf_counter()
        pin.computeAllTerms(model, data, q, v)
        pin.updateFramePlacements(model, data)
        com, vcom = self.preview_com()
        if p.com_feedback == "measured" or step == 0:
            cdd = self.f_ext_avg[:2] / self.mass if step else np.zeros(2)  # Newton: M cdd = sum f + F_hand + M g
            self.chat = np.vstack([com[:2], vcom[:2], cdd])
        else:
            chat_ref = com_step(self.chat_anchor, self.u1, t - self.t_anchor)
            if p.com_feedback == "reference":
                self.chat = chat_ref
            elif p.com_feedback == "measured-pv":
                self.chat = np.vstack([com[:2], vcom[:2], chat_ref[2]])
            else:
                self.chat = np.vstack([self.com_pv_avg[:2], self.com_pv_avg[2:], chat_ref[2]])
        hand = hand_operational_space(model, data, q, v, self.robot.wbc.hand_frame)
        if p.hand_offset == "period-average" and step:
            vdot_meas = (v - self.v_update) / (self.n_sub * self.dt_sim)
        self.v_update = v.copy()
        edd = hand.J @ vdot_meas + hand.Jdot_v
        f_now = self.hand_force_grid[step]
        me = hand.Me
        if p.hand_mass == "constrained":
            contacts = [self.sole_frames[side] for side, on in self.in_contact.items() if on]
            me = constrained_hand_mass(model, q, self.robot.wbc.hand_frame, contacts)
        if p.hand_offset == "none":  # the model's own acceleration: b = 0
            e_ref, ed_ref, edd_ref = (x[0] for x in hand_reference(self.scenario, np.array([t])))  # as the instance
            a0 = desired_acceleration(self.k_now, self.c_now, hand.position, hand.velocity, e_ref, ed_ref, edd_ref)
            edd = edd - acceleration_offset(edd, a0, f_now, hand.velocity, me, hand.G)
        pstate = PreviewState(t, self.chat, hand.position, hand.velocity, edd, f_now, self.k_now, self.c_now,
                              me, hand.G)
        d = self.ctrl.update(pstate)
        self.u1 = d.u_m_s3
        if p.gain_timing == "immediate":
            self.k_now, self.c_now = d.k_s2, d.c_s1
        else:  # the previous plan's K_1, C_1 over this period, this plan's over the next
            self.k_now, self.c_now, self.k_next, self.c_next = self.k_next, self.c_next, d.k_s2, d.c_s1
        self.preview_times.append(time.perf_counter() - tp0)
        p1, e1, horizon = predicted_plan_points(d)
        self.pred_hand.append(e1)
        self.control.add_decision(d, p1, horizon)
        self.control.add_state(t, self.chat, hand.position, self.zmp_f, f_now, f_now - me @ edd)
        self.chat_anchor, self.t_anchor = self.chat.copy(), t
        return d

    def qp_input(self, step: int, state: SimState) -> WbcInput:
        """References of this 1 kHz step: CoM (Eq. 2 from the last update), hand, the feet in contact
        (lift-off as planned; contact-triggered landing) and the swing feet."""
        model, data, p, t = self.model, self.data, self.params, state.t_s
        com_ref = _com_reference(self.chat_anchor, self.u1, t - self.t_anchor, self.com0[2])
        if self.partial_com is not None:  # the QP tracks c_r = c - d0
            com_ref = ComReference(com_ref.position - self.com_offset0, com_ref.velocity, com_ref.acceleration)
        e_ref, ed_ref, edd_ref = (x[step] for x in self.hand_ref_grid)
        contacts, swing = [], {}
        zero3 = np.zeros(3)
        for side, ref in self.feet.items():
            frame = self.sole_frames[side]
            idx = min(step, self.n_steps - 1)
            planned = bool(ref.planned_contact[idx])
            if self.in_contact[side] and not planned:
                self.in_contact[side] = False  # lift-off at the planned instant
            elif not self.in_contact[side] and planned:
                meas = self.meas
                touching = meas.bodies.count(frame) if meas is not None and meas.bodies is not None else 0
                if touching >= p.landing_min_contacts:
                    self.in_contact[side] = True
                    pin.framesForwardKinematics(model, data, state.q)
                    self.stance_anchor[side] = data.oMf[self.sole_ids[side]].translation[:2].copy()
                    self.landing_windows.append(int(round(0.05 / self.dt_sim)))
                    self.landing_peaks.append(0.0)
            if self.in_contact[side]:
                contacts.append(frame)
            else:
                pos = ref.position_m[idx].copy()
                vel6 = np.concatenate([ref.velocity_m_s[idx], zero3])
                acc6 = np.concatenate([ref.acceleration_m_s2[idx], zero3])
                late = [t - tl for tl in self.t_land[side] if 0.0 <= t - tl < 0.3]
                if planned and late:  # past the nominal touch-down: keep descending
                    pos[2] = -p.landing_descent_m_s * late[0]
                    vel6[2] = -p.landing_descent_m_s
                swing[frame] = FrameReference(pin.SE3(self.sole_rot[side], pos), vel6, acc6)
        return WbcInput(com=com_ref, hand=HandReference(e_ref, ed_ref, edd_ref, self.k_now, self.c_now),
                        contacts=tuple(contacts), swing=swing)

    def step_simulator(self, step: int, state: SimState, tau: np.ndarray) -> float:
        """Apply tau and the hand force for one simulator step; read the contacts. Returns the step's wall time."""
        ts0 = time.perf_counter()
        self.simulator.step(tau, self.hand_force_grid[step])
        ts1 = time.perf_counter()
        self.v_prev = state.v
        self.after = self.simulator.state()
        # the body names only when the next step checks a landing (a foot planned in contact that
        # is not a QP contact yet): qp_input reads them there and nowhere else
        nxt = min(step + 1, self.n_steps - 1)
        landing = any(not self.in_contact[s] and ref.planned_contact[nxt] for s, ref in self.feet.items())
        self.meas = self.simulator.contacts(with_bodies=landing)
        return ts1 - ts0

    def log_step(self, step: int, res: WbcResult, sim_step_s: float) -> None:
        """Measured contact forces, ZMP (raw, filtered), CoM, slip, landing peaks; the fall criteria."""
        model, data, p, meas, after = self.model, self.data, self.params, self.meas, self.after
        f_hand = self.hand_force_grid[step]
        f_contact = meas.total_force()
        if p.com_feedback == "measured":  # the only feedback that reads it
            self.f_ext_avg = self.force_avg(f_contact + f_hand + self.weight_n)
        zmp_raw = zmp_from_contacts(meas.points, meas.forces)
        self.zmp_f = self.zmp_avg(zmp_raw)
        com = pin.centerOfMass(model, data, after.q, after.v).copy()  # forward kinematics at (q, v) too
        pin.updateFramePlacements(model, data)
        if p.com_feedback == "measured-pv-filtered":  # the only feedback that reads it
            c_pv, cd_pv = self.preview_com()
            self.com_pv_avg = self.com_pv_filter(np.concatenate([c_pv[:2], cd_pv[:2]]))
        rec = self.rec
        rec["com"][step], rec["zmp_raw"][step], rec["zmp_filtered"][step] = com, zmp_raw, self.zmp_f
        rec["q"][step], rec["hand_force"][step] = after.q, f_hand
        slip = 0.0  # max horizontal drift of the soles in contact (Python floats: 2-vectors)
        for s in self.feet:
            if self.in_contact[s]:
                (x, y), (x0, y0) = data.oMf[self.sole_ids[s]].translation[:2].tolist(), self.stance_anchor[s].tolist()
                slip = max(slip, math.sqrt((x - x0) ** 2 + (y - y0) ** 2))
        for i in range(len(self.landing_windows)):
            if self.landing_windows[i] > 0:
                self.landing_windows[i] -= 1
                self.landing_peaks[i] = max(self.landing_peaks[i], float(f_contact[2]))
        scal = self.scal
        scal["normal_force_n"][step], scal["n_contacts"][step], scal["stance_slip_m"][step] = (
            f_contact[2], meas.count, slip)
        scal["tau_ratio"][step] = (np.abs(res.tau) / self.tau_max).max()
        scal["qp_build_s"][step], scal["qp_solve_s"][step], scal["sim_step_s"][step] = (
            res.build_time_s, res.solve_time_s, sim_step_s)
        self.qp_contacts[step] = self.in_contact["right"], self.in_contact["left"]
        self.n_done = step + 1
        tilt = math.acos(min(1.0, max(-1.0, float(data.oMf[self.root_id].rotation[2, 2]))))
        if com[2] < self.com0[2] - p.com_drop_m:
            self.fell, self.reason = True, f"CoM dropped {self.com0[2] - com[2]:.3f} m at t = {after.t_s:.3f} s"
        elif tilt > p.base_tilt_rad:
            self.fell, self.reason = True, f"base tilted {tilt:.2f} rad at t = {after.t_s:.3f} s"

    # ------------------------------------------------------------------ the loop
    def run(self, on_update: Callable[[int, PreviewDecision], None] | None = None) -> WalkLog:
        """All stages over the run (``on_update(k, decision)`` after the k-th preview update), with
        BLAS limited to one thread (threadpoolctl): the loop's matrices are small, and a second
        BLAS thread waiting for a busy core slowed C1's preview update from 9.8 to 126 ms (p50,
        2 cores under load, docs/whole_body.md section 9)."""
        with threadpool_limits(1):
            return self._run(on_update)

    def _run(self, on_update: Callable[[int, PreviewDecision], None] | None) -> WalkLog:
        self.simulator.reset(self.q0, np.zeros(self.model.nv))
        self.t_wall0 = time.perf_counter()
        for step in range(self.n_steps):
            t_step0 = time.perf_counter()
            state = self.read_state(step)
            if step % self.n_sub == 0:
                try:
                    d = self.update_preview(step, state, self.measured_acceleration(step, state))
                except InfeasibleModelError as err:
                    if step == 0:  # the scenario itself: an input error
                        raise
                    # the measured state leaves Eq. 1 undefined even with the fallbacks: the run ends
                    self.fell, self.reason = True, f"preview failure at t = {state.t_s:.3f} s: {err}"
                    break
                if on_update is not None:
                    t_cb = time.perf_counter()
                    on_update(step // self.n_sub, d)
                    t_step0 += time.perf_counter() - t_cb  # the caller's hook is not the loop's time
                if step == 0:  # the first update builds or loads the solvers: not part of the loop's timing
                    self.t_wall0 = time.perf_counter()
            inp = self.qp_input(step, state)
            if self.recorder is not None:
                self.recorder.record(state, inp)
            try:
                res = self.wbc.solve(state.q, state.v, inp)
            except WbcSolveError as err:
                self.fell, self.reason = True, f"QP failure at t = {state.t_s:.3f} s: {err}"
                break
            sim_step_s = self.step_simulator(step, state, res.tau)
            self.log_step(step, res, sim_step_s)
            self.scal["step_wall_s"][step] = time.perf_counter() - t_step0
            if self.fell:
                break
        return self.walk_log(time.perf_counter() - self.t_wall0)

    def walk_log(self, wall_time_s: float) -> WalkLog:
        """The log of the steps done so far."""
        n, rec, scal = self.n_done, self.rec, self.scal
        control = self.control.build()
        n_dec = len(control.k_s2)
        return WalkLog(
            control=control, predicted_hand_m=np.array(self.pred_hand).reshape(-1, 3)[:n_dec],
            t_s=self.t_grid[:n], q=rec["q"][:n], hand_force=rec["hand_force"][:n],
            com=rec["com"][:n], zmp_raw=rec["zmp_raw"][:n], zmp_filtered=rec["zmp_filtered"][:n],
            zmp_ref=zmp_reference(self.scenario, self.t_grid[:n]), normal_force_n=scal["normal_force_n"][:n],
            n_contacts=scal["n_contacts"][:n], qp_contacts=self.qp_contacts[:n],
            stance_slip_m=scal["stance_slip_m"][:n], tau_ratio=scal["tau_ratio"][:n],
            landing_peaks_n=np.array(self.landing_peaks), qp_build_s=scal["qp_build_s"][:n],
            qp_solve_s=scal["qp_solve_s"][:n], sim_step_s=scal["sim_step_s"][:n], step_wall_s=scal["step_wall_s"][:n],
            preview_solve_s=np.array(self.preview_times), fell=self.fell, fall_reason=self.reason,
            wall_time_s=wall_time_s,
        )


def run_walking(
    robot: Robot,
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
    recorder: QpInputRecorder | None = None,
) -> WalkLog:
    """Walk the scenario with the preview controller ``config`` in the loop (module docstring):
    ``WalkingLoop(...).run(on_update)``. ``on_update(k, decision)`` is called after the k-th
    preview update (progress bars, or to keep the instances the controller faced); ``recorder``
    (optional) keeps what the QP was given at every step."""
    return WalkingLoop(robot, simulator, scenario, config, settings, solver, params, duration_s=duration_s,
                       rescue=rescue, recorder=recorder).run(on_update)
