"""The default experiment (docs/formulation.md section 9): footsteps, ZMP reference, hand path, hand force.

One frozen, validated, JSON-serialisable ``Scenario`` holds every number; the functions here turn
it into time series. All functions take arrays of times (s) and are exact (no sampling inside),
so the preview can ask for t_k + i dt, i = 1..N, at any t_k, also beyond the end of the run, where
every reference holds its final position with zero velocity and acceleration.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from ocp_preview.errors import InvalidInputError
from ocp_preview.geometry import convex_hull_2d, polygon_margin
from ocp_preview.robot import RobotGeometry
from ocp_preview.validation import as_array, as_float, as_int


@dataclass(frozen=True)
class ForceEvent:
    """A known hand force bump F_peak (1 - cos(2 pi s)) / 2, s = (t - t_c)/duration + 1/2 in [0, 1].

    t_center_s: centre of the bump (s); duration_s: its length (s); peak_n: peak force vector (N),
    world frame.
    """

    t_center_s: float
    duration_s: float
    peak_n: tuple[float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "t_center_s", as_float("force_events.t_center_s", self.t_center_s))
        object.__setattr__(self, "duration_s", as_float("force_events.duration_s", self.duration_s,
                                                        low=0.0, low_open=True))
        object.__setattr__(self, "peak_n", tuple(as_array("force_events.peak_n", self.peak_n, (3,))))

    def value(self, t_s: float) -> np.ndarray:
        """Force (3,) in N at one time t_s (s)."""
        s = (t_s - self.t_center_s) / self.duration_s + 0.5
        if s < 0.0 or s > 1.0:
            return np.zeros(3)
        return np.asarray(self.peak_n, dtype=float) * (0.5 * (1.0 - math.cos(2.0 * math.pi * s)))

    def force(self, t_s: np.ndarray) -> np.ndarray:
        """Force (len(t), 3) in N."""
        s = (np.asarray(t_s, dtype=float) - self.t_center_s) / self.duration_s + 0.5
        bump = np.where((s >= 0) & (s <= 1), 0.5 * (1 - np.cos(2 * math.pi * s)), 0.0)
        return bump[:, None] * np.asarray(self.peak_n)[None, :]


def _default_events() -> tuple[ForceEvent, ...]:
    return (ForceEvent(2.5, 0.5, (0.0, 5.0, 0.0)), ForceEvent(4.5, 0.5, (8.0, 0.0, 0.0)))


@dataclass(frozen=True)
class Scenario:
    """Walk, hand path and hand force of one experiment (SI units, world frame, z up, x forward).

    Timeline: double support until t_first_s, then n_walk_steps steps of t_step_s, each a
    t_ds_s double-support transfer then single support on the new foot; a closing step lands
    beside the last support foot, then a final t_ds_s transfer to the feet midpoint: the run
    ends at t_end_s = t_first_s + n_walk_steps t_step_s + t_ds_s.
    Support foot j = 1, 2, ... has its sole frame at x = (j - 1) step_length_m and
    y = -foot_y_m (odd j, right foot) or +foot_y_m (even j, left foot).

    The defaults are the paper's experiment (docs/formulation.md section 9); the robot's geometry (feet,
    soles, CoM height, hand home) has no default: :meth:`for_robot` takes it from a robot.
    """

    dt_s: float = 0.01
    t_first_s: float = 1.2
    t_step_s: float = 0.8
    t_ds_s: float = 0.2
    n_walk_steps: int = 7
    step_length_m: float = 0.05
    hand_walk_start_s: float = 1.0
    hand_lateral_amplitude_m: float = 0.10
    hand_lateral_period_s: float = 4.0
    force_events: tuple[ForceEvent, ...] = field(default_factory=_default_events)
    # the robot's geometry (keyword-only, no default: ``Scenario.for_robot``)
    foot_y_m: float = field(kw_only=True)
    sole_x_min_m: float = field(kw_only=True)
    sole_x_max_m: float = field(kw_only=True)
    sole_y_half_m: float = field(kw_only=True)
    com_height_m: float = field(kw_only=True)
    hand_home_m: tuple[float, float, float] = field(kw_only=True)

    def __post_init__(self) -> None:
        s = object.__setattr__
        for name in ("dt_s", "t_step_s", "t_ds_s", "com_height_m", "sole_y_half_m",
                     "hand_lateral_period_s", "foot_y_m"):
            s(self, name, as_float(name, getattr(self, name), low=0.0, low_open=True))
        for name in ("t_first_s", "step_length_m", "sole_x_min_m", "sole_x_max_m", "hand_walk_start_s",
                     "hand_lateral_amplitude_m"):
            s(self, name, as_float(name, getattr(self, name)))
        s(self, "n_walk_steps", as_int("n_walk_steps", self.n_walk_steps, low=0))
        if self.t_first_s < 0:
            raise InvalidInputError("t_first_s", f"must be >= 0, got {self.t_first_s}")
        if self.t_ds_s >= self.t_step_s:
            raise InvalidInputError("t_ds_s", f"must be < t_step_s = {self.t_step_s}, got {self.t_ds_s}")
        if self.sole_x_min_m >= self.sole_x_max_m:
            raise InvalidInputError("sole_x_min_m", f"must be < sole_x_max_m = {self.sole_x_max_m}")
        if self.hand_walk_start_s >= self.t_end_s:
            raise InvalidInputError("hand_walk_start_s", f"must be < t_end_s = {self.t_end_s}")
        s(self, "hand_home_m", tuple(as_array("hand_home_m", self.hand_home_m, (3,))))
        events = tuple(e if isinstance(e, ForceEvent) else ForceEvent(**e) for e in self.force_events)
        s(self, "force_events", events)

    # ------------------------------------------------------------------ derived
    @property
    def t_end_s(self) -> float:
        return self.t_first_s + self.n_walk_steps * self.t_step_s + self.t_ds_s

    @property
    def n_control_steps(self) -> int:
        """Number of preview updates over the run, t_k = k dt for k = 0..n-1."""
        return int(round(self.t_end_s / self.dt_s))

    @property
    def sole_centre_offset_m(self) -> float:
        """x of the sole rectangle's centre in the sole frame: the foot's ZMP reference point."""
        return 0.5 * (self.sole_x_min_m + self.sole_x_max_m)

    def with_changes(self, **changes: Any) -> Scenario:
        return replace(self, **changes)

    @classmethod
    def for_robot(cls, geometry: RobotGeometry, *, reference: RobotGeometry | None = None, quick: bool = False,
                  **changes: Any) -> Scenario:
        """The paper's experiment (``quick``: the short one) on a robot: feet, soles, CoM height and hand
        home from ``geometry`` (to the millimetre, ``RobotGeometry.scenario_fields``).

        ``reference``: the robot the experiment's numbers were chosen for (the paper's iCub). The
        experiment is then scaled to this robot by three rules: step length by the leg-length ratio,
        the hand's lateral amplitude by the arm-length ratio (both to the mm), the force peaks by
        the mass ratio (to 0.01 N). ``changes`` override any field afterwards.
        """
        base = cls.quick_fields() if quick else {}
        fields_ = {**base, **geometry.scenario_fields()}
        if reference is not None:
            leg = geometry.leg_length_m / reference.leg_length_m
            arm = geometry.arm_length_m / reference.arm_length_m
            mass = geometry.mass_kg / reference.mass_kg
            events = fields_.get("force_events", _default_events())
            fields_["step_length_m"] = round(cls.step_length_m * leg, 3)
            fields_["hand_lateral_amplitude_m"] = round(cls.hand_lateral_amplitude_m * arm, 3)
            fields_["force_events"] = tuple(
                ForceEvent(e.t_center_s, e.duration_s, tuple(round(f * mass, 2) for f in e.peak_n)) for e in events)
        return cls(**{**fields_, **changes})

    @staticmethod
    def quick_fields() -> dict[str, Any]:
        """A short walk (2 steps, 2.4 s) with one lateral and one longitudinal event, for smoke tests."""
        return {"t_first_s": 0.4, "n_walk_steps": 2, "hand_walk_start_s": 0.2,
                "force_events": (ForceEvent(1.1, 0.5, (0.0, 5.0, 0.0)), ForceEvent(1.9, 0.5, (8.0, 0.0, 0.0)))}

    @classmethod
    def quick(cls, geometry: RobotGeometry, **changes: Any) -> Scenario:
        """The short walk of :meth:`quick_fields` on a robot (``for_robot(geometry, quick=True)``)."""
        return cls.for_robot(geometry, quick=True, **changes)

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["force_events"] = [asdict(e) for e in self.force_events]
        return d

    @classmethod
    def from_dict(cls, d: Any, geometry: RobotGeometry | None = None) -> Scenario:
        """A scenario from its JSON object; with ``geometry``, the robot's fields the object leaves out
        come from the robot (as ``for_robot`` gives them), so a file need only say what it changes."""
        if not isinstance(d, dict):
            raise InvalidInputError("<scenario>", f"expected a JSON object, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise InvalidInputError(unknown[0], f"unknown scenario field (expected one of {sorted(known)})")
        d = dict(d)
        if geometry is not None:
            d = {**geometry.scenario_fields(), **d}
        missing = [f.name for f in fields(cls) if f.kw_only and f.name not in d]
        if missing:
            raise InvalidInputError(missing[0], "missing: the robot's geometry has no default (Scenario.for_robot)")
        if "force_events" in d:
            ev = d["force_events"]
            if not isinstance(ev, list):
                raise InvalidInputError("force_events", "expected a list of events")
            out = []
            for i, e in enumerate(ev):
                if not isinstance(e, dict) or set(e) != {"t_center_s", "duration_s", "peak_n"}:
                    raise InvalidInputError(f"force_events[{i}]",
                                            "expected an object with t_center_s, duration_s, peak_n")
                try:
                    out.append(ForceEvent(**e))
                except InvalidInputError as exc:  # name the event: force_events[1].peak_n[2]
                    message = str(exc)[len(exc.field) + 2:]
                    raise InvalidInputError(f"force_events[{i}]{exc.field[len('force_events'):]}",
                                            message) from None
            d["force_events"] = tuple(out)
        return cls(**d)


# ---------------------------------------------------------------------- footsteps
@dataclass(frozen=True)
class Footstep:
    """One foot placement: ``side`` 'right' or 'left', sole frame position (m), and the time
    interval during which that foot stands there (s; t_off_s = inf for the final placement)."""

    side: str
    x_m: float
    y_m: float
    t_on_s: float
    t_off_s: float


def footsteps(sc: Scenario) -> list[Footstep]:
    """Every placement of both feet over the run, in time order of landing."""
    y = {"right": -sc.foot_y_m, "left": sc.foot_y_m}
    t_step = [sc.t_first_s + (j - 1) * sc.t_step_s for j in range(1, sc.n_walk_steps + 1)]
    # the swing of step j (support foot j) lasts over its single support; the swing foot lands at
    # the start of step j + 1 on the position of support foot j + 1 (or beside foot n: closing step)
    placements: list[Footstep] = []
    last = {"right": (0.0, 0.0), "left": (0.0, 0.0)}  # (x, t_on)
    for j in range(1, sc.n_walk_steps + 1):
        support = "right" if j % 2 == 1 else "left"
        swing = "left" if support == "right" else "right"
        x_next = j * sc.step_length_m if j < sc.n_walk_steps else (j - 1) * sc.step_length_m
        t_lift = t_step[j - 1] + sc.t_ds_s
        t_land = t_step[j - 1] + sc.t_step_s
        x_old, t_on = last[swing]
        placements.append(Footstep(swing, x_old, y[swing], t_on, t_lift))
        last[swing] = (x_next, t_land)
    for side in ("right", "left"):
        x, t_on = last[side]
        placements.append(Footstep(side, x, y[side], t_on, math.inf))
    placements.sort(key=lambda f: (f.t_on_s, f.side))
    return placements


@functools.lru_cache(maxsize=64)
def _support_points(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Knot times (s) and ZMP reference knots (m) of the piecewise-linear p_bar (read-only arrays,
    computed once per scenario: the preview asks for them every update)."""
    times, points = _support_points_uncached(sc)
    times.setflags(write=False)
    points.setflags(write=False)
    return times, points


def _support_points_uncached(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    c = sc.sole_centre_offset_m
    mid0 = np.array([c, 0.0])
    times = [0.0, sc.t_first_s]
    points = [mid0, mid0]
    for j in range(1, sc.n_walk_steps + 1):
        centre = np.array([(j - 1) * sc.step_length_m + c, (-1 if j % 2 else 1) * sc.foot_y_m])
        t_j = sc.t_first_s + (j - 1) * sc.t_step_s
        times += [t_j + sc.t_ds_s, t_j + sc.t_step_s]
        points += [centre, centre]
    x_last = (sc.n_walk_steps - 1) * sc.step_length_m + c if sc.n_walk_steps else c
    end = np.array([x_last, 0.0])
    times.append(sc.t_end_s)
    points.append(end)
    return np.asarray(times), np.asarray(points)


def zmp_reference(sc: Scenario, t_s: np.ndarray) -> np.ndarray:
    """p_bar(t) (len(t), 2): support centre, linear transfer in double support, held after t_end."""
    knots_t, knots_p = _support_points(sc)
    t = np.clip(np.asarray(t_s, dtype=float), 0.0, sc.t_end_s)
    return np.column_stack([np.interp(t, knots_t, knots_p[:, 0]), np.interp(t, knots_t, knots_p[:, 1])])


#: Tolerance (s) of the contact test: knot times are sums of floats (1.2 + 7 * 0.8 is not exactly 6.8).
CONTACT_EPS_S = 1e-9


def in_contact(foot: Footstep, t_s: float) -> bool:
    """Whether a placement is in contact at t (its landing and lift-off instants included)."""
    return foot.t_on_s - CONTACT_EPS_S <= t_s <= foot.t_off_s + CONTACT_EPS_S


def feet_in_contact(sc: Scenario, t_s: float) -> list[Footstep]:
    """Placements in contact at t (a landing instant counts as double support)."""
    return [f for f in footsteps(sc) if in_contact(f, t_s)]


def sole_corners_world(sc: Scenario, foot: Footstep) -> np.ndarray:
    """(4, 2) corners of a sole rectangle in the world plane (feet are not yawed)."""
    xs = (foot.x_m + sc.sole_x_min_m, foot.x_m + sc.sole_x_max_m)
    ys = (foot.y_m - sc.sole_y_half_m, foot.y_m + sc.sole_y_half_m)
    return np.array([[xs[0], ys[0]], [xs[1], ys[0]], [xs[1], ys[1]], [xs[0], ys[1]]])


def support_polygon(sc: Scenario, t_s: float) -> np.ndarray:
    """Convex hull (counter-clockwise vertices, (M, 2)) of the soles in contact at t."""
    return convex_hull_2d(np.vstack([sole_corners_world(sc, f) for f in feet_in_contact(sc, t_s)]))


def support_margin(polygon: np.ndarray, p: np.ndarray) -> float:
    """Signed distance (m) of point p inside the convex polygon (>0 inside, <0 outside)."""
    return polygon_margin(p, polygon)


def support_y_limits(sc: Scenario, t_s: np.ndarray) -> np.ndarray:
    """Lateral extent (len(t), 2) of the support polygon (for Fig. 5)."""
    out = np.empty((len(t_s), 2))
    for i, t in enumerate(np.asarray(t_s, dtype=float)):
        ys = np.concatenate([sole_corners_world(sc, f)[:, 1] for f in feet_in_contact(sc, min(t, sc.t_end_s))])
        out[i] = ys.min(), ys.max()
    return out


# ---------------------------------------------------------------------- hand
def _s5(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    inside = (s > 0) & (s < 1)
    sc = np.clip(s, 0.0, 1.0)
    pos = 10 * sc**3 - 15 * sc**4 + 6 * sc**5
    vel = np.where(inside, 30 * sc**2 - 60 * sc**3 + 30 * sc**4, 0.0)
    acc = np.where(inside, 60 * sc - 180 * sc**2 + 120 * sc**3, 0.0)
    return pos, vel, acc


@functools.lru_cache(maxsize=64)
def walked_distance_m(sc: Scenario) -> float:
    """D_x = p_bar_x(T_end) - p_bar_x(0) (computed once per scenario)."""
    p = zmp_reference(sc, np.array([0.0, sc.t_end_s]))
    return float(p[1, 0] - p[0, 0])


def hand_reference(sc: Scenario, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """e*(t), ed*(t), edd*(t) (each len(t) x 3), exact derivatives; held after t_end."""
    t_raw = np.asarray(t_s, dtype=float)
    after = t_raw > sc.t_end_s
    t = np.minimum(t_raw, sc.t_end_s)
    span = sc.t_end_s - sc.hand_walk_start_s
    dx = walked_distance_m(sc)
    p5, v5, a5 = _s5((t - sc.hand_walk_start_s) / span)
    w = 2 * math.pi / sc.hand_lateral_period_s
    amp = sc.hand_lateral_amplitude_m
    n = t.shape[0]
    e = np.tile(np.asarray(sc.hand_home_m), (n, 1))
    e[:, 0] += dx * p5
    e[:, 1] += amp * (1 - np.cos(w * t)) / 2
    ed = np.zeros((n, 3))
    ed[:, 0] = dx * v5 / span
    ed[:, 1] = amp * w * np.sin(w * t) / 2
    edd = np.zeros((n, 3))
    edd[:, 0] = dx * a5 / span**2
    edd[:, 1] = amp * w**2 * np.cos(w * t) / 2
    ed[after] = 0.0
    edd[after] = 0.0
    return e, ed, edd


def load_scenario(path: str | os.PathLike, geometry: RobotGeometry | None = None) -> Scenario:
    """Read and validate a scenario file (the robot's fields it leaves out from ``geometry``);
    errors name the file or the field."""
    from ocp_preview.io import read_json_object

    return Scenario.from_dict(read_json_object(path, "scenario"), geometry)


def check_vertical_force(sc: Scenario, mass_kg: float, gravity_m_s2: float = 9.81, horizon_s: float = 0.0,
                         scale: float = 1.0, time_shift_s: float = 0.0) -> None:
    """Reject a scenario whose hand force makes M g - F_z <= 0 (Eq. 1) at a time the loop or its
    preview (``horizon_s`` beyond the end) sees, naming the event: ``force_events[j].peak_n[2]``.

    Checked on the control grid k dt, which is where the preview and the plant sample the force.
    """
    from ocp_preview.errors import InfeasibleModelError

    n = sc.n_control_steps + int(math.ceil(horizon_s / sc.dt_s - 1e-9)) + 1
    t = sc.dt_s * np.arange(n)
    margin = mass_kg * gravity_m_s2 - hand_force(sc, t, scale, time_shift_s)[:, 2]
    bad = np.flatnonzero(margin <= 0.0)
    if bad.size:
        i = int(bad[0])
        shifted = np.array([t[i] - time_shift_s])
        j = int(np.argmax([scale * ev.force(shifted)[0, 2] for ev in sc.force_events]))
        raise InfeasibleModelError(
            f"force_events[{j}].peak_n[2]",
            f"M g - F_z = {margin[i]:.6g} N at t = {t[i]:.3f} s must be > 0 (Eq. 1, M = {mass_kg:g} kg)")


def hand_force(sc: Scenario, t_s: np.ndarray, scale: float = 1.0, time_shift_s: float = 0.0) -> np.ndarray:
    """Known hand force (len(t), 3) in N: sum of the events, optionally scaled and delayed
    (``time_shift_s`` > 0 makes every event happen later), for mis-estimate studies."""
    t = np.asarray(t_s, dtype=float) - time_shift_s
    total = np.zeros((t.shape[0], 3))
    for ev in sc.force_events:
        total += ev.force(t)
    return scale * total
