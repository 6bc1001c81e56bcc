"""The fast solver (compiled Newton, fatrop where Newton cannot run) against IPOPT, the numpy cost,
bounds, statuses, work limits and Ctrl-C."""

from __future__ import annotations

import dataclasses
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from ocp_preview.errors import InvalidInputError
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.cost import evaluate_cost
from ocp_preview.problem.examples import random_instance
from ocp_preview.problem.instance import GainBounds, load_instance
from ocp_preview.solvers import fatrop_oracle
from ocp_preview.solvers.base import SolveStatus, shift_solution
from ocp_preview.solvers.fast import FastOptions, FastSolver
from ocp_preview.solvers.ipopt import IpoptSolver
from ocp_preview.solvers.registry import SOLVER_NAMES, make_solver

N = 20
C3_T25 = Path(__file__).parent / "data" / "c3_t2.5.json"  # ocp-preview export-instance --controller C3 --time 2.5


@pytest.fixture(scope="module")
def fast() -> FastSolver:
    return FastSolver()


@pytest.fixture(scope="module")
def ipopt() -> IpoptSolver:
    return IpoptSolver()


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(1.0, abs(b))


@pytest.mark.parametrize(("seed", "fec_mode"), [(0, "coupled"), (1, "coupled"), (2, "coupled"),
                                                 (3, "direct"), (4, "none"), (5, "rigid-arm"), (6, "body-reaction")])
def test_matches_ipopt_and_numpy_cost(fast: FastSolver, ipopt: IpoptSolver, seed: int, fec_mode: str) -> None:
    inst = random_instance(np.random.default_rng(seed), N, fec_mode)
    r = fast.solve(inst)
    ref = ipopt.solve(inst)
    assert r.success, r.status
    assert ref.success
    assert _rel(r.cost, ref.cost) < 1e-8
    assert _rel(evaluate_cost(inst, r.k_s2, r.c_s1, r.u_m_s3).total, r.cost) < 1e-10
    assert r.kkt_residual < 1e-8
    assert r.respects_bounds(inst)
    assert r.extra["oracle"].startswith("compiled")
    np.testing.assert_allclose(r.k_s2, ref.k_s2, atol=1e-3 * (1 + np.max(np.abs(ref.k_s2))))


def test_warm_started_chain(fast: FastSolver, ipopt: IpoptSolver) -> None:
    base = random_instance(np.random.default_rng(7), N + 3)
    prev = None
    for k in range(3):
        sl = slice(k, k + N)
        inst = base.with_changes(n_steps=N, eref_m=base.eref_m[sl], edref_m_s=base.edref_m_s[sl],
                                 eddref_m_s2=base.eddref_m_s2[sl], f_n=base.f_n[sl], pref_m=base.pref_m[sl])
        r = fast.solve(inst, None if prev is None else shift_solution(prev))
        assert r.success and r.extra["warm"] == (k > 0)
        assert r.extra["engine"] == "newton", r.status
        assert r.kkt_residual < 1e-8
        assert _rel(r.cost, ipopt.solve(inst).cost) < 1e-8
        prev = r


@pytest.mark.parametrize("bounds", [GainBounds(), None])
def test_newton_from_ipopt_warm_start(fast: FastSolver, ipopt: IpoptSolver, bounds: GainBounds | None) -> None:
    inst = random_instance(np.random.default_rng(9), N, bounds=bounds)
    ref = ipopt.solve(inst)
    # A perturbed warm start that carries IPOPT's multipliers (same stagewise layout).
    ws = shift_solution(ref)
    r = fast.solve(inst, ws)
    assert r.success and r.extra["engine"] == "newton", r.status
    assert _rel(r.cost, ref.cost) < 1e-8
    assert _rel(evaluate_cost(inst, r.k_s2, r.c_s1, r.u_m_s3).total, r.cost) < 1e-10
    assert r.respects_bounds(inst, tol=0.0)
    assert fast.solve(inst.with_changes(bounds=bounds), r).iterations <= 2


def test_bounds_respected_when_active(fast: FastSolver, ipopt: IpoptSolver) -> None:
    tight = GainBounds(k_min=48.0, k_max=52.0, c_min=13.0, c_max=15.0)
    inst = random_instance(np.random.default_rng(11), N, bounds=tight, force_scale_n=20.0)
    free = fast.solve(inst.with_changes(bounds=None))
    assert free.success
    # The unconstrained optimum leaves the tight box, so the bounds bind.
    assert not free.respects_bounds(inst)
    r = fast.solve(inst)
    ref = ipopt.solve(inst)
    assert r.success, r.status
    assert r.respects_bounds(inst, tol=0.0)
    warm = fast.solve(inst, shift_solution(r))
    assert warm.success and warm.extra["engine"] == "newton"
    assert warm.respects_bounds(inst, tol=0.0)
    assert _rel(warm.cost, ref.cost) < 1e-8
    at_bound = np.isclose(r.k_s2, 48.0) | np.isclose(r.k_s2, 52.0) | np.isclose(r.c_s1, 13.0) \
        | np.isclose(r.c_s1, 15.0)
    assert at_bound.any()
    assert _rel(r.cost, ref.cost) < 1e-8
    assert r.kkt_residual < 1e-8


def test_failure_is_reported_not_replaced(ipopt: IpoptSolver) -> None:
    """No internal fallback: a starved Newton solve reports MAX_ITERATIONS with its own iterate
    (the controller owns the fallback policy) and is not handed to fatrop."""
    inst = random_instance(np.random.default_rng(5), N)
    starved = FastSolver(FastOptions(max_iter=1, newton_max_iter=1, tol=1e-14))
    r = starved.solve(inst)
    assert not r.success and r.status is SolveStatus.MAX_ITERATIONS
    assert r.extra["engine"] == "newton" and r.detail.startswith("newton: newton_max_iter = 1")
    assert r.iterations == 1 and not np.allclose(r.k_s2, inst.kbar_s2)  # its iterate, not the closed form
    ws = shift_solution(ipopt.solve(inst))
    r = starved.solve(inst, ws)
    assert not r.success and r.status is SolveStatus.MAX_ITERATIONS and r.extra["engine"] == "newton"


def test_wall_time_limit() -> None:
    inst = random_instance(np.random.default_rng(5), N)
    r = FastSolver(FastOptions(max_wall_time_s=1e-9)).solve(inst)
    assert r.status is SolveStatus.TIME_LIMIT and not r.success and r.iterations == 0
    assert r.extra["build_time_s"] <= r.solve_time_s
    with pytest.raises(InvalidInputError, match="max_wall_time_s"):
        FastOptions(max_wall_time_s=-1.0)


@pytest.mark.parametrize("engine", ["newton", "fatrop"])
def test_formerly_hanging_instance_returns(engine: str) -> None:
    """C3 at t = 2.5 s with dt = 1 s and no bounds: fatrop looped forever from its non-finite
    start; both engines now return a NUMERICAL_FAILURE status at once."""
    inst = load_instance(C3_T25).with_changes(dt_s=1.0, bounds=None)
    r = FastSolver(FastOptions(engine=engine)).solve(inst)
    assert r.status is SolveStatus.NUMERICAL_FAILURE and not r.success, r.detail
    assert r.extra["engine"] == engine


class _BlockingSolver:
    """Stands in for a fatrop run that never returns (sleeps, releasing the GIL as CasADi does)."""

    def __call__(self, **kwargs):
        time.sleep(60.0)

    def stats(self):
        return {}


def _with_blocking_fatrop(solver: FastSolver, n: int) -> None:
    prob = solver.problem(n, FecMode.COUPLED)
    solver._problems[(n, FecMode.COUPLED)] = dataclasses.replace(
        prob, fatrop_cold=_BlockingSolver(), fatrop_warm=_BlockingSolver())


def test_fatrop_is_bounded_and_interruptible() -> None:
    inst = random_instance(np.random.default_rng(0), N)
    solver = FastSolver(FastOptions(engine="fatrop", max_wall_time_s=0.3))
    _with_blocking_fatrop(solver, N)
    r = solver.solve(inst)
    assert r.status is SolveStatus.TIME_LIMIT and "abandoned" in r.detail
    assert (N, FecMode.COUPLED) not in solver._problems  # the busy problem is dropped, rebuilt next time
    assert solver.solve(inst).success
    _with_blocking_fatrop(solver, N)
    solver = FastSolver(FastOptions(engine="fatrop"))  # default limit (300 s): Ctrl-C must stop it
    _with_blocking_fatrop(solver, N)
    timer = threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        solver.solve(inst)
    timer.join()
    assert time.perf_counter() - t0 < 30.0  # not a timing claim: it did not wait for the 60 s sleep


@pytest.mark.parametrize("step", ["projected", "interior"])
def test_real_time_iteration(fast: FastSolver, step: str) -> None:
    inst = random_instance(np.random.default_rng(6), N)
    conv = fast.solve(inst)
    rti = FastSolver(FastOptions(real_time_iteration=True, rti_step=step))
    r = rti.solve(inst, shift_solution(conv))
    assert r.status is SolveStatus.REAL_TIME_ITERATION and not r.success and r.iterations == 1
    assert r.extra["engine"] == "newton"
    assert r.respects_bounds(inst, tol=0.0)
    assert np.isfinite(r.kkt_residual)
    assert _rel(evaluate_cost(inst, r.k_s2, r.c_s1, r.u_m_s3).total, r.cost) < 1e-10
    assert r.cost >= conv.cost * (1 - 1e-9)


def test_interpreted_oracle_when_no_compiler(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(fatrop_oracle, "compiler", lambda: None)
    inst = random_instance(np.random.default_rng(8), 9)
    r = FastSolver().solve(inst)
    assert "no C compiler" in r.extra["oracle"] and "no C compiler" in r.detail
    assert r.success and r.extra["engine"] == "fatrop"
    ref = FastSolver(FastOptions(compile_oracle=False)).solve(inst)
    assert _rel(r.cost, ref.cost) < 1e-10


def test_registry_and_options() -> None:
    assert "fast" in SOLVER_NAMES
    assert isinstance(make_solver("fast", FastOptions(tol=1e-8)), FastSolver)
    with pytest.raises(InvalidInputError, match="tol"):
        FastOptions(tol=0.0)
    with pytest.raises(InvalidInputError, match="newton_max_iter"):
        FastOptions(newton_max_iter=0)
    with pytest.raises(InvalidInputError, match="engine"):
        FastOptions(engine="sqp")
    with pytest.raises(InvalidInputError, match="rti_step"):
        FastOptions(rti_step="sideways")


def test_fatrop_engine(ipopt: IpoptSolver) -> None:
    inst = random_instance(np.random.default_rng(0), N)
    solver = FastSolver(FastOptions(engine="fatrop"))
    r = solver.solve(inst)
    assert r.success and r.extra["engine"] == "fatrop", r.status
    assert _rel(r.cost, ipopt.solve(inst).cost) < 1e-8
    assert r.kkt_residual < 1e-8
    warm = solver.solve(inst, r)
    assert warm.success and warm.extra["engine"] == "fatrop"


def test_bench_measure_and_fit() -> None:
    from ocp_preview.bench.fast_solver import VARIANTS, fit_exponent, format_row, measure, rows_for

    base = random_instance(np.random.default_rng(12), 13)
    chain = [base.with_changes(n_steps=10, eref_m=base.eref_m[k:k + 10], edref_m_s=base.edref_m_s[k:k + 10],
                               eddref_m_s2=base.eddref_m_s2[k:k + 10], f_n=base.f_n[k:k + 10],
                               pref_m=base.pref_m[k:k + 10]) for k in range(3)]
    results = measure(chain)
    for name, res in results.items():  # timings cover the whole call: at least the solver's own timer
        assert all(r.extra["call_time_s"] >= r.solve_time_s for r in res), name
    assert results["fast warm"][1].iterations < results["fast cold"][1].iterations  # warm from its predecessor
    rows = rows_for(10, results)
    assert [r.variant for r in rows] == list(VARIANTS)
    by = {r.variant: r for r in rows}
    assert by["fast warm"].samples == 2 and by["fast cold"].samples == 3
    assert by["fast warm"].max_abs_cost_gap < 1e-8 and by["fast cold"].max_abs_cost_gap < 1e-8
    assert "newton" in by["fast warm"].engines
    assert format_row(by["fast rti"]).startswith("  10 fast rti")
    assert fit_exponent([10, 20, 40], [1.0, 2.0, 4.0]) == pytest.approx(1.0)


def test_non_finite_warm_start_is_ignored(fast: FastSolver) -> None:
    inst = random_instance(np.random.default_rng(0), N)
    good = fast.solve(inst)
    bad = dataclasses.replace(shift_solution(good), k_s2=np.full(N, np.nan))
    r = fast.solve(inst, bad)
    assert r.success and "ignored" in r.extra["warm_start_ignored"]
    assert _rel(r.cost, good.cost) < 1e-8


def test_solution_across_the_pole_of_eq1_is_not_accepted() -> None:
    """A vertical force near M g: the NLP's minimiser crosses M g - Fec_z = 0 (Eq. 1 undefined)."""
    base = random_instance(np.random.default_rng(2), N)
    mg = base.mass_kg * base.gravity_m_s2
    f = base.f_n.copy()
    f[:, 2] = 0.99 * mg
    inst = base.with_changes(f_n=f, f0_n=f[0])
    r = FastSolver().solve(inst)
    assert not r.success and not r.status.applicable, r.detail  # Newton: wrong inertia
    r = FastSolver(FastOptions(engine="fatrop")).solve(inst)  # converges across the pole: not accepted
    assert not r.success and r.status is SolveStatus.INFEASIBLE and "M g - Fec_z" in r.detail, r.detail
    f[:, 2] = 0.999 * mg
    r = FastSolver().solve(base.with_changes(f_n=f, f0_n=f[0]))  # a status, not an exception
    assert not r.success and not r.status.applicable


def test_gains_fixed_by_equal_bounds(fast: FastSolver, ipopt: IpoptSolver) -> None:
    k_fixed = GainBounds(k_min=50.0, k_max=50.0, c_min=0.0, c_max=100.0)
    inst = random_instance(np.random.default_rng(4), 10, bounds=k_fixed)
    r = fast.solve(inst)
    assert r.success and r.extra["engine"] == "fatrop", r.status  # no interior for K: fatrop
    assert _rel(r.cost, ipopt.solve(inst).cost) < 1e-8
    np.testing.assert_allclose(r.k_s2, 50.0)
    both = GainBounds(k_min=60.0, k_max=60.0, c_min=12.0, c_max=12.0)
    inst = random_instance(np.random.default_rng(4), 10, bounds=both)
    r = fast.solve(inst)
    assert r.success and r.extra["engine"] == "closed-form"
    assert _rel(r.cost, ipopt.solve(inst).cost) < 1e-8
    assert _rel(evaluate_cost(inst, r.k_s2, r.c_s1, r.u_m_s3).total, r.cost) < 1e-10


def test_horizon_beyond_the_compiled_maximum_is_refused_by_name() -> None:
    inst = random_instance(np.random.default_rng(0), fatrop_oracle.MAX_COMPILED_N + 1)
    with pytest.raises(InvalidInputError, match=r"^N: the fast solver builds horizons up to N = 1000"):
        FastSolver().solve(inst)


def test_a_build_announces_itself(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                  capsys: pytest.CaptureFixture) -> None:
    monkeypatch.setenv("OCP_PREVIEW_CACHE", str(tmp_path))
    fatrop_oracle.oracle_library.cache_clear()
    try:
        lib = fatrop_oracle.oracle_library(2, FecMode.NONE)
    finally:
        fatrop_oracle.oracle_library.cache_clear()
    err = capsys.readouterr().err
    assert lib.compiled and "compiling the fast solver for N = 2" in err and "compiled in" in err


def _budget_case() -> tuple:
    """An instance and a warm start from another instance's solution (several Newton iterations away)."""
    inst = random_instance(np.random.default_rng(6), N)
    other = random_instance(np.random.default_rng(7), N)
    return inst, shift_solution(FastSolver().solve(other))


def test_newton_budget_returns_the_better_admissible_decision(fast: FastSolver) -> None:
    inst, warm = _budget_case()
    free = fast.solve(inst, warm)
    assert free.success and free.iterations > 2
    r = FastSolver(FastOptions(newton_budget=2)).solve(inst, warm)
    assert r.status is SolveStatus.BUDGET and r.status.applicable and not r.success
    assert r.iterations <= r.extra["newton_step_calls"] == 2
    assert r.extra["budget_choice"] in ("best iterate", "warm start")
    assert r.respects_bounds(inst, tol=0.0)
    # the cost is Eq. 13 of the returned plan on its re-simulated states (numpy twin) ...
    assert _rel(evaluate_cost(inst, r.k_s2, r.c_s1, r.u_m_s3).total, r.cost) < 1e-10
    # ... no worse than the warm start's and no better than the optimum
    warm_cost = evaluate_cost(inst, warm.k_s2, warm.c_s1, warm.u_m_s3).total
    assert free.cost * (1 - 1e-9) <= r.cost <= warm_cost * (1 + 1e-12)
    # a budget that is not reached changes nothing; cold starts ignore it
    big = FastSolver(FastOptions(newton_budget=200)).solve(inst, warm)
    assert big.status is SolveStatus.CONVERGED and big.cost == free.cost and big.iterations == free.iterations
    cold = FastSolver(FastOptions(newton_budget=1)).solve(inst)
    assert cold.status is SolveStatus.CONVERGED and cold.iterations > 1
    with pytest.raises(InvalidInputError, match="newton_budget"):
        FastOptions(newton_budget=-1)


def test_newton_budget_keeps_the_warm_start_when_every_iterate_is_worse(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fault injection: every Newton iterate is spoiled (its jerks scaled by 50) on three updates in a
    row; each returns the warm start re-simulated, applicable, with its own cost."""
    solver = FastSolver(FastOptions(newton_budget=3))
    inst, warm = _budget_case()
    prob = solver.problem(N, inst.fec_mode)
    ipm = prob.ipm_iteration
    original = ipm._call

    def spoiled() -> None:
        original()
        ipm.res[0].reshape(N, -1)[:, 2:4] *= 50.0

    monkeypatch.setattr(ipm, "_call", spoiled)
    for seed in (11, 12, 13):
        inst = random_instance(np.random.default_rng(seed), N)
        r = solver.solve(inst, warm)
        assert r.status is SolveStatus.BUDGET and r.extra["budget_choice"] == "warm start", r.detail
        np.testing.assert_allclose(r.k_s2, warm.k_s2, rtol=1e-8)
        np.testing.assert_allclose(r.u_m_s3, warm.u_m_s3, rtol=1e-8, atol=1e-12)
        assert _rel(evaluate_cost(inst, r.k_s2, r.c_s1, r.u_m_s3).total, r.cost) < 1e-10
        assert _rel(evaluate_cost(inst, warm.k_s2, warm.c_s1, warm.u_m_s3).total, r.cost) < 1e-6
        warm = shift_solution(r)
