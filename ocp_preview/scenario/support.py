"""Support polygons of a preview horizon from the scenario's footstep plan.

Step i = 1..N of the preview at t_k ends at t_k + i dt; its support is the convex hull of the soles
in contact then (single support: one sole rectangle; double support, including a landing instant:
the hull of both), the real support, not yet shrunk (the margin is part of the constraints). The
terminal DCM polygon is the support at the end of the horizon, t_k + N dt. Beyond the end of the
run the final placement (both feet side by side) holds.
"""

from __future__ import annotations

import numpy as np

from ocp_preview.errors import InvalidInputError
from ocp_preview.geometry import convex_hull_2d
from ocp_preview.problem.constraints import PreviewConstraints, TerminalDcm
from ocp_preview.scenario.scenario import Scenario, footsteps, in_contact, sole_corners_world

#: Default margin (m) by which the support is shrunk .
DEFAULT_ZMP_MARGIN_M = 0.005


def preview_support_polygons(sc: Scenario, t_k_s: float, n_steps: int, dt_s: float | None = None
                             ) -> list[np.ndarray]:
    """The N support polygons (CCW, (m, 2) each) of the steps ending at t_k + i dt, i = 1..N
    (``scenario.support_polygon`` at each of these times; steps with the same feet in contact share
    one array)."""
    if n_steps < 1:
        raise InvalidInputError("n_steps", f"must be >= 1, got {n_steps}")
    dt = sc.dt_s if dt_s is None else dt_s
    steps = footsteps(sc)
    hulls: dict[tuple[int, ...], np.ndarray] = {}  # one hull per contact set (a few per horizon, not N)
    out = []
    for i in range(1, n_steps + 1):
        t = t_k_s + dt * i
        key = tuple(j for j, f in enumerate(steps) if in_contact(f, t))
        if key not in hulls:
            hulls[key] = convex_hull_2d(np.vstack([sole_corners_world(sc, steps[j]) for j in key]))
        out.append(hulls[key])
    return out


def preview_constraints(sc: Scenario, t_k_s: float, n_steps: int, dt_s: float | None = None,
                        zmp_margin_m: float = DEFAULT_ZMP_MARGIN_M, terminal: bool = True) -> PreviewConstraints:
    """Eq. C1 (and, with ``terminal``, Eq. C3 on the support at t_k + N dt) for the preview at t_k."""
    polys = preview_support_polygons(sc, t_k_s, n_steps, dt_s)
    return PreviewConstraints(zmp_margin_m, tuple(polys), TerminalDcm(polys[-1]) if terminal else None)
