"""Whole-body torque QP (the paper's LQP, Sec. 2.2 and Eq. 5), one solve per control step.

Decision variables x = [vdot (nv), f (3 n_p)]: joint accelerations and the 3D forces at the
contact points of the feet in contact (4 per sole: the paper's contact points). Torques are
eliminated: tau = H_a vdot + h_a - J_c,a^T f (actuated rows of the floating-base dynamics
H vdot + h = S^T tau + J_c^T f), so the QP is smaller and the dynamics hold exactly.

Why 4 point forces per foot rather than a 6D wrench: the friction pyramid and unilaterality are
then exact linear constraints per point (a wrench needs CoP and yaw-friction approximations),
the measured contacts in DART are those same points, and the ZMP stays inside the support
polygon by construction. The cost is 12 force variables per foot instead of 6.

Constraints:
- floating-base dynamics (6 unactuated rows), equality;
- sole acceleration of each foot in contact, 6D, world-aligned: J vdot + Jdot v = -D J v
  (D = ``sole_damping_per_s``), equality (one 6D row block, not 4x3 rank-deficient point rows);
- friction pyramid per point in the world frame (flat ground, normal +z):
  |f_x| <= mu f_z, |f_y| <= mu f_z; unilaterality f_z >= ``fz_min_n``;
- torque limits: -tau_max <= tau <= tau_max.

Cost: weighted tasks of :mod:`ocp_preview.wbc.tasks` (CoM, hand impedance Eq. 4, trunk
orientations, posture, swing feet) plus small regularisations. The external hand force is NOT
in the dynamics (docs/formulation.md section 3). Solved by proxsuite (dense), one QP object per
contact mode (sizes differ), warm-started from the previous solution of the same mode.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
import proxsuite

from ocp_preview.errors import InvalidInputError, SolverError
from ocp_preview.wbc.null_space import NullSpacePostureTask
from ocp_preview.wbc.partial_com import PartialComModel
from ocp_preview.wbc.tasks import (
    LWA,
    ComReference,
    ComTask,
    FramePoseTask,
    FrameReference,
    HandImpedanceTask,
    HandReference,
    OrientationTask,
    PostureTask,
    TaskGains,
    TaskRows,
)


@dataclass(frozen=True)
class WbcParams:
    """Whole-body QP parameters (defaults: docs/whole_body.md, the controller that walked).

    Attributes:
        mu: friction pyramid coefficient per tangential axis (-); keep mu * sqrt(2) below the
            simulator's friction so the pyramid lies inside the true cone.
        fz_min_n: minimal normal force per contact point (N).
        sole_damping_per_s: damping D of the contact-sole acceleration equality (s^-1).
        com: CoM task gains (s^-2, s^-1, weight).
        trunk: orientation gains of each trunk frame.
        swing: 6D swing-foot gains.
        hand_weight: weight of the hand impedance task (its K, C come with each input).
        posture: joint posture gains.
        reg_vdot: regularisation weight on vdot.
        reg_force: regularisation weight on the contact forces (N^-2 relative units).
        torque_limit_scale: fraction of the URDF torque limits enforced (-).
        eps_abs: proxsuite absolute tolerance.
        eps_primal_inf: proxsuite primal infeasibility tolerance.
        max_iter: proxsuite iteration limit.
        com_exclude_joint: if set, the CoM task tracks the CoM of the body WITHOUT the subtree
            of this joint (e.g. the manipulating arm's shoulder, cause (a) in docs/whole_body.md,
            :mod:`ocp_preview.wbc.partial_com`); None: the whole-body CoM.
        null_space_joints: joints whose posture is also held in the null space of the hand
            task with ``null_space_posture`` gains (:mod:`ocp_preview.wbc.null_space`).
    """

    mu: float = 0.6
    fz_min_n: float = 0.0
    sole_damping_per_s: float = 20.0
    com: TaskGains = field(default_factory=lambda: TaskGains(100.0, 20.0, 10.0))
    trunk: TaskGains = field(default_factory=lambda: TaskGains(100.0, 20.0, 1.0))
    swing: TaskGains = field(default_factory=lambda: TaskGains(400.0, 40.0, 10.0))
    hand_weight: float = 1.0
    posture: TaskGains = field(default_factory=lambda: TaskGains(20.0, 8.9, 0.05))
    reg_vdot: float = 1e-5
    reg_force: float = 1e-6
    torque_limit_scale: float = 1.0
    eps_abs: float = 1e-6
    eps_primal_inf: float = 1e-8
    max_iter: int = 1000
    com_exclude_joint: str | None = None
    null_space_joints: tuple[str, ...] = ()
    null_space_posture: TaskGains = field(default_factory=lambda: TaskGains(400.0, 40.0, 10.0))

    def __post_init__(self) -> None:
        for name in ("mu", "sole_damping_per_s", "hand_weight", "reg_vdot", "reg_force",
                     "torque_limit_scale", "eps_abs", "eps_primal_inf"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise InvalidInputError(f"WbcParams.{name}", f"must be finite and > 0, got {value}")
        if self.fz_min_n < 0:
            raise InvalidInputError("WbcParams.fz_min_n", f"must be >= 0, got {self.fz_min_n}")


@dataclass(frozen=True)
class WbcRobotConfig:
    """Robot description for the QP (robot-agnostic: frame names and arrays only).

    Attributes:
        hand_frame: frame of the impedance-controlled hand.
        contact_points: sole frame name -> (n_p, 3) contact points in that frame (m).
        trunk_frames: frames whose world orientation is held (e.g. pelvis, chest).
        q_posture: (nq,) posture reference; also gives the trunk orientation references.
        torque_limits_nm: (nv - 6,) actuated torque limits (N m).
        posture_overrides: joint name -> posture gains replacing ``WbcParams.posture`` for
            that joint (e.g. stiffer wrists).
    """

    hand_frame: str
    contact_points: Mapping[str, np.ndarray]
    trunk_frames: tuple[str, ...]
    q_posture: np.ndarray
    torque_limits_nm: np.ndarray
    posture_overrides: Mapping[str, TaskGains] = field(default_factory=dict)


@dataclass(frozen=True)
class WbcInput:
    """Inputs of one control step.

    Attributes:
        com: CoM reference (position, velocity, acceleration).
        hand: hand reference and impedance gains K (s^-2), C (s^-1) of Eq. 4.
        contacts: sole frames in contact (subset of ``WbcRobotConfig.contact_points``).
        swing: reference of each configured sole NOT in contact (6D swing task).
    """

    com: ComReference
    hand: HandReference
    contacts: tuple[str, ...]
    swing: Mapping[str, FrameReference] = field(default_factory=dict)


@dataclass(frozen=True)
class WbcResult:
    """Solution of one control step.

    Attributes:
        tau: (nv - 6,) actuated joint torques (N m), Pinocchio joint order.
        vdot: (nv,) joint accelerations (Pinocchio convention).
        contact_forces: (n_p, 3) forces on the robot at the contact points, world (N).
        contact_points: (n_p, 3) contact points, world (m).
        contact_frames: (n_p,) sole frame of each point.
        status: proxsuite status name.
        solved: True iff proxsuite reports PROXQP_SOLVED.
        iterations: proxsuite iterations.
        solve_time_s: wall time of the proxsuite update + solve call (s).
        proxsuite_time_s: proxsuite's own reported solve time (s).
        build_time_s: model evaluation + QP assembly wall time (s).
        dynamics_residual: max |H vdot + h - S^T tau - J_c^T f| (N, N m).
    """

    tau: np.ndarray
    vdot: np.ndarray
    contact_forces: np.ndarray
    contact_points: np.ndarray
    contact_frames: tuple[str, ...]
    status: str
    solved: bool
    iterations: int
    solve_time_s: float
    proxsuite_time_s: float
    build_time_s: float
    dynamics_residual: float


class WbcSolveError(SolverError):
    """The whole-body QP was not solved; ``result`` holds what proxsuite returned."""

    def __init__(self, result: WbcResult) -> None:
        self.result = result
        super().__init__(f"whole-body QP not solved: {result.status} after "
                         f"{result.iterations} iterations")


#: skew(r).reshape(9) = r @ _SKEW_MAP: the cross-product matrix by one product with +-1 / 0
#: entries (exact: every entry is +-r_k).
_SKEW_MAP = np.zeros((3, 9))
_SKEW_MAP[2, 1], _SKEW_MAP[1, 2] = -1.0, 1.0
_SKEW_MAP[2, 3], _SKEW_MAP[0, 5] = 1.0, -1.0
_SKEW_MAP[1, 6], _SKEW_MAP[0, 7] = -1.0, 1.0

_SOLVED = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED


def _skew_2d(r: np.ndarray) -> np.ndarray:
    """(k, 3) -> (3 k, 3): the k cross-product matrices stacked."""
    return (r @ _SKEW_MAP).reshape(-1, 3)


@dataclass
class _TaskLayout:
    """Row buffers of the stacked cost tasks for one set of tasks (the weights are constant)."""

    A: np.ndarray  # (m, nv) task Jacobians
    b: np.ndarray  # (m,) desired task accelerations minus drifts
    w: np.ndarray  # (m,) weights
    slices: tuple[slice, ...]  # rows of each task, in stacking order


class _ModeQP:
    """Preallocated proxsuite problem for one contact mode: the constant structure (friction
    rows, force regularisation, zero blocks) is written once; each step updates the values."""

    def __init__(self, nv: int, n_act: int, contacts: tuple[str, ...], n_points: int,
                 params: WbcParams, points_per_contact: tuple[int, ...] = ()) -> None:
        self.contacts = contacts
        self.n_f = 3 * n_points
        self.n = nv + self.n_f
        self.n_eq = 6 + 6 * len(contacts)
        n_fric = 5 * n_points
        self.n_in = n_act + n_fric
        self.P = np.zeros((self.n, self.n))
        self.g = np.zeros(self.n)
        self.A = np.zeros((self.n_eq, self.n))
        self.b = np.zeros(self.n_eq)
        self.C = np.zeros((self.n_in, self.n))
        self.lo = np.full(self.n_in, -1e20)
        self.up = np.full(self.n_in, 1e20)
        # friction pyramid + unilaterality, constant: rows [+-1, 0, -mu], [0, +-1, -mu], [0, 0, 1]
        mu = params.mu
        block = np.array([[1.0, 0.0, -mu], [-1.0, 0.0, -mu], [0.0, 1.0, -mu],
                          [0.0, -1.0, -mu], [0.0, 0.0, 1.0]])
        self.C[n_act:, nv:] = np.kron(np.eye(n_points), block)
        self.up[n_act:] = np.tile([0.0, 0.0, 0.0, 0.0, 1e20], n_points)
        self.lo[n_act:] = np.tile([-1e20, -1e20, -1e20, -1e20, params.fz_min_n], n_points)
        diag = np.arange(self.n)
        self.reg = np.where(diag < nv, params.reg_vdot, params.reg_force)
        # P = [[tasks + posture + reg_vdot, 0], [0, reg_force I]]: the force block is constant
        self.P_diag = self.P.reshape(-1)[:: self.n + 1]  # a view of P's diagonal
        self.P_diag[nv:] = self.reg[nv:]
        self.reg_vdot = self.reg[:nv].copy()
        # contact blocks: rows of A / b, of Jc and of the points, per contact (in mode order)
        counts = points_per_contact or (n_points // max(len(contacts), 1),) * len(contacts)
        self.Jc = np.zeros((self.n_f, nv))
        self.points = np.zeros((n_points, 3))
        starts = np.concatenate([[0], np.cumsum(counts)]).astype(int)
        self.blocks = tuple(
            (slice(6 + 6 * k, 12 + 6 * k), self.Jc[3 * starts[k]: 3 * starts[k + 1]].reshape(-1, 3, nv),
             self.points[starts[k]: starts[k + 1]])
            for k in range(len(contacts))
        )
        self.frames = tuple(c for c, m in zip(contacts, counts, strict=True) for _ in range(m))
        self.Jc_top_t = self.Jc[:, :6].T  # views used every step
        self.Jc_act_t = self.Jc[:, 6:].T
        self.layouts: dict[tuple, _TaskLayout] = {}
        self.qp = proxsuite.proxqp.dense.QP(self.n, self.n_eq, self.n_in)
        self.qp.settings.eps_abs = params.eps_abs
        self.qp.settings.eps_rel = 0.0
        self.qp.settings.eps_primal_inf = params.eps_primal_inf
        self.qp.settings.max_iter = params.max_iter
        self.qp.settings.compute_timings = True
        self.qp.settings.verbose = False
        self.initialised = False

    def solve(self) -> None:
        if not self.initialised:
            # cold start; warm starting before a first solve segfaults proxsuite 0.8
            self.qp.settings.initial_guess = (
                proxsuite.proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
            )
            self.qp.init(self.P, self.g, self.A, self.b, self.C, self.lo, self.up)
            self.qp.solve()
            self.qp.settings.initial_guess = (
                proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            )
            self.initialised = True
            return
        self.qp.update(self.P, self.g, self.A, self.b, self.C, self.lo, self.up)
        self.qp.solve()


class WholeBodyQP:
    """The whole-body QP over (vdot, contact forces), torques eliminated (module docstring).

    ``model``: free-flyer Pinocchio model (its ``Data`` is owned by this object).
    """

    def __init__(self, model: pin.Model, robot: WbcRobotConfig,
                 params: WbcParams | None = None) -> None:
        self.model = model
        self.data = model.createData()
        self.params = WbcParams() if params is None else params
        self.robot = robot
        nv = model.nv
        self.n_act = nv - 6
        tau_max = np.asarray(robot.torque_limits_nm, dtype=float)
        if tau_max.shape != (self.n_act,) or np.any(tau_max <= 0):
            raise InvalidInputError("WbcRobotConfig.torque_limits_nm",
                                    f"expected ({self.n_act},) positive values")
        self.tau_max = self.params.torque_limit_scale * tau_max
        q_post = np.asarray(robot.q_posture, dtype=float)
        if q_post.shape != (model.nq,):
            raise InvalidInputError("WbcRobotConfig.q_posture", f"expected ({model.nq},)")
        for name in (robot.hand_frame, *robot.contact_points, *robot.trunk_frames):
            if not model.existFrame(name):
                raise InvalidInputError("WbcRobotConfig", f"model has no frame {name!r}")
        self.contact_ids = {name: model.getFrameId(name) for name in robot.contact_points}
        self.contact_local = {name: np.asarray(p, dtype=float).reshape(-1, 3)
                              for name, p in robot.contact_points.items()}
        p = self.params
        ref_data = model.createData()
        pin.framesForwardKinematics(model, ref_data, q_post)
        self.com_task = ComTask(p.com)
        self.partial_com = (None if p.com_exclude_joint is None
                            else PartialComModel(model, p.com_exclude_joint))
        self.hand_task = HandImpedanceTask(model.getFrameId(robot.hand_frame), p.hand_weight)
        self.trunk_tasks = [
            OrientationTask(model.getFrameId(f), ref_data.oMf[model.getFrameId(f)].rotation,
                            p.trunk)
            for f in robot.trunk_frames
        ]
        self.swing_tasks = {name: FramePoseTask(fid, p.swing)
                            for name, fid in self.contact_ids.items()}
        self.posture_task = PostureTask(model, q_post, p.posture, robot.posture_overrides)
        self.null_space_task = (NullSpacePostureTask(model, self.hand_task.frame_id, p.null_space_joints,
                                                     q_post, p.null_space_posture)
                                if p.null_space_joints else None)
        self._modes: dict[tuple[str, ...], _ModeQP] = {}
        self._lower = np.tril(np.ones((nv, nv), dtype=bool), -1)  # strict lower triangle mask
        self._H = np.zeros((nv, nv))
        self._contact_set = frozenset(self.contact_ids)

    def _mode(self, contacts: tuple[str, ...]) -> _ModeQP:
        mode = self._modes.get(contacts)
        if mode is None:
            counts = tuple(len(self.contact_local[c]) for c in contacts)
            mode = _ModeQP(self.model.nv, self.n_act, contacts, sum(counts), self.params, counts)
            self._modes[contacts] = mode
        return mode

    def _validate(self, q: np.ndarray, v: np.ndarray, inp: WbcInput) -> None:
        if q.shape != (self.model.nq,) or not np.isfinite(q).all():
            raise InvalidInputError("q", f"expected finite ({self.model.nq},), got {q.shape}")
        if v.shape != (self.model.nv,) or not np.isfinite(v).all():
            raise InvalidInputError("v", f"expected finite ({self.model.nv},), got {v.shape}")
        for c in inp.contacts:
            if c not in self._contact_set:
                raise InvalidInputError("WbcInput.contacts", f"unknown contact frame {c!r}")
        for c in self.contact_ids:
            if c not in inp.contacts and c not in inp.swing:
                raise InvalidInputError("WbcInput.swing", f"no reference for free sole {c!r}")

    def _layout(self, mode: _ModeQP, rows: list[TaskRows]) -> _TaskLayout:
        """The task-row buffers of this mode for this stack of tasks, keyed by each task's row count
        and weight (a task whose weight changes gets a new layout; at most 32 kept per mode)."""
        key = tuple((len(r.b), r.weight if isinstance(r.weight, float) else np.asarray(r.weight).tobytes())
                    for r in rows)
        layout = mode.layouts.get(key)
        if layout is None:
            counts = [len(r.b) for r in rows]
            ends = np.cumsum(counts)
            slices = tuple(slice(int(e) - m, int(e)) for e, m in zip(ends, counts, strict=True))
            w = np.concatenate([np.full(len(r.b), r.weight) for r in rows])
            layout = _TaskLayout(np.zeros((int(ends[-1]), self.model.nv)), np.zeros(int(ends[-1])), w, slices)
            if len(mode.layouts) >= 32:
                mode.layouts.clear()
            mode.layouts[key] = layout
        return layout

    def _build(self, q: np.ndarray, v: np.ndarray, inp: WbcInput) -> _ModeQP:
        """Evaluate the model at (q, v) and write the QP of this step into its mode's buffers
        (``self._H``, ``self._h``: symmetric mass matrix and nonlinear effects)."""
        model, data, nv = self.model, self.data, self.model.nv
        contacts = tuple(c for c in self.contact_ids if c in inp.contacts)
        mode = self._mode(contacts)

        pin.computeAllTerms(model, data, q, v)
        # data.acom[0] = Jcom_dot v from the kinematics computeAllTerms left (its data.a is the
        # drift of vdot = 0): bitwise the values of centerOfMass(q, v, 0), without its second pass
        pin.centerOfMass(model, data, pin.KinematicLevel.ACCELERATION, True)
        pin.updateFramePlacements(model, data)
        H = self._H
        np.copyto(H, data.M)  # crba fills the upper triangle only
        np.copyto(H, data.M.T, where=self._lower)
        h = self._h = data.nle

        # contact kinematics: 6D sole Jacobians and point Jacobians (vectorised per foot), written
        # into the mode's Jc and point buffers
        A, b = mode.A, mode.b
        damping = self.params.sole_damping_per_s
        for c, (rows, Jp, points) in zip(contacts, mode.blocks, strict=True):
            fid = self.contact_ids[c]
            J6 = pin.getFrameJacobian(model, data, fid, LWA)
            drift6 = pin.getFrameClassicalAcceleration(model, data, fid, LWA).vector
            oMf = data.oMf[fid]
            r = self.contact_local[c] @ oMf.rotation.T  # (n_p, 3) lever arms, world
            # (n_p, 3, nv); one (3 n_p x 3) @ (3 x nv) product (the batched matmul's values, faster)
            np.subtract(J6[None, :3, :], (_skew_2d(r) @ J6[3:]).reshape(-1, 3, nv), out=Jp)
            np.add(r, oMf.translation, out=points)
            A[rows, :nv] = J6
            b[rows] = -drift6 - damping * (J6 @ v)

        # dynamics: unactuated rows (equality) and actuated rows (torque limits)
        A[:6, :nv] = H[:6]
        np.negative(mode.Jc_top_t, out=A[:6, nv:])
        np.negative(h[:6], out=b[:6])
        n_act = self.n_act
        C = mode.C
        C[:n_act, :nv] = H[6:]
        np.negative(mode.Jc_act_t, out=C[:n_act, nv:])
        np.subtract(-self.tau_max, h[6:], out=mode.lo[:n_act])
        np.subtract(self.tau_max, h[6:], out=mode.up[:n_act])

        # cost: stacked weighted task rows + analytic posture (identity) block + regularisation
        rows: list[TaskRows] = [
            self.com_task.rows(data, data.acom[0], inp.com) if self.partial_com is None
            else self.com_task.partial_rows(self.partial_com.evaluate(data, q, v), inp.com),
            self.hand_task.rows(model, data, v, inp.hand),
        ]
        rows.extend(t.rows(model, data, v) for t in self.trunk_tasks)
        if self.null_space_task is not None:
            rows.append(self.null_space_task.rows(model, data, q, v))
        for c, ref in inp.swing.items():
            if c not in contacts:
                rows.append(self.swing_tasks[c].rows(model, data, v, ref))
        layout = self._layout(mode, rows)
        A_t, b_t = layout.A, layout.b
        for r, sl in zip(rows, layout.slices, strict=True):
            A_t[sl] = r.A
            b_t[sl] = r.b
        Aw = A_t.T * layout.w
        P = mode.P  # off-diagonal blocks and the force diagonal never change
        np.matmul(Aw, A_t, out=P[:nv, :nv])
        g = mode.g  # g[nv:] stays 0
        np.negative(Aw @ b_t, out=g[:nv])
        posture = self.posture_task.rows(q, v)
        diag = mode.P_diag
        diag[6:nv] += posture.weight
        g[6:nv] -= posture.weight * posture.b  # weight: (nv - 6,) per joint
        diag[:nv] += mode.reg_vdot
        return mode

    def solve(self, q: np.ndarray, v: np.ndarray, inp: WbcInput) -> WbcResult:
        """Solve one control step; raises :class:`WbcSolveError` if proxsuite does not solve."""
        t0 = time.perf_counter()
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        self._validate(q, v, inp)
        mode = self._build(q, v, inp)
        t1 = time.perf_counter()

        mode.solve()
        t2 = time.perf_counter()
        nv = self.model.nv
        res = mode.qp.results
        x = np.array(res.x)
        vdot, f = x[:nv], x[nv:]
        # H vdot + h - J_c^T f: its actuated rows are tau (so S^T tau matches them exactly), its
        # unactuated rows the residual of the dynamics equality
        generalised = self._H @ vdot + self._h - mode.Jc.T @ f
        tau = generalised[6:]
        status = res.info.status
        result = WbcResult(
            tau=tau,
            vdot=vdot,
            contact_forces=f.reshape(-1, 3),
            contact_points=mode.points.copy(),
            contact_frames=mode.frames,
            status=status.name,
            solved=status == _SOLVED,
            iterations=int(res.info.iter),
            solve_time_s=t2 - t1,
            proxsuite_time_s=float(res.info.solve_time) * 1e-6,
            build_time_s=t1 - t0,
            dynamics_residual=float(np.abs(generalised[:6]).max()),
        )
        if not result.solved:
            mode.initialised = False  # next call of this mode starts cold
            raise WbcSolveError(result)
        return result
