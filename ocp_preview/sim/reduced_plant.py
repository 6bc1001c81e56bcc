"""Reduced plant: the paper's own reduced models stepped at dt under the TRUE hand force.

The hand follows one step of Eqs. 10-12 with the applied gains K_1, C_1 (so the constant
b = edd - Me^-1 F - a + G ed of Eq. 12 is invariant along the run), the CoM one step of Eq. 2
under u_1, and the ZMP is Eq. 1 with the true transmitted force Fec = F - Me edd (Eq. 9),
whatever the controller assumed. With ``force_feedforward`` the hand controller compensates the
known force (the Me^-1 F of Eq. 12 is cancelled): the hand does not yield to F and the body
receives all of it (a counterfactual of docs/formulation.md section 6, not the paper's plant).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ocp_preview.models.balance import com_step, zmp
from ocp_preview.models.hand import desired_acceleration
from ocp_preview.scenario.scenario import Scenario, hand_force, hand_reference, zmp_reference


@dataclass(frozen=True)
class ReducedState:
    """Plant state at t_s (world frame, SI): CoM (3 x 2), hand e, ed, edd, the gains in force,
    the true hand force, the transmitted force Fec and the ZMP (Eq. 1)."""

    t_s: float
    chat: np.ndarray
    e_m: np.ndarray
    ed_m_s: np.ndarray
    edd_m_s2: np.ndarray
    k_s2: float
    c_s1: float
    f_n: np.ndarray
    fec_n: np.ndarray
    zmp_m: np.ndarray


class ReducedPlant:
    """Reduced models of Eqs. 1-2 and 9-12 as the simulated system (no model mismatch);
    ``force_feedforward``: the hand's Me^-1 F compensated (module docstring)."""

    def __init__(self, scenario: Scenario, mass_kg: float, com_height_m: float, me_kg: np.ndarray,
                 g_s1: np.ndarray, gravity_m_s2: float = 9.81, force_feedforward: bool = False) -> None:
        self.scenario = scenario
        self.mass_kg = mass_kg
        self.com_height_m = com_height_m
        self.me_kg = np.asarray(me_kg, dtype=float)
        self.g_s1 = np.asarray(g_s1, dtype=float)
        self.gravity_m_s2 = gravity_m_s2
        self.force_feedforward = force_feedforward
        self._offset = np.zeros(3)

    def _yield(self, f_n: np.ndarray) -> np.ndarray:
        """The hand acceleration the force causes, Me^-1 F of Eq. 12 (zero when compensated)."""
        return np.zeros(3) if self.force_feedforward else np.linalg.solve(self.me_kg, f_n)

    def _zmp(self, chat: np.ndarray, fec: np.ndarray) -> np.ndarray:
        return zmp(chat[0], chat[2], fec, self.mass_kg, self.com_height_m, self.gravity_m_s2)

    def reset(self, k_s2: float = 50.0, c_s1: float = 2.0 * math.sqrt(50.0)) -> ReducedState:
        """CoM at rest above p_bar(0); hand on its reference with the reference velocity."""
        sc = self.scenario
        chat = np.zeros((3, 2))
        chat[0] = zmp_reference(sc, np.array([0.0]))[0]
        e, ed, edd_ref = (x[0] for x in hand_reference(sc, np.array([0.0])))
        f = hand_force(sc, np.array([0.0]))[0]
        edd = edd_ref + self._yield(f)  # Eq. 7 with a = edd*, nu = ed
        a = desired_acceleration(k_s2, c_s1, e, ed, e, ed, edd_ref)
        self._offset = edd - self._yield(f) - a + self.g_s1 @ ed
        fec = f - self.me_kg @ edd
        return ReducedState(0.0, chat, e, ed, edd, k_s2, c_s1, f, fec, self._zmp(chat, fec))

    def step(self, state: ReducedState, u_m_s3: np.ndarray, k_s2: float, c_s1: float) -> ReducedState:
        """Apply u_1, K_1, C_1 over [t, t + dt]."""
        dt = self.scenario.dt_s
        t = state.t_s + dt
        e = state.e_m + dt * state.ed_m_s + dt**2 / 2 * state.edd_m_s2  # Eq. 10
        ed = state.ed_m_s + dt * state.edd_m_s2
        eref, edref, eddref = (x[0] for x in hand_reference(self.scenario, np.array([t])))
        a = desired_acceleration(k_s2, c_s1, e, ed, eref, edref, eddref)  # Eq. 4
        f = hand_force(self.scenario, np.array([t]))[0]
        edd = self._offset + self._yield(f) + a - self.g_s1 @ ed  # Eq. 12
        fec = f - self.me_kg @ edd  # Eq. 9: what the body really receives
        chat = com_step(state.chat, np.asarray(u_m_s3, dtype=float), dt)
        return ReducedState(t, chat, e, ed, edd, k_s2, c_s1, f, fec, self._zmp(chat, fec))
