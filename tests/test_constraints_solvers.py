"""Hard constraints, solvers: the hard constraints of Eqs. C1, C3 in IPOPT (reference) and the fast solver,
checked at the solutions by an independent numpy computation of Eq. 1 (ocp_preview.problem.cost)."""

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from ocp_preview.models.hand import FecMode
from ocp_preview.problem.constraints import N_ROWS, check_constraints, constraint_parameters
from ocp_preview.problem.examples import random_instance, with_box_constraints
from ocp_preview.problem.instance import load_instance
from ocp_preview.problem.symbolic import NW, NX, parameter_vector, split_lifted
from ocp_preview.solvers.base import SolveStatus
from ocp_preview.solvers.ipopt import IpoptOptions, IpoptSolver
from ocp_preview.solvers.riccati import riccati_resolve, riccati_solve_factored, riccati_steps_for, riccati_vector_step
from ocp_preview.solvers.riccati_constrained import constrained_stage_functions


def constrained(seed, n=30, mode=FecMode.COUPLED, **kwargs):
    return with_box_constraints(random_instance(np.random.default_rng(seed), n, mode), **kwargs)


def hopeless(n=30):
    """C2's balance model (Fec = F) under a lateral push of 0.6 M g over the whole horizon: the ZMP
    offset z F / (M g) = 0.6 z is far outside the support, the CoM must accelerate to hold the ZMP
    inside, and its DCM then leaves the terminal polygon: no u can satisfy Eqs. C1 and C3."""
    inst = constrained(7, n, FecMode.DIRECT)
    f = np.zeros((n, 3))
    f[:, 1] = 0.6 * inst.mass_kg * inst.gravity_m_s2
    return inst.with_changes(f_n=f, f0_n=f[0])


@pytest.fixture(scope="module")
def ipopt():
    return IpoptSolver()


@pytest.mark.parametrize("mode", list(FecMode))
def test_ipopt_solution_keeps_every_zmp_inside_its_shrunk_polygon(ipopt, mode):
    for seed in (0, 1):
        inst = constrained(seed, 30, mode)
        free = ipopt.solve(inst.with_changes(constraints=None))
        assert check_constraints(inst, free.k_s2, free.c_s1, free.u_m_s3).worst_m < -1e-5  # they matter
        r = ipopt.solve(inst)
        assert r.success, r.status
        chk = check_constraints(inst, r.k_s2, r.c_s1, r.u_m_s3)  # numpy Eq. 1, independent of CasADi
        assert chk.worst_m >= -1e-8
        assert np.all(chk.zmp_slack_m >= -1e-8) and chk.dcm_slack_m >= -1e-8
        assert chk.n_active >= 1 and r.extra["active_constraints"] == chk.n_active
        assert r.cost >= free.cost * (1 - 1e-9)
        assert r.extra["stagewise_lam_h"].shape == (30, 16)
        assert np.all(r.extra["stagewise_lam_h"] <= 1e-9)  # CasADi sign on h >= 0


def test_ipopt_warm_start_with_constraint_multipliers(ipopt):
    from ocp_preview.solvers.base import shift_solution

    inst = constrained(3, 30)
    r = ipopt.solve(inst)
    again = ipopt.solve(inst, warm_start=r)
    assert again.success and again.iterations <= r.iterations
    assert again.cost == pytest.approx(r.cost, rel=1e-9)
    assert "stagewise_lam_h" in shift_solution(r).extra


def test_ipopt_hopeless_force_is_reported_infeasible():
    inst = hopeless()
    r = IpoptSolver(IpoptOptions(max_iter=200)).solve(inst)
    assert not r.success
    assert r.status in (SolveStatus.INFEASIBLE, SolveStatus.MAX_ITERATIONS), (r.status, r.detail)
    assert r.iterations <= 200
    assert check_constraints(inst, r.k_s2, r.c_s1, r.u_m_s3).worst_m < -1e-3


# ---------------------------------------------------------------------- the fast solver
from ocp_preview.problem.instance import GainBounds  # noqa: E402
from ocp_preview.solvers.base import shift_solution  # noqa: E402
from ocp_preview.solvers.fast import FastOptions, FastSolver  # noqa: E402

ACTIVE = {"half_size_m": (0.03, 0.02), "offset_m": (0.0, 0.02)}  # ~30 active ZMP rows (coupled)


@pytest.fixture(scope="module")
def fast():
    return FastSolver()


@pytest.mark.parametrize(("seed", "mode", "box"), [
    (0, FecMode.COUPLED, ACTIVE), (1, FecMode.COUPLED, ACTIVE), (2, FecMode.COUPLED, {}),
    (0, FecMode.DIRECT, {}), (3, FecMode.DIRECT, ACTIVE),
])
def test_fast_equals_ipopt_with_active_constraints(ipopt, fast, seed, mode, box):
    inst = constrained(seed, 30, mode, **box)
    ref = ipopt.solve(inst)
    r = fast.solve(inst)
    assert ref.success and r.success, (ref.status, r.status)
    assert r.status is SolveStatus.CONVERGED and r.detail.startswith("newton")
    chk = check_constraints(inst, r.k_s2, r.c_s1, r.u_m_s3)
    assert chk.worst_m >= -1e-9 and chk.n_active >= 1
    assert abs(chk.n_active - ref.extra["active_constraints"]) <= 1
    assert r.cost == pytest.approx(ref.cost, rel=1e-7)  # the barrier keeps slacks ~1e-10 m
    assert r.kkt_residual <= fast.options.tol and ref.kkt_residual <= 1e-8
    np.testing.assert_allclose(r.k_s2, ref.k_s2, atol=1e-3 * (1 + np.max(np.abs(ref.k_s2))))
    np.testing.assert_allclose(r.u_m_s3, ref.u_m_s3, atol=1e-4 * (1 + np.max(np.abs(ref.u_m_s3))))
    assert r.extra["stagewise_lam_h"].shape == (30, 16)
    np.testing.assert_allclose(r.extra["stagewise_lam_h"], ref.extra["stagewise_lam_h"],
                               atol=1e-3 * (1 + np.max(np.abs(ref.extra["stagewise_lam_h"]))))


def test_fast_warm_start_and_cross_warm_start(ipopt, fast):
    inst = constrained(1, 30, FecMode.COUPLED, **ACTIVE)
    cold = fast.solve(inst)
    warm = fast.solve(inst, warm_start=cold)
    assert warm.success and warm.iterations <= 4 and warm.cost == pytest.approx(cold.cost, rel=1e-8)
    from_ipopt = fast.solve(inst, warm_start=ipopt.solve(inst))  # same multiplier layout and sign
    assert from_ipopt.success and from_ipopt.iterations <= 4
    shifted = fast.solve(inst, warm_start=shift_solution(cold))
    assert shifted.success and shifted.cost == pytest.approx(cold.cost, rel=1e-7)


def test_fast_with_gains_fixed_by_the_bounds(ipopt, fast):
    inst = constrained(0, 30, FecMode.DIRECT, **ACTIVE)
    inst = inst.with_changes(bounds=GainBounds(inst.kbar_s2, inst.kbar_s2, inst.cbar_s1, inst.cbar_s1))
    ref, r = ipopt.solve(inst), fast.solve(inst)
    assert ref.success and r.success, (ref.status, r.status)
    assert np.all(r.k_s2 == inst.kbar_s2) and np.all(r.c_s1 == inst.cbar_s1)
    assert r.cost == pytest.approx(ref.cost, rel=1e-7) and r.kkt_residual <= 1e-9
    assert check_constraints(inst, r.k_s2, r.c_s1, r.u_m_s3).worst_m >= -1e-9


@pytest.mark.parametrize("mode", [FecMode.NONE, FecMode.DIRECT])
def test_fast_with_fixed_gains_under_a_large_force(ipopt, fast, mode):
    """C1, C2 with constraints: a pinned gain must not move in the Newton step. With the pin 1e12
    the step kept a gain change of |J' lam| / 1e12 in the states and then reset the gain: a
    dynamics defect of ~1e-9 m every iteration, max_iter (312 of 700 previews of the DART walk)."""
    inst = with_box_constraints(random_instance(np.random.default_rng(0), 30, mode, force_scale_n=20.0))
    inst = inst.with_changes(bounds=GainBounds(inst.kbar_s2, inst.kbar_s2, inst.cbar_s1, inst.cbar_s1))
    ref, r = ipopt.solve(inst), fast.solve(inst)
    assert ref.success and r.status is SolveStatus.CONVERGED, (ref.status, r.status, r.detail)
    assert r.iterations <= 20 and r.kkt_residual <= fast.options.tol
    assert np.all(r.k_s2 == inst.kbar_s2) and np.all(r.c_s1 == inst.cbar_s1)
    assert r.cost == pytest.approx(ref.cost, rel=1e-8)
    warm = fast.solve(inst, warm_start=shift_solution(r))
    assert warm.status is SolveStatus.CONVERGED and warm.cost == pytest.approx(ref.cost, rel=1e-7)


def test_fast_hopeless_force_fails_cleanly(fast):
    inst = hopeless()
    r = fast.solve(inst)
    assert not r.success
    assert r.status is SolveStatus.INFEASIBLE and "infeasible: constraint violation" in r.detail, r.detail
    assert r.iterations <= fast.options.constrained_max_iter
    assert np.all(np.isfinite(r.u_m_s3))


def test_paper_schemes_refuse_constrained_instances(tmp_path, capsys):
    from ocp_preview.cli import main as cli_main
    from ocp_preview.errors import InvalidInputError
    from ocp_preview.problem.instance import save_instance
    from ocp_preview.solvers.closed_form import ClosedFormSolver
    from ocp_preview.solvers.nelder_mead import NelderMeadSolver

    inst = constrained(0, 10)
    for solver in (ClosedFormSolver(), NelderMeadSolver()):
        with pytest.raises(InvalidInputError, match="unconstrained scheme") as err:
            solver.solve(inst)
        assert err.value.field == "constraints"
        assert "\n" not in str(err.value)
    ClosedFormSolver().solve(inst.with_changes(constraints=None))  # the plain instance still solves
    path = tmp_path / "c.json"
    save_instance(inst, path)
    assert cli_main(["solve", str(path), "--solver", "closed-form", "-o", str(tmp_path / "s.json")]) == 2
    assert cli_main(["compare", str(path), "--solvers", "closed-form", "nelder-mead"]) == 2
    assert cli_main(["compare", str(path), "--solvers", "closed-form", "ipopt"]) == 0
    assert "closed-form: skipped" in capsys.readouterr().out


def test_constrained_bench_rows():
    from ocp_preview.bench.constrained import format_header, format_row, measure, rows_for

    chain = [constrained(s, 30, FecMode.COUPLED, **ACTIVE) for s in (0, 1, 2)]
    res = measure(chain)
    rows = rows_for(30, "on", chain, res)
    assert [r.variant for r in rows] == ["ipopt cold", "ipopt warm", "fast cold", "fast warm"]
    for r in rows:
        assert r.successes == r.samples and r.max_abs_cost_gap < 1e-6 and r.median_active >= 1
        assert r.min_slack_m >= -1e-9 and r.median_time_s > 0
    assert all("call_time_s" in x.extra for x in res["fast warm"])
    assert "active" in format_header() and format_row(rows[0]).startswith("  30 on")


# C4's DART quick walk with the constraints at 3 times the force (the walk of docs/solvers.md section
# 12), preview 110 cut to N = 30 (PreviewInstance.truncated, save_instance): strongly active ZMP rows
# (Sigma = y / s up to ~1e15). Without the refinement of the Newton step the engine stalled at a KKT
# residual of 1.5e-8 (stationarity) with full steps at the final barrier: MAX_ITERATIONS.
HARD_C4 = Path(__file__).parent / "data" / "c4_dart_3x_constrained_k110_n30.json"


def test_fast_converges_at_the_precision_floor_of_strongly_active_rows(ipopt, fast):
    inst = load_instance(HARD_C4)
    r = fast.solve(inst)
    assert r.status is SolveStatus.CONVERGED, (r.status, r.detail, r.kkt_residual)
    assert r.kkt_residual <= fast.options.tol and r.iterations <= 30
    assert r.extra["refined_steps"] >= 1 and r.extra["refinement_from_iteration"] is not None
    chk = check_constraints(inst, r.k_s2, r.c_s1, r.u_m_s3)
    assert chk.worst_m >= -1e-9 and chk.n_active >= 5
    ref = ipopt.solve(inst)
    assert ref.success, ref.detail
    assert r.cost == pytest.approx(ref.cost, rel=1e-7)
    off = FastSolver(FastOptions(constrained_refinement=False)).solve(inst)
    assert off.extra["refined_steps"] == 0 and off.extra["refinement_from_iteration"] is None


def test_riccati_resolve_with_the_same_factorisation_gives_the_same_step():
    """The vector-only re-solve (riccati_resolve) with the step's own right-hand side reproduces the
    factorised solve (riccati_solve_factored), on the constrained stage at a random constrained point."""
    n = 4
    inst = constrained(5, n)
    stage = constrained_stage_functions(inst.fec_mode)["stage"]
    backward, forward = riccati_steps_for(stage, with_factor=True)
    vector = riccati_vector_step(stage)
    rng = np.random.default_rng(0)
    v = ca.MX.sym("v", (NW + NX) * n)
    p = ca.MX.sym("p", parameter_vector(inst).size)
    sp = split_lifted(v, p, n, ca.MX(rng.standard_normal(NX * n)))
    pc = ca.DM(constraint_parameters(inst.constraints).T)
    s, y = ca.DM(rng.uniform(0.01, 1, (N_ROWS, n))), ca.DM(rng.uniform(0.01, 1, (N_ROWS, n)))
    blocks = list(stage.map(n)(sp.xp, sp.ws, sp.xs, sp.lam, sp.ps, sp.pg, pc, s, y, 1e-3))
    dgrad, dhess = ca.DM(rng.standard_normal((NW, n))), ca.DM(rng.uniform(1, 2, (NW, n)))
    dz, lam, pivot, factor = riccati_solve_factored(n, stage, backward, forward, blocks, dgrad, dhess, 1.0)
    dz2, lam2 = riccati_resolve(n, factor, vector, forward, blocks[0], blocks[3] + dgrad, blocks[4])
    f = ca.Function("f", [v, p], [dz, lam, pivot, dz2, lam2])
    w0 = np.tile([inst.kbar_s2, inst.cbar_s1, 0.1, -0.1], n)
    x0 = np.concatenate([np.concatenate([w0[4 * i:4 * i + 4], 0.01 * rng.standard_normal(NX)]) for i in range(n)])
    out = [np.array(o).ravel() for o in f(x0, parameter_vector(inst))]
    assert out[2][0] > 0
    np.testing.assert_allclose(out[3], out[0], rtol=1e-9, atol=1e-12 * np.max(np.abs(out[0])))
    np.testing.assert_allclose(out[4], out[1], rtol=1e-9, atol=1e-12 * np.max(np.abs(out[1])))
