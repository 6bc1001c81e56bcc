"""Hand impedance preview (paper Eqs. 4, 9-12, docs/formulation.md section 3).

The right hand is a reduced fixed-base manipulator with operational-space mass ``Me`` (kg) and
``G = Jd J+`` (1/s), frozen over the horizon. The impedance gains are scalar: stiffness K (1/s^2)
and damping C (1/s), applied to all three axes. All vectors are in the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np


class FecMode(str, Enum):
    """Which force the balance model sees on the CoM (docs/formulation.md section 6)."""

    NONE = "none"  # C1: plain ZMP preview, Fec = 0
    DIRECT = "direct"  # C2: the hand force as if applied on the CoM, Fec = F
    COUPLED = "coupled"  # C3, C4: Eq. 9, Fec = F - Me edd (depends on K, C)
    RIGID_ARM = "rigid-arm"  # C3, C4 in the consistent mode: F at the hand, the arm's momentum (section 10)


def desired_acceleration(
    k_s2: np.ndarray,
    c_s1: np.ndarray,
    e_m: np.ndarray,
    ed_m_s: np.ndarray,
    eref_m: np.ndarray,
    edref_m_s: np.ndarray,
    eddref_m_s2: np.ndarray,
) -> np.ndarray:
    """Eq. 4: a = K (e* - e) + C (ed* - ed) + edd* (m/s^2); K, C broadcast over the last axis."""
    k = np.asarray(k_s2, dtype=float)[..., None]
    c = np.asarray(c_s1, dtype=float)[..., None]
    return k * (eref_m - e_m) + c * (edref_m_s - ed_m_s) + eddref_m_s2


def acceleration_offset(
    edd0_m_s2: np.ndarray,
    a0_m_s2: np.ndarray,
    f0_n: np.ndarray,
    ed0_m_s: np.ndarray,
    me_kg: np.ndarray,
    g_s1: np.ndarray,
) -> np.ndarray:
    """Constant b of Eq. 12 rewritten as edd_i = b + Me^-1 F_i + a_i - G ed_i (m/s^2)."""
    return edd0_m_s2 - np.linalg.solve(me_kg, f0_n) - a0_m_s2 + g_s1 @ ed0_m_s


@dataclass(frozen=True)
class HandPreview:
    """Previewed hand trajectory for steps i = 1..N (arrays N x 3, world frame, SI)."""

    e_m: np.ndarray
    ed_m_s: np.ndarray
    edd_m_s2: np.ndarray
    a_m_s2: np.ndarray
    fec_n: np.ndarray  # force transmitted to the CoM, Eq. 9 (coupled) or per fec_mode


def transmitted_force(f_n: np.ndarray, edd_m_s2: np.ndarray, me_kg: np.ndarray, mode: FecMode) -> np.ndarray:
    """Force on the CoM seen by the balance model (N x 3, N): Eq. 9 is Fec = F - Me edd; the
    rigid-arm model sees the full hand force F (at the hand, docs/formulation.md section 10)."""
    mode = FecMode(mode)
    if mode is FecMode.NONE:
        return np.zeros_like(np.asarray(f_n, dtype=float))
    if mode in (FecMode.DIRECT, FecMode.RIGID_ARM):
        return np.array(f_n, dtype=float)
    return np.asarray(f_n) - np.asarray(edd_m_s2) @ np.asarray(me_kg).T


def preview_hand(
    k_s2: np.ndarray,
    c_s1: np.ndarray,
    *,
    e0_m: np.ndarray,
    ed0_m_s: np.ndarray,
    edd0_m_s2: np.ndarray,
    a0_m_s2: np.ndarray,
    f0_n: np.ndarray,
    f_n: np.ndarray,
    eref_m: np.ndarray,
    edref_m_s: np.ndarray,
    eddref_m_s2: np.ndarray,
    me_kg: np.ndarray,
    g_s1: np.ndarray,
    dt_s: float,
    fec_mode: FecMode = FecMode.COUPLED,
) -> HandPreview:
    """Recursion of Eqs. 10-12 over the horizon for gains K_i, C_i (N,) and force F_i (N x 3)."""
    k = np.asarray(k_s2, dtype=float)
    c = np.asarray(c_s1, dtype=float)
    n = k.shape[0]
    g_s1 = np.asarray(g_s1, dtype=float)
    b = acceleration_offset(edd0_m_s2, a0_m_s2, f0_n, ed0_m_s, me_kg, g_s1)
    # Everything in edd_i that does not depend on the state: b + Me^-1 F_i + edd*_i.
    drive = b + np.linalg.solve(me_kg, np.asarray(f_n, dtype=float).T).T + eddref_m_s2
    e_prev, ed_prev, edd_prev = (np.asarray(x, dtype=float) for x in (e0_m, ed0_m_s, edd0_m_s2))
    e = np.empty((n, 3))
    ed = np.empty((n, 3))
    edd = np.empty((n, 3))
    half_dt2 = dt_s**2 / 2.0
    for i in range(n):
        e_prev = e_prev + dt_s * ed_prev + half_dt2 * edd_prev  # Eq. 10
        ed_prev = ed_prev + dt_s * edd_prev
        # Eq. 12 with a_i of Eq. 4 (the edd*_i of a_i is inside ``drive``)
        edd_prev = (drive[i] + k[i] * (eref_m[i] - e_prev) + c[i] * (edref_m_s[i] - ed_prev)
                    - g_s1 @ ed_prev)
        e[i], ed[i], edd[i] = e_prev, ed_prev, edd_prev
    a = desired_acceleration(k, c, e, ed, eref_m, edref_m_s, eddref_m_s2)
    return HandPreview(e, ed, edd, a, transmitted_force(f_n, edd, me_kg, fec_mode))
