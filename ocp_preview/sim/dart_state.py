"""State conversion between Pinocchio (q, v) and a DART skeleton's (positions, velocities).

Conventions (verified in tests/test_dart_state.py against both libraries):

- Pinocchio free flyer: q = [p_world (3), quaternion x y z w (4), joints], v = [v_local (3),
  omega_local (3), joint rates]: the base-origin velocity and angular velocity in the base frame.
- DART FreeJoint: positions = [log(R) (3), p_world (3)], velocities = [omega_world (3),
  v_world (3)], the base-origin (classical) velocity in the world frame.
- Actuated joints are matched by name (the two libraries order them differently).

No simulator import: this module works on arrays, so the controller side can use it too.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

FREE_FLYER_NQ = 7
FREE_FLYER_NV = 6


@dataclass(frozen=True)
class DartStateMap:
    """Index map between a free-flyer Pinocchio model and a DART skeleton with a FreeJoint root.

    Attributes:
        nq, nv: Pinocchio dimensions (nq = nv + 1).
        pin_q_index: (n_joints,) index in Pinocchio q of each 1-DoF actuated joint.
        pin_v_index: (n_joints,) index in Pinocchio v of the same joints.
        dart_index: (n_joints,) DART dof index of the same joints (DART ndofs = nv).
        joint_names: the joint names, in Pinocchio order.
    """

    nq: int
    nv: int
    pin_q_index: np.ndarray
    pin_v_index: np.ndarray
    dart_index: np.ndarray
    joint_names: tuple[str, ...]

    @classmethod
    def from_names(cls, model: pin.Model, dart_dof_names: Sequence[str]) -> DartStateMap:
        """Build the map from a Pinocchio model and the DART dof names (in DART dof order).

        The first 6 DART dofs must be the FreeJoint's; every other joint of ``model`` must be a
        1-DoF joint whose name is a DART dof name.
        """
        if len(dart_dof_names) != model.nv:
            raise ValueError(
                f"dart_dof_names: {len(dart_dof_names)} dofs, Pinocchio model has nv={model.nv}"
            )
        if model.nq != model.nv + 1 or model.joints[1].nv != FREE_FLYER_NV:
            raise ValueError("model: expected a free-flyer root joint (nq = nv + 1)")
        position = {name: i for i, name in enumerate(dart_dof_names)}
        names, iq, iv, idart = [], [], [], []
        for jid in range(2, model.njoints):
            name = model.names[jid]
            if model.joints[jid].nv != 1:
                raise ValueError(f"model: joint {name!r} is not 1-DoF")
            if name not in position or position[name] < FREE_FLYER_NV:
                raise ValueError(f"dart_dof_names: no actuated DART dof named {name!r}")
            names.append(name)
            iq.append(model.idx_qs[jid])
            iv.append(model.idx_vs[jid])
            idart.append(position[name])
        return cls(
            nq=model.nq,
            nv=model.nv,
            pin_q_index=np.array(iq),
            pin_v_index=np.array(iv),
            dart_index=np.array(idart),
            joint_names=tuple(names),
        )


def pin_to_dart(
    state_map: DartStateMap, q: np.ndarray, v: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pinocchio (q, v) -> DART (positions, velocities); conventions in the module docstring."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    if q.shape != (state_map.nq,):
        raise ValueError(f"q: expected shape ({state_map.nq},), got {q.shape}")
    if v.shape != (state_map.nv,):
        raise ValueError(f"v: expected shape ({state_map.nv},), got {v.shape}")
    quat = q[3:FREE_FLYER_NQ]
    R_world_base = pin.Quaternion(quat / np.linalg.norm(quat)).toRotationMatrix()
    positions = np.empty(state_map.nv)
    velocities = np.empty(state_map.nv)
    positions[:3] = pin.log3(R_world_base)
    positions[3:6] = q[:3]
    velocities[:3] = R_world_base @ v[3:6]
    velocities[3:6] = R_world_base @ v[:3]
    positions[state_map.dart_index] = q[state_map.pin_q_index]
    velocities[state_map.dart_index] = v[state_map.pin_v_index]
    return positions, velocities


def dart_to_pin(
    state_map: DartStateMap, positions: np.ndarray, velocities: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """DART (positions, velocities) -> Pinocchio (q, v); conventions in the module docstring."""
    positions = np.asarray(positions, dtype=float)
    velocities = np.asarray(velocities, dtype=float)
    for name, arr in (("positions", positions), ("velocities", velocities)):
        if arr.shape != (state_map.nv,):
            raise ValueError(f"{name}: expected shape ({state_map.nv},), got {arr.shape}")
    return dart_to_pin_unchecked(state_map, positions, velocities)


def dart_to_pin_unchecked(
    state_map: DartStateMap, positions: np.ndarray, velocities: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`dart_to_pin` for float arrays of the right shape (the simulator's own read-out,
    every step): the same numbers without the argument checks."""
    R_world_base = pin.exp3(positions[:3])
    q = np.empty(state_map.nq)
    v = np.empty(state_map.nv)
    q[:3] = positions[3:6]
    q[3:FREE_FLYER_NQ] = pin.Quaternion(R_world_base).coeffs()
    v[:3] = R_world_base.T @ velocities[3:6]
    v[3:6] = R_world_base.T @ velocities[:3]
    q[state_map.pin_q_index] = positions[state_map.dart_index]
    v[state_map.pin_v_index] = velocities[state_map.dart_index]
    return q, v
