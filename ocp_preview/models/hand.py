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
    BODY_REACTION = "body-reaction"  # rigid-arm plus the body's filtered reaction to the arm (section 11)

    @property
    def uses_arm(self) -> bool:
        """The balance model has the arm terms Lc, Ll (rigid-arm, body-reaction)."""
        return self in (FecMode.RIGID_ARM, FecMode.BODY_REACTION)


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
    if mode is FecMode.DIRECT or mode.uses_arm:
        return np.array(f_n, dtype=float)
    return np.asarray(f_n) - np.asarray(edd_m_s2) @ np.asarray(me_kg).T


def _hand_recursion(k: np.ndarray, c: np.ndarray, drive: np.ndarray, eref_m: np.ndarray, edref_m_s: np.ndarray,
                    g_s1: np.ndarray, e0_m: np.ndarray, ed0_m_s: np.ndarray, edd0_m_s2: np.ndarray, dt_s: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """e_i, ed_i, edd_i (N x 3) of Eqs. 10 and 12, stepped on Python floats (per step a few
    3-vector operations, for which numpy's per-call cost dominates); ``drive``: b + Me^-1 F_i +
    edd*_i (N x 3)."""
    (g00, g01, g02), (g10, g11, g12), (g20, g21, g22) = np.asarray(g_s1, dtype=float).tolist()
    ex, ey, ez = np.asarray(e0_m, dtype=float).tolist()
    vx, vy, vz = np.asarray(ed0_m_s, dtype=float).tolist()
    ax, ay, az = np.asarray(edd0_m_s2, dtype=float).tolist()
    h = dt_s**2 / 2.0
    rows = []
    for ki, ci, (dx, dy, dz), (rx, ry, rz), (sx, sy, sz) in zip(
            k.tolist(), c.tolist(), drive.tolist(), eref_m.tolist(), edref_m_s.tolist(), strict=True):
        ex, ey, ez = ex + dt_s * vx + h * ax, ey + dt_s * vy + h * ay, ez + dt_s * vz + h * az  # Eq. 10
        vx, vy, vz = vx + dt_s * ax, vy + dt_s * ay, vz + dt_s * az
        # Eq. 12 with a_i of Eq. 4 (the edd*_i of a_i is inside ``drive``), minus G ed_i
        ax = dx + ki * (rx - ex) + ci * (sx - vx) - (g00 * vx + g01 * vy + g02 * vz)
        ay = dy + ki * (ry - ey) + ci * (sy - vy) - (g10 * vx + g11 * vy + g12 * vz)
        az = dz + ki * (rz - ez) + ci * (sz - vz) - (g20 * vx + g21 * vy + g22 * vz)
        rows.append((ex, ey, ez, vx, vy, vz, ax, ay, az))
    out = np.array(rows, dtype=float).reshape(-1, 9)
    return out[:, :3].copy(), out[:, 3:6].copy(), out[:, 6:].copy()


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
    g_s1 = np.asarray(g_s1, dtype=float)
    b = acceleration_offset(edd0_m_s2, a0_m_s2, f0_n, ed0_m_s, me_kg, g_s1)
    # Everything in edd_i that does not depend on the state: b + Me^-1 F_i + edd*_i.
    drive = b + np.linalg.solve(me_kg, np.asarray(f_n, dtype=float).T).T + eddref_m_s2
    e, ed, edd = _hand_recursion(k, c, drive, np.asarray(eref_m, dtype=float), np.asarray(edref_m_s, dtype=float),
                                 g_s1, e0_m, ed0_m_s, edd0_m_s2, dt_s)
    a = desired_acceleration(k, c, e, ed, eref_m, edref_m_s, eddref_m_s2)
    return HandPreview(e, ed, edd, a, transmitted_force(f_n, edd, me_kg, fec_mode))
