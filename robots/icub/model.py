"""iCub robot description for the whole-body controller and the simulator.

:func:`load_icub` builds the Pinocchio model (free flyer, nq 39, nv 38) from the ONE sanitised
URDF of :mod:`ocp_preview.robots.icub.urdf`; the simulator loads ``IcubRobot.urdf_xml`` (the same text), so
the two libraries simulate the same rigid bodies by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ocp_preview.robots.icub.posture import NOMINAL_BASE_POSE, NOMINAL_JOINTS_RAD
from ocp_preview.robots.icub.urdf import CONTACT_SPHERE_RADIUS_M, sanitised_icub_urdf, sole_corners_local


@dataclass(frozen=True)
class IcubRobot:
    """Sanitised iCub model, frames and nominal posture.

    Attributes:
        model: Pinocchio model, free flyer (nq 39, nv 38), tiny masses on massless links,
            ``effortLimit[6:]`` the URDF joint torque limits (N m).
        urdf_xml: the sanitised URDF text (also what DART loads).
        q_nominal: (nq,) nominal standing configuration, base yawed by pi (world x forward),
            knees bent, both soles flat on z = 0. Read-only.
        right_hand_frame, left_sole_frame, right_sole_frame, root_frame: frame names.
        sole_corners_local: (4, 3) contact points of each sole in its sole frame (m), the sole
            rectangle corners; the DART spheres are tangent to the sole plane there.
        contact_sphere_radius_m: radius of the DART contact spheres (m).
        torque_limits_nm: (nv - 6,) actuated joint torque limits (N m), Pinocchio order.
        joint_names: actuated joint names in Pinocchio order.
        mass_kg: total mass (kg).
    """

    model: pin.Model
    urdf_xml: str
    q_nominal: np.ndarray
    right_hand_frame: str
    left_sole_frame: str
    right_sole_frame: str
    root_frame: str
    sole_corners_local: np.ndarray
    contact_sphere_radius_m: float
    torque_limits_nm: np.ndarray
    joint_names: tuple[str, ...]
    mass_kg: float

    @property
    def sole_frames(self) -> tuple[str, str]:
        """(right, left) sole frame names."""
        return (self.right_sole_frame, self.left_sole_frame)


def _nominal_configuration(model: pin.Model, sole_frames: tuple[str, str]) -> np.ndarray:
    q = pin.neutral(model)
    q[:7] = NOMINAL_BASE_POSE
    q[3:7] /= np.linalg.norm(q[3:7])
    for name, value in NOMINAL_JOINTS_RAD.items():
        if not model.existJointName(name):
            raise ValueError(f"NOMINAL_JOINTS_RAD names unknown joint {name!r}")
        q[model.idx_qs[model.getJointId(name)]] = value
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    sole_z = [data.oMf[model.getFrameId(f)].translation[2] for f in sole_frames]
    q[2] -= float(np.mean(sole_z))  # soles on z = 0 (corrects rounding of the stored pose)
    return q


def load_icub() -> IcubRobot:
    """Build the sanitised iCub (Pinocchio model + URDF text + nominal posture)."""
    urdf = sanitised_icub_urdf()
    model = pin.buildModelFromXML(urdf.xml, pin.JointModelFreeFlyer())
    frames = {"right_hand": "r_hand", "left_sole": "l_sole", "right_sole": "r_sole",
              "root": "root_link"}
    for key, name in frames.items():
        if not model.existFrame(name):
            raise ValueError(f"iCub model lacks the {key} frame {name!r}")
    q_nominal = _nominal_configuration(model, (frames["right_sole"], frames["left_sole"]))
    q_nominal.setflags(write=False)
    corners = sole_corners_local()
    corners.setflags(write=False)
    torque_limits = np.array(model.effortLimit[6:], dtype=float)
    torque_limits.setflags(write=False)
    return IcubRobot(
        model=model,
        urdf_xml=urdf.xml,
        q_nominal=q_nominal,
        right_hand_frame=frames["right_hand"],
        left_sole_frame=frames["left_sole"],
        right_sole_frame=frames["right_sole"],
        root_frame=frames["root"],
        sole_corners_local=corners,
        contact_sphere_radius_m=CONTACT_SPHERE_RADIUS_M,
        torque_limits_nm=torque_limits,
        joint_names=tuple(model.names[i] for i in range(2, model.njoints)),
        mass_kg=float(sum(inertia.mass for inertia in model.inertias)),
    )
