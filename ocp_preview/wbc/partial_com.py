"""CoM of the body without one subtree (cause (a) of docs/whole_body.md): position, Jacobian and drift.

The whole-body CoM c of a robot holding its hand out moves when the hand yields, because the arm
carries mass (iCub right arm: 2.17 kg of 28.36 kg). A CoM task on c then makes the rest of the
body move against the arm. The CoM of the body WITHOUT the subtree rooted at joint j,

    c_r = (M c - m_s c_s) / (M - m_s),     J_r = (M J_c - m_s J_s) / (M - m_s),

(m_s, c_s, J_s: mass, CoM and CoM Jacobian of the subtree) does not see the arm's motion, so a
task on c_r holds the body while the arm follows the hand impedance. The drift (Jdot v) of c_r is
built the same way from the classical accelerations of the link CoMs at vdot = 0.

Robot-agnostic: a Pinocchio model and a joint name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ocp_preview.errors import InvalidInputError


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (length 3), broadcast; np.cross's axis handling costs ~25 us a call."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def subtree_joints(model: pin.Model, root_joint: str) -> tuple[int, ...]:
    """Joint ids of the subtree rooted at ``root_joint`` (itself included)."""
    if not model.existJointName(root_joint):
        raise InvalidInputError("com_exclude_joint", f"model has no joint {root_joint!r}")
    root = model.getJointId(root_joint)
    out = [root]
    for j in range(root + 1, model.njoints):
        parent = model.parents[j]
        if parent in out:
            out.append(j)
    return tuple(out)


@dataclass(frozen=True)
class PartialCom:
    """CoM of the body without a subtree at one state (world frame).

    Attributes:
        position: (3,) c_r (m). jacobian: (3, nv) J_r. drift: (3,) Jdot_r v (m s^-2).
        velocity: (3,) J_r v (m s^-1). subtree_mass_kg: m_s. subtree_com: (3,) c_s (m).
    """

    position: np.ndarray
    jacobian: np.ndarray
    drift: np.ndarray
    velocity: np.ndarray
    subtree_mass_kg: float
    subtree_com: np.ndarray


class PartialComModel:
    """Evaluates :class:`PartialCom` for the subtree rooted at ``root_joint``."""

    def __init__(self, model: pin.Model, root_joint: str) -> None:
        self.model = model
        self.joints = subtree_joints(model, root_joint)
        self.masses = np.array([model.inertias[j].mass for j in self.joints])
        self.levers = np.array([model.inertias[j].lever for j in self.joints])
        self.subtree_mass_kg = float(self.masses.sum())
        self.total_mass_kg = float(sum(inertia.mass for inertia in model.inertias))
        if not self.subtree_mass_kg < self.total_mass_kg:
            raise InvalidInputError("com_exclude_joint", "the subtree holds the whole mass")

    def subtree_jacobian(self, data: pin.Data) -> np.ndarray:
        """(3, nv) Jacobian of the subtree CoM from ``data`` holding the joint Jacobians:
        sum_j m_j (J_j,lin - [R_j p_j]x J_j,ang) / m_s over the links at once (Pinocchio's
        ``jacobianSubtreeCenterOfMass`` writes into data.Jcom, which the QP reads)."""
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        jac = np.array([pin.getJointJacobian(self.model, data, j, lwa) for j in self.joints])  # (n, 6, nv)
        r = np.einsum("nij,nj->ni", np.array([data.oMi[j].rotation for j in self.joints]), self.levers)
        ang_x_r = _cross(jac[:, 3:].transpose(0, 2, 1), r[:, None, :])  # (n, nv, 3): -(r x J_ang)
        return np.einsum("n,nik->ik", self.masses, jac[:, :3] + ang_x_r.transpose(0, 2, 1)) / self.subtree_mass_kg

    def subtree_com(self, data: pin.Data) -> tuple[np.ndarray, np.ndarray]:
        """(c_s, drift_s) of the subtree from ``data`` holding forwardKinematics(q, v, 0): the
        mass-weighted link CoM positions and classical accelerations (all links at once: numpy's
        cross on single 3-vectors cost 30 us a call, most of the consistent QP's build)."""
        rot = np.array([data.oMi[j].rotation for j in self.joints])  # (n, 3, 3)
        pos = np.array([data.oMi[j].translation for j in self.joints])
        w = np.array([data.v[j].angular for j in self.joints])
        lin = np.array([data.v[j].linear for j in self.joints])
        dw = np.array([data.a[j].angular for j in self.joints])
        alin = np.array([data.a[j].linear for j in self.joints])
        p = self.levers
        v_p = lin + _cross(w, p)
        a_p = alin + _cross(dw, p) + _cross(w, v_p)
        m = self.masses[:, None]
        c = (m * (pos + np.einsum("nij,nj->ni", rot, p))).sum(axis=0)
        acc = (m * np.einsum("nij,nj->ni", rot, a_p)).sum(axis=0)
        return c / self.subtree_mass_kg, acc / self.subtree_mass_kg

    def position_velocity(self, data: pin.Data) -> tuple[np.ndarray, np.ndarray]:
        """(c_r (m), cd_r (m/s)) from ``data`` holding forwardKinematics(q, v) and the whole-body
        com[0], vcom[0] at (q, v) (e.g. after computeAllTerms)."""
        M, ms = self.total_mass_kg, self.subtree_mass_kg
        c_s, cd_s = np.zeros(3), np.zeros(3)
        for j, m, p in zip(self.joints, self.masses, self.levers, strict=True):
            oMi, vj = data.oMi[j], data.v[j]
            c_s += m * oMi.act(p)
            cd_s += m * (oMi.rotation @ (vj.linear + np.cross(vj.angular, p)))
        mr = M - ms
        return (M * data.com[0] - c_s) / mr, (M * data.vcom[0] - cd_s) / mr

    def evaluate(self, data: pin.Data, q: np.ndarray, v: np.ndarray) -> PartialCom:
        """c_r, J_r, drift at (q, v). ``data`` must hold the whole-body com / Jcom / acom[0]
        (drift at vdot = 0), the joint Jacobians and forwardKinematics at (q, v, 0)
        (WholeBodyQP's state after computeAllTerms and centerOfMass(q, v, 0))."""
        M, ms = self.total_mass_kg, self.subtree_mass_kg
        mr = M - ms
        c_s, drift_s = self.subtree_com(data)
        J_s = self.subtree_jacobian(data)
        c_r = (M * data.com[0] - ms * c_s) / mr
        J_r = (M * data.Jcom - ms * J_s) / mr
        drift_r = (M * data.acom[0] - ms * drift_s) / mr
        return PartialCom(position=c_r, jacobian=J_r, drift=drift_r, velocity=J_r @ v,
                          subtree_mass_kg=ms, subtree_com=c_s)


def partial_com_position(model: pin.Model, q: np.ndarray, root_joint: str) -> np.ndarray:
    """(3,) CoM of the body without the subtree of ``root_joint`` at q (m)."""
    pcm = PartialComModel(model, root_joint)
    data = model.createData()
    nv = model.nv
    pin.forwardKinematics(model, data, q, np.zeros(nv), np.zeros(nv))
    pin.centerOfMass(model, data, q, np.zeros(nv), np.zeros(nv))
    c_s, _ = pcm.subtree_com(data)
    M, ms = pcm.total_mass_kg, pcm.subtree_mass_kg
    return (M * data.com[0] - ms * c_s) / (M - ms)
