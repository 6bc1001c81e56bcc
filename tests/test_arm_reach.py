"""Hand reach of a planar two-link arm against its closed-form workspace, and on the iCub."""

import numpy as np
import pinocchio as pin
import pytest

from ocp_preview.errors import InvalidInputError
from ocp_preview.models.arm_reach import hand_reach_m

L1, L2 = 0.30, 0.25


def two_link(elbow_min: float) -> pin.Model:
    """Revolute z joints, links along x (lengths L1, L2), frame ``hand`` at the tip."""
    model = pin.Model()
    inertia = pin.Inertia.FromSphere(1.0, 0.01)
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "shoulder")
    model.appendBodyToJoint(j1, inertia, pin.SE3.Identity())
    j2 = model.addJoint(j1, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([L1, 0.0, 0.0])), "elbow")
    model.appendBodyToJoint(j2, inertia, pin.SE3.Identity())
    model.addFrame(pin.Frame("hand", j2, 0, pin.SE3(np.eye(3), np.array([L2, 0.0, 0.0])), pin.FrameType.OP_FRAME))
    model.lowerPositionLimit = np.array([-np.pi, elbow_min])
    model.upperPositionLimit = np.array([np.pi, np.pi - 0.1])
    return model


def tip_distance(elbow: float) -> float:
    return float(np.sqrt(L1**2 + L2**2 + 2 * L1 * L2 * np.cos(elbow)))


@pytest.mark.parametrize("elbow_min", [0.0, 0.5])
def test_radial_reach_is_the_workspace_edge(elbow_min):
    """Outward along the base-to-hand line the hand reaches the arm's full stretch (or the
    distance of the elbow's limit); inward it reaches the inner edge the elbow's upper limit sets."""
    model = two_link(elbow_min)
    q = np.array([0.3, 1.2])
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    e0 = data.oMf[model.getFrameId("hand")].translation.copy()
    radial = e0 / np.linalg.norm(e0)
    out = hand_reach_m(model, q, "hand", ("shoulder", "elbow"), radial, max_m=0.6)
    assert out == pytest.approx(tip_distance(elbow_min) - tip_distance(1.2), abs=2e-4)
    inward = hand_reach_m(model, q, "hand", ("shoulder", "elbow"), -radial, max_m=0.6)
    assert inward == pytest.approx(tip_distance(1.2) - tip_distance(np.pi - 0.1), abs=2e-4)


def test_reach_capped_and_bad_input():
    model = two_link(0.0)
    q = np.array([0.0, 1.2])
    # tangential 1 mm is reachable: the cap is returned
    assert hand_reach_m(model, q, "hand", ("shoulder", "elbow"), np.array([0.0, 1.0, 0.0]),
                        max_m=0.001, resolution_m=1e-4) == 0.001
    with pytest.raises(InvalidInputError, match="direction"):
        hand_reach_m(model, q, "hand", ("shoulder", "elbow"), np.zeros(3))
    with pytest.raises(InvalidInputError, match="hand_frame"):
        hand_reach_m(model, q, "palm", ("shoulder", "elbow"), np.array([1.0, 0, 0]))
