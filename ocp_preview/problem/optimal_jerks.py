"""The paper's reduction (Sec. 3.2): CoM jerks in closed form, Eq. 14, for given gains K, C.

For fixed (K, C) the hand preview, hence Fec, alpha, Pu and D, do not depend on u, and the
ZMP is affine in U (also in the rigid-arm model, with the CoM position scaled by alpha M g and
its own offset D, docs/formulation.md section 10); Eq. 14 is the exact minimiser of sum w_p dp_i + w_ph |u_i|^2, so
f(K, C, U(K, C)) is the exact reduced cost that Nelder-Mead minimises over the 2N gains.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ocp_preview.models.arm_balance import rigid_arm_zmp_terms
from ocp_preview.models.balance import preview_matrices, zmp_alpha, zmp_disturbance
from ocp_preview.models.hand import HandPreview
from ocp_preview.problem.cost import body_reaction_offset, hand_error_terms, preview_hand_for
from ocp_preview.problem.instance import PreviewInstance


@dataclass(frozen=True)
class ZmpPreview:
    """Matrices of Eq. 3 for one horizon: P = Px chat + Pu U + D (per axis)."""

    px: np.ndarray  # (N, 3)
    pu: np.ndarray  # (N, N)
    d_m: np.ndarray  # (N, 2)
    alpha: np.ndarray  # (N,), 1/N


def zmp_preview(instance: PreviewInstance, hp: HandPreview) -> ZmpPreview:
    """Px, Pu, D of Eq. 3 with alpha and Fec produced by the hand preview ``hp`` (the rigid-arm
    model: its position scale and offset; body-reaction: the filter's addition, fixed for fixed K, C,
    joins the offset D, docs/formulation.md section 11)."""
    if instance.fec_mode.uses_arm:
        t = rigid_arm_zmp_terms(instance.arm, hp.e_m, instance.eref_m, hp.edd_m_s2, instance.f_n,
                                instance.mass_kg, instance.gravity_m_s2)
        px, pu = preview_matrices(instance.n_steps, instance.dt_s, instance.mass_kg, instance.com_height_m,
                                  t.alpha, t.scale)
        return ZmpPreview(px, pu, t.d_m + body_reaction_offset(instance, hp), t.alpha)
    alpha = zmp_alpha(instance.mass_kg, hp.fec_n[:, 2], instance.gravity_m_s2)
    px, pu = preview_matrices(instance.n_steps, instance.dt_s, instance.mass_kg,
                              instance.com_height_m, alpha)
    return ZmpPreview(px, pu, zmp_disturbance(instance.com_height_m, alpha, hp.fec_n), alpha)


def optimal_jerks(instance: PreviewInstance, zp: ZmpPreview) -> np.ndarray:
    """Eq. 14 for both axes: U = -(Pu^T Pu + w_ph/w_p I)^-1 Pu^T (Px chat - (Pbar - D)), (N x 2)."""
    w = instance.weights
    a = zp.pu.T @ zp.pu + (w.w_ph / w.w_p) * np.eye(instance.n_steps)
    rhs = zp.pu.T @ (zp.px @ instance.chat0 - (instance.pref_m - zp.d_m))
    return -scipy.linalg.cho_solve(scipy.linalg.cho_factor(a, check_finite=False), rhs,
                                   check_finite=False)


@dataclass(frozen=True)
class ReducedEvaluation:
    """f(K, C, U(K, C)) and the jerks U that Eq. 14 gives."""

    cost: float
    u_m_s3: np.ndarray
    zmp_m: np.ndarray


def reduced_cost(instance: PreviewInstance, k_s2: np.ndarray, c_s1: np.ndarray) -> ReducedEvaluation:
    """Exact reduced cost of Eq. 13 after eliminating u with Eq. 14."""
    w = instance.weights
    hp = preview_hand_for(instance, k_s2, c_s1)
    zp = zmp_preview(instance, hp)
    u = optimal_jerks(instance, zp)
    p = zp.px @ instance.chat0 + zp.pu @ u + zp.d_m
    cost = (w.w_e * float(np.sum(hand_error_terms(instance, hp)))
            + w.w_p * float(np.sum((p - instance.pref_m) ** 2))
            + w.w_eh * float(np.sum((k_s2 - instance.kbar_s2) ** 2 + (c_s1 - instance.cbar_s1) ** 2))
            + w.w_ph * float(np.sum(u**2)))
    return ReducedEvaluation(cost, u, p)
