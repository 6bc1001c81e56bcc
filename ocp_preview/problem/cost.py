"""Cost of Eq. 13 evaluated in numpy (docs/formulation.md section 4): the twin of the CasADi graph.

The CoM is stepped with the recursion of Eq. 2 (not the matrices of Eq. 3), so this module is an
independent computation against which the preview matrices and the symbolic cost are tested.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocp_preview.errors import InvalidInputError
from ocp_preview.models.arm_balance import zmp_rigid_arm
from ocp_preview.models.balance import com_step_matrices, zmp
from ocp_preview.models.body_reaction import body_reaction_zmp_offset
from ocp_preview.models.hand import HandPreview, preview_hand
from ocp_preview.problem.instance import PreviewInstance
from ocp_preview.validation import as_array


@dataclass(frozen=True)
class CostEvaluation:
    """Eq. 13 and its parts for one decision (K, C, u), with the previewed trajectories."""

    total: float
    hand: float  # sum w_e de_i
    balance: float  # sum w_p dp_i
    gain_regularisation: float  # sum w_eh ((K - Kbar)^2 + (C - Cbar)^2)
    jerk_regularisation: float  # sum w_ph |u|^2
    hand_preview: HandPreview
    com_m: np.ndarray  # (N, 3, 2): rows c, cd, cdd after each step; columns x, y
    zmp_m: np.ndarray  # (N, 2), Eq. 1 (or the rigid-arm model, docs/formulation.md section 10)


def check_decision(instance: PreviewInstance, k_s2: object, c_s1: object, u_m_s3: object
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate the shapes of a decision (K (N,), C (N,), u (N x 2))."""
    n = instance.n_steps
    return as_array("K", k_s2, (n,)), as_array("C", c_s1, (n,)), as_array("u", u_m_s3, (n, 2))


def preview_hand_for(instance: PreviewInstance, k_s2: np.ndarray, c_s1: np.ndarray) -> HandPreview:
    """Eqs. 10-12 over the instance's horizon for gains K, C."""
    return preview_hand(
        k_s2, c_s1, e0_m=instance.e0_m, ed0_m_s=instance.ed0_m_s, edd0_m_s2=instance.edd0_m_s2,
        a0_m_s2=instance.a0_m_s2, f0_n=instance.f0_n, f_n=instance.f_n, eref_m=instance.eref_m,
        edref_m_s=instance.edref_m_s, eddref_m_s2=instance.eddref_m_s2, me_kg=instance.me_kg,
        g_s1=instance.g_s1, dt_s=instance.dt_s, fec_mode=instance.fec_mode,
    )


def rollout_com(instance: PreviewInstance, u_m_s3: np.ndarray) -> np.ndarray:
    """CoM states after each step by Eq. 2, shape (N, 3, 2)."""
    a, b = com_step_matrices(instance.dt_s)
    (_, a01, a02), (_, _, a12), _ = a.tolist()
    b0, b1, b2 = b.tolist()
    (cx, cy), (vx, vy), (ax, ay) = np.asarray(instance.chat0, dtype=float).tolist()
    rows = []
    for ux, uy in np.asarray(u_m_s3, dtype=float)[: instance.n_steps].tolist():  # Eq. 2 on Python floats
        cx, vx, ax = cx + a01 * vx + a02 * ax + b0 * ux, vx + a12 * ax + b1 * ux, ax + b2 * ux
        cy, vy, ay = cy + a01 * vy + a02 * ay + b0 * uy, vy + a12 * ay + b1 * uy, ay + b2 * uy
        rows.append((cx, cy, vx, vy, ax, ay))
    return np.array(rows, dtype=float).reshape(-1, 3, 2)


def hand_error_terms(instance: PreviewInstance, hp: HandPreview) -> np.ndarray:
    """de_i of Eq. 13 (N,): w_pos |e - e*|^2 + w_vel |ed - ed*|^2 + w_acc |edd - edd*|^2."""
    w = instance.weights
    return (w.w_pos * np.sum((hp.e_m - instance.eref_m) ** 2, axis=1)
            + w.w_vel * np.sum((hp.ed_m_s - instance.edref_m_s) ** 2, axis=1)
            + w.w_acc * np.sum((hp.edd_m_s2 - instance.eddref_m_s2) ** 2, axis=1))


def body_reaction_offset(instance: PreviewInstance, hp: HandPreview) -> np.ndarray:
    """(N, 2) the body-reaction filter's ZMP addition along the hand preview (Eqs. B3-B4,
    docs/formulation.md section 11); zero for the other modes."""
    if instance.body_reaction is None:
        return np.zeros((instance.n_steps, 2))
    s0 = np.zeros((2, 2)) if instance.body_state0_m is None else instance.body_state0_m
    return body_reaction_zmp_offset(instance.body_reaction, instance.dt_s, s0, instance.f0_n, instance.edd0_m_s2,
                                    instance.f_n, hp.edd_m_s2)


def previewed_zmp(instance: PreviewInstance, hp: HandPreview, com: np.ndarray) -> np.ndarray:
    """(N, 2) ZMP of the instance's balance model along the hand preview and CoM states (N, 3, 2)."""
    if instance.fec_mode.uses_arm:  # section 10 (and the filter's addition, section 11)
        return zmp_rigid_arm(instance.arm, com[:, 0, :], com[:, 2, :], hp.e_m, instance.eref_m, hp.edd_m_s2,
                             instance.f_n, instance.mass_kg, instance.com_height_m,
                             instance.gravity_m_s2) + body_reaction_offset(instance, hp)
    return zmp(com[:, 0, :], com[:, 2, :], hp.fec_n, instance.mass_kg, instance.com_height_m,
               instance.gravity_m_s2)


def evaluate_cost(instance: PreviewInstance, k_s2: object, c_s1: object, u_m_s3: object
                  ) -> CostEvaluation:
    """Eq. 13 for the decision (K_i, C_i, u_i), i = 1..N."""
    k, c, u = check_decision(instance, k_s2, c_s1, u_m_s3)
    w = instance.weights
    hp = preview_hand_for(instance, k, c)
    com = rollout_com(instance, u)
    p = previewed_zmp(instance, hp, com)
    hand = w.w_e * float(np.sum(hand_error_terms(instance, hp)))
    balance = w.w_p * float(np.sum((p - instance.pref_m) ** 2))
    gains = w.w_eh * float(np.sum((k - instance.kbar_s2) ** 2 + (c - instance.cbar_s1) ** 2))
    jerk = w.w_ph * float(np.sum(u**2))
    return CostEvaluation(hand + balance + gains + jerk, hand, balance, gains, jerk, hp, com, p)


def gains_within_bounds(instance: PreviewInstance, k_s2: np.ndarray, c_s1: np.ndarray,
                        tol: float = 1e-9) -> bool:
    """True if K, C respect the instance's bounds (always True without bounds)."""
    b = instance.bounds
    if b is None:
        return True
    return bool(np.all(k_s2 >= b.k_min - tol) and np.all(k_s2 <= b.k_max + tol)
                and np.all(c_s1 >= b.c_min - tol) and np.all(c_s1 <= b.c_max + tol))


def constant_gains(instance: PreviewInstance, k_s2: float | None = None, c_s1: float | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """K, C held at one value over the horizon (default Kbar, Cbar)."""
    n = instance.n_steps
    k = instance.kbar_s2 if k_s2 is None else k_s2
    c = instance.cbar_s1 if c_s1 is None else c_s1
    if not (np.isfinite(k) and np.isfinite(c)):
        raise InvalidInputError("K/C", "constant gains must be finite")
    return np.full(n, float(k)), np.full(n, float(c))
