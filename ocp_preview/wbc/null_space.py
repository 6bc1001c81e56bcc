"""Posture of the manipulating arm in the null space of the hand task.

The iCub arm moves the hand position (3D) with four joints (shoulder 3 + elbow): one redundant
direction (the elbow swivel) is held only by the weak whole-body posture task. Measured in DART
(K = 500, 5 N step on the hand): the swivel drifted 0.6-1.0 rad while the hand moved 2 cm, which
changed the hand's operational-space mass Me by up to 70 % during the push, so the impedance the
robot realised (K Me in N/m) was not the one the preview models. A stiff posture task on those
joints would fight the hand task; projected into the null space of the hand Jacobian it cannot:

    P (vdot_a - vdot_a*) = 0,   P = I - J_a^+ J_a,   vdot_a* = Kp (q_a* - q_a) - Kd v_a,

J_a the hand's translational Jacobian restricted to the arm's columns (Euclidean pseudo-inverse).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ocp_preview.errors import InvalidInputError
from ocp_preview.wbc.tasks import LWA, TaskGains, TaskRows


class NullSpacePostureTask:
    """Arm posture rows projected into the null space of the hand task (module docstring)."""

    def __init__(self, model: pin.Model, hand_frame_id: int, joints: tuple[str, ...],
                 q_ref: np.ndarray, gains: TaskGains) -> None:
        idx_q, idx_v = [], []
        for name in joints:
            if not model.existJointName(name) or model.nvs[model.getJointId(name)] != 1:
                raise InvalidInputError("null_space_joints", f"no one-DoF joint {name!r}")
            jid = model.getJointId(name)
            idx_q.append(model.idx_qs[jid])
            idx_v.append(model.idx_vs[jid])
        self.idx_q = np.array(idx_q)
        self.idx_v = np.array(idx_v)
        self.q_ref = np.asarray(q_ref, dtype=float)[self.idx_q]
        self.frame_id = hand_frame_id
        self.gains = gains
        self.nv = model.nv

    def rows(self, model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray) -> TaskRows:
        Ja = pin.getFrameJacobian(model, data, self.frame_id, LWA)[:3, self.idx_v]
        P = np.eye(len(self.idx_v)) - np.linalg.pinv(Ja) @ Ja
        g = self.gains
        acc = g.stiffness * (self.q_ref - q[self.idx_q]) - g.damping * v[self.idx_v]
        A = np.zeros((len(self.idx_v), self.nv))
        A[:, self.idx_v] = P
        return TaskRows(A=A, b=P @ acc, weight=g.weight)
