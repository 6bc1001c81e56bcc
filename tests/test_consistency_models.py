"""The consistency models against independent computations (no simulator): the point-of-application ZMP
against the static hand calculation, the rigid-arm ZMP against Pinocchio's centroidal momentum,
the partial CoM against finite differences, the arm null-space posture rows, and the study's
summary."""

import numpy as np
import pinocchio as pin
import pytest

from ocp_preview.models.arm_zmp import (
    arm_momentum_terms,
    constrained_hand_mass,
    constrained_inverse_hand_mass,
    zmp_force_at_point,
    zmp_rigid_body_arm,
)
from ocp_preview.models.balance import zmp
from ocp_preview.models.standing_response import predict_standing
from ocp_preview.robots import load_robot
from ocp_preview.sim.zmp import static_zmp_with_hand_force
from ocp_preview.studies.consistency import (
    fit_impedance,
    fit_impedance_acceleration,
    force_linear_limits,
    hand_force_acceleration,
    summarise,
    summarise_mode,
)
from ocp_preview.wbc.null_space import NullSpacePostureTask
from ocp_preview.wbc.operational_space import hand_operational_space
from ocp_preview.wbc.partial_com import PartialComModel, partial_com_position
from ocp_preview.wbc.tasks import TaskGains

G = 9.81
ARM = load_robot("icub").arm_joints


@pytest.fixture(scope="module")
def robot():
    return load_robot("icub")


@pytest.fixture(scope="module")
def terms(robot):
    return arm_momentum_terms(robot.model, robot.q_nominal, robot.right_hand_frame, ARM)


@pytest.mark.parametrize("force", [(0.0, 5.0, 0.0), (8.0, -3.0, -6.0), (2.0, 1.0, 9.0)])
def test_point_of_application_matches_static_hand_calculation(force):
    """Eq. A1 at rest with Fec = F is the exact static moment balance with F at the hand; with
    the hand at CoM height and F_z = 0 it is Eq. 1."""
    rng = np.random.default_rng(3)
    mass, c = 28.36, np.array([0.04, 0.003, 0.47])
    e = c + rng.uniform(-0.2, 0.2, 3)
    f = np.array(force)
    p = zmp_force_at_point(c[:2], np.zeros(2), f, e, mass, c[2])
    np.testing.assert_allclose(p, static_zmp_with_hand_force(c, e, f, mass), atol=1e-14)
    e_at_com = np.array([e[0], e[1], c[2]])
    f_xy = np.array([f[0], f[1], 0.0])
    cdd = np.array([0.3, -0.2])
    np.testing.assert_allclose(zmp_force_at_point(c[:2], cdd, f_xy, e_at_com, mass, c[2]),
                               zmp(c[:2], cdd, f_xy, mass, c[2]), atol=1e-14)


def _arm_velocity(robot, ed):
    """(nv,) joint velocity of least arm kinetic energy with hand velocity ed (KKT), and J."""
    model, q = robot.model, robot.q_nominal
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    pin.framesForwardKinematics(model, data, q)
    idx = [model.idx_vs[model.getJointId(n)] for n in ARM]
    J = pin.getFrameJacobian(model, data, model.getFrameId(robot.right_hand_frame),
                             pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
    H = pin.crba(model, data, q)
    H = np.triu(H) + np.triu(H, 1).T
    Ha, Ja = H[np.ix_(idx, idx)], J[:, idx]
    kkt = np.block([[Ha, Ja.T], [Ja, np.zeros((3, 3))]])
    v = np.zeros(model.nv)
    v[idx] = np.linalg.solve(kkt, np.r_[np.zeros(len(idx)), ed])[: len(idx)]
    return v, J


def test_arm_terms_match_centroidal_momentum(robot, terms):
    """Arm joint velocities v_a = J+ ed reproduce the hand velocity, and Pinocchio's centroidal
    momentum of the whole robot at that v equals the terms' momentum and moment about O."""
    model, q = robot.model, robot.q_nominal
    data = model.createData()
    rng = np.random.default_rng(0)
    ed = rng.standard_normal(3)
    v, J = _arm_velocity(robot, ed)  # independent J+: least arm kinetic energy
    np.testing.assert_allclose(J @ v, ed, atol=1e-12)
    h = pin.computeCentroidalMomentum(model, data, q, v)
    com = pin.centerOfMass(model, data, q)
    np.testing.assert_allclose(terms.momentum_per_hand_kg @ ed, h.linear, atol=1e-12)
    np.testing.assert_allclose(terms.moment_per_hand_kg_m @ ed, h.angular + np.cross(com, h.linear),
                               atol=1e-12)
    eps = 1e-6
    dc = (pin.centerOfMass(model, data, pin.integrate(model, q, eps * v))
          - pin.centerOfMass(model, data, pin.integrate(model, q, -eps * v))) / (2 * eps)
    np.testing.assert_allclose(terms.com_per_hand @ ed, dc, atol=1e-8)
    # the arm is 2.17 kg; its momentum per hand velocity exceeds a point mass Me (docs/whole_body.md)
    assert terms.arm_mass_kg == pytest.approx(2.168, abs=1e-3)
    assert terms.momentum_per_hand_kg[1, 1] > 2.0 * np.linalg.eigvalsh(
        hand_operational_space(model, data, q, np.zeros(model.nv), robot.right_hand_frame).Me)[0]


def test_rigid_arm_zmp_matches_newton_euler(robot, terms):
    """Eq. A2 against the exact ZMP from the rate of the whole robot's momentum (Pinocchio) for
    arm accelerations a_a = J+ edd at rest and a hand force; the model drops only M cdd_z."""
    model, q = robot.model, robot.q_nominal
    data = model.createData()
    edd = np.array([0.5, -2.0, 0.3])
    f = np.array([1.0, 4.0, -2.0])
    a, J = _arm_velocity(robot, edd)  # at v = 0 the hand acceleration is J a
    np.testing.assert_allclose(J @ a, edd, atol=1e-12)
    pin.computeCentroidalMomentumTimeVariation(model, data, q, np.zeros(model.nv), a)
    dh = data.dhg
    com = pin.centerOfMass(model, data, q)
    dl_o = dh.angular + np.cross(com, dh.linear)
    e = terms.hand_0
    mg = terms.mass_kg * G
    fz = mg - f[2] + dh.linear[2]
    exact = np.array([(mg * com[0] + e[2] * f[0] - e[0] * f[2] - dl_o[1]) / fz,
                      (mg * com[1] + e[2] * f[1] - e[1] * f[2] + dl_o[0]) / fz])
    model_p = zmp_rigid_body_arm(terms, e[None], edd[None], f[None])[0]
    np.testing.assert_allclose(model_p, exact, atol=2e-4)  # |dp_z| / (M g) ~ 3e-4
    # at rest the model is the static hand calculation
    np.testing.assert_allclose(zmp_rigid_body_arm(terms, e[None], np.zeros((1, 3)), f[None])[0],
                               static_zmp_with_hand_force(com, e, f, terms.mass_kg), atol=1e-14)


def test_partial_com_jacobian_and_drift(robot):
    model = robot.model
    rng = np.random.default_rng(1)
    q = pin.integrate(model, robot.q_nominal, 0.1 * rng.standard_normal(model.nv))
    v = rng.standard_normal(model.nv)
    pcm = PartialComModel(model, ARM[0])

    def evaluate(qq):
        data = model.createData()
        pin.computeAllTerms(model, data, qq, v)
        pin.centerOfMass(model, data, qq, v, np.zeros(model.nv))
        return pcm.evaluate(data, qq, v)

    pc = evaluate(q)
    np.testing.assert_allclose(pc.position, partial_com_position(model, q, ARM[0]), atol=1e-14)
    h = 1e-6
    basis = np.eye(model.nv)
    jac = np.column_stack([(partial_com_position(model, pin.integrate(model, q, h * basis[i]), ARM[0])
                            - partial_com_position(model, pin.integrate(model, q, -h * basis[i]),
                                                   ARM[0])) / (2 * h) for i in range(model.nv)])
    np.testing.assert_allclose(pc.jacobian, jac, atol=1e-8)
    drift = (evaluate(pin.integrate(model, q, h * v)).velocity
             - evaluate(pin.integrate(model, q, -h * v)).velocity) / (2 * h)
    np.testing.assert_allclose(pc.drift, drift, atol=1e-6)
    assert pc.subtree_mass_kg == pytest.approx(2.168, abs=1e-3)
    # the walking loop's read of (c_r, cd_r) from computeAllTerms alone
    data = model.createData()
    pin.computeAllTerms(model, data, q, v)
    c_r, cd_r = pcm.position_velocity(data)
    np.testing.assert_allclose(c_r, partial_com_position(model, q, ARM[0]), atol=1e-14)
    cd_fd = (partial_com_position(model, pin.integrate(model, q, h * v), ARM[0])
             - partial_com_position(model, pin.integrate(model, q, -h * v), ARM[0])) / (2 * h)
    np.testing.assert_allclose(cd_r, cd_fd, atol=1e-8)


def test_subtree_terms_against_the_sum_over_links(robot):
    """The vectorised subtree CoM, Jacobian and drift against the sum over the arm's links, one
    3-vector at a time, and the Jacobian against Pinocchio's jacobianSubtreeCenterOfMass."""
    model = robot.model
    rng = np.random.default_rng(2)
    q = pin.integrate(model, robot.q_nominal, 0.1 * rng.standard_normal(model.nv))
    v = rng.standard_normal(model.nv)
    data = model.createData()
    pin.computeAllTerms(model, data, q, v)
    pin.centerOfMass(model, data, q, v, np.zeros(model.nv))
    pcm = PartialComModel(model, ARM[0])
    jac, c, acc = np.zeros((3, model.nv)), np.zeros(3), np.zeros(3)
    for j, m, p in zip(pcm.joints, pcm.masses, pcm.levers, strict=True):
        oMi, vj, aj = data.oMi[j], data.v[j], data.a[j]
        Jj = pin.getJointJacobian(model, data, j, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        jac += m * (Jj[:3] - np.cross(oMi.rotation @ p, Jj[3:], axisa=0, axisb=0, axisc=0))
        v_p = vj.linear + np.cross(vj.angular, p)
        acc += m * (oMi.rotation @ (aj.linear + np.cross(aj.angular, p) + np.cross(vj.angular, v_p)))
        c += m * oMi.act(p)
    ms = pcm.subtree_mass_kg
    np.testing.assert_allclose(pcm.subtree_jacobian(data), jac / ms, rtol=0, atol=1e-13)
    ref = pin.jacobianSubtreeCenterOfMass(model, model.createData(), q, model.getJointId(ARM[0]))
    np.testing.assert_allclose(pcm.subtree_jacobian(data), ref, rtol=0, atol=1e-13)
    c_s, drift_s = pcm.subtree_com(data)
    np.testing.assert_allclose(c_s, c / ms, rtol=0, atol=1e-14)
    np.testing.assert_allclose(drift_s, acc / ms, rtol=0, atol=1e-12)


def test_null_space_posture_leaves_the_hand_free(robot):
    model = robot.model
    data = model.createData()
    q = robot.q_nominal
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    fid = model.getFrameId(robot.right_hand_frame)
    task = NullSpacePostureTask(model, fid, ARM, q, TaskGains(400.0, 40.0, 10.0))
    rows = task.rows(model, data, q, np.zeros(model.nv))
    Ja = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3, task.idx_v]
    np.testing.assert_allclose(rows.A[:, task.idx_v] @ np.linalg.pinv(Ja), 0.0, atol=1e-12)
    assert np.linalg.matrix_rank(rows.A) == len(ARM) - 3  # the elbow swivel


def test_constrained_hand_mass_is_symmetric_positive(robot):
    me = constrained_hand_mass(robot.model, robot.q_nominal, robot.right_hand_frame, robot.sole_frames)
    np.testing.assert_allclose(me, me.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(me) > 0.2)


def test_constrained_inverse_hand_mass_matches_the_mass(robot):
    """The KKT form is the inverse of constrained_hand_mass, with both soles or one."""
    model = robot.model
    data = model.createData()
    q = robot.q_nominal
    hand, soles = model.getFrameId(robot.hand_frame), [model.getFrameId(f) for f in robot.sole_frames]
    for frames, ids in ((robot.sole_frames, soles), (robot.sole_frames[:1], soles[:1])):
        w = constrained_inverse_hand_mass(model, data, q, hand, ids)
        np.testing.assert_allclose(w @ constrained_hand_mass(model, q, robot.hand_frame, frames), np.eye(3),
                                   atol=1e-9)


def test_hand_force_acceleration_sign_and_contacts(robot):
    """a_F = Me_c^-1 F: along the push (positive definite), zero without force; one sole in contact
    leaves the hand lighter (a larger acceleration) than two."""
    q = np.tile(robot.q_nominal, (3, 1))
    f = np.array([[0.0, 5.0, 0.0], [0.0, 0.0, 0.0], [0.0, 5.0, 0.0]])
    a = hand_force_acceleration(robot, q, f, np.array([[True, True], [True, True], [True, False]]))
    me = constrained_hand_mass(robot.model, robot.q_nominal, robot.hand_frame, robot.sole_frames)
    np.testing.assert_allclose(a[0], np.linalg.solve(me, f[0]), rtol=1e-9)
    assert a[0, 1] > 0 and np.all(a[1] == 0.0)
    assert a[2, 1] > a[0, 1]
    np.testing.assert_allclose(hand_force_acceleration(robot, q, f)[2], a[0], rtol=1e-12)  # default: both soles


def test_acceleration_fit_recovers_k_when_the_mass_varies():
    """A 1-D hand whose mass doubles along its excursion, m(x) = m0 + m1 x, realising
    xdd = -K x - C xd + F / m(x) exactly: the constant-mass fit (k over m0) is biased by the
    mass change, the acceleration-form fit with a_F = F / m(x(t)) recovers K and C."""
    dt, K, C, m0, m1 = 1e-3, 50.0, 2 * np.sqrt(50.0), 0.4, 12.0
    t = np.arange(0.0, 1.5, dt)
    f = np.where((t > 0.4) & (t < 0.9), 1.0 - np.cos(2 * np.pi * (t - 0.4) / 0.5), 0.0)  # 2 N peak
    x, v = np.zeros(t.size), 0.0
    a_f = np.zeros(t.size)
    xk = 0.0
    for k in range(t.size):
        a_f[k] = f[k] / (m0 + m1 * xk)
        v += dt * (-K * xk - C * v + a_f[k])
        xk += dt * v
        x[k] = xk
    assert m1 * x.max() > 0.75 * m0  # the mass changes by > 75 % along the path
    new = fit_impedance_acceleration(t, x, a_f, dt, 0.1)
    old = fit_impedance(t, x, f, dt, m0, 0.1)
    assert new["K_r_accel"] == pytest.approx(K, rel=0.01) and new["C_r_accel"] == pytest.approx(C, rel=0.03)
    assert abs(old["K_r_model_mass"] / K - 1.0) > 0.2 and abs(old["K_r"] / K - 1.0) > 0.1


def test_summary_of_variants_realised_and_linearisation():
    """Variants are summarised over the cases that carry them, the realised ratios from the
    configuration-aware fit (and the constant-mass one), the linearisation errors per case."""
    def case(K, meas, lin, rig, rigid=True):
        v = {"closed-loop": {"zmp_shift_predicted_m": lin, "hand_dev_predicted_m": 2 * lin}}
        if rigid:
            v["rigid-closed-loop"] = {"zmp_shift_predicted_m": rig, "hand_dev_predicted_m": 2 * rig}
        return {"plant": "standing", "mode": "consistent", "direction": "lateral", "bump_s": 0.5, "peak_n": 5.0,
                "K": K, "fell": False, "zmp_shift_measured_m": meas, "zmp_shift_predicted_m": lin,
                "hand_dev_measured_m": 2 * meas, "hand_dev_predicted_m": 2 * lin, "variants": v,
                "realised": {"K_r_accel": 1.05 * K, "K_r_model_mass": 1.5 * K}}
    cases = [case(20.0, 3.0, 2.0, 3.0), case(100.0, 2.0, 1.5, 2.1), case(500.0, 1.0, 1.0, 1.0, rigid=False)]
    s = summarise_mode(cases, "consistent", {"lateral": 5.0, "forward": 1.0})  # hand devs 6, 4, 2
    assert s["by_reach"]["within"]["n_cases"] == 2 and s["by_reach"]["beyond"]["n_cases"] == 1
    assert s["by_reach"]["beyond"]["rel_error_worst"] == pytest.approx(1.0 / 3.0)  # K = 20: |2 - 3| / 3
    assert "by_reach" not in summarise_mode(cases, "consistent")
    rig = s["variants"]["rigid-closed-loop"]
    assert rig["n_cases"] == 2 and s["variants"]["closed-loop"]["n_cases"] == 3
    assert rig["rel_error_worst"] == pytest.approx(0.05) and rig["hand"]["rel_error_worst"] == pytest.approx(0.05)
    assert s["realised_K_ratio_20_200"]["median"] == pytest.approx(1.05)
    assert s["realised_K_ratio_20_200"]["within_20pct"] == 2
    assert s["realised_K_ratio_20_200_constant_mass"]["within_20pct"] == 0
    lin = s["linearisation"]["zmp_shift"]
    assert lin["linear_vs_rigid"]["worst"] == pytest.approx(1.0 / 3.0)  # |2 - 3| / 3
    assert lin["linear_vs_dart"]["worst"] == pytest.approx(1.0 / 3.0)
    assert lin["rigid_vs_dart"]["median"] == pytest.approx(0.025)


def test_force_linear_limits_against_every_linear_model():
    """Measured ZMP peaks whose dZMP/dK sign flips between 5 and 10 N for one K pair: no model
    linear in the force beats the computed bound; a brute-force search over force-linear
    predictions (a per-newton response per K, sign of every K pair) reaches it exactly; the
    minimax relative error equals a fine grid search."""
    rng = np.random.default_rng(3)
    ks = (10.0, 50.0, 200.0)
    meas = {(5.0, 10.0): 4.0, (5.0, 50.0): 3.0, (5.0, 200.0): 3.5,  # (peak, K): mm
            (10.0, 10.0): 9.0, (10.0, 50.0): 5.0, (10.0, 200.0): 4.0}  # K 50 -> 200: + at 5 N, - at 10 N

    def rows(pred_per_n=None):
        return [{"plant": "standing", "direction": "lateral", "bump_s": 0.2, "peak_n": pk, "K": K, "fell": False,
                 "mode": "consistent", "zmp_shift_measured_m": m * 1e-3,
                 "zmp_shift_predicted_m": (pred_per_n[K] * pk if pred_per_n else m) * 1e-3}
                for (pk, K), m in meas.items()]
    lim = force_linear_limits(rows())
    assert (lim["sign_agreement_max"], lim["sign_pairs"]) == (3, 4)
    assert lim["sign_flips"] == [{"plant": "standing", "phase": None, "direction": "lateral", "bump_s": 0.2,
                                  "K_pair": [50.0, 200.0], "measured_sign_by_peak": {5.0: 1.0, 10.0: -1.0}}]
    best = max(summarise(rows(dict(zip(ks, rng.uniform(0.1, 1.0, 3), strict=True))))["sign_agreement"]
               for _ in range(400))
    assert best == lim["sign_agreement_max"]
    grid = []
    for K in ks:
        m5, m10 = meas[(5.0, K)], meas[(10.0, K)]
        a = np.linspace(0.0, 2.0, 200001)
        grid.append(np.min(np.maximum(np.abs(5 * a - m5) / m5, np.abs(10 * a - m10) / m10)))
    assert lim["rel_error_worst_min"] == pytest.approx(max(grid), abs=1e-4)
    assert lim["rel_error_worst_case"]["K"] == 200.0  # 3.5 mm at 5 N, 4 mm at 10 N: 3 / 11 at best


def test_prediction_rigid_hand_limit_and_summary(terms):
    """A very stiff hand transmits F: the serial shift tends to z F / (M g); the rigid-arm one to
    the static moment e_z F / (M g). The summary counts dZMP/dK sign pairs."""
    t = np.arange(0.0, 1.5, 1e-3)
    f = np.zeros((t.size, 3))
    f[:, 1] = 5.0 * np.clip(t - 0.2, 0.0, 1.0)  # slow ramp: quasi-static
    me = np.diag([0.3, 0.3, 1.4])
    z = terms.com_0[2]
    serial = predict_standing(1e5, 2 * np.sqrt(1e5), f, 1e-3, me, terms, z, "serial")
    rigid = predict_standing(1e5, 2 * np.sqrt(1e5), f, 1e-3, me, terms, z, "rigid-arm")
    mg = terms.mass_kg * G
    assert serial.zmp_shift_m[-1, 1] == pytest.approx(z * 5.0 / mg, rel=1e-3)
    assert rigid.zmp_shift_m[-1, 1] == pytest.approx(terms.hand_0[2] * 5.0 / mg, rel=1e-2)
    cases = [{"plant": "standing", "direction": "lateral", "bump_s": 0.5, "peak_n": 5.0, "K": K,
              "zmp_shift_measured_m": m, "zmp_shift_predicted_m": p}
             for K, m, p in ((10, 3.0, 2.0), (50, 2.0, 2.5), (500, 1.0, 1.0))]
    s = summarise(cases)
    assert (s["sign_agreement"], s["sign_pairs"]) == (1, 2)
    assert s["rel_error_worst"] == pytest.approx(1.0 / 3.0)  # |2 - 3| / 3


@pytest.fixture(scope="module")
def closed_loop(robot):
    from ocp_preview.runs.modes import qp_params
    from ocp_preview.sim.qp_closed_loop import StandingClosedLoop

    return StandingClosedLoop(robot, qp_params("consistent", robot.arm_joints), 50.0, 2 * np.sqrt(50.0))


def test_closed_loop_force_map_and_static_compliance(robot, closed_loop):
    """The force enters through the contact-constrained dynamics: the hand acceleration per unit
    force is the inverse of the constrained hand mass (computed independently by arm_zmp); the QP's
    hand task then realises the commanded static stiffness: displacement = Me^-1 F / K (to 1 %)."""
    model, q = robot.model, robot.q_nominal
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    jh = pin.getFrameJacobian(model, data, model.getFrameId(robot.hand_frame), pin.LOCAL_WORLD_ALIGNED)[:3]
    me = constrained_hand_mass(model, q, robot.hand_frame, robot.sole_frames)
    np.testing.assert_allclose(jh @ closed_loop.b, np.linalg.inv(me), rtol=1e-6, atol=1e-8)
    ideal = np.linalg.inv(me) / 50.0  # the weighted posture and null-space tasks add the rest (measured 0.3 %)
    assert np.linalg.norm(closed_loop.static_compliance() - ideal) < 0.01 * np.linalg.norm(ideal)


def test_closed_loop_response_ends_static(closed_loop):
    """Under a slow ramp held constant, the response settles at the static compliance, the ground
    takes the push back, and the ZMP read from the momentum rate is the static balance of the CoM
    shift and the moment of the force at the hand, dc_y + e_z F / (M g)."""
    n = 3000
    f = np.zeros((n, 3))
    f[:, 1] = 5.0 * np.clip(np.arange(n) / 1000.0, 0.0, 1.0)
    r = closed_loop.response(f, 1e-3)
    np.testing.assert_allclose(r.hand_dev_m[-1], closed_loop.static_compliance() @ f[-1], rtol=2e-2, atol=1e-5)
    assert np.abs(r.ground_force_n[-1, 1] + 5.0) < 0.05  # the ground takes the push back
    static = r.com_shift_m[-1, 1] + closed_loop.hand_0[2] * 5.0 / (closed_loop.mass_kg * G)
    assert r.zmp_shift_m[-1, 1] == pytest.approx(static, rel=1e-2)
    assert np.all(np.isfinite(r.body_com_shift_m))
