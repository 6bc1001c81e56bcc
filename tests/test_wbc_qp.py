"""Whole-body QP: constraints hold at the solution on seeded random states (checked with
independent Pinocchio computations: RNEA, frames added at the contact points)."""

import numpy as np
import pinocchio as pin
import pytest

from ocp_preview.errors import InvalidInputError
from ocp_preview.robots.icub import load_icub
from ocp_preview.wbc.qp import WbcInput, WbcParams, WbcRobotConfig, WbcSolveError, WholeBodyQP
from ocp_preview.wbc.tasks import ComReference, FrameReference, HandReference


@pytest.fixture(scope="module")
def robot():
    return load_icub()


def _config(robot):
    return WbcRobotConfig(
        hand_frame=robot.right_hand_frame,
        contact_points={robot.right_sole_frame: robot.sole_corners_local,
                        robot.left_sole_frame: robot.sole_corners_local},
        trunk_frames=(robot.root_frame, "chest"),
        q_posture=robot.q_nominal,
        torque_limits_nm=robot.torque_limits_nm,
    )


def _model_with_point_frames(robot):
    """Copy of the model with one OP frame per sole contact point."""
    model = pin.Model(robot.model)
    names = []
    for sole in (robot.right_sole_frame, robot.left_sole_frame):
        sole_frame = model.frames[model.getFrameId(sole)]
        for i, p in enumerate(robot.sole_corners_local):
            placement = sole_frame.placement * pin.SE3(np.eye(3), p)
            name = f"{sole}_pt{i}"
            model.addFrame(pin.Frame(name, sole_frame.parentJoint, model.getFrameId(sole),
                                     placement, pin.FrameType.OP_FRAME))
            names.append(name)
    return model, names


def _random_input(robot, rng, q, contacts):
    model, data = robot.model, robot.model.createData()
    pin.framesForwardKinematics(model, data, q)
    com = pin.centerOfMass(model, data, q)
    hand = data.oMf[model.getFrameId(robot.right_hand_frame)].translation
    swing = {}
    for sole in (robot.right_sole_frame, robot.left_sole_frame):
        if sole not in contacts:
            oMf = data.oMf[model.getFrameId(sole)]
            target = pin.SE3(oMf.rotation, oMf.translation + np.array([0.0, 0.0, 0.02]))
            swing[sole] = FrameReference(target, 0.1 * rng.normal(size=6), rng.normal(size=6))
    K = float(rng.uniform(20, 500))
    return WbcInput(
        com=ComReference(com + 0.01 * rng.normal(size=3), 0.05 * rng.normal(size=3),
                         0.2 * rng.normal(size=3)),
        hand=HandReference(hand + 0.03 * rng.normal(size=3), 0.1 * rng.normal(size=3),
                           rng.normal(size=3), K, 2 * np.sqrt(K)),
        contacts=contacts,
        swing=swing,
    )


def _random_state(robot, rng):
    q = pin.integrate(robot.model, robot.q_nominal, 0.02 * rng.normal(size=robot.model.nv))
    return q, 0.1 * rng.normal(size=robot.model.nv)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("mode", ["double", "right", "left"])
def test_constraints_hold_at_solution(robot, seed, mode):
    rng = np.random.default_rng(seed)
    params = WbcParams()
    wbc = WholeBodyQP(robot.model, _config(robot), params)
    contacts = {"double": (robot.right_sole_frame, robot.left_sole_frame),
                "right": (robot.right_sole_frame,), "left": (robot.left_sole_frame,)}[mode]
    q, v = _random_state(robot, rng)
    result = wbc.solve(q, v, _random_input(robot, rng, q, contacts))
    assert result.solved and result.status == "PROXQP_SOLVED"
    n_points = 4 * len(contacts)
    assert result.contact_forces.shape == (n_points, 3)

    # dynamics: RNEA(q, v, vdot) = S^T tau + sum_i J_i^T f_i with point Jacobians from frames
    model, names = _model_with_point_frames(robot)
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    rhs = np.zeros(model.nv)
    rhs[6:] = result.tau
    used = [n for n in names if n.rsplit("_pt", 1)[0] in contacts]
    for name, f, p in zip(used, result.contact_forces, result.contact_points, strict=True):
        fid = model.getFrameId(name)
        np.testing.assert_allclose(data.oMf[fid].translation, p, atol=1e-12)
        J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        rhs += J.T @ f
    lhs = pin.rnea(model, data, q, v, result.vdot)
    np.testing.assert_allclose(lhs, rhs, atol=1e-5 * max(1.0, np.abs(lhs).max()))

    # friction pyramid, unilaterality, torque limits (solver tolerance eps_abs = 1e-6)
    f = result.contact_forces
    tol = 1e-5
    assert np.all(f[:, 2] >= params.fz_min_n - tol)
    assert np.all(np.abs(f[:, 0]) <= params.mu * f[:, 2] + tol)
    assert np.all(np.abs(f[:, 1]) <= params.mu * f[:, 2] + tol)
    assert np.all(np.abs(result.tau) <= robot.torque_limits_nm + tol)

    # contact soles: classical acceleration = -D * velocity (6D, world-aligned)
    pin.forwardKinematics(model, data, q, v, result.vdot)
    pin.updateFramePlacements(model, data)
    for sole in contacts:
        fid = model.getFrameId(sole)
        acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        vel = pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(acc.vector, -params.sole_damping_per_s * vel.vector,
                                   atol=1e-5)


def test_torque_limits_active(robot):
    """Tight limits become active and are respected."""
    rng = np.random.default_rng(7)
    params = WbcParams(torque_limit_scale=0.3)
    wbc = WholeBodyQP(robot.model, _config(robot), params)
    q, v = _random_state(robot, rng)
    contacts = (robot.right_sole_frame,)
    result = wbc.solve(q, v, _random_input(robot, rng, q, contacts))
    bound = 0.3 * robot.torque_limits_nm
    assert np.all(np.abs(result.tau) <= bound + 1e-5)
    assert np.any(np.abs(result.tau) >= bound - 1e-4)  # at least one limit active


def test_failure_is_reported(robot):
    """A solver that stops early (iteration limit 1, tight limits) is raised, not swallowed.

    (The QP itself is always feasible: with tiny torques the robot can still fall.)"""
    rng = np.random.default_rng(3)
    params = WbcParams(torque_limit_scale=0.05, max_iter=1)
    wbc = WholeBodyQP(robot.model, _config(robot), params)
    q, v = _random_state(robot, rng)
    contacts = (robot.right_sole_frame, robot.left_sole_frame)
    with pytest.raises(WbcSolveError) as info:
        wbc.solve(q, v, _random_input(robot, rng, q, contacts))
    assert not info.value.result.solved
    assert info.value.result.status == "PROXQP_MAX_ITER_REACHED"


def test_bad_inputs_name_the_field(robot):
    wbc = WholeBodyQP(robot.model, _config(robot))
    rng = np.random.default_rng(0)
    q, v = _random_state(robot, rng)
    inp = _random_input(robot, rng, q, (robot.right_sole_frame,))
    with pytest.raises(InvalidInputError, match="WbcInput.swing"):
        wbc.solve(q, v, WbcInput(com=inp.com, hand=inp.hand, contacts=inp.contacts))
    with pytest.raises(InvalidInputError, match="WbcInput.contacts"):
        wbc.solve(q, v, WbcInput(com=inp.com, hand=inp.hand, contacts=("r_hand",)))
    with pytest.raises(InvalidInputError, match="ComReference.position"):
        ComReference(np.zeros(2), np.zeros(3), np.zeros(3))


def test_only_sim_dart_imports_dartpy():
    """Architecture rule: the controller never imports the simulator."""
    import subprocess
    import sys
    from pathlib import Path

    package = Path(__file__).resolve().parents[1] / "ocp_preview"
    offenders = [p.relative_to(package).as_posix() for p in package.rglob("*.py")
                 if "import dartpy" in p.read_text()]
    offenders.remove("sim/dart.py")
    assert offenders == []
    code = ("import sys, ocp_preview.wbc.qp, ocp_preview.wbc.tasks, "
            "ocp_preview.wbc.operational_space; assert 'dartpy' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
