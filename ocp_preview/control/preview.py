"""Receding-horizon preview controller (paper Fig. 1): measured state -> instance -> solve -> u_1, K_1, C_1.

Every dt the controller builds the preview instance from the measured state and the scenario's
references over t_k + i dt, i = 1..N, solves it (warm-started with the previous solution shifted
by one step), and returns the first step.

Failure policy, the only one in the package (solvers report, the controller decides; every
decision records what happened):

1. the primary solver; its result is applied if its status is applicable (converged, a
   real-time iteration, or the closed form of C1/C2);
2. otherwise the ``rescue`` solver if given (e.g. IPOPT behind the fast solver), on the same
   instance and warm start; applied if applicable (``Fallback.RESCUE``, "rescue" in logs);
3. otherwise the last applied plan advanced by one more step (``Fallback.SHIFTED``): k failures
   in a row apply steps 2, ..., k+1 of that plan, which becomes the next warm start;
4. without a plan, or once its N steps are used up (N failures in a row), Eq. 14 with
   K = Kbar, C = Cbar on the current instance (``Fallback.CLOSED_FORM``); the next solve then
   starts cold.

The decision keeps the primary result and the rescue result (both statuses and times):
``solve_time_s`` is their sum. A solver exception is never swallowed.

With ``PreviewSettings.constraints`` a preview found infeasible (status INFEASIBLE)
follows the same policy and is counted in the run summaries (``infeasible_previews``); the
closed form of step 4 is unconstrained (Eq. 14 cannot hold the constraints).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from ocp_preview.control.controllers import ControllerConfig
from ocp_preview.errors import InvalidInputError
from ocp_preview.models.arm_balance import RigidArm
from ocp_preview.models.body_reaction import BodyReaction, discretise, first_step_state, steady_state
from ocp_preview.models.hand import FecMode, desired_acceleration
from ocp_preview.problem.instance import GainBounds, PreviewInstance
from ocp_preview.robot import RobotGeometry
from ocp_preview.scenario.scenario import Scenario, hand_force, hand_reference, zmp_reference
from ocp_preview.scenario.support import preview_constraints
from ocp_preview.solvers.base import Solver, SolveResult, shift_solution
from ocp_preview.solvers.closed_form import ClosedFormOptions, ClosedFormSolver


@dataclass(frozen=True)
class PreviewState:
    """What the preview reads at t_k (world frame, SI).

    chat: CoM state (3 x 2: c, cd, cdd; x, y); e_m, ed_m_s, edd_m_s2: hand state;
    f_n: hand force now (N); k_s2, c_s1: gains in force now; me_kg, g_s1: hand
    operational-space mass and Jd J+ at the current state (frozen over the horizon).
    """

    t_s: float
    chat: np.ndarray
    e_m: np.ndarray
    ed_m_s: np.ndarray
    edd_m_s2: np.ndarray
    f_n: np.ndarray
    k_s2: float
    c_s1: float
    me_kg: np.ndarray
    g_s1: np.ndarray


@dataclass(frozen=True)
class PreviewSettings:
    """n_steps: horizon N (keep N >= 150 for C4: with w_p/w_ph = 1e7 the loop is unstable at
    N = 100, docs/formulation.md section 6); mass_kg: robot mass (kg) and com_height_m: LIP height z (m),
    both the robot's and so required, by keyword (``PreviewSettings.for_robot``);
    kbar_s2, cbar_s1: gain references; bounds: gain bounds (None: unconstrained);
    force_scale, force_shift_s: the preview's estimate of the hand force is the scenario's
    force scaled and delayed by these (1, 0: perfectly known force).
    constraints: add the hard constraints to every instance (the scenario's support
    polygons of the horizon shrunk by zmp_margin_m, Eq. C1, and with terminal_dcm the terminal DCM
    in the support at t + N dt, Eq. C3). C1 and C2 then solve their fixed-gain problem (K, C fixed
    at Kbar, Cbar by equal bounds) with the controller's solver (ipopt or fast) instead of the
    unconstrained Eq. 14.
    arm: the arm terms (Lc, Ll) of the rigid-arm balance model (docs/formulation.md section 10),
    given to the instances of the controllers whose fec_mode is rigid-arm or body-reaction (None: no
    such controller); body_reaction: the body-reaction filter (section 11), given to the instances
    of the body-reaction controllers."""

    n_steps: int = 150
    mass_kg: float = field(kw_only=True)
    com_height_m: float = field(kw_only=True)
    kbar_s2: float = 50.0
    cbar_s1: float = 2.0 * math.sqrt(50.0)
    bounds: GainBounds | None = GainBounds()
    force_scale: float = 1.0
    force_shift_s: float = 0.0
    gravity_m_s2: float = 9.81
    constraints: bool = False
    zmp_margin_m: float = 0.005
    terminal_dcm: bool = True
    arm: RigidArm | None = None
    body_reaction: BodyReaction | None = None

    def __post_init__(self) -> None:
        if isinstance(self.n_steps, bool) or not isinstance(self.n_steps, int) or self.n_steps < 1:
            raise InvalidInputError("n_steps", f"horizon must be an integer >= 1, got {self.n_steps!r}")

    @classmethod
    def for_robot(cls, geometry: RobotGeometry, **changes: Any) -> PreviewSettings:
        """Settings with the robot's mass and CoM height (exact, not rounded); ``changes`` override."""
        return cls(**{"mass_kg": geometry.mass_kg, "com_height_m": geometry.com_height_m, **changes})


class Fallback(StrEnum):
    """What the controller applied instead of its solver's plan (module docstring, steps 2-4)."""

    RESCUE = "rescue"  # the rescue solver's plan
    SHIFTED = "shifted"  # the last solved plan advanced by one more step
    CLOSED_FORM = "closed-form"  # Eq. 14 with Kbar, Cbar


@dataclass(frozen=True)
class PreviewDecision:
    """First step of the applied plan: CoM jerk u_1 (2,), gains K_1, C_1.

    result: the primary solver's result (also when it failed); rescue_result: the rescue
    solver's result when it was tried; applied: the plan applied (one of them, the shifted plan
    or the closed form); fallback: None or the :class:`Fallback` applied.
    """

    u_m_s3: np.ndarray
    k_s2: float
    c_s1: float
    result: SolveResult
    instance: PreviewInstance
    fallback: Fallback | None
    rescue_result: SolveResult | None = None
    applied: SolveResult | None = None

    @property
    def solve_time_s(self) -> float:
        """Time of the primary solve plus the rescue's (s)."""
        return self.result.solve_time_s + (0.0 if self.rescue_result is None else self.rescue_result.solve_time_s)

    @property
    def rescue_status(self) -> str:
        """The rescue's status, '' when no rescue was tried."""
        return "" if self.rescue_result is None else self.rescue_result.status.value


def build_instance(scenario: Scenario, config: ControllerConfig, settings: PreviewSettings,
                   state: PreviewState, dt_s: float | None = None, body_state0_m: np.ndarray | None = None
                   ) -> PreviewInstance:
    """The preview instance the controller faces at ``state.t_s`` (docs/formulation.md section 8);
    ``body_state0_m``: the body-reaction filter's state s_0 (body-reaction controllers, None: zero).

    Built by the trusted constructor (:meth:`PreviewInstance.trusted`: the loop's measured
    state, model terms and scenario references are valid by construction; the scalar and Eq. 1
    checks stay); the instance is the one ``PreviewInstance(...)`` would validate and build.
    """
    dt = scenario.dt_s if dt_s is None else dt_s
    n = settings.n_steps
    t = state.t_s + dt * np.arange(1, n + 1)
    # one call for t_k and the horizon (elementwise: the values of two separate calls)
    refs = hand_reference(scenario, np.concatenate(([state.t_s], t)))
    e0ref, ed0ref, edd0ref = (x[0] for x in refs)
    eref, edref, eddref = (x[1:] for x in refs)
    a0 = desired_acceleration(state.k_s2, state.c_s1, state.e_m, state.ed_m_s, e0ref, ed0ref, edd0ref)
    f = hand_force(scenario, t, settings.force_scale, settings.force_shift_s)
    bounds, constraints = settings.bounds, None
    if settings.constraints:
        constraints = preview_constraints(scenario, state.t_s, n, dt, settings.zmp_margin_m, settings.terminal_dcm)
        if not config.optimise_gains:  # C1, C2: the fixed gains as equal bounds
            bounds = GainBounds(settings.kbar_s2, settings.kbar_s2, settings.cbar_s1, settings.cbar_s1)
    return PreviewInstance.trusted(
        dt_s=dt, n_steps=n, mass_kg=settings.mass_kg, com_height_m=settings.com_height_m,
        chat0=state.chat, e0_m=state.e_m, ed0_m_s=state.ed_m_s, edd0_m_s2=state.edd_m_s2, a0_m_s2=a0,
        f0_n=state.f_n, me_kg=state.me_kg, g_s1=state.g_s1, eref_m=eref, edref_m_s=edref,
        eddref_m_s2=eddref, f_n=f, pref_m=zmp_reference(scenario, t), weights=config.weights,
        kbar_s2=settings.kbar_s2, cbar_s1=settings.cbar_s1, fec_mode=config.fec_mode,
        bounds=bounds, gravity_m_s2=settings.gravity_m_s2, constraints=constraints,
        arm=settings.arm if config.fec_mode.uses_arm else None,
        **({"body_reaction": settings.body_reaction, "body_state0_m": body_state0_m}
           if config.fec_mode is FecMode.BODY_REACTION else {}),
    )


def _closed_form() -> ClosedFormSolver:
    """Eq. 14 with Kbar, Cbar, without the diagnostic gain gradient (nothing in the loop reads it)."""
    return ClosedFormSolver(ClosedFormOptions(gain_gradient=False))


class PreviewController:
    """One controller (C1-C4) in the receding-horizon loop; holds the last applied plan."""

    def __init__(self, config: ControllerConfig, scenario: Scenario, settings: PreviewSettings,
                 solver: Solver, rescue: Solver | None = None) -> None:
        self.config = config
        self.scenario = scenario
        self.settings = settings
        iterative = config.optimise_gains or settings.constraints  # Eq. 14 cannot hold the constraints
        self.solver: Solver = solver if iterative else _closed_form()
        self.rescue = rescue if iterative else None
        self._previous: SolveResult | None = None  # the last applied plan (shifted on every update)
        self._shifts = 0  # failures in a row since the last solved plan
        self._body_state: np.ndarray | None = None  # body-reaction filter state s_0 at the next update

    def instance(self, state: PreviewState) -> PreviewInstance:
        return build_instance(self.scenario, self.config, self.settings, state, body_state0_m=self._body_state)

    def update(self, state: PreviewState) -> PreviewDecision:
        """One receding-horizon step; a body-reaction controller runs its filter on the measured
        (F, edd) held over each period (Eq. B3, from the steady state of the first update's)."""
        body = self.settings.body_reaction if self.config.fec_mode is FecMode.BODY_REACTION else None
        if body is not None and self._body_state is None:
            self._body_state = steady_state(body, state.f_n, state.edd_m_s2)
        inst = self.instance(state)
        if body is not None:
            step = discretise(body, inst.dt_s)
            self._body_state = first_step_state(step, self._body_state, state.f_n, state.edd_m_s2)
        warm = shift_solution(self._previous) if self._previous is not None else None
        result = self.solver.solve(inst, warm_start=warm)
        rescued = None
        fallback = None
        applied = result
        if not result.status.applicable and self.rescue is not None:
            rescued = self.rescue.solve(inst, warm_start=warm)
            applied, fallback = rescued, Fallback.RESCUE
        if applied.status.applicable:
            self._previous, self._shifts = applied, 0
        elif warm is not None and self._shifts + 1 < inst.n_steps:
            # step k+1 of the last solved plan after k failures in a row
            applied, fallback = warm, Fallback.SHIFTED
            self._previous, self._shifts = warm, self._shifts + 1
        else:
            applied, fallback = _closed_form().solve(inst.with_changes(constraints=None)), Fallback.CLOSED_FORM
            self._previous, self._shifts = None, 0
        return PreviewDecision(applied.u_m_s3[0].copy(), float(applied.k_s2[0]), float(applied.c_s1[0]),
                               result, inst, fallback, rescued, applied)
