"""Swing-foot references of the scenario's footstep plan (for the walking whole-body tasks).

Between two placements of the same foot the sole frame moves with a quintic s5 in x (and y),
and lifts by ``clearance_m`` 64 s^3 (1 - s)^3 in z (zero position, velocity and acceleration at
lift-off and touch-down, peak ``clearance_m`` at mid-swing), s = (t - t_lift) / (t_land - t_lift).
The sole stays flat (no rotation). World frame, z = 0 is the ground; positions are the sole
frame's origin (m), with exact derivatives (m/s, m/s^2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocp_preview.errors import InvalidInputError
from ocp_preview.scenario.scenario import Footstep, Scenario, footsteps

SIDES = ("left", "right")


@dataclass(frozen=True)
class FootReference:
    """Sole-frame reference of one foot at times t: position, velocity, acceleration (n x 3) and
    whether the plan has the foot on the ground (n,)."""

    position_m: np.ndarray
    velocity_m_s: np.ndarray
    acceleration_m_s2: np.ndarray
    planned_contact: np.ndarray


def _placements(sc: Scenario, side: str) -> list[Footstep]:
    if side not in SIDES:
        raise InvalidInputError("side", f"expected one of {SIDES}, got {side!r}")
    return sorted((f for f in footsteps(sc) if f.side == side), key=lambda f: f.t_on_s)


def foot_reference(sc: Scenario, side: str, t_s: np.ndarray, clearance_m: float = 0.025) -> FootReference:
    """Reference of the ``side`` sole frame over ``t_s`` (s), following the footstep plan."""
    if not clearance_m >= 0:
        raise InvalidInputError("clearance_m", f"must be >= 0, got {clearance_m}")
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    steps = _placements(sc, side)
    pos = np.zeros((t.size, 3))
    vel = np.zeros((t.size, 3))
    acc = np.zeros((t.size, 3))
    contact = np.zeros(t.size, dtype=bool)
    eps = 1e-9
    for i, t_raw in enumerate(t):
        ti = max(t_raw, steps[0].t_on_s)  # before the run: standing on the first placement
        for k, f in enumerate(steps):
            if f.t_on_s - eps <= ti <= f.t_off_s + eps:  # standing on this placement
                pos[i] = (f.x_m, f.y_m, 0.0)
                contact[i] = True
                break
            nxt = steps[k + 1] if k + 1 < len(steps) else None
            if nxt is not None and f.t_off_s < ti < nxt.t_on_s:  # swinging from f to nxt
                dur = nxt.t_on_s - f.t_off_s
                s = (ti - f.t_off_s) / dur
                p5 = 10 * s**3 - 15 * s**4 + 6 * s**5
                v5 = (30 * s**2 - 60 * s**3 + 30 * s**4) / dur
                a5 = (60 * s - 180 * s**2 + 120 * s**3) / dur**2
                d = np.array([nxt.x_m - f.x_m, nxt.y_m - f.y_m])
                pos[i, :2] = (f.x_m, f.y_m) + d * p5
                vel[i, :2] = d * v5
                acc[i, :2] = d * a5
                # z = 64 h s^3 (1 - s)^3
                pos[i, 2] = 64 * clearance_m * s**3 * (1 - s) ** 3
                vel[i, 2] = 64 * clearance_m * (3 * s**2 * (1 - s) ** 3 - 3 * s**3 * (1 - s) ** 2) / dur
                acc[i, 2] = 64 * clearance_m * (6 * s * (1 - s) ** 3 - 18 * s**2 * (1 - s) ** 2
                                                + 6 * s**3 * (1 - s)) / dur**2
                break
    return FootReference(pos, vel, acc, contact)
