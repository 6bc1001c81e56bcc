"""The rigid-arm balance model of the preview OCP (docs/formulation.md section 10).

Moment balance about the ground point below the previewed CoM c (translation invariant, so it
holds while the robot walks), the body held by the whole-body QP and the manipulating arm
moving with the hand:

    p = c + alpha [ -M z cdd + e_z F_xy - (e_xy - c_xy) F_z + M g Lc_xy (e - e*) + S Ll edd ],

alpha = 1 / (M g - F_z) (1/N), e_z the hand height above the ground, F the full hand force
applied at the hand, Lc (3 x 3, -) the whole-body CoM shift per hand displacement (the arm's
weight moves with the hand; e - e* the hand's deviation from its reference), Ll (3 x 3, kg m)
the arm's moment of momentum about the ground point below the CoM per hand velocity (its rate
per hand acceleration) and S dL = (-dL_y, dL_x). Lc, Ll come from Pinocchio's centroidal
momentum matrix (:func:`ocp_preview.models.arm_zmp.arm_momentum_terms`) at one posture.

For fixed K, C the ZMP is affine in the CoM state (``rigid_arm_zmp_terms``): the CoM position
enters with the factor alpha M g instead of 1 (the lever of F_z), the rest is an offset D, so
Eq. 14 keeps its form.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ocp_preview.errors import InvalidInputError
from ocp_preview.models.arm_zmp import ArmMomentumTerms
from ocp_preview.models.balance import zmp_alpha
from ocp_preview.validation import as_array


@dataclass(frozen=True)
class RigidArm:
    """Arm terms of the rigid-arm model (world frame, at one posture).

    com_per_hand: (3, 3) Lc = dc / de, whole-body CoM shift per hand displacement (-).
    moment_per_hand_kg_m: (3, 3) Ll, the arm's angular momentum about the ground point below
        the CoM per hand velocity (kg m); JSON keys ``Lc``, ``Ll``.
    """

    com_per_hand: np.ndarray
    moment_per_hand_kg_m: np.ndarray

    def __post_init__(self) -> None:
        for name, key in (("com_per_hand", "arm.Lc"), ("moment_per_hand_kg_m", "arm.Ll")):
            value = as_array(key, getattr(self, name), (3, 3))
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    def to_dict(self) -> dict[str, Any]:
        return {"Lc": self.com_per_hand.tolist(), "Ll": self.moment_per_hand_kg_m.tolist()}

    @classmethod
    def from_dict(cls, d: Any) -> RigidArm | None:
        if d is None:
            return None
        if not isinstance(d, dict):
            raise InvalidInputError("arm", f"expected an object or null, got {type(d).__name__}")
        for key in ("Lc", "Ll"):
            if key not in d:
                raise InvalidInputError(f"arm.{key}", "missing field")
        unknown = sorted(set(d) - {"Lc", "Ll"})
        if unknown:
            raise InvalidInputError(f"arm.{unknown[0]}", "unknown field (expected one of ['Lc', 'Ll'])")
        return cls(com_per_hand=d["Lc"], moment_per_hand_kg_m=d["Ll"])


def _skew(x: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


def rigid_arm_from_terms(terms: ArmMomentumTerms) -> RigidArm:
    """Lc and Ll about the ground point below the CoM from the arm terms about the world origin
    (L_P = L_O - P x p_arm, P = (c_x, c_y, 0), p_arm the arm's linear momentum)."""
    below = np.array([terms.com_0[0], terms.com_0[1], 0.0])
    ll = terms.moment_per_hand_kg_m - _skew(below) @ terms.momentum_per_hand_kg
    return RigidArm(com_per_hand=terms.com_per_hand, moment_per_hand_kg_m=ll)


@dataclass(frozen=True)
class RigidArmZmpTerms:
    """p = scale c_xy - M z alpha cdd_xy + D (the rigid-arm model, affine in the CoM state).

    alpha: (n,) 1/N; scale: (n,) alpha M g (-); d_m: (n, 2) the offset D (m)."""

    alpha: np.ndarray
    scale: np.ndarray
    d_m: np.ndarray


def rigid_arm_zmp_terms(arm: RigidArm, e_m: np.ndarray, eref_m: np.ndarray, edd_m_s2: np.ndarray,
                        f_n: np.ndarray, mass_kg: float, gravity_m_s2: float) -> RigidArmZmpTerms:
    """alpha, scale and D of the rigid-arm ZMP for hand positions ``e_m``, references ``eref_m``,
    accelerations ``edd_m_s2`` and forces ``f_n`` (n, 3 each)."""
    e = np.atleast_2d(np.asarray(e_m, dtype=float))
    f = np.atleast_2d(np.asarray(f_n, dtype=float))
    edd = np.atleast_2d(np.asarray(edd_m_s2, dtype=float))
    mg = mass_kg * gravity_m_s2
    alpha = zmp_alpha(mass_kg, f[:, 2], gravity_m_s2)
    shift = (e - np.atleast_2d(eref_m)) @ arm.com_per_hand[:2].T  # whole-body CoM shift (n, 2)
    dl = edd @ arm.moment_per_hand_kg_m.T
    moment = (e[:, 2:3] * f[:, :2] - e[:, :2] * f[:, 2:3] + mg * shift
              + np.column_stack([-dl[:, 1], dl[:, 0]]))
    return RigidArmZmpTerms(alpha=alpha, scale=alpha * mg, d_m=alpha[:, None] * moment)


def zmp_rigid_arm(arm: RigidArm, c_m: np.ndarray, cdd_m_s2: np.ndarray, e_m: np.ndarray, eref_m: np.ndarray,
                  edd_m_s2: np.ndarray, f_n: np.ndarray, mass_kg: float, com_height_m: float,
                  gravity_m_s2: float) -> np.ndarray:
    """The rigid-arm ZMP (n, 2) (module docstring); ``c_m``, ``cdd_m_s2``: (n, 2) horizontal CoM
    position and acceleration, the hand arrays (n, 3) (world, SI)."""
    t = rigid_arm_zmp_terms(arm, e_m, eref_m, edd_m_s2, f_n, mass_kg, gravity_m_s2)
    c = np.atleast_2d(np.asarray(c_m, dtype=float))
    cdd = np.atleast_2d(np.asarray(cdd_m_s2, dtype=float))
    return t.scale[:, None] * c - (mass_kg * com_height_m * t.alpha)[:, None] * cdd + t.d_m
