"""Pinocchio <-> DART state conversion, checked on seeded random states against both libraries.

Every registered robot gets the same checks (mass, CoM, frame placements and velocities, J v,
kinetic energy, momentum, forward dynamics)."""

import numpy as np
import pinocchio as pin
import pytest

from ocp_preview.robots import ROBOT_NAMES, load_robot
from ocp_preview.sim.dart import DartSimulator
from ocp_preview.sim.dart_state import dart_to_pin, pin_to_dart

SEEDS = list(range(6))


@pytest.fixture(scope="module", params=ROBOT_NAMES)
def robot(request):
    return load_robot(request.param)


@pytest.fixture(scope="module")
def sim(robot):
    return DartSimulator(robot.urdf_xml, robot.model, robot.right_hand_frame)


def _random_state(robot, seed):
    rng = np.random.default_rng(seed)
    model = robot.model
    q = pin.integrate(model, robot.q_nominal, 0.5 * rng.normal(size=model.nv))
    q[:3] += rng.normal(size=3)
    return q, rng.normal(size=model.nv)


def _dart_angular_momentum(sim):
    """Angular momentum about the world origin from DART body quantities only."""
    skel = sim.skeleton
    total = np.zeros(3)
    for i in range(skel.getNumBodyNodes()):
        body = skel.getBodyNode(i)
        mass = body.getMass()
        c = np.array(body.getCOM())
        vc = np.array(body.getCOMLinearVelocity())
        tf = body.getWorldTransform()
        R = np.array(tf.rotation())
        I_com = np.array(body.getInertia().getMoment())
        omega = np.array(body.getAngularVelocity())
        total += mass * np.cross(c, vc) + R @ I_com @ R.T @ omega
    return total


def test_mass_agrees(robot, sim):
    assert sim.mass_kg == pytest.approx(robot.mass_kg, abs=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_round_trip(robot, sim, seed):
    q, v = _random_state(robot, seed)
    positions, velocities = pin_to_dart(sim.state_map, q, v)
    q2, v2 = dart_to_pin(sim.state_map, positions, velocities)
    # quaternion sign is arbitrary: compare through the configuration difference; DART's
    # rotation vector is near |theta| = pi here (base yawed by pi), where log3 loses ~1e-12
    np.testing.assert_allclose(pin.difference(robot.model, q, q2), 0.0, atol=1e-10)
    np.testing.assert_allclose(v2, v, atol=1e-12)
    sim.reset(q, v)
    q3, v3 = sim.state().q, sim.state().v
    np.testing.assert_allclose(pin.difference(robot.model, q, q3), 0.0, atol=1e-10)
    np.testing.assert_allclose(v3, v, atol=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_kinematics_and_momentum_agree(robot, sim, seed):
    model, data = robot.model, robot.model.createData()
    q, v = _random_state(robot, seed)
    sim.reset(q, v)
    pin.forwardKinematics(model, data, q, v)
    pin.updateFramePlacements(model, data)
    np.testing.assert_allclose(sim.com(), pin.centerOfMass(model, data, q, v), atol=1e-10)
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for frame in (robot.right_hand_frame, robot.right_sole_frame, robot.left_sole_frame,
                  robot.root_frame):
        fid = model.getFrameId(frame)
        oMf = sim.body_placement(frame)
        np.testing.assert_allclose(oMf.homogeneous, data.oMf[fid].homogeneous, atol=1e-10)
        lin, ang = sim.body_velocity_world(frame)
        vel = pin.getFrameVelocity(model, data, fid, lwa)
        np.testing.assert_allclose(lin, vel.linear, atol=1e-10)
        np.testing.assert_allclose(ang, vel.angular, atol=1e-10)
        # J v (translational, world-aligned) against DART's frame velocity
        pin.computeJointJacobians(model, data, q)
        J = pin.getFrameJacobian(model, data, fid, lwa)
        np.testing.assert_allclose(J[:3] @ v, lin, atol=1e-10)
    H = pin.crba(model, data, q)
    H = np.triu(H) + np.triu(H, 1).T
    kinetic = 0.5 * v @ H @ v
    assert sim.kinetic_energy() == pytest.approx(kinetic, rel=1e-10)
    # momentum about the world origin: Pinocchio's centroidal momentum transported to 0
    h_g = pin.computeCentroidalMomentum(model, data, q, v)
    com = data.com[0]
    L_origin = h_g.angular + np.cross(com, h_g.linear)
    np.testing.assert_allclose(_dart_angular_momentum(sim), L_origin, atol=1e-10)
    np.testing.assert_allclose(sim.mass_kg * np.array(sim.skeleton.getCOMLinearVelocity()),
                               h_g.linear, atol=1e-10)


@pytest.mark.parametrize("seed", SEEDS[:3])
def test_forward_dynamics_agree(robot, sim, seed):
    """Actuated joint accelerations: DART forward dynamics vs Pinocchio ABA (same torques)."""
    model, data = robot.model, robot.model.createData()
    q, v = _random_state(robot, seed)
    tau = np.random.default_rng(100 + seed).normal(size=model.nv - 6)
    sim.reset(q, v)
    skel = sim.skeleton
    forces = np.zeros(model.nv)
    forces[sim.state_map.dart_index] = tau[sim.state_map.pin_v_index - 6]
    skel.setForces(forces)
    skel.computeForwardDynamics()
    acc_dart = np.array(skel.getAccelerations())[sim.state_map.dart_index]
    acc_pin = pin.aba(model, data, q, v, np.r_[np.zeros(6), tau])[sim.state_map.pin_v_index]
    np.testing.assert_allclose(acc_dart, acc_pin, rtol=1e-8, atol=1e-8 * np.abs(acc_pin).max())
    skel.setForces(np.zeros(model.nv))


def test_simulator_input_checks_and_options(robot, sim):
    from ocp_preview.sim.dart import DartConfig

    with pytest.raises(ValueError, match="tau"):
        sim.step(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="hand_force"):
        sim.step(np.zeros(robot.model.nv - 6), np.zeros(2))
    with pytest.raises(ValueError, match="DartConfig.dt_s"):
        DartConfig(dt_s=0.0)
    joint = robot.joint_names[-1]
    assert not sim.skeleton.getJoint(joint).areLimitsEnforced()
    limited = DartSimulator(robot.urdf_xml, robot.model, robot.right_hand_frame,
                            DartConfig(enforce_joint_limits=True))
    assert limited.skeleton.getJoint(joint).areLimitsEnforced()
