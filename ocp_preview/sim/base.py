"""Simulator interface between the whole-body controller and a physics engine.

The controller side only sees these types; ``ocp_preview/sim/dart.py`` is the one module that
imports dartpy. States are in Pinocchio's convention (q: free-flyer pose with x y z w quaternion,
v: base velocity in the base frame), see ``ocp_preview/sim/dart_state.py``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class SimState:
    """Measured robot state.

    Attributes:
        t_s: simulated time (s).
        q: (nq,) configuration, Pinocchio convention.
        v: (nv,) velocity, Pinocchio convention.
    """

    t_s: float
    q: np.ndarray
    v: np.ndarray


@dataclass(frozen=True)
class ContactMeasurement:
    """Contacts reported by the simulator after the last step, world frame.

    Attributes:
        points: (n, 3) contact points (m).
        forces: (n, 3) contact forces ON THE ROBOT (N); the ground pushes up, f_z >= 0.
        bodies: (n,) names of the robot bodies in contact, or None if not requested.
    """

    points: np.ndarray
    forces: np.ndarray
    bodies: tuple[str, ...] | None = None

    @property
    def count(self) -> int:
        """Number of contact points."""
        return len(self.points)

    def total_force(self) -> np.ndarray:
        """(3,) sum of the contact forces on the robot (N)."""
        return self.forces.sum(axis=0) if self.count else np.zeros(3)


class Simulator(Protocol):
    """A fixed-step robot simulator driven by joint torques and an external hand force."""

    @property
    def dt_s(self) -> float:
        """Integration step (s)."""
        ...

    def reset(self, q: np.ndarray, v: np.ndarray) -> None:
        """Set the robot state (Pinocchio convention) and the time to 0."""
        ...

    def step(self, tau: np.ndarray, hand_force: np.ndarray) -> None:
        """Advance one step with actuated torques tau (nv - 6,) N m and a world-frame force
        (3,) N applied at the hand frame origin during the step."""
        ...

    def state(self) -> SimState:
        """Measured state after the last step."""
        ...

    def contacts(self, with_bodies: bool = False) -> ContactMeasurement:
        """Contacts of the last step (body names only if ``with_bodies``)."""
        ...
