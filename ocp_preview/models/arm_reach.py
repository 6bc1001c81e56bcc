"""How far the hand can move from a posture with the arm's joints alone (m), per direction.

The preview's hand models (Eqs. 7-12, the rigid-arm model of docs/formulation.md section 10)
hold one hand mass over the horizon; near the edge of the arm's workspace (the arm straight, or
a joint at its limit) the hand's mass along the push grows without bound and the hand force goes
into the body instead. :func:`hand_reach_m` measures that edge: the largest displacement s along a
world direction d such that the hand reaches e0 + s d with the arm's joints inside their position
limits and the rest of the robot fixed (damped least-squares inverse kinematics, bisection on s).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ocp_preview.errors import InvalidInputError

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _solve_ik(model: pin.Model, data: pin.Data, q0: np.ndarray, frame_id: int, target: np.ndarray,
              v_idx: np.ndarray, q_idx: np.ndarray, tol_m: float, max_iter: int) -> float:
    """Distance (m) left between the hand and ``target`` after damped least squares on the arm's
    joints, clipped to their limits after every step."""
    q = q0.copy()
    lo, hi = model.lowerPositionLimit[q_idx], model.upperPositionLimit[q_idx]
    err = np.inf
    for _ in range(max_iter):
        pin.framesForwardKinematics(model, data, q)
        r = target - data.oMf[frame_id].translation
        err = float(np.linalg.norm(r))
        if err < tol_m:
            break
        pin.computeJointJacobians(model, data, q)
        J = pin.getFrameJacobian(model, data, frame_id, LWA)[:3, v_idx]
        step = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(3), r)
        q[q_idx] = np.clip(q[q_idx] + step, lo, hi)  # revolute arm joints: nq = nv = 1 each
    return err


def hand_reach_m(model: pin.Model, q: np.ndarray, hand_frame: str, arm_joints: Sequence[str],
                 direction: np.ndarray, max_m: float = 0.5, tol_m: float = 1e-6, resolution_m: float = 1e-4,
                 max_iter: int = 200) -> float:
    """Largest s in [0, max_m] (to ``resolution_m``) with e0 + s d reachable by the arm's joints
    (revolute, one coordinate each) within their position limits from posture ``q``; d is
    normalised. ``max_m`` if the whole segment is reachable. Work bounded: at most
    log2(max_m / resolution_m) + 1 inverse-kinematics solves of ``max_iter`` steps."""
    d = np.asarray(direction, dtype=float)
    if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) == 0:
        raise InvalidInputError("direction", "expected a finite nonzero 3-vector")
    if not 0 < resolution_m < max_m:
        raise InvalidInputError("resolution_m", f"expected 0 < resolution_m < max_m = {max_m}")
    d = d / np.linalg.norm(d)
    if not model.existFrame(hand_frame):
        raise InvalidInputError("hand_frame", f"model has no frame {hand_frame!r}")
    joints = [model.joints[model.getJointId(name)] for name in arm_joints]
    if any(j.nq != 1 or j.nv != 1 for j in joints) or not joints:
        raise InvalidInputError("arm_joints", "expected one-coordinate (revolute) joints of the model")
    v_idx = np.array([j.idx_v for j in joints])
    q_idx = np.array([j.idx_q for j in joints])
    data = model.createData()
    fid = model.getFrameId(hand_frame)
    q0 = np.asarray(q, dtype=float).copy()
    pin.framesForwardKinematics(model, data, q0)
    e0 = data.oMf[fid].translation.copy()

    def reachable(s: float) -> bool:
        return _solve_ik(model, data, q0, fid, e0 + s * d, v_idx, q_idx, tol_m, max_iter) < tol_m

    if reachable(max_m):
        return float(max_m)
    lo, hi = 0.0, float(max_m)
    while hi - lo > resolution_m:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if reachable(mid) else (lo, mid)
    return lo
