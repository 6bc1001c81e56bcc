"""The rigid walking closed loop (``sim.qp_closed_loop.rigid_walking_*``): the QP inputs recorded on a
DART walk replayed on the rigid-body robot. Its step against Pinocchio's constrained dynamics, its
impact against Pinocchio's impulse dynamics, the recorder against a walk without it, and the
replay against DART (short walks in the first double support)."""

from dataclasses import fields, replace

import numpy as np
import pinocchio as pin
import pytest

from ocp_preview.robots import load_robot
from ocp_preview.runs.walking import QpInputRecorder, WalkLog
from ocp_preview.scenario.scenario import ForceEvent
from ocp_preview.sim.dart import DartSimulator
from ocp_preview.sim.qp_closed_loop import (
    LandingDetection,
    impact_projection,
    rigid_contact_dynamics,
    rigid_walking_replay,
    rigid_walking_response,
)
from ocp_preview.studies import consistency_walking as cw
from ocp_preview.studies.consistency import qp_params
from ocp_preview.wbc.partial_com import partial_com_position
from ocp_preview.wbc.qp import WbcInput
from ocp_preview.wbc.tasks import ComReference, FrameReference, HandReference

K = 50.0
DURATION_S = 0.5
BUMP = ForceEvent(0.44, 0.08, (0.0, 10.0, 0.0))  # in the first double support (0.4-0.6 s)
START = 350  # replay start (step): REPLAY_LEAD_S before the bump
PLAIN_S = 0.15  # the walk without the recorder, against the recorded walk's first steps
#: fields of a walk log that are wall times, not results
TIMINGS = {"qp_build_s", "qp_solve_s", "sim_step_s", "step_wall_s", "preview_solve_s", "wall_time_s",
           "solve_time_s", "rescue_time_s"}


@pytest.fixture(scope="module")
def robot():
    return load_robot("icub")


@pytest.fixture(scope="module")
def walks(robot):
    """Baseline (recorded) and bump walks of the consistent QP, C = 2 sqrt(K)."""
    sim = DartSimulator(robot.urdf_xml, robot.model, robot.hand_frame)
    sc = cw.walking_scenario("icub")
    params = qp_params("consistent", robot.arm_joints)
    rec = QpInputRecorder()
    base = cw.run_walk(robot, sim, sc, K, 2 * np.sqrt(K), params, DURATION_S, recorder=rec)
    bump = cw.run_walk(robot, sim, sc.with_changes(force_events=(BUMP,)), K, 2 * np.sqrt(K), params, DURATION_S)
    plain = cw.run_walk(robot, sim, sc, K, 2 * np.sqrt(K), params, PLAIN_S)
    assert not (base.fell or bump.fell or plain.fell)
    return {"base": base, "bump": bump, "plain": plain, "record": rec.build(), "params": params, "sim": sim}


def _sole_constraints(model, sole_ids):
    cms = [pin.RigidConstraintModel(pin.ContactType.CONTACT_6D, model, model.frames[i].parentJoint,
                                    model.frames[i].placement, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
           for i in sole_ids]
    return pin.StdVec_RigidConstraintModel(cms), pin.StdVec_RigidConstraintData([c.createData() for c in cms])


def test_step_and_impact_match_pinocchio(robot, rng):
    """One rigid-contact step against ``pin.constraintDynamics`` (hand force folded into the
    generalised force), the impact against ``pin.impulseDynamics`` (restitution 0)."""
    model = robot.model
    data = model.createData()
    hand_id = model.getFrameId(robot.hand_frame)
    sole_ids = [model.getFrameId(f) for f in robot.sole_frames]
    q = pin.integrate(model, np.array(robot.q_nominal), 0.02 * rng.normal(size=model.nv))
    v_free = 0.1 * rng.normal(size=model.nv)
    cms, cds = _sole_constraints(model, sole_ids)
    settings = pin.ProximalSettings(1e-14, 1e-12, 1)
    ref = model.createData()
    pin.initConstraintDynamics(model, ref, cms, cds)
    v_ref = pin.impulseDynamics(model, ref, q, v_free, cms, cds, 0.0, settings).copy()
    v = impact_projection(model, data, q, v_free, sole_ids)
    np.testing.assert_allclose(v, v_ref, atol=1e-9)
    tau, force = 5.0 * rng.normal(size=model.nv - 6), np.array([3.0, -2.0, 4.0])
    a, wrenches = rigid_contact_dynamics(model, data, q, v, tau, force, hand_id, sole_ids)
    pin.computeJointJacobians(model, ref, q)
    pin.updateFramePlacements(model, ref)
    gen = pin.getFrameJacobian(model, ref, hand_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3].T @ force
    gen[6:] += tau
    a_ref = pin.constraintDynamics(model, ref, q, v, gen, cms, cds, settings)
    np.testing.assert_allclose(a, a_ref, rtol=1e-9, atol=1e-6 * np.abs(a_ref).max())
    np.testing.assert_allclose(wrenches.reshape(-1), ref.lambda_c, rtol=1e-7, atol=1e-7)


def test_contact_switch_projects_v(robot):
    """A sole joining the contact set starts its step with an impact; the replay stands on the
    soles in contact (total normal force ~ M g)."""
    model, params = robot.model, qp_params("consistent", robot.arm_joints)
    data = model.createData()
    q0 = np.array(robot.q_nominal)
    pin.framesForwardKinematics(model, data, q0)
    hand = data.oMf[model.getFrameId(robot.hand_frame)].translation.copy()
    com = partial_com_position(model, q0, params.com_exclude_joint)  # what the consistent QP tracks
    left = data.oMf[model.getFrameId(robot.left_sole_frame)]
    zero3 = np.zeros(3)
    lift = FrameReference(pin.SE3(left.rotation, left.translation + [0.0, 0.0, 0.002]), np.zeros(6), np.zeros(6))
    single = WbcInput(ComReference(com, zero3, zero3), HandReference(hand, zero3, zero3, K, 2 * np.sqrt(K)),
                      (robot.right_sole_frame,), {robot.left_sole_frame: lift})
    both = replace(single, contacts=tuple(robot.sole_frames), swing={})
    inputs = [single] * 30 + [both] * 30
    walk = rigid_walking_replay(robot, params, q0, np.zeros(model.nv), inputs, np.zeros((60, 3)), 1e-3)
    assert walk.impacts == (0, 30)
    assert np.all(np.isfinite(walk.zmp_m))
    np.testing.assert_allclose(walk.ground_force_n[:, 2], robot.mass_kg * 9.81, rtol=0.1)


def test_contact_triggered_landing(robot):
    """With ``LandingDetection`` the replay lands a planned sole when it reaches the ground, not
    when the record does: never without the plan, later than a record that lands it in the air,
    and a record that never lands it is overridden."""
    model, params = robot.model, qp_params("consistent", robot.arm_joints)
    data = model.createData()
    q0 = np.array(robot.q_nominal)
    pin.framesForwardKinematics(model, data, q0)
    hand = data.oMf[model.getFrameId(robot.hand_frame)].translation.copy()
    com = partial_com_position(model, q0, params.com_exclude_joint)
    left = data.oMf[model.getFrameId(robot.left_sole_frame)]
    zero3 = np.zeros(3)

    def swing(dz):
        return {robot.left_sole_frame: FrameReference(pin.SE3(left.rotation, left.translation + [0.0, 0.0, dz]),
                                                      np.zeros(6), np.zeros(6))}

    single = WbcInput(ComReference(com, zero3, zero3), HandReference(hand, zero3, zero3, K, 2 * np.sqrt(K)),
                      (robot.right_sole_frame,), swing(0.002))
    down = replace(single, swing=swing(-0.003))
    both = replace(single, contacts=tuple(robot.sole_frames), swing={})
    n = 80
    never = [single] * 25 + [down] * (n - 25)  # the record never lands the left sole
    early = [single] * 25 + [both] * (n - 25)  # the record lands it while it is still up
    plan = {robot.right_sole_frame: np.ones(n, bool), robot.left_sole_frame: np.arange(n) >= 25}
    landing = LandingDetection(plan, 2, 0.05)
    zero = np.zeros((n, 3))
    run = lambda inputs, detect: rigid_walking_replay(robot, params, q0, np.zeros(model.nv), inputs, zero,  # noqa: E731
                                                      1e-3, detect)
    assert run(never, None).impacts == (0,)
    j = run(never, landing).impacts
    assert len(j) == 2 and 25 < j[1] < n
    assert run(early, None).impacts == (0, 25)
    late = run(early, landing).impacts
    assert len(late) == 2 and late[1] > 25
    unplanned = LandingDetection({**plan, robot.left_sole_frame: np.zeros(n, bool)}, 2, 0.05)
    assert run(never, unplanned).impacts == (0,)


def test_recorder_changes_nothing(walks):
    """The log of a recorded walk is bitwise the log of the same walk without the recorder (over
    the shorter walk); the record holds the state each QP read and its contact set."""
    base, plain, rec = walks["base"], walks["plain"], walks["record"]
    pairs = [(f.name, getattr(base, f.name), getattr(plain, f.name)) for f in fields(WalkLog)
             if f.name not in TIMINGS | {"control", "fell", "fall_reason"}]
    pairs += [(f"control.{g.name}", getattr(base.control, g.name), getattr(plain.control, g.name))
              for g in fields(base.control) if g.name not in TIMINGS | {"controller"}]
    for name, a, b in pairs:  # the recorded walk is longer: its first rows
        np.testing.assert_array_equal(a[:len(b)], b, err_msg=name)
    n = len(base.t_s)
    assert len(rec.inputs) == n and rec.q.shape == (n, base.q.shape[1])
    np.testing.assert_array_equal(rec.q[1:], base.q[:-1])
    np.testing.assert_allclose(rec.t_s, base.t_s - 1e-3, atol=1e-12)
    assert all(len(inp.contacts) == int(c.sum()) for inp, c in zip(rec.inputs, base.qp_contacts, strict=True))


def test_rigid_replay_follows_dart(robot, walks):
    """Without the bump the rigid replay of the recorded inputs stays on the DART walk (sub-mm)."""
    base, rec = walks["base"], walks["record"]
    n = len(base.t_s)
    walk = rigid_walking_replay(robot, walks["params"], rec.q[START], rec.v[START], rec.inputs[START:n],
                                np.zeros((n - START, 3)), 1e-3)
    assert np.abs(walk.com_m - base.com[START:]).max() < 1e-4
    assert np.abs(walk.hand_m - cw.hand_positions(robot, base.q[START:])).max() < 1e-4


def test_rigid_response_no_bump_linear_and_dart(robot, walks):
    """No force: both replays identical (zero response); a tiny force: the response is linear in
    it; the bump: the rigid prediction follows the DART bump minus baseline (ZMP, hand)."""
    base, bump, rec, params = walks["base"], walks["bump"], walks["record"], walks["params"]
    n = len(base.t_s)
    inputs, q0, v0 = rec.inputs[START:n], rec.q[START], rec.v[START]
    m = n - START
    still = rigid_walking_replay(robot, params, q0, v0, inputs, np.zeros((m, 3)), 1e-3)
    zero = rigid_walking_response(robot, params, q0, v0, inputs, np.zeros((m, 3)), 1e-3)
    assert not np.any(zero.zmp_shift_m) and not np.any(zero.hand_dev_m)
    f = np.zeros((m, 3))
    f[20:, 1] = 0.02  # the ZMP's second-order term is ~2 % of its response per 0.5 N (measured)
    full = rigid_walking_response(robot, params, q0, v0, inputs, f, 1e-3, still)
    half = rigid_walking_response(robot, params, q0, v0, inputs, f / 2, 1e-3, still)
    for a, b in ((full.hand_dev_m, half.hand_dev_m), (full.zmp_shift_m, half.zmp_shift_m)):
        assert np.abs(a[:, 1]).max() > 0
        np.testing.assert_allclose(b[:, 1], a[:, 1] / 2, atol=0.01 * np.abs(a[:, 1]).max())
    t0 = BUMP.t_center_s - BUMP.duration_s / 2
    diff = cw.walking_difference(robot, bump, base, t0, 1e-3)
    r = rigid_walking_response(robot, params, q0, v0, inputs, diff.hand_force_n[START:], 1e-3, still)
    sel = diff.window[START:]
    dart_hand = diff.hand_m[START:][sel, 1]
    assert np.abs(dart_hand).max() > 5e-3
    assert np.abs(r.hand_dev_m[sel, 1] - dart_hand).max() < 0.01 * np.abs(dart_hand).max()
    peaks = cw.rigid_walking_variant(robot, params, rec, diff, t0, 1, 1e-3, {(START, n): still}, base)
    meas = cw.measure_walking(diff, 1)
    assert peaks["replay_start_s"] == pytest.approx(t0 - cw.REPLAY_LEAD_S)
    assert peaks["replay_drift_com_m"] < 1e-4 and peaks["replay_drift_zmp_m"] < 1e-3
    for key in ("zmp_shift", "hand_dev", "com_dev"):
        assert peaks[f"{key}_predicted_m"] == pytest.approx(meas[f"{key}_measured_m"], rel=0.02), key
