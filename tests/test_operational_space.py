"""Hand operational-space terms: finite differences of J and Jd v, Me and G definitions."""

import numpy as np
import pinocchio as pin
import pytest

from ocp_preview.robots.icub import load_icub
from ocp_preview.wbc.operational_space import hand_operational_space


@pytest.fixture(scope="module")
def robot():
    return load_icub()


def _random_state(robot, seed):
    rng = np.random.default_rng(seed)
    q = pin.integrate(robot.model, robot.q_nominal, 0.3 * rng.normal(size=robot.model.nv))
    return q, rng.normal(size=robot.model.nv)


def test_me_eigenvalues_match_formulation(robot):
    data = robot.model.createData()
    v0 = np.zeros(robot.model.nv)
    fixed = hand_operational_space(robot.model, data, robot.q_nominal, v0, robot.right_hand_frame)
    eig = np.linalg.eigvalsh(fixed.Me)
    np.testing.assert_allclose(eig, [0.31, 0.32, 1.44], atol=0.006)  # docs/formulation.md section 9
    floating = hand_operational_space(robot.model, data, robot.q_nominal, v0,
                                      robot.right_hand_frame, fixed_base=False)
    eig_float = np.linalg.eigvalsh(floating.Me)
    assert abs(eig_float[2] - 1.44) > abs(eig[2] - 1.44)  # the fixed-base variant is the match


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_jacobian_and_drift_finite_differences(robot, seed):
    model, data = robot.model, robot.model.createData()
    q, v = _random_state(robot, seed)
    terms = hand_operational_space(model, data, q, v, robot.right_hand_frame)
    fdata = model.createData()
    fid = model.getFrameId(robot.right_hand_frame)

    def pos(qq):
        pin.framesForwardKinematics(model, fdata, qq)
        return fdata.oMf[fid].translation.copy()

    h = 1e-6  # central differences on the configuration manifold, error O(h^2)
    J_fd = np.column_stack([
        (pos(pin.integrate(model, q, h * e)) - pos(pin.integrate(model, q, -h * e))) / (2 * h)
        for e in np.eye(model.nv)
    ])
    np.testing.assert_allclose(terms.J, J_fd, atol=1e-8)
    np.testing.assert_allclose(terms.position, pos(q), atol=1e-14)
    np.testing.assert_allclose(terms.velocity, J_fd @ v, atol=1e-7)
    # d^2/dt^2 p(q exp(t v)) at t = 0 is Jdot v (vdot = 0); second central difference
    h2 = 1e-4
    acc_fd = (pos(pin.integrate(model, q, h2 * v)) - 2 * pos(q)
              + pos(pin.integrate(model, q, -h2 * v))) / h2**2
    np.testing.assert_allclose(terms.Jdot_v, acc_fd, atol=1e-5)


@pytest.mark.parametrize("fixed_base", [True, False])
def test_me_and_g_definitions(robot, fixed_base):
    model, data = robot.model, robot.model.createData()
    q, v = _random_state(robot, 5)
    terms = hand_operational_space(model, data, q, v, robot.right_hand_frame, fixed_base)
    # independent: H from RNEA columns, Jd from finite differences of J along v
    rdata = model.createData()
    zero = np.zeros(model.nv)
    g = pin.rnea(model, rdata, q, zero, zero)
    H = np.column_stack([pin.rnea(model, rdata, q, zero, e) - g for e in np.eye(model.nv)])
    fid = model.getFrameId(robot.right_hand_frame)

    def jac(qq):
        pin.computeJointJacobians(model, rdata, qq)
        pin.updateFramePlacements(model, rdata)
        return pin.getFrameJacobian(model, rdata, fid, pin.LOCAL_WORLD_ALIGNED)[:3].copy()

    h = 1e-6
    Jd = (jac(pin.integrate(model, q, h * v)) - jac(pin.integrate(model, q, -h * v))) / (2 * h)
    s = slice(6, model.nv) if fixed_base else slice(0, model.nv)
    J, Hs = terms.J[:, s], H[s, s]
    Me = np.linalg.inv(J @ np.linalg.solve(Hs, J.T))
    np.testing.assert_allclose(terms.Me, Me, rtol=1e-9, atol=1e-12)
    G = Jd[:, s] @ np.linalg.solve(Hs, J.T) @ Me
    np.testing.assert_allclose(terms.G, G, atol=1e-6)


def test_bad_input_names_field(robot):
    data = robot.model.createData()
    with pytest.raises(ValueError, match="frame_name"):
        hand_operational_space(robot.model, data, robot.q_nominal, np.zeros(38), "nope")
    with pytest.raises(ValueError, match="v:"):
        hand_operational_space(robot.model, data, robot.q_nominal, np.zeros(3), "r_hand")
