"""DART simulation of a URDF robot on a flat ground (the ONLY module importing dartpy).

The robot is loaded from the same sanitised URDF text as the controller's Pinocchio model
(robots/icub/urdf.py), with a FreeJoint root; its only collision shapes are the sole spheres of
that URDF. The ground is a fixed box whose top face is the plane z = 0. Contacts use
DARTCollisionDetector (docs/whole_body.md). Joint position limits are not enforced unless
``DartConfig.enforce_joint_limits`` (DART's default; the QP does not know the limits either).

Sign trap (docs/whole_body.md): DART ``Contact.force`` may carry the ground side's sign; the force on
the robot is the one pushing up, so :meth:`DartSimulator.contacts` flips forces with f_z < 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import dartpy as dart
import numpy as np
import pinocchio as pin

from ocp_preview.sim.base import ContactMeasurement, SimState
from ocp_preview.sim.dart_state import DartStateMap, dart_to_pin_unchecked, pin_to_dart

GROUND_NAME = "ground"


@dataclass(frozen=True)
class DartConfig:
    """DART world parameters.

    Attributes:
        dt_s: integration step (s), default 1 kHz.
        friction: Coulomb friction coefficient of the robot and ground shapes (-).
        gravity_mps2: gravity magnitude (m s^-2), along -z.
        ground_size_m: ground box side length (m); its top face is z = 0.
        ground_thickness_m: ground box thickness (m).
        enforce_joint_limits: let DART enforce the URDF joint position limits (constraint
            impulses the controller does not model).
    """

    dt_s: float = 1e-3
    friction: float = 1.0
    gravity_mps2: float = 9.81
    ground_size_m: float = 10.0
    ground_thickness_m: float = 0.1
    enforce_joint_limits: bool = False

    def __post_init__(self) -> None:
        for name in ("dt_s", "friction", "gravity_mps2", "ground_size_m", "ground_thickness_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"DartConfig.{name} must be > 0, got {getattr(self, name)}")


def _make_ground(config: DartConfig) -> dart.dynamics.Skeleton:
    ground = dart.dynamics.Skeleton(GROUND_NAME)
    joint, body = ground.createWeldJointAndBodyNodePair()
    body.setName(GROUND_NAME)
    size = np.array([config.ground_size_m, config.ground_size_m, config.ground_thickness_m])
    shape_node = body.createShapeNode(dart.dynamics.BoxShape(size))
    shape_node.createCollisionAspect()
    shape_node.createDynamicsAspect().setFrictionCoeff(config.friction)
    tf = dart.math.Isometry3()
    tf.set_translation(np.array([0.0, 0.0, -0.5 * config.ground_thickness_m]))
    joint.setTransformFromParentBodyNode(tf)
    return ground


class DartSimulator:
    """Robot + ground in DART, driven by joint torques and a world-frame force at the hand.

    Implements :class:`ocp_preview.sim.base.Simulator`. ``model`` is the Pinocchio model built
    from ``urdf_xml`` (used for the state map and the dimensions only).
    """

    def __init__(
        self,
        urdf_xml: str,
        model: pin.Model,
        hand_body: str,
        config: DartConfig | None = None,
    ) -> None:
        self._config = DartConfig() if config is None else config
        loader = dart.utils.DartLoader()
        options = loader.getOptions()
        options.mDefaultRootJointType = dart.utils.DartLoaderRootJointType.FLOATING
        loader.setOptions(options)
        skel = loader.parseSkeletonString(urdf_xml, "")
        if skel is None:
            raise ValueError("urdf_xml: DART could not parse the URDF")
        if skel.getRootJoint().getType() != "FreeJoint":
            raise ValueError("urdf_xml: DART root joint is not a FreeJoint")
        self._skel = skel
        self._hand = skel.getBodyNode(hand_body)
        if self._hand is None:
            raise ValueError(f"hand_body: DART skeleton has no body {hand_body!r}")
        for i in range(skel.getNumBodyNodes()):
            body = skel.getBodyNode(i)
            for k in range(body.getNumShapeNodes()):
                node = body.getShapeNode(k)
                if node.hasDynamicsAspect():
                    node.getDynamicsAspect().setFrictionCoeff(self._config.friction)
                else:
                    node.createDynamicsAspect().setFrictionCoeff(self._config.friction)
        for i in range(skel.getNumJoints()):
            joint = skel.getJoint(i)
            if joint.getNumDofs() == 1:
                joint.setLimitEnforcement(self._config.enforce_joint_limits)
        dof_names = [skel.getDof(i).getName() for i in range(skel.getNumDofs())]
        self._map = DartStateMap.from_names(model, dof_names)
        self._world = dart.simulation.World()
        self._world.setTimeStep(self._config.dt_s)
        self._world.setGravity(np.array([0.0, 0.0, -self._config.gravity_mps2]))
        self._world.addSkeleton(skel)
        self._world.addSkeleton(_make_ground(self._config))
        self._world.getConstraintSolver().setCollisionDetector(
            dart.collision.DARTCollisionDetector()
        )
        self._forces = np.zeros(skel.getNumDofs())  # the 6 root entries stay 0
        self._zero3 = np.zeros(3)
        self._tau_index = self._map.pin_v_index - 6
        if sorted(self._map.dart_index.tolist()) != list(range(6, self._map.nv)):
            raise ValueError("state map: the actuated joints must cover every non-root DART dof")

    @property
    def dt_s(self) -> float:
        """Integration step (s)."""
        return self._config.dt_s

    @property
    def state_map(self) -> DartStateMap:
        """Pinocchio <-> DART index map."""
        return self._map

    @property
    def skeleton(self) -> dart.dynamics.Skeleton:
        """The robot's DART skeleton (for tests and diagnostics)."""
        return self._skel

    @property
    def mass_kg(self) -> float:
        """Total robot mass in DART (kg)."""
        return float(self._skel.getMass())

    def reset(self, q: np.ndarray, v: np.ndarray) -> None:
        """Set the robot state (Pinocchio convention) and the time to 0."""
        positions, velocities = pin_to_dart(self._map, q, v)
        self._world.reset()
        self._world.setTime(0.0)
        self._skel.setPositions(positions)
        self._skel.setVelocities(velocities)
        self._skel.clearExternalForces()

    def step(self, tau: np.ndarray, hand_force: np.ndarray) -> None:
        """One step with actuated torques ``tau`` (nv - 6,) N m, Pinocchio joint order, and the
        world-frame ``hand_force`` (3,) N applied at the hand body origin."""
        tau = np.asarray(tau, dtype=float)
        hand_force = np.asarray(hand_force, dtype=float)
        if tau.shape != (self._map.nv - 6,):
            raise ValueError(f"tau: expected shape ({self._map.nv - 6},), got {tau.shape}")
        if hand_force.shape != (3,):
            raise ValueError(f"hand_force: expected shape (3,), got {hand_force.shape}")
        if not (np.isfinite(tau).all() and all(map(math.isfinite, hand_force.tolist()))):
            raise ValueError("tau/hand_force: non-finite values")
        self._forces[self._map.dart_index] = tau[self._tau_index]  # every actuated dof (checked at init)
        self._skel.setForces(self._forces)
        self._hand.setExtForce(hand_force, self._zero3, False, True)
        self._world.step()

    def state(self) -> SimState:
        """Measured state (Pinocchio convention) after the last step."""
        q, v = dart_to_pin_unchecked(self._map, self._skel.getPositions(), self._skel.getVelocities())
        return SimState(t_s=float(self._world.getTime()), q=q, v=v)

    def dart_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Raw DART (positions, velocities), for tests."""
        return np.array(self._skel.getPositions()), np.array(self._skel.getVelocities())

    def body_velocity_world(self, body: str) -> tuple[np.ndarray, np.ndarray]:
        """(linear, angular) world-frame velocity of a body origin (m/s, rad/s), for tests."""
        node = self._skel.getBodyNode(body)
        if node is None:
            raise ValueError(f"body: no DART body {body!r}")
        return np.array(node.getLinearVelocity()), np.array(node.getAngularVelocity())

    def body_placement(self, body: str) -> pin.SE3:
        """World placement of a body frame, for tests."""
        node = self._skel.getBodyNode(body)
        if node is None:
            raise ValueError(f"body: no DART body {body!r}")
        tf = node.getWorldTransform()
        return pin.SE3(np.array(tf.rotation()), np.array(tf.translation()))

    def com(self) -> np.ndarray:
        """(3,) robot CoM in the world (m)."""
        return np.array(self._skel.getCOM())

    def kinetic_energy(self) -> float:
        """Robot kinetic energy (J)."""
        return float(self._skel.computeKineticEnergy())

    def contacts(self, with_bodies: bool = False) -> ContactMeasurement:
        """Robot-ground contacts of the last step, forces on the robot (f_z >= 0); the robot
        body names only if ``with_bodies`` (slower)."""
        contacts = self._world.getLastCollisionResult().getContacts()
        n = len(contacts)
        if n:
            points = np.array([contact.point for contact in contacts], dtype=float)
            forces = np.array([contact.force for contact in contacts], dtype=float)
            flip = forces[:, 2] < 0.0
            if flip.any():
                forces[flip] *= -1.0
        else:
            points = np.empty((0, 3))
            forces = np.empty((0, 3))
        bodies = None
        if with_bodies:
            names = []
            for contact in contacts:
                name1 = contact.collisionObject1.getShapeFrame().asShapeNode().getBodyNodePtr()
                name2 = contact.collisionObject2.getShapeFrame().asShapeNode().getBodyNodePtr()
                name1, name2 = name1.getName(), name2.getName()
                names.append(name2 if name1 == GROUND_NAME else name1)
            bodies = tuple(names)
        return ContactMeasurement(points=points, forces=forces, bodies=bodies)
