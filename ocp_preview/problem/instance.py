"""One preview problem (docs/formulation.md section 8): a frozen, validated dataclass and its JSON file.

Error messages name the JSON field (``F[12, 2]``, ``weights.w_p``), since that is what a user
edits. Preview step i = 1..N is row i-1 of every N-row array.
"""

from __future__ import annotations

import math
import os
from dataclasses import MISSING, dataclass, field, fields, replace
from typing import Any

import numpy as np

from ocp_preview.errors import InfeasibleModelError, InvalidInputError
from ocp_preview.io import read_json_object, write_json_atomic
from ocp_preview.models.arm_balance import RigidArm
from ocp_preview.models.body_reaction import BodyReaction, samples_per_step
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.constraints import PreviewConstraints
from ocp_preview.validation import as_array, as_float, as_int


@dataclass(frozen=True)
class Weights:
    """Weights of the cost Eq. 13 (docs/formulation.md section 4).

    w_e: hand task (1/m^2 scale through de); w_p: ZMP task (1/m^2); w_eh: gain regularisation;
    w_ph: CoM jerk regularisation (s^6/m^2); w_pos, w_vel, w_acc: weights of the position,
    velocity and acceleration terms inside de (default position only).
    """

    w_e: float
    w_p: float
    w_eh: float
    w_ph: float
    w_pos: float = 1.0
    w_vel: float = 0.0
    w_acc: float = 0.0

    def __post_init__(self) -> None:
        for name in ("w_e", "w_eh", "w_ph", "w_pos", "w_vel", "w_acc"):
            object.__setattr__(self, name, as_float(f"weights.{name}", getattr(self, name), low=0.0))
        # Eq. 14 divides by w_p: the balance task must be present.
        object.__setattr__(self, "w_p", as_float("weights.w_p", self.w_p, low=0.0, low_open=True))

    def to_dict(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in ("w_e", "w_p", "w_eh", "w_ph", "w_pos", "w_vel", "w_acc")}

    @classmethod
    def from_dict(cls, d: Any) -> Weights:
        if not isinstance(d, dict):
            raise InvalidInputError("weights", f"expected an object, got {type(d).__name__}")
        required = ("w_e", "w_p", "w_eh", "w_ph", "w_pos", "w_vel", "w_acc")
        _check_keys("weights", d, required, ())
        return cls(**{k: d[k] for k in required})


@dataclass(frozen=True)
class GainBounds:
    """Box bounds on the impedance gains: K in [k_min, k_max] (1/s^2), C in [c_min, c_max] (1/s)."""

    k_min: float = 0.0
    k_max: float = 500.0
    c_min: float = 0.0
    c_max: float = 100.0

    def __post_init__(self) -> None:
        for name in ("k_min", "k_max", "c_min", "c_max"):
            object.__setattr__(self, name, as_float(f"bounds.{_BOUND_KEYS[name]}", getattr(self, name)))
        # A negative stiffness or damping is not an impedance a controller applies (docs/formulation.md
        # section 5); bounds=None is the paper's unconstrained problem.
        for name in ("k_min", "c_min"):
            if getattr(self, name) < 0.0:
                raise InvalidInputError(f"bounds.{_BOUND_KEYS[name]}",
                                        f"must be >= 0 (a negative gain is no impedance), got {getattr(self, name)}")
        if self.k_min > self.k_max:
            raise InvalidInputError("bounds.K_min", f"must be <= K_max = {self.k_max}, got {self.k_min}")
        if self.c_min > self.c_max:
            raise InvalidInputError("bounds.C_min", f"must be <= C_max = {self.c_max}, got {self.c_min}")

    def to_dict(self) -> dict[str, float]:
        return {v: getattr(self, k) for k, v in _BOUND_KEYS.items()}

    @classmethod
    def from_dict(cls, d: Any) -> GainBounds | None:
        if d is None:
            return None
        if not isinstance(d, dict):
            raise InvalidInputError("bounds", f"expected an object or null, got {type(d).__name__}")
        _check_keys("bounds", d, tuple(_BOUND_KEYS.values()), ())
        return cls(**{k: d[v] for k, v in _BOUND_KEYS.items()})


_BOUND_KEYS = {"k_min": "K_min", "k_max": "K_max", "c_min": "C_min", "c_max": "C_max"}

#: Python attribute -> JSON key (docs/formulation.md section 8).
_JSON_KEYS = {
    "dt_s": "dt", "n_steps": "N", "mass_kg": "M", "com_height_m": "z", "gravity_m_s2": "g",
    "chat0": "chat0", "e0_m": "e0", "ed0_m_s": "ed0", "edd0_m_s2": "edd0", "a0_m_s2": "a0",
    "f0_n": "F0", "me_kg": "Me", "g_s1": "G", "eref_m": "eref", "edref_m_s": "edref",
    "eddref_m_s2": "eddref", "f_n": "F", "pref_m": "pref", "weights": "weights",
    "kbar_s2": "Kbar", "cbar_s1": "Cbar", "fec_mode": "fec_mode", "bounds": "bounds",
}


def _check_keys(where: str, d: dict, required: tuple[str, ...], optional: tuple[str, ...]) -> None:
    missing = [k for k in required if k not in d]
    if missing:
        raise InvalidInputError(f"{where}.{missing[0]}" if where else missing[0], "missing field")
    unknown = sorted(set(d) - set(required) - set(optional))
    if unknown:
        raise InvalidInputError(f"{where}.{unknown[0]}" if where else unknown[0],
                                f"unknown field (expected one of {sorted(required + optional)})")


@dataclass(frozen=True)
class PreviewInstance:
    """The data of one preview solve at time t_k (SI units, world frame, docs/formulation.md section 8).

    chat0: CoM state (3 x 2): rows c (m), cd (m/s), cdd (m/s^2); columns x, y.
    e0_m, ed0_m_s, edd0_m_s2: current hand state; a0_m_s2: Eq. 4 with the gains now in force;
    f0_n: current hand force (N). me_kg: operational-space mass (3x3, SPD); g_s1: Jd J+ (3x3).
    eref_m, edref_m_s, eddref_m_s2, f_n: hand reference and previewed hand force (N x 3);
    pref_m: ZMP reference (N x 2). kbar_s2, cbar_s1: gain references of the regularisation.
    bounds: gain bounds, None for the paper's unconstrained problem.
    constraints: hard ZMP-in-support and terminal DCM constraints (
    :mod:`ocp_preview.problem.constraints`), None for none (the paper's problem); optional JSON
    field ``constraints`` (absent or null: None).
    arm: Lc, Ll of the rigid-arm balance model (:class:`~ocp_preview.models.arm_balance.RigidArm`,
    docs/formulation.md section 10), required with ``fec_mode`` rigid-arm, None otherwise; optional
    JSON field ``arm``.
    body_reaction: the body-reaction filter (:class:`~ocp_preview.models.body_reaction.BodyReaction`,
    docs/formulation.md section 11), required with ``fec_mode`` body-reaction (with ``arm``), None
    otherwise; body_state0_m: its state s_0 at t_0 (2 axes x 2, m), None for zero; optional JSON
    fields ``body_reaction``, ``body_state0``.
    """

    dt_s: float
    n_steps: int
    mass_kg: float
    com_height_m: float
    chat0: np.ndarray
    e0_m: np.ndarray
    ed0_m_s: np.ndarray
    edd0_m_s2: np.ndarray
    a0_m_s2: np.ndarray
    f0_n: np.ndarray
    me_kg: np.ndarray
    g_s1: np.ndarray
    eref_m: np.ndarray
    edref_m_s: np.ndarray
    eddref_m_s2: np.ndarray
    f_n: np.ndarray
    pref_m: np.ndarray
    weights: Weights
    kbar_s2: float = 50.0
    cbar_s1: float = 2.0 * math.sqrt(50.0)
    fec_mode: FecMode = FecMode.COUPLED
    bounds: GainBounds | None = field(default_factory=GainBounds)
    gravity_m_s2: float = 9.81
    constraints: PreviewConstraints | None = None
    arm: RigidArm | None = None
    body_reaction: BodyReaction | None = None
    body_state0_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        k = _JSON_KEYS
        s = object.__setattr__
        s(self, "dt_s", as_float(k["dt_s"], self.dt_s, low=0.0, low_open=True))
        s(self, "n_steps", as_int(k["n_steps"], self.n_steps, low=1))
        s(self, "mass_kg", as_float(k["mass_kg"], self.mass_kg, low=0.0, low_open=True))
        s(self, "com_height_m", as_float(k["com_height_m"], self.com_height_m, low=0.0, low_open=True))
        s(self, "gravity_m_s2", as_float(k["gravity_m_s2"], self.gravity_m_s2, low=0.0, low_open=True))
        n = self.n_steps
        shapes = {
            "chat0": (3, 2), "e0_m": (3,), "ed0_m_s": (3,), "edd0_m_s2": (3,), "a0_m_s2": (3,),
            "f0_n": (3,), "me_kg": (3, 3), "g_s1": (3, 3), "eref_m": (n, 3), "edref_m_s": (n, 3),
            "eddref_m_s2": (n, 3), "f_n": (n, 3), "pref_m": (n, 2),
        }
        for name, shape in shapes.items():
            s(self, name, as_array(k[name], getattr(self, name), shape))
        me = self.me_kg
        if not np.allclose(me, me.T, rtol=1e-9, atol=1e-12):
            raise InvalidInputError("Me", "must be symmetric (an operational-space mass matrix)")
        eig = np.linalg.eigvalsh(me)
        if eig[0] <= 0.0:
            raise InvalidInputError("Me", f"must be positive definite, smallest eigenvalue {eig[0]:.3g} kg")
        if self.body_state0_m is not None:
            s(self, "body_state0_m", as_array("body_state0", self.body_state0_m, (2, 2)))
        s(self, "kbar_s2", as_float("Kbar", self.kbar_s2))
        s(self, "cbar_s1", as_float("Cbar", self.cbar_s1))
        try:
            s(self, "fec_mode", FecMode(self.fec_mode))
        except ValueError:
            raise InvalidInputError(
                "fec_mode", f"expected one of {[m.value for m in FecMode]}, got {self.fec_mode!r}"
            ) from None
        self._check_configuration()
        self._check_vertical_margin()

    def _check_configuration(self) -> None:
        """Weights and bounds types, and the C_max dt bound (scalar checks; kept by ``trusted``)."""
        if not isinstance(self.weights, Weights):
            raise InvalidInputError("weights", f"expected Weights, got {type(self.weights).__name__}")
        if self.bounds is not None:
            if not isinstance(self.bounds, GainBounds):
                raise InvalidInputError("bounds", f"expected GainBounds or None, got {self.bounds!r}")
            # C dt <= 1 keeps the velocity mode 1 - C dt of Eq. 10 stable and non-oscillating
            # (docs/formulation.md section 5); the default C_max = 100 1/s at dt = 0.01 s sits
            # exactly on the limit, so the limit is inclusive.
            if self.bounds.c_max * self.dt_s > 1.0 + 1e-12:
                raise InvalidInputError(
                    "bounds.C_max",
                    f"C_max dt = {self.bounds.c_max * self.dt_s:.3g} must be <= 1 for the explicit hand "
                    f"integrator of Eq. 10 (C_max <= {1.0 / self.dt_s:.6g} 1/s at dt = {self.dt_s} s)",
                )
        if self.arm is not None and not isinstance(self.arm, RigidArm):
            raise InvalidInputError("arm", f"expected RigidArm or None, got {type(self.arm).__name__}")
        if (self.arm is None) == self.fec_mode.uses_arm:
            raise InvalidInputError("arm", "required (Lc, Ll) with fec_mode 'rigid-arm' or 'body-reaction', "
                                    "and only with them" if self.arm is None
                                    else "only with fec_mode 'rigid-arm' or 'body-reaction'")
        if self.body_reaction is not None and not isinstance(self.body_reaction, BodyReaction):
            raise InvalidInputError("body_reaction", f"expected BodyReaction or None, got "
                                    f"{type(self.body_reaction).__name__}")
        if (self.body_reaction is None) == (self.fec_mode is FecMode.BODY_REACTION):
            raise InvalidInputError("body_reaction", "required with fec_mode 'body-reaction', and only with it"
                                    if self.body_reaction is None else "only with fec_mode 'body-reaction'")
        if self.body_state0_m is not None and self.body_reaction is None:
            raise InvalidInputError("body_state0", "only with fec_mode 'body-reaction'")
        if self.body_reaction is not None:
            samples_per_step(self.body_reaction, self.dt_s)
        if self.constraints is not None:
            if not isinstance(self.constraints, PreviewConstraints):
                raise InvalidInputError("constraints", f"expected PreviewConstraints or None, got "
                                        f"{type(self.constraints).__name__}")
            if self.constraints.n_steps != self.n_steps:
                raise InvalidInputError("constraints.support_polygons",
                                        f"expected N = {self.n_steps} polygons, got {self.constraints.n_steps}")

    def _check_vertical_margin(self) -> None:
        """Eq. 1 needs M g - F_z > 0 on the whole horizon and now (a model condition, not a
        type check: the trusted constructor keeps it)."""
        margin = self.mass_kg * self.gravity_m_s2 - self.f_n[:, 2]
        bad = np.flatnonzero(margin <= 0.0)
        if bad.size:
            i = int(bad[0])
            raise InfeasibleModelError(
                f"F[{i}, 2]", f"M g - F_z = {margin[i]:.6g} N must be > 0 on the whole horizon (Eq. 1)"
            )
        if self.mass_kg * self.gravity_m_s2 - self.f0_n[2] <= 0.0:
            raise InfeasibleModelError("F0[2]", "M g - F0_z must be > 0 (Eq. 1)")

    @classmethod
    def trusted(cls, **values: Any) -> PreviewInstance:
        """The library's own fast constructor, for instances built inside a loop from data that is
        already valid by construction (the receding-horizon preview: a measured state whose q, v the
        whole-body QP checks every step, Me, G from the model, references and forces from a
        validated scenario; slices of a validated instance).

        Same fields and defaults as the validated constructor and the same instance: arrays are
        copied to read-only float arrays, scalars converted, ``fec_mode`` made a ``FecMode``; the
        scalar checks stay (weights and bounds types, the C_max dt bound, the Eq. 1 margin M g - F_z
        > 0). Skipped: the shape and finiteness scans of the arrays and the Me symmetry and
        positive-definiteness test. User input (files, the CLI, tests) goes through
        ``PreviewInstance(...)``.
        """
        inst = object.__new__(cls)
        s = object.__setattr__
        for name, (default, factory) in _DEFAULTS.items():
            if name in values:
                value = values[name]
            elif factory is not MISSING:
                value = factory()
            elif default is not MISSING:
                value = default
            else:
                raise TypeError(f"PreviewInstance.trusted() missing field {name!r}")
            if name in _ARRAY_FIELDS or (name == "body_state0_m" and value is not None):
                value = np.array(value, dtype=float)
                value.setflags(write=False)
            elif name in _FLOAT_FIELDS:
                value = float(value)
            s(inst, name, value)
        unknown = set(values) - set(_DEFAULTS)
        if unknown:
            raise TypeError(f"PreviewInstance.trusted() got unknown fields {sorted(unknown)}")
        s(inst, "n_steps", int(inst.n_steps))
        s(inst, "fec_mode", FecMode(inst.fec_mode))
        inst._check_configuration()
        inst._check_vertical_margin()
        return inst

    # ------------------------------------------------------------------ derived data
    @property
    def hand_offset_m_s2(self) -> np.ndarray:
        """b of Eq. 12 written edd_i = b + Me^-1 F_i + a_i - G ed_i (m/s^2)."""
        from ocp_preview.models.hand import acceleration_offset

        return acceleration_offset(self.edd0_m_s2, self.a0_m_s2, self.f0_n, self.ed0_m_s,
                                   self.me_kg, self.g_s1)

    def truncated(self, n_steps: int) -> PreviewInstance:
        """The same problem over the first ``n_steps`` <= N steps of the horizon."""
        if not 1 <= n_steps <= self.n_steps:
            raise InvalidInputError("n_steps", f"must be in [1, {self.n_steps}], got {n_steps}")
        rows = slice(0, n_steps)
        # a slice of a validated instance is valid: the trusted constructor (same instance as replace)
        values = {name: getattr(self, name) for name in _DEFAULTS}
        values.update(n_steps=n_steps, eref_m=self.eref_m[rows], edref_m_s=self.edref_m_s[rows],
                      eddref_m_s2=self.eddref_m_s2[rows], f_n=self.f_n[rows], pref_m=self.pref_m[rows],
                      constraints=None if self.constraints is None else self.constraints.truncated(n_steps))
        return PreviewInstance.trusted(**values)

    def with_changes(self, **changes: Any) -> PreviewInstance:
        """A validated copy with some fields replaced (``dataclasses.replace``)."""
        return replace(self, **changes)

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for attr, key in _JSON_KEYS.items():
            v = getattr(self, attr)
            if isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, (Weights, GainBounds)):
                v = v.to_dict()
            elif isinstance(v, FecMode):
                v = v.value
            out[key] = v
        if self.constraints is not None:  # optional field: files without it load as before
            out["constraints"] = self.constraints.to_dict()
        if self.arm is not None:
            out["arm"] = self.arm.to_dict()
        if self.body_reaction is not None:
            out["body_reaction"] = self.body_reaction.to_dict()
        if self.body_state0_m is not None:
            out["body_state0"] = self.body_state0_m.tolist()
        return out

    @classmethod
    def from_dict(cls, d: Any) -> PreviewInstance:
        if not isinstance(d, dict):
            raise InvalidInputError("<instance>", f"expected a JSON object, got {type(d).__name__}")
        required = tuple(v for v in _JSON_KEYS.values())
        _check_keys("", d, required, ("constraints", "arm", "body_reaction", "body_state0"))
        kwargs = {attr: d[key] for attr, key in _JSON_KEYS.items()}
        kwargs["weights"] = Weights.from_dict(d["weights"])
        kwargs["bounds"] = GainBounds.from_dict(d["bounds"])
        kwargs["constraints"] = PreviewConstraints.from_dict(d.get("constraints"))
        kwargs["arm"] = RigidArm.from_dict(d.get("arm"))
        kwargs["body_reaction"] = BodyReaction.from_dict(d.get("body_reaction"))
        kwargs["body_state0_m"] = d.get("body_state0")
        return cls(**kwargs)


#: Field -> (default, default factory) of PreviewInstance (MISSING where none), for ``trusted``.
_DEFAULTS: dict[str, tuple[Any, Any]] = {f.name: (f.default, f.default_factory) for f in fields(PreviewInstance)}
_ARRAY_FIELDS = frozenset({"chat0", "e0_m", "ed0_m_s", "edd0_m_s2", "a0_m_s2", "f0_n", "me_kg", "g_s1",
                           "eref_m", "edref_m_s", "eddref_m_s2", "f_n", "pref_m"})
_FLOAT_FIELDS = frozenset({"dt_s", "mass_kg", "com_height_m", "gravity_m_s2", "kbar_s2", "cbar_s1"})


def load_instance(path: str | os.PathLike) -> PreviewInstance:
    """Read and validate an instance file (docs/formulation.md section 8)."""
    return PreviewInstance.from_dict(read_json_object(path, "instance"))


def save_instance(instance: PreviewInstance, path: str | os.PathLike) -> None:
    """Write an instance file atomically."""
    write_json_atomic(path, instance.to_dict())
