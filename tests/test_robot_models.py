"""Every registered robot gets the same model checks: sanitation against the raw URDF, torque
limits, nominal posture (soles flat on z = 0 at the planned places, CoM over the support polygon,
joint limits), the derived geometry, and the registry's errors."""

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from ocp_preview.errors import InvalidInputError
from ocp_preview.robot import arm_length_m, make_robot
from ocp_preview.robots import ROBOT_NAMES, load_robot
from ocp_preview.scenario.scenario import Scenario, footsteps, sole_corners_world, support_margin, support_polygon
from ocp_preview.scenario.swing import foot_reference

MIN_MASS_KG = 1e-3  # what sanitise_urdf gives a massless link (both robots use the default)


@pytest.fixture(scope="module", params=ROBOT_NAMES)
def robot(request):
    return load_robot(request.param)


def _raw_urdf(robot):
    return ET.parse(robot.visual_urdf).getroot()


def test_registry():
    assert ROBOT_NAMES[:2] == ("icub", "talos")
    with pytest.raises(InvalidInputError, match="--robot: unknown robot 'nao'"):
        load_robot("nao")


def test_mass_against_raw_urdf(robot):
    raw = _raw_urdf(robot)
    masses = [float(link.find("inertial/mass").get("value")) if link.find("inertial/mass") is not None else 0.0
              for link in raw.findall("link")]
    n_massless = sum(m <= 0 for m in masses)
    assert robot.mass_kg == pytest.approx(sum(masses) + n_massless * MIN_MASS_KG, abs=1e-9)
    assert robot.model.nv == robot.model.nq - 1 and len(robot.joint_names) == robot.model.nv - 6


def test_sanitised_urdf(robot):
    root = ET.fromstring(robot.urdf_xml)
    assert not root.findall(".//visual") and not root.findall(".//dynamics")
    for link in root.findall("link"):
        assert float(link.find("inertial/mass").get("value")) > 0
        inertia = link.find("inertial/inertia")
        assert min(float(inertia.get(k)) for k in ("ixx", "iyy", "izz")) > 0
        cols = link.findall("collision")
        if link.get("name") in robot.sole_frames:
            assert len(cols) == len(robot.sole_corners_local)
            assert all(c.find("geometry/sphere") is not None for c in cols)
        else:
            assert not cols


def test_torque_limits_from_urdf(robot):
    effort = {j.get("name"): float(j.find("limit").get("effort"))
              for j in _raw_urdf(robot).findall("joint") if j.get("type") in ("revolute", "continuous")}
    for name, tau_max in zip(robot.joint_names, robot.torque_limits_nm, strict=True):
        assert tau_max == effort[name] > 0


def test_nominal_posture(robot):
    model, data, q = robot.model, robot.model.createData(), robot.q_nominal
    pin.framesForwardKinematics(model, data, q)
    g = robot.geometry
    for frame, y in ((robot.right_sole_frame, -g.foot_y_m), (robot.left_sole_frame, g.foot_y_m)):
        sole = data.oMf[model.getFrameId(frame)]
        np.testing.assert_allclose(sole.translation, [0.0, y, 0.0], atol=1e-6)
        np.testing.assert_allclose(sole.rotation, np.eye(3), atol=1e-6)  # flat, x forward
    com = pin.centerOfMass(model, data, q)
    sc = Scenario.for_robot(g)
    assert support_margin(support_polygon(sc, 0.0), com[:2]) > 0.01
    for side in ("right", "left"):  # the scenario's first footholds are where the soles are
        plan = foot_reference(sc, side, np.array([0.0])).position_m[0, :2]
        frame = robot.right_sole_frame if side == "right" else robot.left_sole_frame
        np.testing.assert_allclose(data.oMf[model.getFrameId(frame)].translation[:2], plan, atol=1e-3)
    assert np.all(q[7:] >= model.lowerPositionLimit[7:]) and np.all(q[7:] <= model.upperPositionLimit[7:])
    with pytest.raises(ValueError):
        robot.q_nominal[0] = 1.0


def test_geometry(robot):
    g, model, data = robot.geometry, robot.model, robot.model.createData()
    pin.framesForwardKinematics(model, data, robot.q_nominal)
    assert g.com_height_m == pytest.approx(pin.centerOfMass(model, data, robot.q_nominal)[2], abs=1e-12)
    np.testing.assert_allclose(g.hand_home_m, data.oMf[model.getFrameId(robot.hand_frame)].translation, atol=1e-12)
    corners = robot.sole_corners_local
    assert (g.sole_x_min_m, g.sole_x_max_m) == (corners[:, 0].min(), corners[:, 0].max())
    # the arm length is posture-independent: the same at the neutral configuration
    assert arm_length_m(model, robot.arm_root_frame, robot.hand_frame) == pytest.approx(g.arm_length_m)
    assert 0.2 < g.arm_length_m < 1.0 and 0.3 < g.leg_length_m < 1.2
    # the scenario's fields: the geometry to the millimetre
    sc = Scenario.for_robot(g)
    assert sc.foot_y_m == round(g.foot_y_m, 3) and sc.com_height_m == round(g.com_height_m, 3)
    corners_world = sole_corners_world(sc, footsteps(sc)[0])
    assert np.ptp(corners_world[:, 1]) == pytest.approx(2 * g.sole_y_half_m)


def test_icub_geometry_is_the_papers():
    """The iCub's derived scenario is the paper's experiment (docs/formulation.md section 9), exactly."""
    sc = Scenario.for_robot(load_robot("icub").geometry)
    assert (sc.foot_y_m, sc.sole_x_min_m, sc.sole_x_max_m, sc.sole_y_half_m, sc.com_height_m, sc.hand_home_m) == (
        0.068, -0.030, 0.086, 0.025, 0.470, (0.207, -0.086, 0.578))
    icub = load_robot("icub").geometry
    assert Scenario.for_robot(icub, reference=icub) == sc


def test_scaling_rules():
    icub, talos = load_robot("icub").geometry, load_robot("talos").geometry
    sc, ref = Scenario.for_robot(talos, reference=icub), Scenario.for_robot(icub)
    assert sc.step_length_m == round(ref.step_length_m * talos.leg_length_m / icub.leg_length_m, 3)
    assert sc.hand_lateral_amplitude_m == round(ref.hand_lateral_amplitude_m * talos.arm_length_m
                                                / icub.arm_length_m, 3)
    ratio = talos.mass_kg / icub.mass_kg
    for e, e0 in zip(sc.force_events, ref.force_events, strict=True):
        np.testing.assert_allclose(e.peak_n, np.asarray(e0.peak_n) * ratio, atol=0.005)


def test_cli_robot_option_and_study_aliases(tmp_path):
    from ocp_preview.cli import STUDIES
    from ocp_preview.cli import main as cli_main

    assert STUDIES["icub"] == STUDIES["walk"] and STUDIES["icub-standing"] == STUDIES["standing"]
    for argv in (["export-instance", "--time", "0.1", "-o", str(tmp_path / "x.json"), "--robot", "nao"],
                 ["study", "walk", "--robot", "nao"], ["bench", "--robot", "nao"]):
        with pytest.raises(SystemExit) as exc:
            cli_main(argv)
        assert exc.value.code == 2
    assert not (tmp_path / "x.json").exists()


def test_arm_joints_move_the_hand(robot):
    """The arm joints span the hand's position (hand Jacobian over them has rank 3); an unknown
    joint is refused naming the field."""
    model = robot.model
    data = model.createData()
    q = robot.q_nominal
    pin.computeJointJacobians(model, data, q)
    pin.framesForwardKinematics(model, data, q)
    J = pin.getFrameJacobian(model, data, model.getFrameId(robot.hand_frame), pin.LOCAL_WORLD_ALIGNED)[:3]
    idx = [model.idx_vs[model.getJointId(n)] for n in robot.arm_joints]
    assert np.linalg.matrix_rank(J[:, idx], tol=1e-6) == 3
    with pytest.raises(InvalidInputError, match="arm_joints"):
        make_robot("x", model, robot.urdf_xml, q, hand_frame=robot.hand_frame,
                   right_sole_frame=robot.right_sole_frame, left_sole_frame=robot.left_sole_frame,
                   root_frame=robot.root_frame, arm_root_frame=robot.arm_root_frame,
                   arm_joints=("no_such_joint",), sole_corners_local=robot.sole_corners_local,
                   contact_sphere_radius_m=0.005, trunk_frames=())
