"""Talos of example-robot-data (``talos_data/robots/talos_reduced.urdf``) for the library.

Why talos_reduced and not talos_full_v2: the reduced model keeps both arms (7 joints + 1 gripper
joint each, 32 actuated joints, nq 39 / nv 38) and freezes only the finger linkage; the full
model adds 12 mimic finger joints (Pinocchio raises on ``mimic``, DART couples them, so the two
libraries would simulate different systems) and uses ``package:///`` mesh URIs DART cannot
resolve. The preview only needs the hand's operational-space terms, which the fingers barely
change.

Loaded by hand (``example_robot_data``'s Python loaders are not installed): Pinocchio reads the
sanitised URDF text; the half_sitting posture comes from ``srdf/talos.srdf``
(``loadReferenceConfigurations``). ``model.armature`` stays 0: the SRDF's rotor inertias
cannot be represented in DART, and the two simulators must agree.

Sanitation (the library's :func:`ocp_preview.robot.sanitise_urdf`): visuals and collisions
removed; 4 zero-mass and 5 zero-inertia links (all fixed leaves) get 1 g / 1e-6 kg m^2; joint
damping (1.0) and Coulomb friction (1.0 N m, arms and torso), which DART would apply and
Pinocchio not, removed; 4 spheres of ``CONTACT_SPHERE_RADIUS_M`` tangent to each sole at the
corners of the 0.205 x 0.122 m sole rectangle (SRDF ``specificities/feet``, centred below the
ankle), the only collision shapes.

Nominal posture: half_sitting with the right forearm raised forward (``HAND_FORWARD_JOINTS_RAD``:
elbow at -1.6 rad, shoulder joints 1 and 2 at 0 and -0.2 rad), as the paper's iCub holds its hand
in front of the body. In half_sitting the arm hangs almost straight down: the hand's
operational-space mass is then 19.9 kg along z (eigenvalues 2.4, 2.5, 24.6 kg), and C4 on the
scaled walk drove the measured hand state to where even K = Kbar, C = Cbar gives M g - Fec_z < 0
(measured: the study stopped at the first C4 run). Forearm forward: eigenvalues 2.4, 2.5, 7.6 kg,
hand at (0.39, -0.35, 1.08) m, CoM 12 mm further forward. Then three small corrections: the
ankle roll joints turned by 1.7 mrad so the soles are flat (the SRDF posture rolls both feet, so
only one edge of each foot would touch); the base shifted by (+8.8, +0.2) mm horizontally so the
soles sit at (0, -+0.085, 0) (world x forward, as the robot's base frame already is) and
vertically so the soles are on z = 0.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from ocp_preview.robot import Robot, SanitisedUrdf, make_robot, sanitise_urdf
from ocp_preview.robots import example_robot_data_dir
from ocp_preview.wbc.tasks import TaskGains

CONTACT_SPHERE_RADIUS_M = 0.005
#: Sole rectangle in the sole frame (SRDF: width 0.205 m along x, height 0.122 m along y, centred).
SOLE_X_RANGE_M = (-0.1025, 0.1025)
SOLE_Y_RANGE_M = (-0.061, 0.061)
SOLE_LINKS = ("right_sole_link", "left_sole_link")
FRAMES = {"hand_frame": "gripper_right_base_link", "right_sole_frame": "right_sole_link",
          "left_sole_frame": "left_sole_link", "root_frame": "base_link", "arm_root_frame": "arm_right_1_link"}
#: The joints that move the gripper's position: shoulder (1-3) and elbow (4); 5-7 are the wrist.
ARM_JOINTS = ("arm_right_1_joint", "arm_right_2_joint", "arm_right_3_joint", "arm_right_4_joint")
#: Frames whose world orientation the QP holds: pelvis and chest.
TRUNK_FRAMES = ("base_link", "torso_2_link")
#: The right forearm raised forward from half_sitting (rad).
HAND_FORWARD_JOINTS_RAD = {"arm_right_1_joint": 0.0, "arm_right_2_joint": -0.2, "arm_right_4_joint": -1.6}
ANKLE_ROLL_JOINTS = {"right_sole_link": "leg_right_6_joint", "left_sole_link": "leg_left_6_joint"}

#: Stiffer posture on the joints the hand task does not see: the wrist (arm_*_5..7; the hand
#: frame is the gripper base, past the wrist), the grippers and the head. The gains are
#: accelerations (s^-2, s^-1): the QP turns them into torques through the whole mass matrix, so
#: the explicit-PD bound Kd < 2 m_eff / dt of docs/whole_body.md (m_eff = 1 / (M^-1)_ii, 18x below M_ii on
#: the torso) does not apply to them; the discrete loop only needs D dt < 2, and 63 s^-1 x 1 ms
#: is 0.06. The same gains as the iCub's wrists.
STIFF_POSTURE = TaskGains(stiffness=1000.0, damping=63.0, weight=1.0)
STIFF_JOINTS = (*(f"arm_{s}_{j}_joint" for s in ("left", "right") for j in (5, 6, 7)),
                "gripper_left_joint", "gripper_right_joint", "head_1_joint", "head_2_joint")


def talos_data_dir() -> Path:
    return example_robot_data_dir() / "robots" / "talos_data"


def talos_urdf_path() -> Path:
    """The original talos_reduced URDF (it has the meshes, for replays)."""
    return talos_data_dir() / "robots" / "talos_reduced.urdf"


def sole_corners_local() -> np.ndarray:
    """(4, 3) sole-rectangle corners in the sole frame (z = 0), metres: back-right, front-right,
    front-left, back-left."""
    (x0, x1), (y0, y1) = SOLE_X_RANGE_M, SOLE_Y_RANGE_M
    return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])


def sanitised_talos_urdf() -> SanitisedUrdf:
    path = talos_urdf_path()
    return sanitise_urdf(path.read_text(), SOLE_LINKS, sole_corners_local(), CONTACT_SPHERE_RADIUS_M,
                         source=f"Talos URDF {path}")


def _nominal_configuration(model: pin.Model) -> np.ndarray:
    pin.loadReferenceConfigurations(model, str(talos_data_dir() / "srdf" / "talos.srdf"), False)
    q = np.array(model.referenceConfigurations["half_sitting"], dtype=float)
    for name, value in HAND_FORWARD_JOINTS_RAD.items():
        q[model.idx_qs[model.getJointId(name)]] = value
    data = model.createData()
    for _ in range(3):  # flatten the soles with the ankle roll joints (axis x of the sole frame)
        pin.framesForwardKinematics(model, data, q)
        for sole, joint in ANKLE_ROLL_JOINTS.items():
            rot = data.oMf[model.getFrameId(sole)].rotation
            q[model.idx_qs[model.getJointId(joint)]] -= float(np.arctan2(rot[2, 1], rot[2, 2]))
    pin.framesForwardKinematics(model, data, q)
    soles = np.array([data.oMf[model.getFrameId(f)].translation for f in SOLE_LINKS])
    q[:3] -= soles.mean(axis=0)  # soles centred on the world origin, on z = 0
    return q


def load_talos() -> Robot:
    """Build the sanitised Talos (Pinocchio model + URDF text + nominal posture + QP configuration)."""
    urdf = sanitised_talos_urdf()
    model = pin.buildModelFromXML(urdf.xml, pin.JointModelFreeFlyer())
    q_nominal = _nominal_configuration(model)
    return make_robot("talos", model, urdf.xml, q_nominal, **FRAMES, arm_joints=ARM_JOINTS,
                      sole_corners_local=sole_corners_local(),
                      contact_sphere_radius_m=CONTACT_SPHERE_RADIUS_M, trunk_frames=TRUNK_FRAMES,
                      posture_overrides={name: STIFF_POSTURE for name in STIFF_JOINTS},
                      visual_urdf=talos_urdf_path(), mesh_package_dirs=(example_robot_data_dir().parent,))
