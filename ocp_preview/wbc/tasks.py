"""Acceleration tasks of the whole-body QP (pink-like: small objects, one contract).

Every task returns :class:`TaskRows` ``(A, b, weight)``: the QP cost term is
``weight * |A vdot - b|^2``, A (m x nv), b (m,) in the task's acceleration units. The desired
task-space acceleration of each task is a PD law plus a feed-forward, minus the velocity-product
drift (``Jdot v``), so that ``A vdot = b`` means "task acceleration = desired acceleration".

All quantities are in the world frame, read from a Pinocchio ``Data`` on which
:func:`ocp_preview.wbc.qp.WholeBodyQP` has run ``computeAllTerms`` + frame placements with
``vdot = 0`` (so ``data.a`` holds the drift accelerations).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ocp_preview.errors import InvalidInputError

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class TaskGains:
    """PD gains and weight of a task.

    Attributes:
        stiffness: proportional gain (s^-2).
        damping: derivative gain (s^-1).
        weight: cost weight (dimensionless, relative to the other tasks).
    """

    stiffness: float
    damping: float
    weight: float

    def __post_init__(self) -> None:
        for name in ("stiffness", "damping", "weight"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise InvalidInputError(f"TaskGains.{name}", f"must be finite and >= 0, got {value}")


@dataclass(frozen=True)
class TaskRows:
    """One weighted least-squares term: sum_i weight_i (A vdot - b)_i^2 (A: m x nv, b: m;
    weight a scalar or an (m,) array)."""

    A: np.ndarray
    b: np.ndarray
    weight: float | np.ndarray


def _vec(name: str, x: np.ndarray, size: int) -> np.ndarray:
    """``x`` as a float array of shape (size,), all finite (checked element by element in Python:
    for 3 or 6 numbers that is several times cheaper than a numpy reduction, and these checks run
    for every reference of every 1 kHz step)."""
    if type(x) is not np.ndarray or x.dtype != np.float64:
        x = np.asarray(x, dtype=float)
    if x.shape != (size,) or not all(map(math.isfinite, x.tolist())):
        raise InvalidInputError(name, f"expected a finite ({size},) array, got {x!r}")
    return x


def _vec3(name: str, x: np.ndarray) -> np.ndarray:
    return _vec(name, x, 3)


@dataclass(frozen=True)
class ComReference:
    """CoM reference (world): position (m), velocity (m s^-1), acceleration (m s^-2)."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "acceleration"):
            object.__setattr__(self, name, _vec3(f"ComReference.{name}", getattr(self, name)))


@dataclass(frozen=True)
class HandReference:
    """Hand impedance input of Eq. 4: reference e*, ed*, edd* (world; m, m s^-1, m s^-2) and the
    scalar stiffness K (s^-2) and damping C (s^-1) applied to all three axes."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    stiffness: float
    damping: float

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "acceleration"):
            object.__setattr__(self, name, _vec3(f"HandReference.{name}", getattr(self, name)))
        for name in ("stiffness", "damping"):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise InvalidInputError(f"HandReference.{name}", f"must be finite, got {value}")
            object.__setattr__(self, name, value)


@dataclass(frozen=True)
class FrameReference:
    """6D frame reference (world): placement, spatial velocity and acceleration
    [linear (m s^-1 | m s^-2), angular (rad s^-1 | rad s^-2)], world-aligned at the frame."""

    placement: pin.SE3
    velocity: np.ndarray
    acceleration: np.ndarray

    def __post_init__(self) -> None:
        for name in ("velocity", "acceleration"):
            object.__setattr__(self, name, _vec(f"FrameReference.{name}", getattr(self, name), 6))


class ComTask:
    """CoM acceleration task: Jcom vdot = cdd* + Kp (c* - c) + Kd (cd* - cd) - Jcom_dot v."""

    def __init__(self, gains: TaskGains) -> None:
        self.gains = gains

    def rows(self, data: pin.Data, com_drift: np.ndarray, ref: ComReference) -> TaskRows:
        """``com_drift``: Jcom_dot v (m s^-2); ``data`` must hold com, vcom and Jcom."""
        g = self.gains
        acc = (ref.acceleration + g.stiffness * (ref.position - data.com[0])
               + g.damping * (ref.velocity - data.vcom[0]))
        return TaskRows(A=data.Jcom, b=acc - com_drift, weight=g.weight)

    def partial_rows(self, com, ref: ComReference) -> TaskRows:
        """The same law on the CoM of a partial body (``com``: a
        :class:`~ocp_preview.wbc.partial_com.PartialCom`)."""
        g = self.gains
        acc = (ref.acceleration + g.stiffness * (ref.position - com.position)
               + g.damping * (ref.velocity - com.velocity))
        return TaskRows(A=com.jacobian, b=acc - com.drift, weight=g.weight)


class HandImpedanceTask:
    """Hand translation task with Eq. 4: a = K (e* - e) + C (ed* - ed) + edd*.

    J vdot = a - Jdot v, with J the translational world-aligned Jacobian of the hand frame.
    K, C come with every reference (the impedance the preview adapts); the external hand force is
    NOT part of this task nor of the QP dynamics (docs/formulation.md section 3).
    """

    def __init__(self, frame_id: int, weight: float) -> None:
        self.frame_id = frame_id
        self.weight = weight

    def rows(self, model: pin.Model, data: pin.Data, v: np.ndarray,
             ref: HandReference) -> TaskRows:
        J = pin.getFrameJacobian(model, data, self.frame_id, LWA)[:3]
        drift = pin.getFrameClassicalAcceleration(model, data, self.frame_id, LWA).linear
        e = data.oMf[self.frame_id].translation
        ed = J @ v
        a = (ref.stiffness * (ref.position - e) + ref.damping * (ref.velocity - ed)
             + ref.acceleration)
        return TaskRows(A=J, b=a - drift, weight=self.weight)


class OrientationTask:
    """Frame orientation task (trunk): J_ang vdot = Kp log(R* R^T) - Kd omega - Jdot_ang v."""

    def __init__(self, frame_id: int, rotation_ref: np.ndarray, gains: TaskGains) -> None:
        self.frame_id = frame_id
        self.rotation_ref = np.array(rotation_ref, dtype=float)
        self.gains = gains

    def rows(self, model: pin.Model, data: pin.Data, v: np.ndarray) -> TaskRows:
        g = self.gains
        J = pin.getFrameJacobian(model, data, self.frame_id, LWA)[3:]
        drift = pin.getFrameClassicalAcceleration(model, data, self.frame_id, LWA).angular
        R = data.oMf[self.frame_id].rotation
        err_world = pin.log3(self.rotation_ref @ R.T)
        acc = g.stiffness * err_world - g.damping * (J @ v)
        return TaskRows(A=J, b=acc - drift, weight=g.weight)


class FramePoseTask:
    """6D frame task (swing foot), world-aligned: [lin; ang] acceleration with PD on the pose
    error (translation difference, rotation log(R* R^T)) plus the reference acceleration."""

    def __init__(self, frame_id: int, gains: TaskGains) -> None:
        self.frame_id = frame_id
        self.gains = gains

    def rows(self, model: pin.Model, data: pin.Data, v: np.ndarray,
             ref: FrameReference) -> TaskRows:
        g = self.gains
        J = pin.getFrameJacobian(model, data, self.frame_id, LWA)
        drift = pin.getFrameClassicalAcceleration(model, data, self.frame_id, LWA).vector
        oMf = data.oMf[self.frame_id]
        err = np.empty(6)
        err[:3] = ref.placement.translation - oMf.translation
        err[3:] = pin.log3(ref.placement.rotation @ oMf.rotation.T)
        acc = ref.acceleration + g.stiffness * err + g.damping * (ref.velocity - J @ v)
        return TaskRows(A=J, b=acc - drift, weight=g.weight)


class PostureTask:
    """Joint posture task on the actuated joints: vdot_a = Kp (q*_a - q_a) - Kd v_a.

    ``gains`` applies to every joint except those named in ``overrides`` (joint name -> gains);
    the weight is then per joint (``TaskRows.weight`` is an (nv - 6,) array).
    """

    def __init__(self, model: pin.Model, q_ref: np.ndarray, gains: TaskGains,
                 overrides: Mapping[str, TaskGains] | None = None) -> None:
        if model.nq != model.nv + 1:
            raise InvalidInputError("model", "PostureTask expects a free-flyer model")
        n_act = model.nv - 6
        self.q_ref_joints = np.array(q_ref[7:], dtype=float)
        self.gains = gains
        self.kp = np.full(n_act, gains.stiffness)
        self.kd = np.full(n_act, gains.damping)
        self.weight = np.full(n_act, gains.weight)
        for name, g in (overrides or {}).items():
            if not model.existJointName(name) or model.getJointId(name) < 2:
                raise InvalidInputError("posture overrides", f"no actuated joint {name!r}")
            i = model.idx_vs[model.getJointId(name)] - 6
            self.kp[i], self.kd[i], self.weight[i] = g.stiffness, g.damping, g.weight
        A = np.zeros((n_act, model.nv))
        A[:, 6:] = np.eye(n_act)
        self._A = A

    def rows(self, q: np.ndarray, v: np.ndarray) -> TaskRows:
        acc = self.kp * (self.q_ref_joints - q[7:]) - self.kd * v[6:]
        return TaskRows(A=self._A, b=acc, weight=self.weight)
