"""Reduced closed loop: physics of C1/C2 under a steady push, plant vs preview, fallback policy,
export-instance round trip."""

import math

import numpy as np
import pytest

from ocp_preview.control.controllers import CONTROLLERS, controller
from ocp_preview.control.preview import Fallback, PreviewController, PreviewSettings
from ocp_preview.errors import InvalidInputError
from ocp_preview.problem.examples import random_spd
from ocp_preview.problem.instance import PreviewInstance, load_instance, save_instance
from ocp_preview.robots import load_robot
from ocp_preview.runs.reduced_loop import preview_state, run_reduced
from ocp_preview.scenario import ForceEvent, Scenario
from ocp_preview.sim.reduced_plant import ReducedPlant
from ocp_preview.solvers.base import SolveResult, SolveStatus
from ocp_preview.solvers.ipopt import IpoptSolver

ICUB = load_robot("icub").geometry

ME = np.diag([0.31, 0.32, 1.44])
G0 = np.zeros((3, 3))
MASS = 28.364


def _standing_push(force_y_n):
    """No walking, no hand motion, an almost constant lateral push (long bump centred at t = 0)."""
    return Scenario.for_robot(ICUB, t_first_s=3.0, n_walk_steps=0, hand_lateral_amplitude_m=0.0, hand_walk_start_s=0.5,
                              force_events=(ForceEvent(0.0, 40.0, (0.0, force_y_n, 0.0)),))


@pytest.mark.parametrize("force_y", [5.0, -10.0])
def test_c2_shifts_the_com_away_from_a_steady_push(force_y):
    sc = _standing_push(force_y)
    settings = PreviewSettings(n_steps=150, mass_kg=MASS, com_height_m=sc.com_height_m)
    logs = {name: run_reduced(controller(name), sc, settings, IpoptSolver(), ME, G0)[0] for name in ("C1", "C2")}
    late = logs["C2"].t_s > 2.0
    alpha = 1 / (MASS * 9.81)
    shift = sc.com_height_m * alpha * force_y  # ZMP offset that the push produces at rest
    c2 = logs["C2"]
    assert np.abs(c2.zmp_m[late, 1] - c2.zmp_ref_m[late, 1]).max() < 0.05 * abs(shift)
    com_y = c2.com[late, 0, 1]
    np.testing.assert_allclose(com_y, c2.zmp_ref_m[late, 1] - shift, atol=0.1 * abs(shift))
    assert np.sign(com_y.mean() - c2.zmp_ref_m[late, 1].mean()) == -np.sign(force_y)
    # C1 ignores the force: its CoM stays put and the ZMP is pushed by about the static shift
    c1 = logs["C1"]
    np.testing.assert_allclose(c1.zmp_m[late, 1] - c1.zmp_ref_m[late, 1], shift, atol=0.1 * abs(shift))


def test_coupled_preview_predicts_the_plant_exactly():
    sc = Scenario.quick(ICUB)
    settings = PreviewSettings(n_steps=150, mass_kg=MASS, com_height_m=sc.com_height_m)
    log, _ = run_reduced(controller("C3"), sc, settings, IpoptSolver(), ME, G0, n_control_steps=140)
    np.testing.assert_allclose(log.predicted_zmp_m, log.zmp_m[1:], atol=1e-12)
    c1_log, _ = run_reduced(controller("C1"), sc, settings, IpoptSolver(), ME, G0, n_control_steps=140)
    # C1 assumes no force: its prediction misses the push the hand transmits (events at 1.1 s)
    assert np.abs(c1_log.predicted_zmp_m - c1_log.zmp_m[1:]).max() > 1e-3


def test_plant_hand_obeys_eq7_at_rest():
    """Standing still with a constant force and a fixed reference, the hand settles at
    e* + Me^-1 F / K (Eq. 7 with edd = ed = 0)."""
    sc = _standing_push(4.0).with_changes(force_events=(ForceEvent(0.0, 1e4, (1.0, 4.0, -2.0)),))
    me = random_spd(np.random.default_rng(1), 0.3, 1.5)
    plant = ReducedPlant(sc, MASS, sc.com_height_m, me, G0)
    s = plant.reset(50.0, 2 * math.sqrt(50.0))
    for _ in range(400):
        s = plant.step(s, np.zeros(2), 50.0, 2 * math.sqrt(50.0))
    eref = np.asarray(sc.hand_home_m)
    np.testing.assert_allclose(s.e_m - eref, np.linalg.solve(me, s.f_n) / 50.0, rtol=1e-4)


class _FailingSolver:
    name = "always-fails"

    def solve(self, instance, warm_start=None):
        n = instance.n_steps
        return SolveResult(self.name, np.full(n, 400.0), np.full(n, 5.0), np.ones((n, 2)), float("nan"),
                           SolveStatus.MAX_ITERATIONS, False, 1, 0.25, detail="Maximum_Iterations_Exceeded")


def test_fallback_policy_is_reported():
    sc = Scenario.quick(ICUB)
    settings = PreviewSettings(n_steps=20, mass_kg=MASS, com_height_m=sc.com_height_m)
    ctrl = PreviewController(controller("C3"), sc, settings, _FailingSolver())
    plant = ReducedPlant(sc, MASS, sc.com_height_m, ME, G0)
    s = plant.reset()
    d = ctrl.update(preview_state(s, ME, G0))
    assert d.fallback is Fallback.CLOSED_FORM and d.k_s2 == pytest.approx(settings.kbar_s2)
    assert d.result.status is SolveStatus.MAX_ITERATIONS and d.applied.status is SolveStatus.NOT_OPTIMISED
    # with a previous success, the fallback is that solution shifted
    ok = IpoptSolver().solve(d.instance)
    ctrl._previous = ok
    d2 = ctrl.update(preview_state(plant.step(s, d.u_m_s3, d.k_s2, d.c_s1), ME, G0))
    assert d2.fallback is Fallback.SHIFTED and d2.k_s2 == pytest.approx(ok.k_s2[1])


def test_export_instance_round_trip(tmp_path):
    sc = Scenario.quick(ICUB)
    settings = PreviewSettings(n_steps=150, mass_kg=MASS, com_height_m=sc.com_height_m)
    log, (inst,) = run_reduced(controller("C3"), sc, settings, IpoptSolver(), ME, G0, capture_times_s=[1.0])
    path = tmp_path / "inst.json"
    save_instance(inst, path)
    back = load_instance(path)
    assert isinstance(back, PreviewInstance)
    full, _ = run_reduced(controller("C3"), sc, settings, IpoptSolver(), ME, G0, n_control_steps=101)
    k = int(round(1.0 / sc.dt_s))
    res = IpoptSolver().solve(back)
    assert res.success
    assert res.k_s2[0] == pytest.approx(full.k_s2[k], rel=1e-5)
    np.testing.assert_allclose(res.u_m_s3[0], full.u_m_s3[k], rtol=1e-4, atol=1e-6)


def test_controller_table():
    names = [c.name for c in CONTROLLERS]
    assert names[:4] == ["C1", "C2", "C3", "C4"]
    assert controller("C4").weights.w_p == 1e7 and controller("C3").weights.w_e == 1e7
    assert not controller("C1").optimise_gains and controller("C3").optimise_gains
    with pytest.raises(InvalidInputError, match="controller"):
        controller("C5")
    with pytest.raises(InvalidInputError, match="n_steps"):
        PreviewSettings(n_steps=-5, mass_kg=MASS, com_height_m=0.47)


def test_rescue_solver_is_tried_before_the_shifted_fallback():
    sc = Scenario.quick(ICUB)
    settings = PreviewSettings(n_steps=20, mass_kg=MASS, com_height_m=sc.com_height_m)
    ctrl = PreviewController(controller("C3"), sc, settings, _FailingSolver(), rescue=IpoptSolver())
    s = ReducedPlant(sc, MASS, sc.com_height_m, ME, G0).reset()
    d = ctrl.update(preview_state(s, ME, G0))
    assert d.fallback is Fallback.RESCUE and d.rescue_result.success and d.applied is d.rescue_result
    # the primary's failure and time stay in the decision
    assert d.result.status is SolveStatus.MAX_ITERATIONS and d.rescue_status == "converged"
    assert d.solve_time_s == pytest.approx(0.25 + d.rescue_result.solve_time_s)
    ref = IpoptSolver().solve(d.instance)
    assert d.k_s2 == pytest.approx(ref.k_s2[0], rel=1e-6)


class _RtiSolver:
    """A solver returning a deliberate, unconverged real-time iteration (the fast solver's RTI)."""

    name = "rti-double"

    def solve(self, instance, warm_start=None):
        n = instance.n_steps
        return SolveResult(self.name, np.full(n, 60.0), np.full(n, 12.0), np.zeros((n, 2)), 1.0,
                           SolveStatus.REAL_TIME_ITERATION, False, 1, 0.0)


def test_real_time_iteration_is_applied_not_replaced_by_a_fallback():
    sc = Scenario.quick(ICUB)
    settings = PreviewSettings(n_steps=20, mass_kg=MASS, com_height_m=sc.com_height_m)
    ctrl = PreviewController(controller("C3"), sc, settings, _RtiSolver(), rescue=_FailingSolver())
    plant = ReducedPlant(sc, MASS, sc.com_height_m, ME, G0)
    s = plant.reset()
    d = ctrl.update(preview_state(s, ME, G0))
    assert d.fallback is None and d.k_s2 == 60.0
    d2 = ctrl.update(preview_state(plant.step(s, d.u_m_s3, d.k_s2, d.c_s1), ME, G0))
    assert d2.fallback is None and d2.c_s1 == 12.0


class _FailsAfter:
    """Converges (IPOPT) on the first call, then fails ``failures`` times in a row, then converges."""

    name = "flaky"

    def __init__(self, failures: int) -> None:
        self.failures, self.calls, self.ipopt = failures, 0, IpoptSolver()

    def solve(self, instance, warm_start=None):
        self.calls += 1
        if 2 <= self.calls <= 1 + self.failures:
            return _FailingSolver().solve(instance, warm_start)
        return self.ipopt.solve(instance, warm_start)


@pytest.mark.parametrize("failures", [1, 3, 22])
def test_failures_in_a_row_apply_successive_steps_of_the_last_plan(failures):
    """k failures in a row apply steps 2..k+1 of the last solved plan; once its N steps are used
    up (N = 20 here, 22 failures) the closed form takes over, and the solver starts cold again."""
    n = 20
    sc = Scenario.quick(ICUB)
    settings = PreviewSettings(n_steps=n, mass_kg=MASS, com_height_m=sc.com_height_m)
    ctrl = PreviewController(controller("C3"), sc, settings, _FailsAfter(failures))
    plant = ReducedPlant(sc, MASS, sc.com_height_m, ME, G0)
    s = plant.reset()
    d = ctrl.update(preview_state(s, ME, G0))
    plan = d.applied
    assert d.fallback is None and d.result.success
    for k in range(1, failures + 2):
        s = plant.step(s, d.u_m_s3, d.k_s2, d.c_s1)
        d = ctrl.update(preview_state(s, ME, G0))
        if k > failures:  # the solver is back
            assert d.fallback is None and d.result.success
            assert d.result.extra.get("stagewise_lam_x") is not None
        elif k < n:
            assert d.fallback is Fallback.SHIFTED and not d.result.success
            assert d.k_s2 == plan.k_s2[k] and d.c_s1 == plan.c_s1[k]
            np.testing.assert_array_equal(d.u_m_s3, plan.u_m_s3[k])
        else:
            assert d.fallback is Fallback.CLOSED_FORM and d.k_s2 == pytest.approx(settings.kbar_s2)


def test_rescue_failing_too_falls_back_to_the_shifted_plan_and_records_both():
    sc = Scenario.quick(ICUB)
    settings = PreviewSettings(n_steps=20, mass_kg=MASS, com_height_m=sc.com_height_m)
    ctrl = PreviewController(controller("C3"), sc, settings, _FailsAfter(2), rescue=_FailingSolver())
    plant = ReducedPlant(sc, MASS, sc.com_height_m, ME, G0)
    s = plant.reset()
    d0 = ctrl.update(preview_state(s, ME, G0))
    assert d0.rescue_result is None and d0.rescue_status == ""
    d = d0
    for k in (1, 2):
        s = plant.step(s, d.u_m_s3, d.k_s2, d.c_s1)
        d = ctrl.update(preview_state(s, ME, G0))
        assert d.fallback is Fallback.SHIFTED and d.k_s2 == d0.applied.k_s2[k]
        assert d.result.status is SolveStatus.MAX_ITERATIONS and d.rescue_status == "max_iterations"
        assert d.solve_time_s == pytest.approx(0.5)


def test_run_log_counts_primary_failures_and_total_time():
    sc = Scenario.quick(ICUB)
    settings = PreviewSettings(n_steps=20, mass_kg=MASS, com_height_m=sc.com_height_m)
    log, _ = run_reduced(controller("C3"), sc, settings, _FailsAfter(2), ME, G0, n_control_steps=4)
    assert log.success.tolist() == [True, False, False, True]
    assert log.status.tolist()[1:3] == ["max_iterations", "max_iterations"]
    assert log.fallback.tolist() == ["", "shifted", "shifted", ""]
    assert log.rescue_status.tolist() == ["", "", "", ""]
    assert log.solve_time_s[1] == pytest.approx(0.25)
    rescued, _ = run_reduced(controller("C3"), sc, settings, _FailsAfter(2), ME, G0, n_control_steps=4,
                             rescue=IpoptSolver())
    assert rescued.success.tolist() == [True, False, False, True]  # the primary's failures still count
    assert rescued.fallback.tolist() == ["", "rescue", "rescue", ""]
    assert rescued.rescue_status.tolist() == ["", "converged", "converged", ""]
    assert rescued.solve_time_s[1] == pytest.approx(0.25 + rescued.rescue_time_s[1])
