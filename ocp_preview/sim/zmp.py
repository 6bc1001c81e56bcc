"""ZMP measured from contact forces, support polygon, and the LIP ZMP of Eq. 1.

- :func:`zmp_from_contacts`: the centre of pressure of the measured contact forces on the ground
  plane z = z_ground, p = sum(x_i f_z,i - (z_i - z_g) f_x,i) / sum f_z,i (and likewise for y):
  the point of the plane about which the contact forces have no horizontal moment (for a flat
  ground this is the ZMP).
- :class:`MovingAverage`: the ~10 ms filter SIM_NOTES.md asks for before metrics (DART reports
  fewer sphere contacts than expected in some steps and rare 1 ms force spikes).
- :func:`convex_hull_2d`, :class:`ConvexPolygon`, :func:`polygon_margin`: support polygon and
  signed distance to it.
- :func:`lip_zmp`: Eq. 1, p = c - M z alpha cdd + z alpha Fec_xy, alpha = 1/(M g - Fec_z).
- :func:`static_zmp_with_hand_force`: exact static ZMP of a robot at rest under a force applied
  at a point e (moment balance), to compare with Eq. 1 in the quasi-static case: Eq. 1 puts the
  force at the CoM height z, so the two differ by (e_z - z) F_xy / (M g - F_z).
"""

from __future__ import annotations

import numpy as np

from ocp_preview.errors import InvalidInputError


def zmp_from_contacts(
    points: np.ndarray, forces: np.ndarray, ground_z_m: float = 0.0, min_normal_n: float = 1e-6
) -> np.ndarray:
    """(2,) centre of pressure (m) of contact forces on the robot; NaN if sum f_z < min_normal_n.

    ``points``, ``forces``: (n, 3) world-frame contact points (m) and forces on the robot (N).
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    forces = np.asarray(forces, dtype=float).reshape(-1, 3)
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
    first component is NaN (no contact) are skipped."""

    def __init__(self, window: int, dim: int) -> None:
        if window < 1:
            raise InvalidInputError("window", f"must be >= 1, got {window}")
        self._buf = np.full((window, dim), np.nan)
        self._k = 0

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Push one sample, return the current average (NaN until a finite sample arrived)."""
        self._buf[self._k % len(self._buf)] = x
        self._k += 1
        valid = np.isfinite(self._buf[:, 0])
        if valid.all():
            return self._buf.mean(axis=0)
        if not valid.any():
            return np.full(self._buf.shape[1], np.nan)
        return self._buf[valid].mean(axis=0)


def convex_hull_2d(points_xy: np.ndarray) -> np.ndarray:
    """(k, 2) counter-clockwise convex hull of 2D points (Andrew's monotone chain)."""
    pts = np.unique(np.asarray(points_xy, dtype=float).reshape(-1, 2), axis=0)
    if len(pts) < 3:
        return pts

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[np.ndarray] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[np.ndarray] = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


class ConvexPolygon:
    """CCW convex polygon with precomputed inward edge normals (for per-step margins)."""

    def __init__(self, vertices: np.ndarray) -> None:
        self.vertices = np.asarray(vertices, dtype=float).reshape(-1, 2)
        if len(self.vertices) < 3:
            raise InvalidInputError("vertices", "a polygon needs at least 3 vertices")
        edge = np.roll(self.vertices, -1, axis=0) - self.vertices
        normal_in = np.stack([-edge[:, 1], edge[:, 0]], axis=1)
        self._normals = normal_in / np.linalg.norm(normal_in, axis=1, keepdims=True)
        self._offsets = np.einsum("ij,ij->i", self.vertices, self._normals)

    def margin(self, p_xy: np.ndarray) -> float:
        """Signed distance (m) from a point to the boundary: > 0 inside, NaN for NaN input."""
        p = np.asarray(p_xy, dtype=float)
        if not (np.isfinite(p[0]) and np.isfinite(p[1])):
            return float("nan")
        return float(np.min(self._normals @ p - self._offsets))


def polygon_margin(p_xy: np.ndarray, hull: np.ndarray) -> float:
    """Signed distance (m) from a point to the boundary of a CCW convex polygon: > 0 inside."""
    return ConvexPolygon(hull).margin(p_xy)


def _alpha(mass_kg: float, fec_z_n: float, g_mps2: float) -> float:
    denom = mass_kg * g_mps2 - fec_z_n
    if not denom > 0:
        raise InvalidInputError("Fec_z", f"M g - Fec_z must be > 0, got {denom}")
    return 1.0 / denom


def lip_zmp(
    com_xy_m: np.ndarray,
    com_acc_xy_mps2: np.ndarray,
    fec_n: np.ndarray,
    mass_kg: float,
    com_height_m: float,
    g_mps2: float = 9.81,
) -> np.ndarray:
    """Eq. 1: p = c - M z alpha cdd + z alpha Fec_xy, alpha = 1 / (M g - Fec_z); (2,) m."""
    fec = np.asarray(fec_n, dtype=float)
    alpha = _alpha(mass_kg, fec[2], g_mps2)
    return (np.asarray(com_xy_m, dtype=float)
            - mass_kg * com_height_m * alpha * np.asarray(com_acc_xy_mps2, dtype=float)
            + com_height_m * alpha * fec[:2])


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
