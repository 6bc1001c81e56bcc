"""iCub robot description for the whole-body controller and the simulator.

:func:`load_icub` builds the Pinocchio model (free flyer, nq 39, nv 38) from the ONE sanitised
URDF of :mod:`ocp_preview.robots.icub.urdf`; the simulator loads ``Robot.urdf_xml`` (the same
text), so the two libraries simulate the same rigid bodies by construction.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ocp_preview.robot import Robot, make_robot, soles_on_ground
from ocp_preview.robots import example_robot_data_dir
from ocp_preview.robots.icub.control import TRUNK_FRAMES, WRIST_JOINTS, WRIST_POSTURE
from ocp_preview.robots.icub.posture import NOMINAL_BASE_POSE, NOMINAL_JOINTS_RAD
from ocp_preview.robots.icub.urdf import (
    CONTACT_SPHERE_RADIUS_M,
    icub_urdf_path,
    sanitised_icub_urdf,
    sole_corners_local,
)

FRAMES = {"hand_frame": "r_hand", "left_sole_frame": "l_sole", "right_sole_frame": "r_sole",
          "root_frame": "root_link", "arm_root_frame": "r_shoulder_1"}
#: The joints that move the right hand's position (the hand frame is the wrist centre).
ARM_JOINTS = ("r_shoulder_pitch", "r_shoulder_roll", "r_shoulder_yaw", "r_elbow")


def _nominal_configuration(model: pin.Model, sole_frames: tuple[str, str]) -> np.ndarray:
    q = pin.neutral(model)
    q[:7] = NOMINAL_BASE_POSE
    q[3:7] /= np.linalg.norm(q[3:7])
    for name, value in NOMINAL_JOINTS_RAD.items():
        if not model.existJointName(name):
            raise ValueError(f"NOMINAL_JOINTS_RAD names unknown joint {name!r}")
        q[model.idx_qs[model.getJointId(name)]] = value
    return soles_on_ground(model, q, sole_frames)  # corrects rounding of the stored pose


def load_icub() -> Robot:
    """Build the sanitised iCub (Pinocchio model + URDF text + nominal posture + QP configuration)."""
    urdf = sanitised_icub_urdf()
    model = pin.buildModelFromXML(urdf.xml, pin.JointModelFreeFlyer())
    for key, name in FRAMES.items():
        if not model.existFrame(name):
            raise ValueError(f"iCub model lacks the {key} {name!r}")
    q_nominal = _nominal_configuration(model, (FRAMES["right_sole_frame"], FRAMES["left_sole_frame"]))
    return make_robot("icub", model, urdf.xml, q_nominal, **FRAMES, arm_joints=ARM_JOINTS,
                      sole_corners_local=sole_corners_local(),
                      contact_sphere_radius_m=CONTACT_SPHERE_RADIUS_M, trunk_frames=TRUNK_FRAMES,
                      posture_overrides={name: WRIST_POSTURE for name in WRIST_JOINTS},
                      visual_urdf=icub_urdf_path(), mesh_package_dirs=(example_robot_data_dir().parent,))
