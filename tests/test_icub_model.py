"""iCub model: sanitation, frames, nominal posture against docs/formulation.md section 9."""

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from ocp_preview.robots.icub import load_icub
from ocp_preview.robots.icub.urdf import MIN_INERTIA_KGM2, MIN_MASS_KG, icub_urdf_path, sanitised_icub_urdf


@pytest.fixture(scope="module")
def robot():
    return load_icub()


def test_dimensions_and_mass(robot):
    assert robot.model.nq == 39 and robot.model.nv == 38
    assert len(robot.joint_names) == 32
    # original masses (from the raw URDF, parsed independently) + 17 tiny masses
    raw = ET.parse(icub_urdf_path()).getroot()
    masses = [float(link.find("inertial/mass").get("value")) for link in raw.findall("link")]
    n_massless = sum(m <= 0 for m in masses)
    assert n_massless == 17
    assert robot.mass_kg == pytest.approx(sum(masses) + n_massless * MIN_MASS_KG, abs=1e-9)
    assert robot.mass_kg == pytest.approx(28.364, abs=1e-3)  # docs/whole_body.md


def test_sanitation_counts():
    urdf = sanitised_icub_urdf()
    assert len(urdf.massless_links) == 17 and len(urdf.zero_inertia_links) == 14
    assert {"root_link", "head", "r_upper_leg", "r_hip_2"} <= set(urdf.zero_inertia_links)


def test_sanitised_urdf(robot):
    root = ET.fromstring(robot.urdf_xml)
    assert not root.findall(".//visual")
    assert not root.findall(".//dynamics")
    for link in root.findall("link"):
        assert float(link.find("inertial/mass").get("value")) > 0
        inertia = link.find("inertial/inertia")
        diag = [float(inertia.get(k)) for k in ("ixx", "iyy", "izz")]
        assert min(diag) > 0 and max(diag) >= MIN_INERTIA_KGM2
        cols = link.findall("collision")
        if link.get("name") in ("r_sole", "l_sole"):
            assert len(cols) == 4
            for col in cols:
                assert col.find("geometry/sphere") is not None
        else:
            assert not cols


def test_torque_limits_from_urdf(robot):
    raw = ET.parse(icub_urdf_path()).getroot()
    effort = {j.get("name"): float(j.find("limit").get("effort"))
              for j in raw.findall("joint") if j.get("type") == "revolute"}
    for name, tau_max in zip(robot.joint_names, robot.torque_limits_nm, strict=True):
        assert tau_max == effort[name]


def test_nominal_geometry(robot):
    model, data, q = robot.model, robot.model.createData(), robot.q_nominal
    pin.framesForwardKinematics(model, data, q)
    r_sole = data.oMf[model.getFrameId(robot.right_sole_frame)]
    l_sole = data.oMf[model.getFrameId(robot.left_sole_frame)]
    for sole, y in ((r_sole, -0.068), (l_sole, 0.068)):
        np.testing.assert_allclose(sole.translation, [0.0, y, 0.0], atol=1e-6)
        np.testing.assert_allclose(sole.rotation, np.eye(3), atol=1e-6)  # flat, x forward
    com = pin.centerOfMass(model, data, q)
    np.testing.assert_allclose(com, [0.040, 0.003, 0.470], atol=1e-4)
    hand = data.oMf[model.getFrameId(robot.right_hand_frame)].translation
    np.testing.assert_allclose(hand, [0.207, -0.086, 0.578], atol=1e-4)
    # CoM above the support polygon (both sole rectangles)
    assert -0.030 < com[0] < 0.086 and abs(com[1]) < 0.068
    # base yawed by pi: the root x axis points backward in the world
    root = data.oMf[model.getFrameId(robot.root_frame)]
    assert root.rotation[0, 0] < -0.99
    # knees bent, joint limits respected
    for knee in ("l_knee", "r_knee"):
        assert q[model.idx_qs[model.getJointId(knee)]] < -0.3
    assert np.all(q[7:] >= model.lowerPositionLimit[7:])
    assert np.all(q[7:] <= model.upperPositionLimit[7:])


def test_nominal_is_read_only(robot):
    with pytest.raises(ValueError):
        robot.q_nominal[0] = 1.0
