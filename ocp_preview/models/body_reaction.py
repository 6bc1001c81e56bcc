"""The body-reaction filter of the preview OCP (docs/formulation.md section 11).

The rigid-arm model (section 10) holds the body still. The consistent QP's body does react to
the arm: per horizontal axis j (x, y) a linear filter adds to the rigid-arm ZMP an output y_j
driven by the hand force F_j and the hand acceleration edd_j along that axis. It is an ARX model
at the sample period T (1 ms, the simulator's step):

    y_k = a_1 y_{k-1} + a_2 y_{k-2} + sum_{m=0..2} (bF_m F_{k-m} + bE_m edd_{k-m})        (Eq. B1)

identified from the linear closed loop of the consistent QP
(:mod:`ocp_preview.sim.body_reaction_id`). Its observer-canonical realisation (Eq. B2)

    s_{k+1} = A s_k + B u_k,  y_k = C s_k + D u_k,  u = (F_j, edd_j),
    A = [[a_1, 1], [a_2, 0]],  B = [b_1 + a_1 b_0; b_2 + a_2 b_0],  C = [1, 0],  D = b_0,

is discretised exactly at the preview period dt = n T with the inputs sampled at t_i and held
over [t_i, t_{i+1}) (a zero-order hold of the sampled values, as Eq. 10 holds edd_{i-1} over
step i): the filter state of step i, w_i = s at t_{i+1}, obeys

    w_i = Ad w_{i-1} + Bd u_i,  Ad = A^n,  Bd = sum_{k<n} A^k B                             (Eq. B3)
    y_i = C s(t_i) + D u_i = Cw w_i + Dw u_i,  Cw = C Ad^-1,  Dw = D - C Ad^-1 Bd          (Eq. B4)

with u_i = (F_i, edd_i) (the force of step i and the hand acceleration at its end, which Eq. 10
holds over step i + 1), and w_0 = Ad s_0 + Bd u_0 from the filter state s_0 at t_0 and
u_0 = (F0, edd0). Robot-agnostic: only the coefficients are the robot's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.signal import lfilter

from ocp_preview.errors import InvalidInputError
from ocp_preview.validation import as_array, as_float

#: Filter states per horizontal axis, inputs per axis (force, hand acceleration), ARX taps.
STATES_PER_AXIS, INPUTS, TAPS = 2, 2, 3
_KEYS = ("sample_dt", "a", "b_force", "b_acceleration")


@dataclass(frozen=True)
class BodyReaction:
    """Coefficients of Eq. B1 per horizontal axis (rows x, y).

    sample_s: T, the ARX sample period (s); a: (2, 2) [a_1, a_2] (-);
    b_force_m_n: (2, 3) bF_0..2 (m/N); b_acceleration_s2: (2, 3) bE_0..2 (m per m/s^2 = s^2).
    JSON keys ``sample_dt``, ``a``, ``b_force``, ``b_acceleration``. The poles (roots of
    z^2 - a_1 z - a_2) must lie strictly inside the unit circle and a_2 != 0 (Ad invertible).
    """

    sample_s: float
    a: np.ndarray
    b_force_m_n: np.ndarray
    b_acceleration_s2: np.ndarray
    #: :func:`discretise`'s result per preview period (a derived value, computed once: the
    #: controller, the instance's parameters and its initial state each ask for it every update)
    _steps: dict[float, FilterStep] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "sample_s", as_float("body_reaction.sample_dt", self.sample_s, low=0.0,
                                                      low_open=True))
        for name, key, shape in (("a", "a", (2, 2)), ("b_force_m_n", "b_force", (2, TAPS)),
                                 ("b_acceleration_s2", "b_acceleration", (2, TAPS))):
            object.__setattr__(self, name, as_array(f"body_reaction.{key}", getattr(self, name), shape))
        for j in range(2):
            a1, a2 = self.a[j]
            if a2 == 0.0:
                raise InvalidInputError(f"body_reaction.a[{j}, 1]", "must be != 0 (a 2-pole filter)")
            r = float(np.max(np.abs(np.roots([1.0, -a1, -a2]))))
            if r >= 1.0:
                raise InvalidInputError(f"body_reaction.a[{j}]", f"poles must be inside the unit circle, "
                                        f"largest |pole| = {r:.6g}")

    @classmethod
    def zero(cls, sample_s: float = 1e-3) -> BodyReaction:
        """The filter whose output is zero (all taps 0; stable poles): the rigid-arm model."""
        return cls(sample_s, np.tile([0.5, -0.1], (2, 1)), np.zeros((2, TAPS)), np.zeros((2, TAPS)))

    def poles_s(self, axis: int) -> np.ndarray:
        """Continuous-time poles log(z) / T of ``axis`` (1/s, complex)."""
        z = np.roots([1.0, -self.a[axis, 0], -self.a[axis, 1]]).astype(complex)
        return np.log(z) / self.sample_s

    def to_dict(self) -> dict[str, Any]:
        return {"sample_dt": self.sample_s, "a": self.a.tolist(), "b_force": self.b_force_m_n.tolist(),
                "b_acceleration": self.b_acceleration_s2.tolist()}

    @classmethod
    def from_dict(cls, d: Any) -> BodyReaction | None:
        if d is None:
            return None
        if not isinstance(d, dict):
            raise InvalidInputError("body_reaction", f"expected an object or null, got {type(d).__name__}")
        for key in _KEYS:
            if key not in d:
                raise InvalidInputError(f"body_reaction.{key}", "missing field")
        unknown = sorted(set(d) - set(_KEYS))
        if unknown:
            raise InvalidInputError(f"body_reaction.{unknown[0]}", f"unknown field (expected one of {list(_KEYS)})")
        return cls(d["sample_dt"], d["a"], d["b_force"], d["b_acceleration"])


@dataclass(frozen=True)
class FilterStateSpace:
    """Eq. B2 of one axis at T: s+ = A s + B u, y = C s + D u, u = (F, edd); A (2, 2), B (2, 2),
    C (2,), D (2,) (s in m; B, D columns in m/N and s^2)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray


@dataclass(frozen=True)
class FilterStep:
    """Eqs. B3-B4 of both axes at the preview period dt: ad (2, 2, 2), bd (2, 2, 2), cw (2, 2),
    dw (2, 2), the first index the axis (x, y)."""

    dt_s: float
    ad: np.ndarray
    bd: np.ndarray
    cw: np.ndarray
    dw: np.ndarray


def arx_output(body: BodyReaction, axis: int, force_n: np.ndarray, edd_m_s2: np.ndarray,
               keep: tuple[bool, bool] = (True, True)) -> np.ndarray:
    """Eq. B1 at T from rest: the output (n,) (m) for inputs (n,) along ``axis``; ``keep`` masks the
    force or the hand-acceleration taps."""
    a = np.concatenate([[1.0], -body.a[axis]])
    bf = body.b_force_m_n[axis] * float(keep[0])
    be = body.b_acceleration_s2[axis] * float(keep[1])
    return lfilter(bf, a, np.asarray(force_n, dtype=float)) + lfilter(be, a, np.asarray(edd_m_s2, dtype=float))


def state_space(body: BodyReaction, axis: int) -> FilterStateSpace:
    """Eq. B2: the observer-canonical realisation of Eq. B1 along ``axis``."""
    a1, a2 = body.a[axis]
    b = np.column_stack([body.b_force_m_n[axis], body.b_acceleration_s2[axis]])  # (3 taps, 2 inputs)
    return FilterStateSpace(a=np.array([[a1, 1.0], [a2, 0.0]]),
                            b=np.vstack([b[1] + a1 * b[0], b[2] + a2 * b[0]]),
                            c=np.array([1.0, 0.0]), d=b[0].copy())


def samples_per_step(body: BodyReaction, dt_s: float) -> int:
    """n = dt / T, which must be a whole number (InvalidInputError otherwise)."""
    n = dt_s / body.sample_s
    if abs(n - round(n)) > 1e-9 * max(1.0, n) or round(n) < 1:
        raise InvalidInputError("body_reaction.sample_dt", f"the preview period dt = {dt_s} s must be a whole "
                                f"multiple of sample_dt = {body.sample_s} s")
    return int(round(n))


def discretise(body: BodyReaction, dt_s: float) -> FilterStep:
    """Eqs. B3-B4: the filter over one preview step with the inputs held over it (computed once per
    filter and dt; the arrays are read-only)."""
    step = body._steps.get(dt_s)
    if step is None:
        step = body._steps[dt_s] = _discretise(body, dt_s)
    return step


def _discretise(body: BodyReaction, dt_s: float) -> FilterStep:
    n = samples_per_step(body, dt_s)
    ad, bd, cw, dw = (np.zeros((2, 2, 2)), np.zeros((2, 2, 2)), np.zeros((2, 2)), np.zeros((2, 2)))
    for j in range(2):
        ss = state_space(body, j)
        power, total = np.eye(2), np.zeros((2, 2))
        for _ in range(n):  # Bd = sum_{k<n} A^k B, Ad = A^n
            total += power
            power = power @ ss.a
        ad[j], bd[j] = power, total @ ss.b
        cw[j] = np.linalg.solve(ad[j].T, ss.c)  # C Ad^-1
        dw[j] = ss.d - cw[j] @ bd[j]
    for x in (ad, bd, cw, dw):
        x.setflags(write=False)
    return FilterStep(dt_s, ad, bd, cw, dw)


def filter_inputs(f_n: np.ndarray, edd_m_s2: np.ndarray) -> np.ndarray:
    """u (..., 2 axes, 2 inputs) = (F_j, edd_j), j = x, y, from (..., 3) force and acceleration."""
    f = np.asarray(f_n, dtype=float)[..., :2]
    e = np.asarray(edd_m_s2, dtype=float)[..., :2]
    return np.stack([f, e], axis=-1)


def steady_state(body: BodyReaction, f_n: np.ndarray, edd_m_s2: np.ndarray) -> np.ndarray:
    """s (2 axes, 2) with the inputs (F, edd) held for ever: s = (I - A)^-1 B u (m)."""
    u = filter_inputs(f_n, edd_m_s2)
    out = np.zeros((2, STATES_PER_AXIS))
    for j in range(2):
        ss = state_space(body, j)
        out[j] = np.linalg.solve(np.eye(2) - ss.a, ss.b @ u[j])
    return out


def first_step_state(step: FilterStep, s0: np.ndarray, f0_n: np.ndarray, edd0_m_s2: np.ndarray) -> np.ndarray:
    """w_0 = Ad s_0 + Bd u_0 (2 axes, 2) of Eq. B3."""
    u0 = filter_inputs(f0_n, edd0_m_s2)
    s0 = np.asarray(s0, dtype=float)
    return np.stack([step.ad[j] @ s0[j] + step.bd[j] @ u0[j] for j in range(2)])


def filter_states(step: FilterStep, w0: np.ndarray, f_n: np.ndarray, edd_m_s2: np.ndarray) -> np.ndarray:
    """Eq. B3 over the horizon: w_1..w_N (N, 2 axes, 2) for forces and accelerations (N, 3)."""
    u = filter_inputs(f_n, edd_m_s2)
    out = np.zeros((u.shape[0], 2, STATES_PER_AXIS))
    w = np.array(w0, dtype=float)
    for i in range(u.shape[0]):
        w = np.stack([step.ad[j] @ w[j] + step.bd[j] @ u[i, j] for j in range(2)])
        out[i] = w
    return out


def filter_output(step: FilterStep, w: np.ndarray, f_n: np.ndarray, edd_m_s2: np.ndarray) -> np.ndarray:
    """Eq. B4: the ZMP addition y_i (N, 2) (m) from the states w_i (N, 2, 2) and u_i."""
    u = filter_inputs(f_n, edd_m_s2)
    w = np.asarray(w, dtype=float)
    return np.stack([w[:, j] @ step.cw[j] + u[:, j] @ step.dw[j] for j in range(2)], axis=1)


def body_reaction_zmp_offset(body: BodyReaction, dt_s: float, s0: np.ndarray, f0_n: np.ndarray,
                             edd0_m_s2: np.ndarray, f_n: np.ndarray, edd_m_s2: np.ndarray) -> np.ndarray:
    """The filter's ZMP addition (N, 2) (m) along a hand preview (Eqs. B3-B4 from s_0)."""
    step = discretise(body, dt_s)
    w = filter_states(step, first_step_state(step, s0, f0_n, edd0_m_s2), f_n, edd_m_s2)
    return filter_output(step, w, f_n, edd_m_s2)


def step_parameters(step: FilterStep) -> np.ndarray:
    """The 24 numbers the OCP's stage functions read, per axis x, y: Ad, Bd (row-major), Cw, Dw."""
    return np.concatenate([np.concatenate([step.ad[j].ravel(), step.bd[j].ravel(), step.cw[j], step.dw[j]])
                           for j in range(2)])


#: Length of :func:`step_parameters`.
N_STEP_PARAMETERS = 2 * (4 + 4 + 2 + 2)
