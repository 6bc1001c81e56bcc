"""Property-based checks over random valid instances (hypothesis, derandomized, no deadline).

Each example draws the horizon N, dt, the masses, an SPD Me, G, the force, the weights, the bounds
(or none) and the fec mode, then runs every registered solver on it:

- a solver either returns a result with a typed status or raises a documented error
  (``OcpPreviewError``);
- every successful ``SolveResult.cost`` (IPOPT's: its own objective) equals the independent numpy
  ``evaluate_cost`` at its K, C, u;
- applicable results respect the instance's bounds;
- IPOPT and Nelder-Mead are never worse than the closed form (Kbar, Cbar, Eq. 14) when the bounds
  contain Kbar, Cbar (the closed form is then a feasible point, and the start of both);
- IPOPT and the fast solver agree when both converge, or else both points are verified KKT
  points (projected gradient of Eq. 13 small), IPOPT started at fast's point stays there, the
  reference is the better of several IPOPT starts, and the instance is counted as having
  distinct local optima;
- instances survive the JSON round trip exactly, and a corrupted field is rejected by name.

The fast solver runs as users run it (compiled Newton engine, ``FastSolver()``; fatrop where
Newton cannot, e.g. N = 1), and separately with ``engine="fatrop"`` on the same compiled oracle.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ocp_preview.errors import InvalidInputError, OcpPreviewError
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.cost import evaluate_cost
from ocp_preview.problem.examples import random_instance, random_spd
from ocp_preview.problem.gradient import cost_and_gradient, projected_gradient
from ocp_preview.problem.instance import GainBounds, PreviewInstance, Weights
from ocp_preview.solvers.base import SolveResult, SolveStatus
from ocp_preview.solvers.closed_form import ClosedFormSolver
from ocp_preview.solvers.ipopt import IpoptSolver
from ocp_preview.solvers.nelder_mead import NelderMeadOptions, NelderMeadSolver
from ocp_preview.solvers.registry import SOLVER_NAMES, make_solver

PROPERTY_SETTINGS = settings(max_examples=100, derandomize=True, deadline=None, database=None,
                             suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
#: N = 1 (fatrop only), 2 (the shortest Riccati horizon), 5, 12; each (N, mode) pair compiles one
#: fast-solver library (~7 s) on a fresh machine, so the set is kept small.
HORIZONS = (1, 2, 5, 12)
COST_RTOL = 1e-8
#: IPOPT vs fast: both stop at tol 1e-9 (scaled KKT error); a relative cost gap of 1e-6 is far
#: above what two converged solves of the same local optimum show (measured ~1e-8 at most).
SOLVER_AGREEMENT_RTOL = 1e-6
#: A KKT point: projected gradient of Eq. 13 over (K, C, u) (inf-norm) below this fraction of the
#: gradient at the constant-gain start (Kbar, Cbar, u = 0). Both solvers stop at 1e-9 on their
#: own scaled lifted KKT measure; through the condensed chain rule that was measured up to 2.2e-6.
KKT_RTOL = 1e-5
FAST_ENGINES = ("fast", "fast-fatrop")


@st.composite
def instances(draw: st.DrawFn) -> PreviewInstance:
    """A random valid instance over the whole documented input space (SI units)."""
    seed = draw(st.integers(0, 2**32 - 1))
    n = draw(st.sampled_from(HORIZONS))
    mode = draw(st.sampled_from(list(FecMode)))
    dt = draw(st.sampled_from((0.002, 0.005, 0.01, 0.02)))
    rng = np.random.default_rng(seed)
    mass = draw(st.floats(5.0, 100.0))
    z = draw(st.floats(0.2, 1.2))
    me_lo = draw(st.floats(0.05, 2.0))
    me = random_spd(rng, me_lo, me_lo * draw(st.floats(1.0, 20.0)))
    g_scale = draw(st.sampled_from((0.0, 0.5, 2.0)))
    # keep M g - F_z > 0 on the whole horizon: |F| below 0.4 M g (unit force here, scaled below)
    force_scale = draw(st.floats(0.0, 1.0)) * 0.4 * mass * 9.81 / 3.0
    log_w = [draw(st.floats(lo, hi)) for lo, hi in ((0.0, 8.0), (2.0, 8.0), (-1.0, 2.0), (-1.0, 1.0))]
    w_vel, w_acc = draw(st.sampled_from(((0.0, 0.0), (1.0, 0.0), (1.0, 1e-2))))
    weights = Weights(*(10.0**x for x in log_w), w_pos=1.0, w_vel=w_vel, w_acc=w_acc)
    c_limit = 1.0 / dt  # C dt <= 1 (Eq. 10)
    kind = draw(st.sampled_from(("default", "none", "tight", "excludes_bar")))
    if kind == "none":
        bounds = None
    elif kind == "default":
        bounds = GainBounds(0.0, 500.0, 0.0, min(100.0, c_limit))
    elif kind == "tight":  # contains Kbar = 50, Cbar = 14.1
        bounds = GainBounds(draw(st.floats(0.0, 49.0)), draw(st.floats(51.0, 300.0)), 0.0, min(30.0, c_limit))
    else:  # excludes Kbar: the closed form is then infeasible and not a bound on the optimum
        bounds = GainBounds(60.0, 400.0, 0.0, min(50.0, c_limit))
    inst = random_instance(rng, n, mode, dt_s=dt, force_scale_n=1.0, weights=weights,
                           bounds=bounds, g_scale_s1=g_scale)
    f = np.clip(force_scale * inst.f_n, -0.4 * mass * 9.81, 0.4 * mass * 9.81)
    return inst.with_changes(mass_kg=mass, com_height_m=z, me_kg=me, f_n=f, f0_n=f[0] * 0.5)


def _bar_in_bounds(inst: PreviewInstance) -> bool:
    b = inst.bounds
    return b is None or (b.k_min <= inst.kbar_s2 <= b.k_max and b.c_min <= inst.cbar_s1 <= b.c_max)


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(1.0, abs(a), abs(b))


@pytest.fixture(scope="module")
def solvers() -> dict:
    out = {
        "closed-form": ClosedFormSolver(),
        "nelder-mead": NelderMeadSolver(NelderMeadOptions(max_evaluations=40)),
        "ipopt": IpoptSolver(),
    }
    if "fast" in SOLVER_NAMES:
        from ocp_preview.solvers.fast import FastOptions

        out["fast"] = make_solver("fast")
        out["fast-fatrop"] = make_solver("fast", FastOptions(engine="fatrop"))
    return out


def _new_tally() -> dict:
    return {"examples": 0, "results": 0, "documented_errors": 0, "ipopt_vs_fast": 0, "ipopt_vs_cf": 0,
            "max_cost_gap": {}, "max_ipopt_fast_gap": {}, "distinct_local_optima": {}, "bounded_distinct": {},
            "max_kkt_at_distinct": 0.0, "statuses": {}}


@pytest.fixture(scope="module")
def tally() -> dict:
    """Counts across the examples, checked (and printed) at the end of the module."""
    return _new_tally()


@pytest.fixture(scope="module")
def slow_tally() -> dict:
    return _new_tally()


@PROPERTY_SETTINGS
@given(inst=instances())
def test_all_solvers_on_random_instances(inst: PreviewInstance, solvers: dict, tally: dict) -> None:
    check_all_solvers(inst, solvers, tally)


@pytest.mark.slow
@settings(PROPERTY_SETTINGS, max_examples=2000)
@given(inst=instances())
def test_all_solvers_on_many_random_instances(inst: PreviewInstance, solvers: dict, slow_tally: dict) -> None:
    check_all_solvers(inst, solvers, slow_tally)


@pytest.mark.slow
def test_many_random_instances_counts(slow_tally: dict) -> None:
    """After the 2000-instance sweep: print the tally (how many instances have distinct local optima)."""
    if slow_tally["examples"] == 0:
        pytest.skip("run together with test_all_solvers_on_many_random_instances")
    print(f"\nslow property tally: {slow_tally}")
    assert slow_tally["examples"] >= 2000 and slow_tally["ipopt_vs_fast"] >= 1000


def _kkt_measure(inst: PreviewInstance, r: SolveResult) -> float:
    """Projected gradient of Eq. 13 at r, relative to the gradient at the constant-gain start."""
    k0, c0 = np.full(inst.n_steps, inst.kbar_s2), np.full(inst.n_steps, inst.cbar_s1)
    scale = float(np.max(np.abs(cost_and_gradient(inst, k0, c0, np.zeros((inst.n_steps, 2)))[1])))
    return float(np.max(np.abs(projected_gradient(inst, r.k_s2, r.c_s1, r.u_m_s3)))) / max(1.0, scale)


def check_all_solvers(inst: PreviewInstance, solvers: dict, tally: dict) -> None:
    """The properties of the module docstring on one instance; counts go to ``tally``."""
    tally["examples"] += 1
    results = {}
    for name, solver in solvers.items():
        try:
            results[name] = solver.solve(inst)
        except OcpPreviewError:  # the documented kinds only; anything else fails the test
            tally["documented_errors"] += 1
    n = inst.n_steps
    for name, r in results.items():
        tally["results"] += 1
        key = f"{name}:{r.status.value}"
        tally["statuses"][key] = tally["statuses"].get(key, 0) + 1
        assert r.k_s2.shape == (n,) and r.c_s1.shape == (n,) and r.u_m_s3.shape == (n, 2), name
        assert isinstance(r.success, bool) and isinstance(r.status, SolveStatus) and r.solve_time_s >= 0.0, name
        if not r.status.applicable:
            assert not r.success, (name, r.status)
            continue
        if not np.isfinite(r.cost):
            assert not r.success, f"{name} reports success with cost {r.cost}"
            continue
        independent = evaluate_cost(inst, r.k_s2, r.c_s1, r.u_m_s3).total
        tally["max_cost_gap"][name] = max(tally["max_cost_gap"].get(name, 0.0), _rel(r.cost, independent))
        assert _rel(r.cost, independent) <= COST_RTOL, (name, r.cost, independent)
        if name != "closed-form":  # the closed form holds Kbar, Cbar, whatever the bounds
            assert r.respects_bounds(inst, 1e-6), (name, r.k_s2, r.c_s1)
        else:
            assert r.status is SolveStatus.NOT_OPTIMISED and r.success == r.respects_bounds(inst, 1e-9)
    cf = results.get("closed-form")
    if cf is not None and _bar_in_bounds(inst) and np.isfinite(cf.cost):
        nm = results.get("nelder-mead")
        if nm is not None:  # the simplex starts at (Kbar, Cbar) and keeps its best vertex
            assert nm.cost <= cf.cost * (1 + 1e-12) + 1e-12, (nm.cost, cf.cost)
        ip = results.get("ipopt")
        if ip is not None and ip.success:
            tally["ipopt_vs_cf"] += 1
            assert ip.cost <= cf.cost * (1 + 1e-7) + 1e-9, (ip.cost, cf.cost)
    ip = results.get("ipopt")
    for engine in FAST_ENGINES:
        fa = results.get(engine)
        if ip is None or fa is None or not (ip.success and fa.success):
            continue
        if engine == "fast":
            tally["ipopt_vs_fast"] += 1
        gap = _rel(ip.cost, fa.cost)
        if gap <= SOLVER_AGREEMENT_RTOL:
            tally["max_ipopt_fast_gap"][engine] = max(tally["max_ipopt_fast_gap"].get(engine, 0.0), gap)
            continue
        # Two local optima (the problem is non-convex: bilinear K (e* - e), rational alpha): both
        # points must be KKT points, and IPOPT started at fast's point must stay there.
        kkt = max(_kkt_measure(inst, ip), _kkt_measure(inst, fa))
        tally["max_kkt_at_distinct"] = max(tally["max_kkt_at_distinct"], kkt)
        assert kkt <= KKT_RTOL, (engine, ip.cost, fa.cost, kkt)
        start = SolveResult("fast", fa.k_s2, fa.c_s1, fa.u_m_s3, fa.cost, SolveStatus.SHIFTED, False, 0, 0.0)
        again = solvers["ipopt"].solve(inst, start)
        assert again.success and _rel(again.cost, fa.cost) <= SOLVER_AGREEMENT_RTOL, (ip.cost, fa.cost, again.cost)
        reference = min(ip.cost, again.cost)  # the better of IPOPT's starts (cold, at fast's point)
        assert reference <= min(ip.cost, fa.cost) * (1 + SOLVER_AGREEMENT_RTOL)
        tally["distinct_local_optima"][engine] = tally["distinct_local_optima"].get(engine, 0) + 1
        if inst.bounds is not None:
            tally["bounded_distinct"][engine] = tally["bounded_distinct"].get(engine, 0) + 1


def test_property_counts(tally: dict) -> None:
    """Runs after the property test (file order): it saw 100 instances and compared the solvers."""
    if tally["examples"] == 0:
        pytest.skip("run together with test_all_solvers_on_random_instances")
    print(f"\nproperty tally: {tally}")
    assert tally["examples"] >= 100
    assert tally["ipopt_vs_cf"] >= 30
    if "fast" in SOLVER_NAMES:
        assert tally["ipopt_vs_fast"] >= 30


@PROPERTY_SETTINGS
@given(inst=instances())
def test_json_round_trip(inst: PreviewInstance) -> None:
    text = json.dumps(inst.to_dict(), allow_nan=False)
    back = PreviewInstance.from_dict(json.loads(text))
    assert back.to_dict() == inst.to_dict()
    k = np.full(inst.n_steps, 0.5 * (inst.kbar_s2 + 1.0))
    c = np.full(inst.n_steps, inst.cbar_s1)
    u = np.zeros((inst.n_steps, 2))
    assert evaluate_cost(back, k, c, u).total == evaluate_cost(inst, k, c, u).total


_ARRAY_FIELDS = ("chat0", "e0", "ed0", "edd0", "a0", "F0", "Me", "G", "eref", "edref", "eddref", "F", "pref")


@settings(max_examples=100, derandomize=True, deadline=None, database=None)
@given(inst=instances(), key=st.sampled_from(_ARRAY_FIELDS + ("dt", "N", "M", "z", "g", "weights.w_p")),
       how=st.sampled_from(("nan", "inf", "shape", "text")), where=st.integers(0, 10**6))
def test_corrupted_field_is_rejected_by_name(inst: PreviewInstance, key: str, how: str, where: int) -> None:
    d = inst.to_dict()
    parent, leaf = (d["weights"], "w_p") if key == "weights.w_p" else (d, key)
    value = parent[leaf]
    if isinstance(value, list):
        arr = np.array(value, dtype=float)
        if how == "shape":
            bad = arr.ravel()[:-1].tolist() if arr.size > 1 else [1.0, 2.0]
        elif how == "text":
            bad = "abc"
        else:
            flat = arr.ravel()
            flat[where % flat.size] = math.nan if how == "nan" else math.inf
            bad = flat.reshape(arr.shape).tolist()
    else:
        bad = {"nan": math.nan, "inf": -math.inf, "shape": [value, value], "text": "abc"}[how]
    parent[leaf] = bad
    with pytest.raises(InvalidInputError) as info:
        PreviewInstance.from_dict(d)
    assert info.value.field.split("[")[0] == key or (key == "N" and info.value.field in ("N", "eref")), (
        key, how, str(info.value))
    assert "\n" not in str(info.value)
