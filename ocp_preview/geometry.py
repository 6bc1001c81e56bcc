"""Planar convex geometry of support polygons: hull and signed margin (m)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

from ocp_preview.errors import InvalidInputError


def convex_hull_2d(points_xy: np.ndarray) -> np.ndarray:
    """(k, 2) counter-clockwise convex hull of 2D points (scipy's Qhull); fewer than 3 distinct
    points are returned as they are."""
    pts = np.unique(np.asarray(points_xy, dtype=float).reshape(-1, 2), axis=0)
    if len(pts) < 3:
        return pts
    return pts[ConvexHull(pts).vertices]  # Qhull orders 2D hull vertices counter-clockwise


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


