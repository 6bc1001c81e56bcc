"""The linearised closed loop of the whole-body QP on the standing robot, driven by a hand force.

The QP never sees the hand force (docs/formulation.md section 3): each step it computes the
accelerations vdot_qp(q, v) of its tasks (CoM, hand impedance K, C, trunk, posture, ...) from the
state, and the force adds the contact-constrained response to J_h^T F. Around the nominal
standing posture q0 (state x = (dq, v), dq in the tangent space):

    dq' = v,   v' = A_q dq + A_v v + B F,

A_q, A_v: central finite differences of vdot_qp (the QP solved at a tight tolerance, so that the
differences are not the solver's noise); B: the constrained forward dynamics of a force at the
hand, [M  -Jc^T; Jc  0] [a; lambda] = [J_h^T F; 0] (both soles rigid, 6D). The response to a
force history is integrated (semi-implicit Euler, the simulator's step) and read through the
nonlinear model at q = q0 (+) dq: hand position, whole-body CoM, the CoM of the body without the
arm, and the ZMP from the momentum rate (contact force f = M cdd - M g - F, contact moment about
the CoM n_G = Ldot_G - (e - c) x F).

This is the model of everything the QP realises: the hand mass it leaves to the force, the body
motion its other tasks allow (the still-body model's assumption), their couplings through the
weights. Nonlinear effects (large hand excursions) and the simulator's compliant contacts are
what it leaves out.

Without the linearisation (the rigid closed loop): ``rigid_closed_loop_response`` solves the QP
every step on the standing rigid-body robot; ``rigid_walking_replay`` does it on a walk, replaying
the QP inputs recorded on it (``runs.walking.QpInputRecorder``) with the recorded contact set's
soles rigid and an inelastic impact when a sole lands; both step ``rigid_contact_dynamics``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from ocp_preview.robot import Robot
from ocp_preview.wbc.partial_com import PartialComModel, partial_com_position
from ocp_preview.wbc.qp import WbcInput, WbcParams, WholeBodyQP
from ocp_preview.wbc.tasks import ComReference, FrameReference, HandReference

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: Tangent-space step of the finite differences (rad, m, and per second).
FD_STEP = 1e-5
#: QP tolerance used for the linearisation.
FD_EPS_ABS = 1e-11
GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class ClosedLoopResponse:
    """Response (n samples, from rest) to a hand force history: ``hand_dev_m`` (n, 3) hand minus
    its start, ``com_shift_m`` (n, 3) whole-body CoM shift, ``body_com_shift_m`` (n, 3) shift of
    the CoM without the arm, ``zmp_shift_m`` (n, 2), ``ground_force_n`` (n, 3) change of the
    total contact force (N)."""

    hand_dev_m: np.ndarray
    com_shift_m: np.ndarray
    body_com_shift_m: np.ndarray
    zmp_shift_m: np.ndarray
    ground_force_n: np.ndarray


class StandingClosedLoop:
    """The linearised closed loop (module docstring) of ``robot`` standing at ``robot.q_nominal``
    under the QP ``params`` with hand gains ``k_s2``, ``c_s1``."""

    def __init__(self, robot: Robot, params: WbcParams, k_s2: float, c_s1: float) -> None:
        self.robot = robot
        model = self.model = robot.model
        self.q0 = np.array(robot.q_nominal, dtype=float)
        nv = model.nv
        data = model.createData()
        pin.framesForwardKinematics(model, data, self.q0)
        hand_id = self.hand_id = model.getFrameId(robot.hand_frame)
        self.hand_0 = data.oMf[hand_id].translation.copy()
        self.arm_root = params.com_exclude_joint or robot.arm_joints[0]
        com_ref = (pin.centerOfMass(model, data, self.q0).copy() if params.com_exclude_joint is None
                   else partial_com_position(model, self.q0, params.com_exclude_joint))
        zero3 = np.zeros(3)
        self.inp = WbcInput(com=ComReference(com_ref, zero3, zero3),
                            hand=HandReference(self.hand_0, zero3, zero3, float(k_s2), float(c_s1)),
                            contacts=tuple(robot.sole_frames))
        qp = WholeBodyQP(model, robot.wbc, replace(params, eps_abs=FD_EPS_ABS))

        def vdot(dq: np.ndarray, v: np.ndarray) -> np.ndarray:
            return qp.solve(pin.integrate(model, self.q0, dq), v, self.inp).vdot

        zero = np.zeros(nv)
        a_q = np.empty((nv, nv))
        a_v = np.empty((nv, nv))
        for i in range(nv):
            d = np.zeros(nv)
            d[i] = FD_STEP
            a_q[:, i] = (vdot(d, zero) - vdot(-d, zero)) / (2 * FD_STEP)
            a_v[:, i] = (vdot(zero, d) - vdot(zero, -d)) / (2 * FD_STEP)
        self.a_q, self.a_v = a_q, a_v
        self.b = self._force_map(data)
        self.mass_kg = float(sum(inertia.mass for inertia in model.inertias))
        self._data = model.createData()
        self.y_q, self.y_a, self.y_f = self._output_maps()

    def _force_map(self, data: pin.Data) -> np.ndarray:
        """(nv, 3) acceleration per unit hand force with both soles rigid."""
        model, q0 = self.model, self.q0
        pin.computeAllTerms(model, data, q0, np.zeros(model.nv))
        pin.updateFramePlacements(model, data)
        kkt, nc = _contact_kkt(model, data, [model.getFrameId(f) for f in self.robot.sole_frames])
        jh = pin.getFrameJacobian(model, data, self.hand_id, LWA)[:3]
        rhs = np.vstack([jh.T, np.zeros((nc, 3))])
        return np.linalg.solve(kkt, rhs)[:model.nv]

    def _outputs(self, dq: np.ndarray, a: np.ndarray, f: np.ndarray) -> np.ndarray:
        """(14,) hand (3), CoM (3), CoM without the arm (3), contact force (3), ZMP (2) at
        q0 (+) dq at rest with accelerations ``a`` and hand force ``f``."""
        model, data = self.model, self._data
        q = pin.integrate(model, self.q0, dq)
        zero = np.zeros(model.nv)
        c = pin.centerOfMass(model, data, q, zero, a).copy()
        cdd = data.acom[0]
        dh = pin.computeCentroidalMomentumTimeVariation(model, data, q, zero, a)
        pin.updateFramePlacements(model, data)
        e = data.oMf[self.hand_id].translation
        ground = self.mass_kg * (cdd + np.array([0.0, 0.0, GRAVITY_M_S2])) - f
        n_g = dh.angular - np.cross(e - c, f)
        p = np.array([c[0] - (n_g[1] + c[2] * ground[0]) / ground[2],
                      c[1] + (n_g[0] - c[2] * ground[1]) / ground[2]])
        return np.concatenate([e, c, partial_com_position(model, q, self.arm_root), ground, p])

    def _output_maps(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Linear output maps (Y_q, Y_a, Y_f) of ``_outputs`` at rest (velocity terms are second order)."""
        nv = self.model.nv
        zero = np.zeros(nv)
        zf = np.zeros(3)

        def fd(fun, n):
            cols = []
            for i in range(n):
                d = np.zeros(n)
                d[i] = FD_STEP
                cols.append((fun(d) - fun(-d)) / (2 * FD_STEP))
            return np.column_stack(cols)

        return (fd(lambda d: self._outputs(d, zero, zf), nv), fd(lambda d: self._outputs(zero, d, zf), nv),
                fd(lambda d: self._outputs(zero, zero, d), 3))

    def response(self, force_n: np.ndarray, dt_s: float) -> ClosedLoopResponse:
        """Integrate the linear loop under ``force_n`` (n, 3), one sample every ``dt_s``, from rest
        (the force of sample k acts during step k; the outputs are read after it)."""
        f = np.asarray(force_n, dtype=float)
        n, nv = f.shape[0], self.model.nv
        dq, v = np.zeros(nv), np.zeros(nv)
        dqs, accs = np.empty((n, nv)), np.empty((n, nv))
        for k in range(n):
            a = self.a_q @ dq + self.a_v @ v + self.b @ f[k]
            v = v + dt_s * a
            dq = dq + dt_s * v
            dqs[k], accs[k] = dq, a
        y = dqs @ self.y_q.T + accs @ self.y_a.T + f @ self.y_f.T
        return ClosedLoopResponse(y[:, 0:3], y[:, 3:6], y[:, 6:9], y[:, 12:14], y[:, 9:12])

    def static_compliance(self) -> np.ndarray:
        """(3, 3) static hand displacement per unit hand force (m/N): A_q dq = -B F."""
        dq = -np.linalg.solve(self.a_q, self.b)
        return self.y_q[0:3] @ dq


def _contact_kkt(model: pin.Model, data: pin.Data, sole_ids: list[int]) -> tuple[np.ndarray, int]:
    """([M  -Jc^T; Jc  0], the rows of Jc) of the soles ``sole_ids`` held rigid (6D, world-aligned),
    from ``data`` holding computeAllTerms and the frame placements."""
    jc = np.vstack([pin.getFrameJacobian(model, data, i, LWA) for i in sole_ids])
    nc = jc.shape[0]
    return np.block([[data.M, -jc.T], [jc, np.zeros((nc, nc))]]), nc


def rigid_contact_dynamics(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, tau: np.ndarray,
                           hand_force_n: np.ndarray, hand_id: int,
                           sole_ids: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Forward dynamics of the robot at (q, v) under the actuated torques ``tau`` and the world
    force ``hand_force_n`` (3,) at the origin of frame ``hand_id``, with the soles ``sole_ids`` held
    rigid (6D, world-aligned: J a + Jdot v = 0): [M  -Jc^T; Jc  0] [a; lambda] = [-h + S^T tau +
    J_h^T F; -Jdot v]. Returns a (nv,) and the sole wrenches (n_soles, 6: force N, moment N m about
    the sole frame's origin, world). Leaves ``data`` with the kinematics and frame placements at q."""
    nv = model.nv
    pin.computeAllTerms(model, data, q, v)
    pin.updateFramePlacements(model, data)
    kkt, _ = _contact_kkt(model, data, sole_ids)
    drift = np.concatenate([pin.getFrameClassicalAcceleration(model, data, i, LWA).vector for i in sole_ids])
    jh = pin.getFrameJacobian(model, data, hand_id, LWA)[:3]
    gen = -data.nle + jh.T @ hand_force_n
    gen[6:] += tau
    sol = np.linalg.solve(kkt, np.concatenate([gen, -drift]))
    return sol[:nv], sol[nv:].reshape(-1, 6)


def sole_wrench_zmp(data: pin.Data, sole_ids: list[int], wrenches: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ZMP (2,) on the ground plane z = 0 (m), total contact force (3,) (N)) of the sole wrenches
    of :func:`rigid_contact_dynamics` (``data``: frame placements of the same state)."""
    total_f = wrenches[:, :3].sum(axis=0)
    n_o = sum(np.cross(data.oMf[i].translation, w[:3]) + w[3:] for i, w in zip(sole_ids, wrenches, strict=True))
    return np.array([-n_o[1] / total_f[2], n_o[0] / total_f[2]]), total_f


def rigid_closed_loop_response(robot: Robot, params: WbcParams, k_s2: float, c_s1: float, force_n: np.ndarray,
                               dt_s: float) -> ClosedLoopResponse:
    """The same closed loop without the linearisation: the QP solved at every step from the state,
    the robot's rigid-body dynamics with both soles rigid (Pinocchio, no simulator) under its
    torques and ``force_n`` (n, 3) at the hand, semi-implicit Euler at ``dt_s``. The ZMP is read
    from the sole wrenches. It keeps what the linear loop drops: the posture-dependent hand mass,
    Jacobians and task couplings over large hand excursions."""
    model = robot.model
    data = model.createData()
    nv = model.nv
    q0 = np.array(robot.q_nominal, dtype=float)
    pin.framesForwardKinematics(model, data, q0)
    hand_id = model.getFrameId(robot.hand_frame)
    sole_ids = [model.getFrameId(f) for f in robot.sole_frames]
    arm_root = params.com_exclude_joint or robot.arm_joints[0]
    com_ref = (pin.centerOfMass(model, data, q0).copy() if params.com_exclude_joint is None
               else partial_com_position(model, q0, params.com_exclude_joint))
    zero3 = np.zeros(3)
    hand_0 = data.oMf[hand_id].translation.copy()
    inp = WbcInput(com=ComReference(com_ref, zero3, zero3),
                   hand=HandReference(hand_0, zero3, zero3, float(k_s2), float(c_s1)),
                   contacts=tuple(robot.sole_frames))
    qp = WholeBodyQP(model, robot.wbc, params)
    f = np.asarray(force_n, dtype=float)
    n = f.shape[0]
    q, v = q0.copy(), np.zeros(nv)
    rows = np.empty((n, 14))
    ref = None
    for k in range(n + 1):
        tau = qp.solve(q, v, inp).tau
        fk = f[k - 1] if k else np.zeros(3)
        a, lam = rigid_contact_dynamics(model, data, q, v, tau, fk, hand_id, sole_ids)
        zmp, total_f = sole_wrench_zmp(data, sole_ids, lam)
        row = np.concatenate([data.oMf[hand_id].translation, pin.centerOfMass(model, data, q),
                              partial_com_position(model, q, arm_root), total_f, zmp])
        if k == 0:
            ref = row
        else:
            rows[k - 1] = row - ref
        v = v + dt_s * a
        q = pin.integrate(model, q, dt_s * v)
    return ClosedLoopResponse(rows[:, 0:3], rows[:, 3:6], rows[:, 6:9], rows[:, 12:14], rows[:, 9:12])


def impact_projection(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray,
                      sole_ids: list[int]) -> np.ndarray:
    """The velocity (nv,) just after an inelastic impact at q that stops the soles ``sole_ids``
    (6D, world-aligned): the kinetic-metric projection of v onto Jc v = 0,
    [M  -Jc^T; Jc  0] [v+; Lambda] = [M v; 0] (Lambda the contact impulse)."""
    nv = model.nv
    pin.computeAllTerms(model, data, q, v)
    pin.updateFramePlacements(model, data)
    kkt, nc = _contact_kkt(model, data, sole_ids)
    sol = np.linalg.solve(kkt, np.concatenate([data.M @ v, np.zeros(nc)]))
    return sol[:nv]


@dataclass(frozen=True)
class RigidWalk:
    """A rigid replay of a walk (n steps): ``hand_m``, ``com_m`` (whole body), ``body_com_m``
    (without the arm) (n, 3) after each step (m); ``zmp_m`` (n, 2) and ``ground_force_n`` (n, 3,
    total contact force on the robot) during each step; ``impacts`` the steps whose start
    projected v (a sole joined the contact set)."""

    hand_m: np.ndarray
    com_m: np.ndarray
    body_com_m: np.ndarray
    zmp_m: np.ndarray
    ground_force_n: np.ndarray
    impacts: tuple[int, ...]


@dataclass(frozen=True)
class LandingDetection:
    """Contact-triggered landings in a rigid replay, as the walking loop lands in the simulator:
    ``planned`` sole frame -> (n,) bool, the plan has the sole on the ground at each replay step;
    ``min_points``: sole contact points (``WbcRobotConfig.contact_points``) at or below the
    ground z = 0 that make a planned sole land; ``descent_m_s``: descent speed (m/s) of the swing
    reference of a sole the record has landed and the replay not yet."""

    planned: Mapping[str, np.ndarray]
    min_points: int
    descent_m_s: float


def rigid_walking_replay(robot: Robot, params: WbcParams, q0: np.ndarray, v0: np.ndarray,
                         inputs: Sequence[WbcInput], force_n: np.ndarray, dt_s: float,
                         landing: LandingDetection | None = None) -> RigidWalk:
    """Replay recorded QP inputs on the rigid-body robot: from (q0, v0), step k solves the QP
    ``params`` on ``inputs[k]`` at the current state and integrates the rigid-contact dynamics
    (:func:`rigid_contact_dynamics`, the soles in contact rigid) under its torques and
    ``force_n[k]`` (N, at the hand), semi-implicit Euler at ``dt_s``. At the first step and
    whenever a sole joins the contact set, v is first projected by an inelastic impact
    (:func:`impact_projection`); a sole that leaves it is released. The soles in contact are
    those of ``inputs[k].contacts``, or with ``landing`` the replay's own: lift-off as recorded,
    and a planned sole lands when ``landing.min_points`` of its points reach the ground (held from
    that step, a QP contact from the next, as the simulator's contacts reach the walking loop one
    step late); the QP input then gets the replay's contact set, and the swing reference of a sole
    the record landed earlier keeps descending at ``landing.descent_m_s``."""
    model = robot.model
    data = model.createData()
    hand_id = model.getFrameId(robot.hand_frame)
    body = PartialComModel(model, params.com_exclude_joint or robot.arm_joints[0])
    qp = WholeBodyQP(model, robot.wbc, params)
    f = np.asarray(force_n, dtype=float)
    n = len(inputs)
    if f.shape != (n, 3):
        raise ValueError(f"force_n must be ({n}, 3), got {f.shape}")
    q, v = np.array(q0, dtype=float), np.array(v0, dtype=float)
    pos = np.empty((n + 1, 9))

    def positions() -> np.ndarray:  # hand, CoM, CoM without the arm from data at the current state
        return np.concatenate([data.oMf[hand_id].translation, data.com[0], body.position_velocity(data)[0]])

    zmp, ground = np.empty((n, 2)), np.empty((n, 3))
    impacts = []
    prev: set[str] = set()
    own = _OwnLandings(robot, landing, inputs[0], dt_s) if landing is not None and n else None
    for k, rec in enumerate(inputs):
        inp, held = (rec, rec.contacts) if own is None else own.step(k, rec, model, data, q)
        sole_ids = [model.getFrameId(c) for c in held]
        if k == 0 or set(held) - prev:
            v = impact_projection(model, data, q, v, sole_ids)
            impacts.append(k)
        prev = set(held)
        tau = qp.solve(q, v, inp).tau
        a, lam = rigid_contact_dynamics(model, data, q, v, tau, f[k], hand_id, sole_ids)
        zmp[k], ground[k] = sole_wrench_zmp(data, sole_ids, lam)
        pos[k] = positions()
        v = v + dt_s * a
        q = pin.integrate(model, q, dt_s * v)
    pin.centerOfMass(model, data, q, v)  # forward kinematics at (q, v) too
    pin.updateFramePlacements(model, data)
    pos[n] = positions()
    return RigidWalk(pos[1:, 0:3], pos[1:, 3:6], pos[1:, 6:9], zmp, ground, tuple(impacts))


class _OwnLandings:
    """The contact sets of a replay with contact-triggered landings (``rigid_walking_replay``)."""

    def __init__(self, robot: Robot, landing: LandingDetection, first: WbcInput, dt_s: float) -> None:
        self.frames = tuple(robot.wbc.contact_points)
        self.points = {f: np.asarray(robot.wbc.contact_points[f], dtype=float).reshape(-1, 3) for f in self.frames}
        self.landing, self.dt_s = landing, dt_s
        self.qp = set(first.contacts)  # the QP's contacts
        self.held = set(first.contacts)  # the soles held rigid
        self.joins: dict[str, int] = {}  # sole -> step it becomes a QP contact
        self.last_swing: dict[str, tuple[FrameReference, int]] = {}
        self.prev_rec: tuple[str, ...] = first.contacts

    def step(self, k: int, rec: WbcInput, model: pin.Model, data: pin.Data,
             q: np.ndarray) -> tuple[WbcInput, tuple[str, ...]]:
        """(QP input, soles held) of step k from the recorded input ``rec`` at the state q."""
        for f in self.frames:
            if f in self.qp and f not in rec.contacts and f in self.prev_rec:  # lift-off as recorded
                self.qp.discard(f)
                self.held.discard(f)
            if self.joins.get(f) == k:
                self.qp.add(f)
                del self.joins[f]
        self.prev_rec = rec.contacts
        armed = [f for f in self.frames if f not in self.held and self.landing.planned[f][k]]
        if armed:
            pin.framesForwardKinematics(model, data, q)
            for f in armed:
                oMf = data.oMf[model.getFrameId(f)]
                z = self.points[f] @ oMf.rotation[2] + oMf.translation[2]
                if int(np.sum(z <= 0.0)) >= self.landing.min_points:
                    self.held.add(f)
                    self.joins[f] = k + 1
        swing = {}
        for f in self.frames:
            if f in self.qp:
                continue
            if f in rec.swing:
                swing[f] = rec.swing[f]
                self.last_swing[f] = (rec.swing[f], k)
            else:  # the record landed it, the replay not yet: keep descending
                ref, k_ref = self.last_swing[f]
                pos = ref.placement.translation.copy()
                pos[2] -= self.landing.descent_m_s * self.dt_s * (k - k_ref)
                vel = ref.velocity.copy()
                vel[2] = -self.landing.descent_m_s
                swing[f] = FrameReference(pin.SE3(ref.placement.rotation, pos), vel, ref.acceleration)
        contacts = tuple(f for f in self.frames if f in self.qp)
        return replace(rec, contacts=contacts, swing=swing), tuple(f for f in self.frames if f in self.held)


def rigid_walking_response(robot: Robot, params: WbcParams, q0: np.ndarray, v0: np.ndarray,
                           inputs: Sequence[WbcInput], force_n: np.ndarray, dt_s: float,
                           base: RigidWalk | None = None,
                           landing: LandingDetection | None = None) -> ClosedLoopResponse:
    """The response of the rigid walking loop to ``force_n`` (n, 3): :func:`rigid_walking_replay`
    with the force minus the same replay without it (``base`` if already computed; the replay's
    own drift from the walk it was recorded on cancels), sample k after (hand, CoMs) and during
    (ZMP, ground force) step k; ``landing``: see :func:`rigid_walking_replay`."""
    bump = rigid_walking_replay(robot, params, q0, v0, inputs, force_n, dt_s, landing)
    if base is None:
        base = rigid_walking_replay(robot, params, q0, v0, inputs, np.zeros((len(inputs), 3)), dt_s, landing)
    return ClosedLoopResponse(bump.hand_m - base.hand_m, bump.com_m - base.com_m, bump.body_com_m - base.body_com_m,
                              bump.zmp_m - base.zmp_m, bump.ground_force_n - base.ground_force_n)
