"""ZMP of a robot whose manipulating arm has mass: the preview's Eq. 1 extended.

Eq. 1 (balance.py) puts the force transmitted by the hand, Fec = F - Me edd (Eq. 9), on a point
mass M at CoM height z and ignores that the arm carrying the hand is part of the robot. Measured
on the iCub (docs/whole_body.md, last section), the arm's own momentum and weight decide how the ZMP
responds to the hand gains. This module gives the preview two extensions, one equation each:

(A1) force at its real point of application (cause (b) of docs/whole_body.md): the moment of Fec about the
     ground is taken at the hand e instead of at the CoM,
         p = c - M z alpha cdd + alpha (e_z Fec_xy - (e_xy - c_xy) Fec_z),
     alpha = 1 / (M g - Fec_z); at rest with Fec = F it is the exact static moment balance.

(A2) rigid body with a moving arm: the body (all links but the arm) is held still by the
     whole-body controller; the arm moves with the hand. Moment balance about the world origin O
     on the ground (exact for flat ground and a still body):
         p_x = (M g c_x + e_z F_x - e_x F_z - dL_O,y) / (M g - F_z)
         p_y = (M g c_y + e_z F_y - e_y F_z + dL_O,x) / (M g - F_z)
     with the whole-body CoM c = c_0 + Lc (e - e_0) (the arm's weight moves with the hand) and
     the rate of angular momentum about O dL_O = Ll edd (the arm's moment of momentum);
     Lc = Ag_lin,arm J+ / M and Ll = (Ag_ang,arm + [c]x Ag_lin,arm) J+, Ag the centroidal
     momentum matrix (Pinocchio), J+ the dynamically consistent inverse of the hand Jacobian
     over the arm's joints (:func:`arm_momentum_terms`). The full hand force F enters, not Fec:
     the momentum Me edd that Eq. 9 subtracts is inside dL_O and c. (With the QP of the study's
     ``consistent`` mode J+ is the Euclidean pseudo-inverse, see ``inverse``.)

Robot-agnostic: a Pinocchio model, a hand frame and the arm's joint names.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ocp_preview.errors import InvalidInputError
from ocp_preview.models.balance import GRAVITY_M_S2, zmp_alpha


def zmp_force_at_point(
    c_m: np.ndarray,
    cdd_m_s2: np.ndarray,
    fec_n: np.ndarray,
    point_m: np.ndarray,
    mass_kg: float,
    com_height_m: float,
    gravity_m_s2: float = GRAVITY_M_S2,
) -> np.ndarray:
    """Eq. A1: ZMP (..., 2) with Fec applied at ``point_m`` (..., 3) instead of the CoM.

    ``c_m``, ``cdd_m_s2``: horizontal CoM position and acceleration (..., 2); ``fec_n`` (..., 3).
    """
    fec = np.asarray(fec_n, dtype=float)
    e = np.asarray(point_m, dtype=float)
    c = np.asarray(c_m, dtype=float)
    alpha = zmp_alpha(mass_kg, fec[..., 2], gravity_m_s2)[..., None]
    moment = e[..., 2:3] * fec[..., :2] - (e[..., :2] - c) * fec[..., 2:3]
    return c - mass_kg * com_height_m * alpha * np.asarray(cdd_m_s2, dtype=float) + alpha * moment


@dataclass(frozen=True)
class ArmMomentumTerms:
    """Linearised momentum of the manipulating arm per hand motion, at one posture (at rest).

    Attributes:
        mass_kg: total robot mass M (kg).
        arm_mass_kg: mass of the arm's links (kg).
        com_0: (3,) whole-body CoM at the posture (m).
        hand_0: (3,) hand position at the posture (m).
        com_per_hand: (3, 3) Lc = dc / de, whole-body CoM shift per hand displacement (-).
        momentum_per_hand_kg: (3, 3) linear momentum of the arm per hand velocity (kg).
        moment_per_hand_kg_m: (3, 3) Ll, angular momentum of the arm about the world origin
            per hand velocity (kg m); its rate per hand acceleration.
        me_kg: (3, 3) operational-space mass of the hand over the arm's joints (kg).
    """

    mass_kg: float
    arm_mass_kg: float
    com_0: np.ndarray
    hand_0: np.ndarray
    com_per_hand: np.ndarray
    momentum_per_hand_kg: np.ndarray
    moment_per_hand_kg_m: np.ndarray
    me_kg: np.ndarray


def _skew(x: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


def arm_velocity_indices(model: pin.Model, arm_joints: Sequence[str]) -> np.ndarray:
    """Indices in v of the named one-DoF joints."""
    idx = []
    for name in arm_joints:
        if not model.existJointName(name):
            raise InvalidInputError("arm_joints", f"model has no joint {name!r}")
        jid = model.getJointId(name)
        if model.nvs[jid] != 1:
            raise InvalidInputError("arm_joints", f"joint {name!r} is not one-DoF")
        idx.append(model.idx_vs[jid])
    return np.array(idx, dtype=int)


def arm_momentum_terms(
    model: pin.Model,
    q: np.ndarray,
    hand_frame: str,
    arm_joints: Sequence[str],
    subtree_root: str | None = None,
    inverse: str = "dynamic",
) -> ArmMomentumTerms:
    """Lc, momentum and moment per hand motion of the arm at q (robot at rest).

    ``arm_joints``: the joints the hand task moves (e.g. shoulder and elbow); the other joints
    are held (locked) and the hand's motion is distributed over ``arm_joints`` by the
    dynamically consistent inverse J+ = H_a^-1 J_a^T Me of the arm (H_a the arm block of the
    joint-space mass matrix: the links beyond the last arm joint move rigidly).
    ``subtree_root`` (default: the first arm joint) names the arm's mass for ``arm_mass_kg``.
    ``inverse="euclidean"`` distributes the hand motion by the Euclidean pseudo-inverse of J_a
    instead: what a QP whose hand task is stiff and whose arm posture is held in the null space
    of the hand task realises (:mod:`ocp_preview.wbc.null_space`).
    """
    if inverse not in ("dynamic", "euclidean"):
        raise InvalidInputError("inverse", f"expected 'dynamic' or 'euclidean', got {inverse!r}")
    q = np.asarray(q, dtype=float)
    if not model.existFrame(hand_frame):
        raise InvalidInputError("hand_frame", f"model has no frame {hand_frame!r}")
    idx = arm_velocity_indices(model, arm_joints)
    data = model.createData()
    nv = model.nv
    pin.computeJointJacobians(model, data, q)
    pin.framesForwardKinematics(model, data, q)
    H = pin.crba(model, data, q)
    H = np.triu(H) + np.triu(H, 1).T
    fid = model.getFrameId(hand_frame)
    J = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
    Ja = J[:, idx]
    Ha = H[np.ix_(idx, idx)]
    HinvJt = np.linalg.solve(Ha, Ja.T)
    me = np.linalg.inv(Ja @ HinvJt)
    me = 0.5 * (me + me.T)
    jplus = HinvJt @ me if inverse == "dynamic" else np.linalg.pinv(Ja)  # (n_arm, 3)
    Ag = pin.computeCentroidalMap(model, data, q)
    com = pin.centerOfMass(model, data, q).copy()
    mass = float(data.mass[0])
    ag_lin = Ag[:3, idx] @ jplus
    ag_ang = Ag[3:, idx] @ jplus
    moment_o = ag_ang + _skew(com) @ ag_lin
    root = arm_joints[0] if subtree_root is None else subtree_root
    pin.centerOfMass(model, data, q, np.zeros(nv), True)
    arm_mass = float(data.mass[model.getJointId(root)])
    return ArmMomentumTerms(
        mass_kg=mass,
        arm_mass_kg=arm_mass,
        com_0=com,
        hand_0=data.oMf[fid].translation.copy(),
        com_per_hand=ag_lin / mass,
        momentum_per_hand_kg=ag_lin,
        moment_per_hand_kg_m=moment_o,
        me_kg=me,
    )


def zmp_rigid_body_arm(
    terms: ArmMomentumTerms,
    e_m: np.ndarray,
    edd_m_s2: np.ndarray,
    f_n: np.ndarray,
    gravity_m_s2: float = GRAVITY_M_S2,
) -> np.ndarray:
    """Eq. A2: ZMP (n, 2) of the still body with the moving arm, for hand positions ``e_m``
    (n, 3), accelerations ``edd_m_s2`` (n, 3) and hand forces ``f_n`` (n, 3) (world, SI)."""
    e = np.atleast_2d(np.asarray(e_m, dtype=float))
    edd = np.atleast_2d(np.asarray(edd_m_s2, dtype=float))
    f = np.atleast_2d(np.asarray(f_n, dtype=float))
    mg = terms.mass_kg * gravity_m_s2
    alpha = zmp_alpha(terms.mass_kg, f[:, 2], gravity_m_s2)[:, None]
    c = terms.com_0 + (e - terms.hand_0) @ terms.com_per_hand.T
    dl = edd @ terms.moment_per_hand_kg_m.T
    moment = e[:, 2:3] * f[:, :2] - e[:, :2] * f[:, 2:3]
    moment_rate = np.column_stack([-dl[:, 1], dl[:, 0]])
    return alpha * (mg * c[:, :2] + moment + moment_rate)


def constrained_hand_mass(
    model: pin.Model, q: np.ndarray, hand_frame: str, contact_frames: Sequence[str],
) -> np.ndarray:
    """(3, 3) operational-space mass of the hand of the floating-base robot whose contact
    frames are held still (6D each): Me_c = (J H_c^-1 J^T)^-1 with the constrained inverse
    inertia H_c^-1 = H^-1 - H^-1 Jc^T (Jc H^-1 Jc^T)^-1 Jc H^-1 (kg).

    This is the mass that answers an unmodelled hand force instantaneously: the whole-body QP
    computes torques without F, so the simulator adds Me_c^-1 F to the hand acceleration the
    QP commanded (Eq. 7 with Me = Me_c when the hand task is realised exactly)."""
    q = np.asarray(q, dtype=float)
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    pin.framesForwardKinematics(model, data, q)
    H = pin.crba(model, data, q)
    H = np.triu(H) + np.triu(H, 1).T
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for name in (hand_frame, *contact_frames):
        if not model.existFrame(name):
            raise InvalidInputError("frame", f"model has no frame {name!r}")
    J = pin.getFrameJacobian(model, data, model.getFrameId(hand_frame), lwa)[:3]
    Jc = np.vstack([pin.getFrameJacobian(model, data, model.getFrameId(f), lwa)
                    for f in contact_frames])
    Hinv = np.linalg.inv(H)
    HJc = Hinv @ Jc.T
    Hc_inv = Hinv - HJc @ np.linalg.solve(Jc @ HJc, HJc.T)
    me = np.linalg.inv(J @ Hc_inv @ J.T)
    return 0.5 * (me + me.T)


def constrained_inverse_hand_mass(
    model: pin.Model, data: pin.Data, q: np.ndarray, hand_id: int, contact_ids: Sequence[int],
) -> np.ndarray:
    """(3, 3) Me_c^-1 = J H_c^-1 J^T (1/kg) of :func:`constrained_hand_mass` at ``q``, from the
    contact KKT system [H -Jc^T; Jc 0] [a; lambda] = [J^T; 0] (frame ids, ``data`` reused): the
    hand acceleration (m/s^2) per unit hand force (N) that the force adds to what the QP commands."""
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    H = pin.crba(model, data, q)
    H = np.triu(H) + np.triu(H, 1).T
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    J = pin.getFrameJacobian(model, data, hand_id, lwa)[:3]
    nv = model.nv
    if contact_ids:
        Jc = np.vstack([pin.getFrameJacobian(model, data, i, lwa) for i in contact_ids])
        nc = Jc.shape[0]
        kkt = np.block([[H, -Jc.T], [Jc, np.zeros((nc, nc))]])
        a = np.linalg.solve(kkt, np.vstack([J.T, np.zeros((nc, 3))]))[:nv]
    else:
        a = np.linalg.solve(H, J.T)
    w = J @ a
    return 0.5 * (w + w.T)
