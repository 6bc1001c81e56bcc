"""ZMP measured from contact forces, support polygon, and the LIP ZMP of Eq. 1.

- :func:`zmp_from_contacts`: the centre of pressure of the measured contact forces on the ground
  plane z = z_ground, p = sum(x_i f_z,i - (z_i - z_g) f_x,i) / sum f_z,i (and likewise for y):
  the point of the plane about which the contact forces have no horizontal moment (for a flat
  ground this is the ZMP).
- :class:`MovingAverage`: the ~10 ms filter docs/whole_body.md asks for before metrics (DART reports
  fewer sphere contacts than expected in some steps and rare 1 ms force spikes).
- :func:`convex_hull_2d`, :class:`ConvexPolygon`, :func:`polygon_margin`: support polygon and
  signed distance to it.
- :func:`lip_zmp`: Eq. 1, p = c - M z alpha cdd + z alpha Fec_xy, alpha = 1/(M g - Fec_z).
- :func:`static_zmp_with_hand_force`: exact static ZMP of a robot at rest under a force applied
  at a point e (moment balance), to compare with Eq. 1 in the quasi-static case: Eq. 1 puts the
  force at the CoM height z, so the two differ by (e_z - z) F_xy / (M g - F_z).
"""

from __future__ import annotations

import math

import numpy as np

from ocp_preview.errors import InvalidInputError
from ocp_preview.geometry import ConvexPolygon, convex_hull_2d, polygon_margin
from ocp_preview.models.balance import zmp, zmp_alpha

__all__ = [
    "ConvexPolygon", "MovingAverage", "convex_hull_2d", "lip_zmp", "polygon_margin",
    "static_zmp_with_hand_force", "zmp_from_contacts",
]


def zmp_from_contacts(
    points: np.ndarray, forces: np.ndarray, ground_z_m: float = 0.0, min_normal_n: float = 1e-6
) -> np.ndarray:
    """(2,) centre of pressure (m) of contact forces on the robot; NaN if sum f_z < min_normal_n.

    ``points``, ``forces``: (n, 3) world-frame contact points (m) and forces on the robot (N).
    """
    points = np.asarray(points, dtype=float)
    forces = np.asarray(forces, dtype=float)
    if points.ndim != 2 or points.shape[1:] != (3,):  # (n, 3) arrays, the simulator's, pass as they are
        points = points.reshape(-1, 3)
    if forces.ndim != 2 or forces.shape[1:] != (3,):
        forces = forces.reshape(-1, 3)
    if points.shape != forces.shape:
        raise InvalidInputError("forces", f"shape {forces.shape} != points {points.shape}")
    fz = forces[:, 2].sum()
    if not fz >= min_normal_n:
        return np.full(2, np.nan)
    dz = points[:, 2] - ground_z_m
    px = (points[:, 0] @ forces[:, 2] - dz @ forces[:, 0]) / fz
    py = (points[:, 1] @ forces[:, 2] - dz @ forces[:, 1]) / fz
    return np.array([px, py])


class MovingAverage:
    """Causal moving average of the last ``window`` samples of a vector signal; samples whose
    first component is NaN (no contact) are skipped.

    Per sample: one row write, O(1) bookkeeping of which slots hold a valid sample, and one sum
    over the window (the same ``sum / count`` numpy's ``mean`` computes, so the numbers are those
    of the plain mean of the valid samples; a running sum would drift from them).
    """

    def __init__(self, window: int, dim: int) -> None:
        if window < 1:
            raise InvalidInputError("window", f"must be >= 1, got {window}")
        self._buf = np.full((window, dim), np.nan)
        self._valid = [False] * window
        self._n_valid = 0
        self._k = 0

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Push one sample, return the current average (NaN until a finite sample arrived)."""
        window = len(self._valid)
        slot = self._k % window
        self._buf[slot] = x
        self._k += 1
        valid = math.isfinite(self._buf[slot, 0])
        self._n_valid += valid - self._valid[slot]
        self._valid[slot] = valid
        if self._n_valid == window:
            return np.add.reduce(self._buf, axis=0) / window
        if self._n_valid == 0:
            return np.full(self._buf.shape[1], np.nan)
        return self._buf[np.isfinite(self._buf[:, 0])].mean(axis=0)


def _alpha(mass_kg: float, fec_z_n: float, g_mps2: float) -> float:
    return float(zmp_alpha(mass_kg, np.array([fec_z_n]), g_mps2)[0])


def lip_zmp(
    com_xy_m: np.ndarray,
    com_acc_xy_mps2: np.ndarray,
    fec_n: np.ndarray,
    mass_kg: float,
    com_height_m: float,
    g_mps2: float = 9.81,
) -> np.ndarray:
    """Eq. 1: p = c - M z alpha cdd + z alpha Fec_xy, alpha = 1 / (M g - Fec_z); (2,) m."""
    return zmp(np.asarray(com_xy_m, dtype=float), np.asarray(com_acc_xy_mps2, dtype=float),
               np.asarray(fec_n, dtype=float), mass_kg, com_height_m, g_mps2)


def static_zmp_with_hand_force(
    com_m: np.ndarray, point_m: np.ndarray, force_n: np.ndarray, mass_kg: float,
    g_mps2: float = 9.81,
) -> np.ndarray:
    """Exact static ZMP (m) of a robot at rest with a force ``force_n`` applied at ``point_m``:
    p = (M g c_xy + e_z F_xy - e_xy F_z) / (M g - F_z) (moment balance about p, ground z = 0)."""
    c = np.asarray(com_m, dtype=float)
    e = np.asarray(point_m, dtype=float)
    f = np.asarray(force_n, dtype=float)
    alpha = _alpha(mass_kg, f[2], g_mps2)
    return alpha * (mass_kg * g_mps2 * c[:2] + e[2] * f[:2] - e[:2] * f[2])
