"""Solvers: IPOPT vs the paper's Nelder-Mead scheme on the same instance, optimality conditions,
bounds, warm start, and the closed form."""

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from ocp_preview.errors import InvalidInputError
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.examples import random_instance
from ocp_preview.problem.instance import GainBounds, load_instance
from ocp_preview.problem.optimal_jerks import reduced_cost
from ocp_preview.problem.symbolic import condensed_functions, pack_chi, parameter_vector
from ocp_preview.solvers import ipopt as ipopt_module
from ocp_preview.solvers import make_solver, shift_solution, solve
from ocp_preview.solvers.base import SolveResult, SolveStatus
from ocp_preview.solvers.ipopt import IpoptOptions, IpoptSolver
from ocp_preview.solvers.nelder_mead import NelderMeadOptions, NelderMeadSolver

C3_T25 = Path(__file__).parent / "data" / "c3_t2.5.json"  # ocp-preview export-instance --controller C3 --time 2.5


def projected_gradient(inst, res):
    """Gradient of the condensed cost, with components pushing into an active bound zeroed."""
    n = inst.n_steps
    _, grad_fn = condensed_functions(n, inst.fec_mode)
    g = np.asarray(grad_fn(pack_chi(res.k_s2, res.c_s1, res.u_m_s3), parameter_vector(inst))).ravel()
    if inst.bounds is not None:
        b = inst.bounds
        x = pack_chi(res.k_s2, res.c_s1, res.u_m_s3)[: 2 * n]
        lo = np.tile([b.k_min, b.c_min], n)
        hi = np.tile([b.k_max, b.c_max], n)
        at_lo = (x - lo < 1e-6) & (g[: 2 * n] > 0)
        at_hi = (hi - x < 1e-6) & (g[: 2 * n] < 0)
        g[: 2 * n][at_lo | at_hi] = 0.0
    return g


def gradient_scale(inst):
    n = inst.n_steps
    _, grad_fn = condensed_functions(n, inst.fec_mode)
    k = np.full(n, inst.kbar_s2)
    c = np.full(n, inst.cbar_s1)
    return np.abs(np.asarray(grad_fn(pack_chi(k, c, np.zeros((n, 2))), parameter_vector(inst)))).max()


@pytest.fixture(scope="module")
def small_case():
    inst = random_instance(np.random.default_rng(3), 5, FecMode.COUPLED, force_scale_n=8.0)
    ip = IpoptSolver().solve(inst)
    return inst, ip


def test_ipopt_kkt_and_cost(small_case):
    inst, ip = small_case
    assert ip.success and ip.status is SolveStatus.CONVERGED and ip.detail == "Solve_Succeeded"
    # the reported cost is IPOPT's own objective; the independent numpy cost agrees
    assert ip.cost == pytest.approx(ip.recomputed_cost(inst), rel=1e-12)
    assert np.abs(projected_gradient(inst, ip)).max() < 1e-7 * gradient_scale(inst)
    assert ip.respects_bounds(inst)


def test_ipopt_beats_or_equals_nelder_mead(small_case):
    inst, ip = small_case
    nm = NelderMeadSolver(NelderMeadOptions(max_evaluations=20000, xatol=1e-8, fatol=1e-10)).solve(inst)
    assert nm.evaluations <= 20000
    assert ip.cost <= nm.cost * (1 + 1e-9)
    # both minimise the same function: Nelder-Mead gets close on this 10-dimensional problem
    assert nm.cost <= ip.cost * (1 + 1e-3)
    # the jerks Nelder-Mead returns are Eq. 14's for its gains
    np.testing.assert_allclose(nm.u_m_s3, reduced_cost(inst, nm.k_s2, nm.c_s1).u_m_s3)


def test_nelder_mead_from_ipopt_cannot_improve(small_case):
    inst, ip = small_case
    nm = NelderMeadSolver(NelderMeadOptions(max_evaluations=3000)).solve(inst, warm_start=ip)
    assert nm.cost >= ip.cost * (1 - 1e-9)


def test_ipopt_warm_start_converges_faster(small_case):
    inst, ip = small_case
    solver = IpoptSolver()
    cold = solver.solve(inst)
    warm = solver.solve(inst, warm_start=cold)
    assert warm.success
    assert warm.iterations < cold.iterations
    assert warm.cost == pytest.approx(cold.cost, rel=1e-9)
    shifted = solver.solve(inst, warm_start=shift_solution(cold))
    assert shifted.cost == pytest.approx(cold.cost, rel=1e-9)


def test_active_bounds_are_respected():
    inst = random_instance(np.random.default_rng(5), 15, FecMode.COUPLED, force_scale_n=10.0,
                           bounds=GainBounds(k_min=48.0, k_max=52.0, c_min=13.0, c_max=15.0))
    ip = IpoptSolver().solve(inst)
    assert ip.success
    assert ip.respects_bounds(inst, tol=1e-7)
    active = np.isclose(ip.k_s2, 48.0, atol=1e-6) | np.isclose(ip.k_s2, 52.0, atol=1e-6)
    assert active.any(), "the test instance should make some bound active"
    assert np.abs(projected_gradient(inst, ip)).max() < 1e-6 * gradient_scale(inst)
    unbounded = IpoptSolver().solve(inst.with_changes(bounds=None))
    assert unbounded.success and unbounded.cost <= ip.cost * (1 + 1e-9)


def test_closed_form_uses_reference_gains(small_case):
    inst, _ = small_case
    cf = solve(inst, "closed-form")
    assert np.all(cf.k_s2 == inst.kbar_s2) and np.all(cf.c_s1 == inst.cbar_s1)
    assert cf.cost == pytest.approx(cf.recomputed_cost(inst), rel=1e-12)


def test_solution_file_fields(small_case):
    _, ip = small_case
    d = ip.to_dict()
    assert {"K", "C", "u", "cost", "solver", "status", "detail", "success", "solve_time"} <= set(d)
    assert d["status"] == "converged" and d["success"] is True
    assert np.asarray(d["u"]).shape == (5, 2)


def test_registry_errors(small_case):
    inst, _ = small_case
    with pytest.raises(InvalidInputError, match="solver"):
        make_solver("simplex-of-doom")
    with pytest.raises(InvalidInputError, match="options"):
        make_solver("ipopt", NelderMeadOptions())
    with pytest.raises(InvalidInputError, match="warm_start"):
        IpoptSolver().solve(inst, warm_start=shift_solution(IpoptSolver().solve(inst), n_steps=4))


def test_status_is_typed_and_checked():
    assert [s.value for s in SolveStatus][:3] == ["converged", "real_time_iteration", "not_optimised"]
    assert SolveStatus.REAL_TIME_ITERATION.applicable and not SolveStatus.SHIFTED.applicable
    with pytest.raises(InvalidInputError, match="status"):
        SolveResult("x", np.zeros(1), np.zeros(1), np.zeros((1, 2)), 0.0, "Solve_Succeeded", True, 0, 0.0)


def test_ipopt_reports_its_own_objective(small_case, monkeypatch):
    """No numpy evaluation inside the IPOPT wrapper: the cost is IPOPT's f, checked against numpy here."""
    inst, _ = small_case
    monkeypatch.setattr(ipopt_module, "evaluate_cost", lambda *a: pytest.fail("numpy cost used"), raising=False)
    ip = IpoptSolver().solve(inst)
    assert ip.cost == pytest.approx(ip.recomputed_cost(inst), rel=1e-10)
    assert ip.extra["build_time_s"] > 0.0 and ip.solve_time_s >= ip.extra["build_time_s"]


def test_ipopt_point_across_the_pole_is_a_status_not_bad_input():
    """A valid instance (F_z just below M g at one step) on which IPOPT's final point has
    M g - Fec_z <= 0: reported INFEASIBLE, while the closed form solves it."""
    base = load_instance(C3_T25)
    f = base.f_n.copy()
    f[37, 2] = base.mass_kg * base.gravity_m_s2 - 1e-9
    inst = base.with_changes(f_n=f)
    assert solve(inst, "closed-form").success
    ip = IpoptSolver().solve(inst)
    assert not ip.success
    assert ip.status is SolveStatus.INFEASIBLE and "M g - Fec_z" in ip.detail, ip.detail


def test_closed_form_reports_gains_not_optimised(small_case):
    inst, ip = small_case
    cf = solve(inst, "closed-form")
    assert cf.status is SolveStatus.NOT_OPTIMISED and cf.success
    assert cf.kkt_residual > 1.0 and cf.cost > ip.cost  # the gains are not at a stationary point
    assert np.abs(projected_gradient(inst, cf))[: 2 * inst.n_steps].max() == pytest.approx(cf.kkt_residual, rel=1e-6)
    excluding = inst.with_changes(bounds=GainBounds(60.0, 400.0, 0.0, 50.0))
    out = solve(excluding, "closed-form")
    assert not out.success and "outside the bounds" in out.detail


def test_time_limits():
    inst = random_instance(np.random.default_rng(3), 30, FecMode.COUPLED, force_scale_n=8.0)
    nm = NelderMeadSolver(NelderMeadOptions(max_evaluations=10**7, xatol=0.0, fatol=0.0,
                                            max_wall_time_s=0.2)).solve(inst)
    assert nm.status is SolveStatus.TIME_LIMIT and not nm.success and np.isfinite(nm.cost)
    assert nm.cost <= solve(inst, "closed-form").cost  # the best vertex, not the last one
    solver = IpoptSolver(IpoptOptions(max_wall_time_s=1e-6))
    r = solver.solve(inst)
    assert r.status is SolveStatus.TIME_LIMIT and r.detail == "Maximum_WallTime_Exceeded" and not r.success
    with pytest.raises(InvalidInputError, match="max_wall_time_s"):
        IpoptOptions(max_wall_time_s=0.0)


def _interrupt_after(seconds: float) -> threading.Timer:
    t = threading.Timer(seconds, lambda: os.kill(os.getpid(), signal.SIGINT))
    t.start()
    return t


def test_ctrl_c_reaches_the_caller_through_ipopt():
    """CasADi's IPOPT turns Ctrl-C into the status NonIpopt_Exception_Thrown; the caller gets
    KeyboardInterrupt, promptly."""
    inst = random_instance(np.random.default_rng(0), 600, FecMode.COUPLED)
    solver = IpoptSolver(IpoptOptions(max_iter=100000, tol=1e-300))  # would run long
    solver._solver(inst.n_steps, inst.fec_mode, False)  # build outside the interrupted call
    timer = _interrupt_after(0.3)
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        solver.solve(inst)
    timer.join()
    assert time.perf_counter() - t0 < 30.0  # generous: only "it stopped", not a timing claim
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_failed_result_writes_a_valid_solution_file():
    import json

    n = 3
    r = SolveResult("fast", np.array([1.0, np.nan, 2.0]), np.full(n, np.inf), np.zeros((n, 2)), float("nan"),
                    SolveStatus.NUMERICAL_FAILURE, False, 4, 0.1, detail="newton: non-finite iterate")
    d = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    assert d["K"] == [1.0, None, 2.0] and d["cost"] is None and d["status"] == "numerical_failure"


def test_closed_form_without_the_gain_gradient_is_the_same_plan(small_case):
    """gain_gradient=False (the preview controller's closed form) skips only the diagnostic."""
    from ocp_preview.solvers.closed_form import ClosedFormOptions, ClosedFormSolver

    inst, _ = small_case
    full = ClosedFormSolver().solve(inst)
    lean = ClosedFormSolver(ClosedFormOptions(gain_gradient=False)).solve(inst)
    assert np.isfinite(full.kkt_residual) and np.isnan(lean.kkt_residual)
    assert lean.cost == full.cost and lean.status is full.status and lean.success == full.success
    for a, b in ((lean.k_s2, full.k_s2), (lean.c_s1, full.c_s1), (lean.u_m_s3, full.u_m_s3)):
        np.testing.assert_array_equal(a, b)
    assert "not evaluated" in lean.detail and lean.to_dict()["kkt_residual"] is None
