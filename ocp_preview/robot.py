"""The robot description the library takes: :class:`Robot` (model, URDF, frames, contacts, posture,
QP configuration) and :class:`RobotGeometry` (the numbers a scenario and the reduced models read).

The library never names a robot: a robot folder (``ocp_preview.robots.<name>``) builds a
:class:`Robot` and registers its loader (``ocp_preview.robots.load_robot``). Everything the
library needs of the robot is either here or derived from the Pinocchio model at the nominal
posture by :func:`robot_geometry`, with these rules:

- mass: the model's total mass (kg), exact;
- CoM height: the CoM's height above the soles at the nominal posture (m), exact;
- foot spacing ``foot_y_m``: half the lateral distance between the two sole frames (m);
- sole rectangle: the bounding box of the sole contact points in the sole frame (m);
- hand home: the hand frame's position at the nominal posture (m);
- leg length: height of the root frame (pelvis) above the soles at the nominal posture (m);
- arm length: the sum of the distances between successive joint origins from the shoulder joint
  (the parent joint of ``arm_root_frame``) to the hand frame (m), independent of the posture.

:meth:`RobotGeometry.scenario_fields` gives the scenario's geometric fields rounded to the
millimetre (``SCENARIO_DECIMALS``): a scenario file then reads in round numbers, and the iCub's
derived values are the paper's (0.068, 0.470, (0.207, -0.086, 0.578) m).

Also here: the robot-agnostic URDF sanitation both libraries need (:func:`sanitise_urdf`): drop
visuals and collisions, give massless or inertia-less links a tiny inertia, remove joint damping
and friction, add contact spheres tangent to each sole at the contact points.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from ocp_preview.errors import InvalidInputError
from ocp_preview.wbc.operational_space import ReducedRobotTerms, reduced_terms
from ocp_preview.wbc.qp import WbcRobotConfig

#: The scenario's geometric fields derived from the robot are rounded to this many decimals of a metre.
SCENARIO_DECIMALS = 3


@dataclass(frozen=True)
class RobotGeometry:
    """Numbers derived from the model at the nominal posture (module docstring gives the rules).

    Attributes:
        mass_kg: total mass (kg).
        com_height_m: CoM height above the soles (m).
        foot_y_m: lateral distance of each sole frame from the feet midpoint (m).
        sole_x_min_m, sole_x_max_m, sole_y_half_m: sole rectangle in the sole frame (m).
        hand_home_m: hand frame position (m, world).
        leg_length_m: root (pelvis) height above the soles (m).
        arm_length_m: shoulder-to-hand chain length (m).
    """

    mass_kg: float
    com_height_m: float
    foot_y_m: float
    sole_x_min_m: float
    sole_x_max_m: float
    sole_y_half_m: float
    hand_home_m: tuple[float, float, float]
    leg_length_m: float
    arm_length_m: float

    def scenario_fields(self) -> dict[str, object]:
        """The scenario's robot-dependent fields, rounded to the millimetre."""
        def r(x: float) -> float:
            return round(float(x), SCENARIO_DECIMALS)

        return {"foot_y_m": r(self.foot_y_m), "sole_x_min_m": r(self.sole_x_min_m),
                "sole_x_max_m": r(self.sole_x_max_m), "sole_y_half_m": r(self.sole_y_half_m),
                "com_height_m": r(self.com_height_m), "hand_home_m": tuple(r(x) for x in self.hand_home_m)}


@dataclass(frozen=True)
class Robot:
    """One humanoid as the library sees it (frozen; the arrays are read-only).

    Attributes:
        name: registry name (``--robot NAME``).
        model: Pinocchio model with a free flyer, ``effortLimit[6:]`` the joint torque limits.
        urdf_xml: the sanitised URDF text: what DART loads (same rigid bodies as ``model``).
        q_nominal: (nq,) nominal standing configuration, both soles flat on z = 0, world x forward.
        hand_frame: the impedance-controlled hand's frame.
        right_sole_frame, left_sole_frame: sole frames (z = 0 is the sole plane); the sole links of
            the URDF carry these names, so the simulator's contact bodies are named after them.
        root_frame: the floating base (pelvis) frame, for the tilt criterion.
        arm_root_frame: a frame on the hand's shoulder (its parent joint starts the arm).
        arm_joints: the one-DoF joints that move the hand's position (shoulder and elbow; the
            wrist joints that only turn the hand are not in it), shoulder first: the manipulating
            arm of the whole-body consistency models (:mod:`ocp_preview.models.arm_zmp`).
        sole_corners_local: (n_p, 3) contact points of each sole in its sole frame (m).
        contact_sphere_radius_m: radius of the simulator's contact spheres (m).
        torque_limits_nm: (nv - 6,) actuated torque limits (N m), Pinocchio order.
        joint_names: actuated joint names, Pinocchio order.
        wbc: the whole-body QP's description of the robot.
        geometry: derived numbers (:func:`robot_geometry`).
        visual_urdf: URDF file with the meshes, for replays (None: stick figure only).
        mesh_package_dirs: folders that resolve the visual URDF's ``package://`` URIs.
    """

    name: str
    model: pin.Model
    urdf_xml: str
    q_nominal: np.ndarray
    hand_frame: str
    right_sole_frame: str
    left_sole_frame: str
    root_frame: str
    arm_root_frame: str
    arm_joints: tuple[str, ...]
    sole_corners_local: np.ndarray
    contact_sphere_radius_m: float
    torque_limits_nm: np.ndarray
    joint_names: tuple[str, ...]
    wbc: WbcRobotConfig
    geometry: RobotGeometry
    visual_urdf: Path | None = None
    mesh_package_dirs: tuple[Path, ...] = field(default_factory=tuple)

    @property
    def mass_kg(self) -> float:
        return self.geometry.mass_kg

    @property
    def right_hand_frame(self) -> str:
        """The hand frame (the paper pushes the right hand; the name says which hand it is)."""
        return self.hand_frame

    @property
    def sole_frames(self) -> tuple[str, str]:
        """(right, left) sole frame names."""
        return (self.right_sole_frame, self.left_sole_frame)

    def com_nominal_m(self) -> np.ndarray:
        """CoM (3,) at the nominal posture (m)."""
        return pin.centerOfMass(self.model, self.model.createData(), self.q_nominal).copy()

    def reduced_terms(self) -> ReducedRobotTerms:
        """Me, G of the hand at the nominal posture (fixed-base reduction), mass, CoM, hand."""
        return reduced_terms(self.model, self.q_nominal, self.hand_frame)


def _read_only(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def arm_length_m(model: pin.Model, arm_root_frame: str, hand_frame: str) -> float:
    """Sum of the joint-to-joint distances from the parent joint of ``arm_root_frame`` to the
    hand frame (m): the arm's length when stretched."""
    hand_id = model.getFrameId(hand_frame)
    first = model.frames[model.getFrameId(arm_root_frame)].parentJoint
    frame = model.frames[hand_id]
    length = float(np.linalg.norm(frame.placement.translation))
    j = frame.parentJoint
    while j != first:
        if j == 0:
            raise InvalidInputError("arm_root_frame", f"{arm_root_frame!r} is not on the chain of {hand_frame!r}")
        length += float(np.linalg.norm(model.jointPlacements[j].translation))
        j = model.parents[j]
    return length


def robot_geometry(model: pin.Model, q: np.ndarray, hand_frame: str, sole_frames: tuple[str, str],
                   root_frame: str, arm_root_frame: str, sole_corners_local: np.ndarray) -> RobotGeometry:
    """The derived numbers of the module docstring, at configuration ``q`` (soles on z = 0, so heights
    above the soles are world heights)."""
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    com = pin.centerOfMass(model, data, q)
    right, left = (data.oMf[model.getFrameId(f)].translation for f in sole_frames)
    if max(abs(right[2]), abs(left[2])) > 1e-6:
        raise InvalidInputError("q_nominal", f"soles at z = {right[2]:.6f}, {left[2]:.6f} m: expected on z = 0")
    corners = np.asarray(sole_corners_local, dtype=float)
    return RobotGeometry(
        mass_kg=float(sum(inertia.mass for inertia in model.inertias)),
        com_height_m=float(com[2]),
        foot_y_m=float(0.5 * (left[1] - right[1])),
        sole_x_min_m=float(corners[:, 0].min()), sole_x_max_m=float(corners[:, 0].max()),
        sole_y_half_m=float(0.5 * (corners[:, 1].max() - corners[:, 1].min())),
        hand_home_m=tuple(float(x) for x in data.oMf[model.getFrameId(hand_frame)].translation),
        leg_length_m=float(data.oMf[model.getFrameId(root_frame)].translation[2]),
        arm_length_m=arm_length_m(model, arm_root_frame, hand_frame),
    )


def make_robot(name: str, model: pin.Model, urdf_xml: str, q_nominal: np.ndarray, *, hand_frame: str,
               right_sole_frame: str, left_sole_frame: str, root_frame: str, arm_root_frame: str,
               arm_joints: Sequence[str], sole_corners_local: np.ndarray, contact_sphere_radius_m: float,
               trunk_frames: tuple[str, ...],
               posture_overrides: Mapping[str, object] | None = None, visual_urdf: Path | None = None,
               mesh_package_dirs: Sequence[Path] = ()) -> Robot:
    """A :class:`Robot` from its pieces: checks the frames, freezes the arrays, derives the QP
    configuration (same contact points on both soles, posture = nominal) and the geometry."""
    for key, frame in (("hand_frame", hand_frame), ("right_sole_frame", right_sole_frame),
                       ("left_sole_frame", left_sole_frame), ("root_frame", root_frame),
                       ("arm_root_frame", arm_root_frame), *((f"trunk_frames[{i}]", f)
                                                             for i, f in enumerate(trunk_frames))):
        if not model.existFrame(frame):
            raise InvalidInputError(key, f"robot {name!r} has no frame {frame!r}")
    if not arm_joints:
        raise InvalidInputError("arm_joints", f"robot {name!r}: expected at least one joint")
    for i, joint in enumerate(arm_joints):
        if not model.existJointName(joint) or model.nvs[model.getJointId(joint)] != 1:
            raise InvalidInputError(f"arm_joints[{i}]", f"robot {name!r} has no one-DoF joint {joint!r}")
    q = _read_only(q_nominal)
    corners = _read_only(sole_corners_local)
    tau = _read_only(model.effortLimit[6:])
    wbc = WbcRobotConfig(hand_frame=hand_frame, contact_points={right_sole_frame: corners, left_sole_frame: corners},
                         trunk_frames=tuple(trunk_frames), q_posture=q, torque_limits_nm=tau,
                         posture_overrides=dict(posture_overrides or {}))
    geometry = robot_geometry(model, q, hand_frame, (right_sole_frame, left_sole_frame), root_frame,
                              arm_root_frame, corners)
    return Robot(name=name, model=model, urdf_xml=urdf_xml, q_nominal=q, hand_frame=hand_frame,
                 right_sole_frame=right_sole_frame, left_sole_frame=left_sole_frame, root_frame=root_frame,
                 arm_root_frame=arm_root_frame, arm_joints=tuple(arm_joints), sole_corners_local=corners,
                 contact_sphere_radius_m=float(contact_sphere_radius_m), torque_limits_nm=tau,
                 joint_names=tuple(model.names[i] for i in range(2, model.njoints)), wbc=wbc, geometry=geometry,
                 visual_urdf=visual_urdf, mesh_package_dirs=tuple(Path(p) for p in mesh_package_dirs))


def soles_on_ground(model: pin.Model, q: np.ndarray, sole_frames: tuple[str, str]) -> np.ndarray:
    """``q`` with the base height shifted so that the mean sole height is 0."""
    q = np.array(q, dtype=float)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    q[2] -= float(np.mean([data.oMf[model.getFrameId(f)].translation[2] for f in sole_frames]))
    return q


# ---------------------------------------------------------------------- URDF sanitation
@dataclass(frozen=True)
class SanitisedUrdf:
    """The sanitised URDF text and what was changed.

    Attributes:
        xml: URDF text, loadable by Pinocchio and DART.
        massless_links: links whose zero mass was replaced by ``min_mass_kg``.
        zero_inertia_links: links with mass whose all-zero inertia got a tiny diagonal.
    """

    xml: str
    massless_links: tuple[str, ...]
    zero_inertia_links: tuple[str, ...]


def _fmt(x: float) -> str:
    return repr(float(x))


def _sanitise_inertial(link: ET.Element, min_mass_kg: float, min_inertia_kgm2: float,
                       zero_tol_kgm2: float) -> tuple[bool, bool]:
    inertial = link.find("inertial")
    if inertial is None:
        inertial = ET.SubElement(link, "inertial")
    mass_el = inertial.find("mass")
    if mass_el is None:
        mass_el = ET.SubElement(inertial, "mass", {"value": "0"})
    inertia_el = inertial.find("inertia")
    if inertia_el is None:
        inertia_el = ET.SubElement(inertial, "inertia")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    values = {k: float(inertia_el.get(k, "0")) for k in keys}
    massless = float(mass_el.get("value", "0")) <= 0.0
    zero_inertia = all(abs(v) < zero_tol_kgm2 for v in values.values())
    if massless:
        mass_el.set("value", _fmt(min_mass_kg))
    if massless or zero_inertia:
        for k in keys:
            inertia_el.set(k, _fmt(min_inertia_kgm2 if k in ("ixx", "iyy", "izz") else 0.0))
    return massless, (zero_inertia and not massless)


def sanitise_urdf(xml: str, sole_links: Sequence[str], sole_corners_local: np.ndarray, sphere_radius_m: float, *,
                  min_mass_kg: float = 1e-3, min_inertia_kgm2: float = 1e-6, zero_inertia_tol_kgm2: float = 1e-12,
                  source: str = "URDF") -> SanitisedUrdf:
    """The URDF text both Pinocchio and DART load: visuals and collisions removed; massless links
    get ``min_mass_kg`` and a ``min_inertia_kgm2`` diagonal, links with an all-zero inertia (every
    entry below ``zero_inertia_tol_kgm2``) the same diagonal; joint ``<dynamics>`` (damping,
    friction) removed; on each sole link, spheres of ``sphere_radius_m`` tangent to the sole plane
    at the contact points (the only collision shapes)."""
    root = ET.fromstring(xml)
    massless: list[str] = []
    zero_inertia: list[str] = []
    names = set()
    for link in root.findall("link"):
        name = link.get("name", "")
        names.add(name)
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
        was_massless, was_zero = _sanitise_inertial(link, min_mass_kg, min_inertia_kgm2, zero_inertia_tol_kgm2)
        if was_massless:
            massless.append(name)
        if was_zero:
            zero_inertia.append(name)
        if name in sole_links:
            for i, corner in enumerate(np.asarray(sole_corners_local, dtype=float)):
                col = ET.SubElement(link, "collision", {"name": f"{name}_contact_{i}"})
                centre = corner + np.array([0.0, 0.0, sphere_radius_m])
                ET.SubElement(col, "origin", {"xyz": " ".join(_fmt(c) for c in centre), "rpy": "0 0 0"})
                ET.SubElement(ET.SubElement(col, "geometry"), "sphere", {"radius": _fmt(sphere_radius_m)})
    missing = [s for s in sole_links if s not in names]
    if missing:
        raise ValueError(f"{source} lacks sole links {missing}")
    for joint in root.findall("joint"):
        for dyn in joint.findall("dynamics"):
            joint.remove(dyn)
    return SanitisedUrdf(ET.tostring(root, encoding="unicode"), tuple(massless), tuple(zero_inertia))
