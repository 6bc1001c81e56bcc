"""Operational-space terms of a hand frame (paper Sec. 2.2, docs/formulation.md section 3).

Me = (J H^-1 J^T)^-1 (Eq. 7), dynamically consistent inverse J+ = H^-1 J^T Me, G = Jd J+.

Two variants of the reduction:

- ``fixed_base=True`` (default): the paper's "fixed-base manipulator" (free-floating joints and
  contact forces not considered): H and J restricted to the actuated joints (the 6 free-flyer
  columns removed). On the iCub nominal posture this gives Me eigenvalues 0.309, 0.319,
  1.440 kg, the values docs/formulation.md section 9 quotes (0.31, 0.32, 1.44).
- ``fixed_base=False``: the full floating-base H (nv x nv) and J; same posture gives 0.309,
  0.319, 1.428 kg (the floating base makes the hand slightly lighter along its heavy axis).

Robot-agnostic: takes a Pinocchio model, its data and a frame name; never imports a simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

#: Free-flyer velocity dimension removed by ``fixed_base=True``.
FREE_FLYER_NV = 6


@dataclass(frozen=True)
class HandOperationalSpace:
    """Operational-space terms of a frame's translation at one state (world-aligned axes).

    Attributes:
        Me: (3, 3) operational-space mass (kg), Eq. 7.
        J: (3, nv) translational Jacobian of the frame origin, world-aligned (m per unit of v);
            always the full Jacobian, so ``velocity = J @ v``.
        Jdot_v: (3,) classical acceleration drift d/dt(J) v (m s^-2): edd = J vdot + Jdot_v.
        G: (3, 3) Jd J+ (s^-1), J+ = H^-1 J^T Me the dynamically consistent inverse, computed on
            the reduced (``fixed_base``) H and J.
        position: (3,) frame origin in the world (m).
        velocity: (3,) frame origin velocity in the world (m s^-1).
        fixed_base: whether Me, G use the fixed-base reduction.
    """

    Me: np.ndarray
    J: np.ndarray
    Jdot_v: np.ndarray
    G: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    fixed_base: bool


def hand_operational_space(
    model: pin.Model,
    data: pin.Data,
    q: np.ndarray,
    v: np.ndarray,
    frame_name: str,
    fixed_base: bool = True,
) -> HandOperationalSpace:
    """Me, J, Jd v, G = Jd J+ of ``frame_name`` at (q, v) (docs/formulation.md section 3).

    ``fixed_base=True`` removes the free-flyer columns (first 6 of v) from H and J for Me and G
    (requires a free-flyer model); see the module docstring for which variant matches.
    """
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    if q.shape != (model.nq,):
        raise ValueError(f"q: expected shape ({model.nq},), got {q.shape}")
    if v.shape != (model.nv,):
        raise ValueError(f"v: expected shape ({model.nv},), got {v.shape}")
    if not model.existFrame(frame_name):
        raise ValueError(f"frame_name: model has no frame {frame_name!r}")
    if fixed_base and model.nv <= FREE_FLYER_NV:
        raise ValueError("fixed_base=True needs a free-flyer model with actuated joints")
    fid = model.getFrameId(frame_name)
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))  # data.a: drift accelerations
    # one pass for the joint Jacobians and their time variation (it fills data.J too, so a
    # separate computeJointJacobians would recompute the same J)
    pin.computeJointJacobiansTimeVariation(model, data, q, v)
    pin.updateFramePlacements(model, data)
    H = pin.crba(model, data, q)
    H = np.triu(H) + np.triu(H, 1).T
    J = pin.getFrameJacobian(model, data, fid, lwa)[:3].copy()
    Jdot = pin.getFrameJacobianTimeVariation(model, data, fid, lwa)[:3].copy()
    Jdot_v = pin.getFrameClassicalAcceleration(model, data, fid, lwa).linear.copy()
    position = data.oMf[fid].translation.copy()
    velocity = J @ v
    cols = slice(FREE_FLYER_NV, model.nv) if fixed_base else slice(0, model.nv)
    Hr, Jr, Jdr = H[cols, cols], J[:, cols], Jdot[:, cols]
    HinvJt = np.linalg.solve(Hr, Jr.T)
    Me = np.linalg.inv(Jr @ HinvJt)
    Me = 0.5 * (Me + Me.T)
    Jpinv = HinvJt @ Me
    G = Jdr @ Jpinv
    return HandOperationalSpace(
        Me=Me, J=J, Jdot_v=Jdot_v, G=G, position=position, velocity=velocity,
        fixed_base=fixed_base,
    )


@dataclass(frozen=True)
class ReducedRobotTerms:
    """Robot data the reduced models need: mass (kg), hand Me (kg) and G = Jd J+ (1/s) at a
    standing posture (at rest, so G = 0), the CoM (m) and hand position (m) there."""

    mass_kg: float
    me_kg: np.ndarray
    g_s1: np.ndarray
    com_m: np.ndarray
    hand_m: np.ndarray


def reduced_terms(model: pin.Model, q: np.ndarray, hand_frame: str) -> ReducedRobotTerms:
    """Me, G of ``hand_frame`` at rest in configuration ``q`` (fixed-base reduction), mass and CoM."""
    data = model.createData()
    h = hand_operational_space(model, data, q, np.zeros(model.nv), hand_frame)
    com = pin.centerOfMass(model, data, q).copy()
    mass = float(sum(inertia.mass for inertia in model.inertias))
    return ReducedRobotTerms(mass, h.Me.copy(), h.G.copy(), com, h.position.copy())
