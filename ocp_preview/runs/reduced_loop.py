"""Receding-horizon preview on the reduced plant, and the preview-rate run log every closed loop writes.

Me and G are those of the robot at its nominal standing posture (frozen for the whole run, as the
reduced plant has no joints); the CoM height is the scenario's.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import MISSING, dataclass, fields
from typing import Any

import numpy as np

from ocp_preview.control.controllers import ControllerConfig
from ocp_preview.control.preview import PreviewController, PreviewDecision, PreviewSettings, PreviewState
from ocp_preview.io import load_npz, save_npz_atomic
from ocp_preview.models.balance import com_step
from ocp_preview.problem.cost import preview_hand_for, previewed_zmp, rollout_com
from ocp_preview.problem.instance import PreviewInstance
from ocp_preview.scenario.scenario import Scenario, hand_reference, zmp_reference
from ocp_preview.sim.reduced_plant import ReducedPlant, ReducedState
from ocp_preview.solvers.base import Solver

#: Preview steps i at which every decision's previewed ZMP and hand position are logged, to be
#: compared with what the plant then did at t_k + i dt (``ocp_preview.metrics.horizon_prediction``).
PREDICTION_STEPS = (10, 25, 50)


@dataclass(frozen=True)
class RunLog:
    """One closed-loop run. States are at t_k, k = 0..K (index 0: initial); decisions at
    k = 0..K-1 (applied over [t_k, t_k+1]). World frame, SI units."""

    controller: str
    t_s: np.ndarray  # (K+1,)
    com: np.ndarray  # (K+1, 3, 2)
    hand_m: np.ndarray  # (K+1, 3)
    hand_ref_m: np.ndarray  # (K+1, 3)
    zmp_m: np.ndarray  # (K+1, 2) "measured" ZMP (Eq. 1, true transmitted force)
    zmp_ref_m: np.ndarray  # (K+1, 2)
    force_n: np.ndarray  # (K+1, 3) true hand force
    fec_n: np.ndarray  # (K+1, 3) true transmitted force
    k_s2: np.ndarray  # (K,) applied K_1
    c_s1: np.ndarray  # (K,) applied C_1
    u_m_s3: np.ndarray  # (K, 2) applied u_1
    predicted_zmp_m: np.ndarray  # (K, 2) the preview's p_1 for the applied decision
    cost: np.ndarray  # (K,) the primary solver's cost
    solve_time_s: np.ndarray  # (K,) primary + rescue solve time
    iterations: np.ndarray  # (K,) the primary solver's iterations
    success: np.ndarray  # (K,) bool: the primary solver's answer was applicable (SolveStatus.applicable)
    fallback: np.ndarray  # (K,) str ('' when none; "rescue", "shifted", "closed-form")
    status: np.ndarray  # (K,) str: the primary solver's SolveStatus value
    rescue_status: np.ndarray | None = None  # (K,) str: the rescue's SolveStatus value ('' when not tried)
    rescue_time_s: np.ndarray | None = None  # (K,) the rescue's solve time (0 when not tried)
    # (K, len(PREDICTION_STEPS), 2) and (K, len(PREDICTION_STEPS), 3): the applied plan's previewed
    # ZMP p_i (Eq. 1) and hand e_i (Eq. 10) at i = PREDICTION_STEPS (NaN beyond the horizon)
    predicted_zmp_horizon_m: np.ndarray | None = None
    predicted_hand_horizon_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        # logs written before the rescue columns existed: no rescue recorded
        if self.rescue_status is None:
            object.__setattr__(self, "rescue_status", np.full(len(self.status), "", dtype=str))
        if self.rescue_time_s is None:
            object.__setattr__(self, "rescue_time_s", np.zeros(len(self.status)))
        # logs written before the horizon-long predictions: none recorded
        for name, dim in (("predicted_zmp_horizon_m", 2), ("predicted_hand_horizon_m", 3)):
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.full((len(self.status), len(PREDICTION_STEPS), dim), np.nan))

    @property
    def hand_error_m(self) -> np.ndarray:
        return np.linalg.norm(self.hand_m - self.hand_ref_m, axis=1)

    @property
    def zmp_error_m(self) -> np.ndarray:
        return np.linalg.norm(self.zmp_m - self.zmp_ref_m, axis=1)

    def save(self, path: str | os.PathLike) -> None:
        """Write as .npz atomically (temporary file, then rename)."""
        save_npz_atomic(path, {f.name: getattr(self, f.name) for f in fields(self)})

    @classmethod
    def load(cls, path: str | os.PathLike) -> RunLog:
        """Read a run written by ``save`` (fields added since may be absent); errors name the file
        (missing, corrupt, or without a required key)."""
        d = load_npz(path, "run log", [f.name for f in fields(cls) if required_field(f)])
        kw = {f.name: d[f.name] for f in fields(cls) if f.name in d}
        kw["controller"] = str(kw["controller"])
        return cls(**kw)


def required_field(f: Any) -> bool:
    """A dataclass field without a default (a run file must hold it)."""
    return f.default is MISSING and f.default_factory is MISSING


def preview_state(s: ReducedState, me_kg: np.ndarray, g_s1: np.ndarray) -> PreviewState:
    """What the preview reads from the reduced plant (the exact state)."""
    return PreviewState(s.t_s, s.chat, s.e_m, s.ed_m_s, s.edd_m_s2, s.f_n, s.k_s2, s.c_s1, me_kg, g_s1)


def run_reduced(
    config: ControllerConfig,
    scenario: Scenario,
    settings: PreviewSettings,
    solver: Solver,
    me_kg: np.ndarray,
    g_s1: np.ndarray,
    *,
    n_control_steps: int | None = None,
    on_step: Callable[[int], None] | None = None,
    capture_times_s: Sequence[float] = (),
    rescue: Solver | None = None,
    plant: ReducedPlant | None = None,
    stop_after_capture: bool = True,
) -> tuple[RunLog, list[PreviewInstance]]:
    """Run one controller on the reduced plant over the scenario (``rescue``: the controller's
    rescue solver, tried on the instances the primary solver fails; ``plant``: another reduced
    plant of the same scenario, default the paper's with the settings' mass, height, gravity).

    Returns the log and the instances the controller faced at the first control step with
    t_k >= each of ``capture_times_s`` (the run stops after the last capture unless
    ``stop_after_capture`` is False).
    """
    if plant is None:
        plant = ReducedPlant(scenario, settings.mass_kg, settings.com_height_m, me_kg, g_s1, settings.gravity_m_s2)
    ctrl = PreviewController(config, scenario, settings, solver, rescue)
    n = scenario.n_control_steps if n_control_steps is None else n_control_steps
    state = plant.reset(settings.kbar_s2, settings.cbar_s1)
    log = RunLogBuilder(config.name, scenario)
    log.add_state(state.t_s, state.chat, state.e_m, state.zmp_m, state.f_n, state.fec_n)
    pending = sorted(capture_times_s)
    captured: list[PreviewInstance] = []
    for k in range(n):
        while pending and state.t_s >= pending[0] - 1e-9:
            captured.append(ctrl.instance(preview_state(state, me_kg, g_s1)))
            pending.pop(0)
        if capture_times_s and not pending and stop_after_capture:
            break
        d = ctrl.update(preview_state(state, me_kg, g_s1))
        state = plant.step(state, d.u_m_s3, d.k_s2, d.c_s1)
        log.add_state(state.t_s, state.chat, state.e_m, state.zmp_m, state.f_n, state.fec_n)
        p1, _, horizon = predicted_plan_points(d)
        log.add_decision(d, p1, horizon)
        if on_step is not None:
            on_step(k)
    return log.build(), captured


class RunLogBuilder:
    """Builds a :class:`RunLog` row by row: ``add_state`` at every t_k (the first one is t_0),
    ``add_decision`` for each applied preview decision; ``build`` keeps the decisions that a
    measured state follows (one fewer than the states), as :class:`RunLog` defines them."""

    _STATE_SHAPES = {"t_s": (), "com": (3, 2), "hand_m": (3,), "zmp_m": (2,), "force_n": (3,), "fec_n": (3,)}

    def __init__(self, controller: str, scenario: Scenario) -> None:
        self.controller = controller
        self.scenario = scenario
        self._states: dict[str, list] = {name: [] for name in self._STATE_SHAPES}
        self._decisions: dict[str, list] = {name: [] for name in (
            "k_s2", "c_s1", "u_m_s3", "predicted_zmp_m", "cost", "solve_time_s", "iterations", "success",
            "fallback", "status", "rescue_status", "rescue_time_s", "predicted_zmp_horizon_m",
            "predicted_hand_horizon_m")}

    @property
    def n_states(self) -> int:
        return len(self._states["t_s"])

    def add_state(self, t_s: float, chat: np.ndarray, e_m: np.ndarray, zmp_m: np.ndarray, f_n: np.ndarray,
                  fec_n: np.ndarray) -> None:
        """The state at t_k: CoM chat (3 x 2), hand e (3,), ZMP (2,; measured or Eq. 1), hand force and
        transmitted force (3,) (arrays are copied)."""
        for name, value in (("t_s", t_s), ("com", chat), ("hand_m", e_m), ("zmp_m", zmp_m), ("force_n", f_n),
                            ("fec_n", fec_n)):
            self._states[name].append(np.array(value, dtype=float))

    def add_decision(self, decision: PreviewDecision, predicted_zmp_m: np.ndarray,
                     horizon: tuple[np.ndarray, np.ndarray]) -> None:
        """The decision applied over [t_k, t_k+1] and the preview's p_1 for it: applied K_1, C_1, u_1;
        the primary solver's cost, iterations, applicability and status; primary + rescue solve
        time; the fallback; the rescue's status and time; the applied plan's previewed ZMP and
        hand at i = PREDICTION_STEPS (``horizon``; both from :func:`predicted_plan_points`)."""
        d, r = decision, decision.result
        rescue_time = 0.0 if d.rescue_result is None else d.rescue_result.solve_time_s
        zmp_h, hand_h = horizon
        for name, value in (("k_s2", d.k_s2), ("c_s1", d.c_s1), ("u_m_s3", np.array(d.u_m_s3, dtype=float)),
                            ("predicted_zmp_m", predicted_zmp_m), ("cost", r.cost), ("solve_time_s", d.solve_time_s),
                            ("iterations", r.iterations), ("success", r.status.applicable),
                            ("fallback", d.fallback or ""), ("status", r.status.value),
                            ("rescue_status", d.rescue_status), ("rescue_time_s", rescue_time),
                            ("predicted_zmp_horizon_m", zmp_h), ("predicted_hand_horizon_m", hand_h)):
            self._decisions[name].append(value)

    def build(self) -> RunLog:
        st = {name: np.array(v, dtype=float).reshape(-1, *self._STATE_SHAPES[name])
              for name, v in self._states.items()}
        n_dec = max(self.n_states - 1, 0)
        dec = self._decisions
        t = st["t_s"]
        return RunLog(
            controller=self.controller, t_s=t, com=st["com"], hand_m=st["hand_m"],
            hand_ref_m=hand_reference(self.scenario, t)[0], zmp_m=st["zmp_m"],
            zmp_ref_m=zmp_reference(self.scenario, t), force_n=st["force_n"], fec_n=st["fec_n"],
            k_s2=np.array(dec["k_s2"], dtype=float)[:n_dec], c_s1=np.array(dec["c_s1"], dtype=float)[:n_dec],
            u_m_s3=np.array(dec["u_m_s3"], dtype=float).reshape(-1, 2)[:n_dec],
            predicted_zmp_m=np.array(dec["predicted_zmp_m"], dtype=float).reshape(-1, 2)[:n_dec],
            cost=np.array(dec["cost"], dtype=float)[:n_dec],
            solve_time_s=np.array(dec["solve_time_s"], dtype=float)[:n_dec],
            iterations=np.array(dec["iterations"], dtype=int)[:n_dec],
            success=np.array(dec["success"], dtype=bool)[:n_dec],
            fallback=np.array(dec["fallback"], dtype=str)[:n_dec],
            status=np.array(dec["status"], dtype=str)[:n_dec],
            rescue_status=np.array(dec["rescue_status"], dtype=str)[:n_dec],
            rescue_time_s=np.array(dec["rescue_time_s"], dtype=float)[:n_dec],
            predicted_zmp_horizon_m=np.array(dec["predicted_zmp_horizon_m"], dtype=float).reshape(
                -1, len(PREDICTION_STEPS), 2)[:n_dec],
            predicted_hand_horizon_m=np.array(dec["predicted_hand_horizon_m"], dtype=float).reshape(
                -1, len(PREDICTION_STEPS), 3)[:n_dec],
        )


def predicted_first_step(inst: PreviewInstance, k_s2: float, c_s1: float, u_m_s3: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
    """(p_1 of Eq. 1, e_1 of Eq. 10): the ZMP (2,) and hand position (3,) that the preview model
    predicts one step ahead for the applied decision (K_1, C_1, u_1)."""
    first = inst.truncated(1)
    hp = preview_hand_for(first, np.array([k_s2]), np.array([c_s1]))
    chat = com_step(inst.chat0, u_m_s3, inst.dt_s)
    p1 = previewed_zmp(first, hp, chat[None])[0]  # Eq. 1 or the instance's rigid-arm model
    return p1, hp.e_m[0]


def predicted_horizon(decision: PreviewDecision, steps: Sequence[int] = PREDICTION_STEPS
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The applied plan's previewed ZMP p_i (Eq. 1, the p of the cost) and hand position e_i
    (Eq. 10) at preview steps i = ``steps``, from the decision's instance and the plan's K, C, u
    (the trajectories of ``evaluate_cost`` on the horizon cut at max(steps), without its cost
    terms): arrays (len(steps), 2) and (len(steps), 3) in m, NaN for i beyond the horizon or a
    plan without those steps."""
    inst, plan = decision.instance, decision.applied
    zmp_i = np.full((len(steps), 2), np.nan)
    hand_i = np.full((len(steps), 3), np.nan)
    if plan is None:
        return zmp_i, hand_i
    n = min(max(steps), inst.n_steps, len(plan.k_s2))
    cut = inst.truncated(n)
    hp = preview_hand_for(cut, np.asarray(plan.k_s2[:n], dtype=float), np.asarray(plan.c_s1[:n], dtype=float))
    zmp = previewed_zmp(cut, hp, rollout_com(cut, np.asarray(plan.u_m_s3[:n], dtype=float)))
    for row, i in enumerate(steps):
        if i <= n:
            zmp_i[row], hand_i[row] = zmp[i - 1], hp.e_m[i - 1]
    return zmp_i, hand_i


def predicted_plan_points(decision: PreviewDecision) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """From one evaluation of the applied plan: its p_1 (2,) and e_1 (3,) (the first step is the
    applied K_1, C_1, u_1; equal to :func:`predicted_first_step`) and its previewed ZMP and hand at
    i = PREDICTION_STEPS (:func:`predicted_horizon`), m."""
    zmp_h, hand_h = predicted_horizon(decision, (1, *PREDICTION_STEPS))
    return zmp_h[0], hand_h[0], (zmp_h[1:], hand_h[1:])
