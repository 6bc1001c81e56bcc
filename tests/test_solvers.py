"""Solvers: IPOPT vs the paper's Nelder-Mead scheme on the same instance, optimality conditions,
bounds, warm start, and the closed form."""

import numpy as np
import pytest

from ocp_preview.errors import InvalidInputError
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.examples import random_instance
from ocp_preview.problem.instance import GainBounds
from ocp_preview.problem.optimal_jerks import reduced_cost
from ocp_preview.problem.symbolic import condensed_functions, pack_chi, parameter_vector
from ocp_preview.solvers import make_solver, shift_solution, solve
from ocp_preview.solvers.ipopt import IpoptSolver
from ocp_preview.solvers.nelder_mead import NelderMeadOptions, NelderMeadSolver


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
    assert ip.success and ip.status == "Solve_Succeeded"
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
    assert {"K", "C", "u", "cost", "solver", "status", "solve_time"} <= set(d)
    assert np.asarray(d["u"]).shape == (5, 2)


def test_registry_errors(small_case):
    inst, _ = small_case
    with pytest.raises(InvalidInputError, match="solver"):
        make_solver("simplex-of-doom")
    with pytest.raises(InvalidInputError, match="options"):
        make_solver("ipopt", NelderMeadOptions())
    with pytest.raises(InvalidInputError, match="warm_start"):
        IpoptSolver().solve(inst, warm_start=shift_solution(IpoptSolver().solve(inst), n_steps=4))
