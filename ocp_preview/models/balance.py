"""LIP3D balance model with an external force on the CoM (paper Eqs. 1-3, docs/formulation.md section 2).

Per horizontal axis the state is ``chat = [c, cd, cdd]`` (m, m/s, m/s^2) and the input is the
CoM jerk ``u`` (m/s^3), held over one preview step of ``dt_s`` seconds.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ocp_preview.errors import InfeasibleModelError

GRAVITY_M_S2 = 9.81


def com_step_matrices(dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 2 as ``chat+ = A chat + B u`` for one axis. Returns A (3x3) and B (3,)."""
    a = np.array([[1.0, dt_s, dt_s**2 / 2.0], [0.0, 1.0, dt_s], [0.0, 0.0, 1.0]])
    b = np.array([dt_s**3 / 6.0, dt_s**2 / 2.0, dt_s])
    return a, b


def com_step(chat: np.ndarray, u: np.ndarray, dt_s: float) -> np.ndarray:
    """One step of Eq. 2. ``chat`` is (3, n_axes) or (3,), ``u`` is (n_axes,) or scalar."""
    a, b = com_step_matrices(dt_s)
    return a @ chat + np.multiply.outer(b, u)


def zmp_alpha(mass_kg: float, fec_z_n: np.ndarray, gravity_m_s2: float = GRAVITY_M_S2) -> np.ndarray:
    """alpha = 1 / (M g - Fec_z) (1/N) of Eq. 1; raises if M g - Fec_z <= 0 anywhere."""
    denom = mass_kg * gravity_m_s2 - np.asarray(fec_z_n, dtype=float)
    bad = np.flatnonzero(~(denom > 0.0))
    if bad.size:
        i = int(bad[0])
        raise InfeasibleModelError(
            f"Fec_z[{i}]",
            f"M g - Fec_z = {float(np.ravel(denom)[i]):.6g} N must be > 0 (the force on the CoM "
            "cannot lift the robot in the LIP model, Eq. 1)",
        )
    return 1.0 / denom


def zmp(
    c_m: np.ndarray,
    cdd_m_s2: np.ndarray,
    fec_n: np.ndarray,
    mass_kg: float,
    com_height_m: float,
    gravity_m_s2: float = GRAVITY_M_S2,
) -> np.ndarray:
    """ZMP of Eq. 1, p = c - M z alpha cdd + z alpha Fec|xy (m).

    Args:
        c_m: horizontal CoM position (..., 2).
        cdd_m_s2: horizontal CoM acceleration (..., 2).
        fec_n: 3D force applied on the CoM (..., 3), world frame.
    """
    fec_n = np.asarray(fec_n, dtype=float)
    alpha = zmp_alpha(mass_kg, fec_n[..., 2], gravity_m_s2)[..., None]
    return c_m - mass_kg * com_height_m * alpha * cdd_m_s2 + com_height_m * alpha * fec_n[..., :2]


def preview_matrices(
    n_steps: int, dt_s: float, mass_kg: float, com_height_m: float, alpha: np.ndarray,
    position_scale: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Px (N x 3) and the corrected Pu (N x N) of Eq. 3 for one axis.

    Row i (1-based) gives p_i; ``alpha`` (N,) holds alpha_i = 1/(M g - Fec_i|z).
    Pu[i, j] = (1 + 3(i-j) + 3(i-j)^2) dt^3/6 - dt M z alpha_i for j <= i (docs/formulation.md section 2;
    the paper misprints the last row's first entry). ``position_scale`` (N,), default 1: the factor
    s_i of the CoM position in p_i = s_i c_i - M z alpha_i cdd_i + D_i (alpha_i M g for the
    rigid-arm model, docs/formulation.md section 10).
    """
    i = np.arange(1, n_steps + 1, dtype=float)
    mz_alpha = mass_kg * com_height_m * np.asarray(alpha, dtype=float)
    s = np.ones(n_steps) if position_scale is None else np.asarray(position_scale, dtype=float)
    px = np.column_stack([s, s * i * dt_s, s * (i * dt_s) ** 2 / 2.0 - mz_alpha])
    position_part, lower = _jerk_to_position(n_steps, float(dt_s))
    pu = (position_part if position_scale is None else s[:, None] * position_part) - (dt_s * mz_alpha)[:, None] * lower
    return px, pu


@lru_cache(maxsize=32)
def _jerk_to_position(n_steps: int, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(1 + 3d + 3d^2) dt^3/6 for d = i - j >= 0 (else 0), and the lower-triangular ones."""
    i = np.arange(n_steps, dtype=float)
    d = i[:, None] - i[None, :]
    lower = (d >= 0).astype(float)
    pos = (1.0 + 3.0 * d + 3.0 * d**2) * dt_s**3 / 6.0 * lower
    pos.setflags(write=False)
    lower.setflags(write=False)
    return pos, lower


def zmp_disturbance(com_height_m: float, alpha: np.ndarray, fec_n: np.ndarray) -> np.ndarray:
    """D of Eq. 3: D_i = z alpha_i Fec_i|xy, shape (N, 2) (m)."""
    return com_height_m * np.asarray(alpha)[:, None] * np.asarray(fec_n)[:, :2]
