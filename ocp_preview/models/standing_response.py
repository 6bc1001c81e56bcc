"""What the preview's models predict for a robot standing still under a hand force.

The robot holds its CoM reference (c = c_0, cdd = 0 in the balance model) and its hand
reference with constant gains K, C while a known force F(t) acts on the hand. The hand follows
Eqs. 10-12 (``preview_hand``, from rest: b = 0); the ZMP follows one of the balance models:

- ``serial``: Eq. 1 with Fec = F - Me edd (Eq. 9) on the CoM at height z (the paper);
- ``serial-at-hand``: the same Fec applied at the hand (Eq. A1, cause (b) of docs/whole_body.md);
- ``rigid-arm``: the still body with the moving arm (Eq. A2): full F at the hand, the arm's
  weight shift and moment of momentum (``ArmMomentumTerms``).

Each returns the time series of the ZMP shift p - p_0 (n, 2), the CoM shift (n, 3), the hand
deviation e - e_0 (n, 3) and the horizontal force the ground takes (n, 3): Fec for the serial
models (the body is a LIP pushed by Fec), F - (momentum rate of the arm) for ``rigid-arm``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocp_preview.errors import InvalidInputError
from ocp_preview.models.arm_zmp import ArmMomentumTerms, zmp_force_at_point, zmp_rigid_body_arm
from ocp_preview.models.balance import zmp
from ocp_preview.models.hand import preview_hand

BALANCE_MODELS = ("serial", "serial-at-hand", "rigid-arm")


@dataclass(frozen=True)
class StandingPrediction:
    """Predicted response (arrays over the n force samples, world frame, SI)."""

    zmp_shift_m: np.ndarray
    com_shift_m: np.ndarray
    hand_dev_m: np.ndarray
    ground_force_n: np.ndarray


def predict_standing(
    k_s2: float,
    c_s1: float,
    force_n: np.ndarray,
    dt_s: float,
    me_kg: np.ndarray,
    arm: ArmMomentumTerms,
    com_height_m: float,
    balance_model: str,
) -> StandingPrediction:
    """Response to the force samples ``force_n`` (n, 3), one every ``dt_s``, from rest.

    ``arm`` gives the robot's mass, CoM and hand position at the posture (and the arm terms of
    ``rigid-arm``); ``me_kg`` the hand mass of Eqs. 10-12; ``com_height_m`` z of Eq. 1.
    """
    if balance_model not in BALANCE_MODELS:
        raise InvalidInputError("balance_model", f"expected one of {BALANCE_MODELS}, got {balance_model!r}")
    f = np.asarray(force_n, dtype=float)
    n = f.shape[0]
    e0 = arm.hand_0
    zero = np.zeros((n, 3))
    hp = preview_hand(np.full(n, float(k_s2)), np.full(n, float(c_s1)), e0_m=e0, ed0_m_s=np.zeros(3),
                      edd0_m_s2=np.zeros(3), a0_m_s2=np.zeros(3), f0_n=np.zeros(3), f_n=f,
                      eref_m=np.tile(e0, (n, 1)), edref_m_s=zero, eddref_m_s2=zero, me_kg=me_kg,
                      g_s1=np.zeros((3, 3)), dt_s=dt_s)
    c_xy = np.tile(arm.com_0[:2], (n, 1))
    mass = arm.mass_kg
    if balance_model == "serial":
        p = zmp(c_xy, np.zeros((n, 2)), hp.fec_n, mass, com_height_m)
        p0 = zmp(arm.com_0[:2], np.zeros(2), np.zeros(3), mass, com_height_m)
        com_shift, ground = zero, hp.fec_n
    elif balance_model == "serial-at-hand":
        p = zmp_force_at_point(c_xy, np.zeros((n, 2)), hp.fec_n, hp.e_m, mass, com_height_m)
        p0 = arm.com_0[:2]
        com_shift, ground = zero, hp.fec_n
    else:
        p = zmp_rigid_body_arm(arm, hp.e_m, hp.edd_m_s2, f)
        p0 = zmp_rigid_body_arm(arm, e0[None], np.zeros((1, 3)), np.zeros((1, 3)))[0]
        com_shift = (hp.e_m - e0) @ arm.com_per_hand.T
        ground = f - hp.edd_m_s2 @ arm.momentum_per_hand_kg.T
    return StandingPrediction(zmp_shift_m=p - p0, com_shift_m=com_shift, hand_dev_m=hp.e_m - e0,
                              ground_force_n=ground)
