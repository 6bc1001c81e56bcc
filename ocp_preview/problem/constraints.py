"""Hard balance constraints of the preview OCP: ZMP in the support polygon, terminal DCM.

Beyond the paper, which only penalises the ZMP error. Optional part of an instance
(``PreviewInstance.constraints``, JSON object ``constraints``):

- every previewed ZMP p_i (Eq. 1, with the K/C-dependent force Fec_i of Eq. 9 in the coupled mode,
  so nonlinear in K, C) lies inside support polygon i shrunk by ``zmp_margin_m``: its signed
  distance to every edge is >= the margin (Eq. C1);
- optionally, the terminal divergent component of motion (DCM, Eq. C2)
  xi_N = c_N + cd_N / omega, omega = sqrt(g / z), lies inside the terminal polygon shrunk by the
  same margin (Eq. C3): a capturability condition at the end of the horizon.

Polygons are the real support (not yet shrunk), vertices counter-clockwise, convex, at most
``MAX_POLYGON_VERTICES`` vertices (the solvers' compiled stage functions have that many edge rows;
a double-support hull of two rectangles has at most 8). Errors name the JSON field
(``constraints.support_polygons[3]``). This module is numpy only; the CasADi side is
:mod:`ocp_preview.problem.symbolic_constraints`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ocp_preview.errors import InvalidInputError
from ocp_preview.validation import as_float

MAX_POLYGON_VERTICES = 8
#: Relative tolerance of the convexity test (cross products of consecutive edges, m^2 scale).
_CONVEX_TOL = 1e-12


def validate_polygon(field: str, vertices: Any) -> np.ndarray:
    """A read-only (m, 2) array of a convex, counter-clockwise, finite polygon with 3 <= m <= 8 vertices.

    Refused (``InvalidInputError`` naming ``field``): not a list of [x, y] pairs, fewer than 3 or more
    than ``MAX_POLYGON_VERTICES`` vertices, non-finite values, repeated or collinear consecutive
    vertices, clockwise order, non-convex or self-intersecting (turning more than once around).
    """
    try:
        v = np.array(vertices, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(field, f"expected a list of [x, y] vertices: {exc}") from None
    if v.ndim != 2 or v.shape[1] != 2:
        raise InvalidInputError(field, f"expected a list of [x, y] vertices, got shape {v.shape}")
    m = v.shape[0]
    if not 3 <= m <= MAX_POLYGON_VERTICES:
        raise InvalidInputError(field, f"expected 3 to {MAX_POLYGON_VERTICES} vertices, got {m}")
    bad = np.argwhere(~np.isfinite(v))
    if bad.size:
        i, j = (int(x) for x in bad[0])
        raise InvalidInputError(f"{field}[{i}][{j}]", f"must be finite, got {v[i, j]}")
    edges = np.roll(v, -1, axis=0) - v
    lengths = np.linalg.norm(edges, axis=1)
    scale = float(np.max(lengths))
    if not scale > 0 or np.any(lengths <= 1e-9 * scale):
        raise InvalidInputError(field, "degenerate polygon: repeated vertices")
    nxt = np.roll(edges, -1, axis=0)
    cross = edges[:, 0] * nxt[:, 1] - edges[:, 1] * nxt[:, 0]
    tol = _CONVEX_TOL * scale**2
    if np.all(cross < -tol):
        raise InvalidInputError(field, "vertices are clockwise; expected counter-clockwise order")
    if np.any(np.abs(cross) <= tol):
        raise InvalidInputError(field, "degenerate polygon: collinear consecutive vertices")
    if np.any(cross < 0):
        raise InvalidInputError(field, "polygon is not convex (a right turn at a vertex)")
    turning = float(np.sum(np.arctan2(cross, np.einsum("ij,ij->i", edges, nxt))))
    if abs(turning - 2.0 * math.pi) > 1e-6:
        raise InvalidInputError(field, f"polygon winds {turning / (2 * math.pi):.3g} times (self-intersecting)")
    v.setflags(write=False)
    return v


def edge_halfplanes(polygon_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(normals (m, 2), offsets (m,)) of a CCW convex polygon: unit outward edge normals n_j and
    offsets b_j = n_j . v_j, so that the signed distance of p to edge j is b_j - n_j . p (> 0 inside)."""
    v = np.asarray(polygon_m, dtype=float)
    edge = np.roll(v, -1, axis=0) - v
    normal = np.column_stack([edge[:, 1], -edge[:, 0]]) / np.linalg.norm(edge, axis=1, keepdims=True)
    return normal, np.einsum("ij,ij->i", normal, v)


def edge_distances(polygon_m: np.ndarray, p_m: np.ndarray) -> np.ndarray:
    """Signed distances (..., m) of points p (..., 2) to every edge (> 0 inside), Eq. C1's left side."""
    normal, offset = edge_halfplanes(polygon_m)
    return offset - np.asarray(p_m, dtype=float) @ normal.T


def dcm_omega(gravity_m_s2: float, com_height_m: float) -> float:
    """omega = sqrt(g / z) (1/s), the LIP's natural frequency (Eq. C2)."""
    return math.sqrt(gravity_m_s2 / com_height_m)


def dcm(c_m: np.ndarray, cd_m_s: np.ndarray, omega_s1: float) -> np.ndarray:
    """Divergent component of motion, Eq. C2: xi = c + cd / omega (m), per horizontal axis."""
    return np.asarray(c_m, dtype=float) + np.asarray(cd_m_s, dtype=float) / omega_s1


@dataclass(frozen=True)
class TerminalDcm:
    """Terminal capturability (Eq. C3): xi_N inside ``polygon_m`` (CCW, (m, 2)) shrunk by the margin."""

    polygon_m: np.ndarray
    kind: str = "dcm"

    def __post_init__(self) -> None:
        if self.kind != "dcm":
            raise InvalidInputError("constraints.terminal.kind", f"expected 'dcm', got {self.kind!r}")
        object.__setattr__(self, "polygon_m", validate_polygon("constraints.terminal.polygon", self.polygon_m))

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "polygon": self.polygon_m.tolist()}

    @classmethod
    def from_dict(cls, d: Any) -> TerminalDcm | None:
        if d is None:
            return None
        if not isinstance(d, dict):
            raise InvalidInputError("constraints.terminal", f"expected an object or null, got {type(d).__name__}")
        _check_keys("constraints.terminal", d, ("kind", "polygon"))
        return cls(polygon_m=d["polygon"], kind=d["kind"])


@dataclass(frozen=True)
class PreviewConstraints:
    """Hard constraints of one preview (Eqs. C1, C3).

    zmp_margin_m: margin (m, >= 0) by which every polygon is shrunk; support_polygons_m: N polygons
    (step i = 1..N is entry i-1), the real support of each previewed step; terminal: the terminal
    DCM constraint or None. The count N is checked by the instance.
    """

    zmp_margin_m: float
    support_polygons_m: tuple[np.ndarray, ...]
    terminal: TerminalDcm | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "zmp_margin_m", as_float("constraints.zmp_margin_m", self.zmp_margin_m, low=0.0))
        polys = self.support_polygons_m
        if isinstance(polys, np.ndarray) and polys.ndim == 3:
            polys = list(polys)
        if not isinstance(polys, (list, tuple)):
            raise InvalidInputError("constraints.support_polygons", f"expected a list of polygons, got "
                                    f"{type(polys).__name__}")
        checked: dict[int, np.ndarray] = {}  # a polygon object repeated over steps is checked once
        out = []
        for i, p in enumerate(polys):
            if id(p) not in checked:
                checked[id(p)] = validate_polygon(f"constraints.support_polygons[{i}]", p)
            out.append(checked[id(p)])
        object.__setattr__(self, "support_polygons_m", tuple(out))
        if self.terminal is not None and not isinstance(self.terminal, TerminalDcm):
            raise InvalidInputError("constraints.terminal", f"expected TerminalDcm or None, got {self.terminal!r}")

    @property
    def n_steps(self) -> int:
        return len(self.support_polygons_m)

    def truncated(self, n_steps: int) -> PreviewConstraints:
        """The first ``n_steps`` polygons (the terminal polygon is kept as it is)."""
        return replace(self, support_polygons_m=self.support_polygons_m[:n_steps])

    def to_dict(self) -> dict[str, Any]:
        return {"zmp_margin_m": self.zmp_margin_m,
                "support_polygons": [p.tolist() for p in self.support_polygons_m],
                "terminal": None if self.terminal is None else self.terminal.to_dict()}

    @classmethod
    def from_dict(cls, d: Any) -> PreviewConstraints | None:
        if d is None:
            return None
        if not isinstance(d, dict):
            raise InvalidInputError("constraints", f"expected an object or null, got {type(d).__name__}")
        _check_keys("constraints", d, ("zmp_margin_m", "support_polygons"), ("terminal",))
        return cls(d["zmp_margin_m"], d["support_polygons"], TerminalDcm.from_dict(d.get("terminal")))


def _check_keys(where: str, d: dict, required: tuple[str, ...], optional: tuple[str, ...] = ()) -> None:
    missing = [k for k in required if k not in d]
    if missing:
        raise InvalidInputError(f"{where}.{missing[0]}", "missing field")
    unknown = sorted(set(d) - set(required) - set(optional))
    if unknown:
        raise InvalidInputError(f"{where}.{unknown[0]}", f"unknown field (expected one of "
                                f"{sorted(required + optional)})")


def refuse_constraints(instance: Any, solver_name: str) -> None:
    """Raise ``InvalidInputError`` (one line, field ``constraints``) if the instance has constraints:
    the paper's scheme (closed form Eq. 14, Nelder-Mead over K, C) stays unconstrained."""
    if getattr(instance, "constraints", None) is not None:
        raise InvalidInputError("constraints", f"the {solver_name} solver is the paper's unconstrained scheme and "
                                "does not hold hard ZMP/DCM constraints; use the ipopt or fast solver")


# ---------------------------------------------------------------------- data for the solvers
#: Rows per step of the stage inequality h_i >= 0: MAX_POLYGON_VERTICES ZMP edges (Eq. C1), then
#: MAX_POLYGON_VERTICES terminal DCM edges (Eq. C3, used at step N only). Unused rows are padded with
#: a zero normal and offset 1, i.e. the constant, always satisfied row 1 >= 0.
N_ZMP_ROWS = MAX_POLYGON_VERTICES
N_DCM_ROWS = MAX_POLYGON_VERTICES
N_ROWS = N_ZMP_ROWS + N_DCM_ROWS
NP_CONSTRAINT_STAGE = 3 * N_ROWS  # per step: normals (N_ROWS x 2, row-major), then offsets


def _stacked_halfplanes(polygons: tuple[np.ndarray, ...], margin_m: float, rows: int) -> tuple[np.ndarray, np.ndarray]:
    """(normals (P, rows, 2), offsets (P, rows)) of P polygons at once (vectorised
    :func:`edge_halfplanes`, margin subtracted), padded with the rows 0 q <= 1."""
    count = np.array([len(v) for v in polygons])
    verts = np.zeros((len(polygons), rows, 2))
    for i, v in enumerate(polygons):
        verts[i, : len(v)] = v
    j = np.arange(rows)
    nxt = np.where(j[None, :] + 1 < count[:, None], j[None, :] + 1, 0)
    edge = np.take_along_axis(verts, nxt[:, :, None], axis=1) - verts
    real = j[None, :] < count[:, None]
    length = np.where(real, np.linalg.norm(edge, axis=2), 1.0)
    normals = np.where(real[:, :, None], np.stack([edge[:, :, 1], -edge[:, :, 0]], axis=2) / length[:, :, None], 0.0)
    offsets = np.where(real, np.einsum("ijk,ijk->ij", normals, verts) - margin_m, 1.0)
    return normals, offsets


def constraint_parameters(constraints: PreviewConstraints) -> np.ndarray:
    """(N, NP_CONSTRAINT_STAGE) per-step data of h_i = offsets - normals q_i >= 0, with q_i = [p_i] for
    the ZMP rows and [xi_i] for the DCM rows (margin already subtracted from the offsets)."""
    n = constraints.n_steps
    margin = constraints.zmp_margin_m
    nz, bz = _stacked_halfplanes(constraints.support_polygons_m, margin, N_ZMP_ROWS)
    nt = np.zeros((n, N_DCM_ROWS, 2))
    bt = np.ones((n, N_DCM_ROWS))
    if constraints.terminal is not None:
        tn, tb = _stacked_halfplanes((constraints.terminal.polygon_m,), margin, N_DCM_ROWS)
        nt[-1], bt[-1] = tn[0], tb[0]
    return np.hstack([np.concatenate([nz, nt], axis=1).reshape(n, 2 * N_ROWS), bz, bt])


def active_rows(constraints: PreviewConstraints, params: np.ndarray | None = None) -> np.ndarray:
    """(N, N_ROWS) mask of the rows that are real constraints (not padding); ``params``: the
    :func:`constraint_parameters` of ``constraints`` if already computed."""
    params = constraint_parameters(constraints) if params is None else params
    normals = params[:, : 2 * N_ROWS].reshape(-1, N_ROWS, 2)
    return np.any(normals != 0.0, axis=2)


# ---------------------------------------------------------------------- independent checks (numpy)
ACTIVE_TOL_M = 1e-6  # an edge row counts as active when its slack is within this of 0 (m)


@dataclass(frozen=True)
class ConstraintCheck:
    """Margins of a decision, computed in numpy from Eq. 1 (``ocp_preview.problem.cost``).

    zmp_m: previewed ZMP (N, 2); zmp_slack_m: per step min_j (distance to edge j) - margin (N,),
    >= 0 when Eq. C1 holds; dcm_m: terminal DCM (2,); dcm_slack_m: its slack (nan without terminal);
    n_active: number of edge rows (Eq. C1 and C3) whose slack is within ``ACTIVE_TOL_M`` of 0.
    """

    zmp_m: np.ndarray
    zmp_slack_m: np.ndarray
    dcm_m: np.ndarray
    dcm_slack_m: float
    n_active: int

    @property
    def worst_m(self) -> float:
        """The smallest slack of all constraints (>= 0: all hold)."""
        worst = float(np.min(self.zmp_slack_m))
        return worst if not np.isfinite(self.dcm_slack_m) else min(worst, self.dcm_slack_m)


def check_constraints(instance: Any, k_s2: np.ndarray, c_s1: np.ndarray, u_m_s3: np.ndarray) -> ConstraintCheck:
    """Eq. C1 and C3 slacks of the decision (K, C, u) of an instance with constraints."""
    from ocp_preview.problem.cost import evaluate_cost

    cons = instance.constraints
    if cons is None:
        raise InvalidInputError("constraints", "the instance has no constraints")
    ev = evaluate_cost(instance, k_s2, c_s1, u_m_s3)
    rows = [edge_distances(poly, ev.zmp_m[i]) - cons.zmp_margin_m for i, poly in enumerate(cons.support_polygons_m)]
    omega = dcm_omega(instance.gravity_m_s2, instance.com_height_m)
    xi = dcm(ev.com_m[-1, 0, :], ev.com_m[-1, 1, :], omega)  # Eq. C2 at step N
    dcm_slack = float("nan")
    if cons.terminal is not None:
        rows.append(edge_distances(cons.terminal.polygon_m, xi) - cons.zmp_margin_m)
        dcm_slack = float(np.min(rows[-1]))
    n_active = int(sum(np.count_nonzero(np.abs(r) <= ACTIVE_TOL_M) for r in rows))
    slack = np.array([np.min(r) for r in rows[: cons.n_steps]])
    return ConstraintCheck(ev.zmp_m, slack, xi, dcm_slack, n_active)
