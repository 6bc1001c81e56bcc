"""The body-reaction balance model inside the preview OCP (docs/formulation.md section 11): the
CasADi stage against the numpy twin, the preview-period discretisation against the 1 ms ARX
(scipy's lfilter on held inputs), a zero filter against the rigid-arm model, Eq. 14, the fast
solver against IPOPT, the identification against a known filter, the instance file and its errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from ocp_preview.errors import InvalidInputError
from ocp_preview.models.body_reaction import (
    BodyReaction,
    arx_output,
    discretise,
    filter_output,
    filter_states,
    first_step_state,
    steady_state,
)
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.cost import evaluate_cost
from ocp_preview.problem.examples import example_body_reaction, random_instance, with_box_constraints
from ocp_preview.problem.gradient import projected_gradient
from ocp_preview.problem.instance import PreviewInstance, load_instance, save_instance
from ocp_preview.problem.optimal_jerks import reduced_cost
from ocp_preview.problem.symbolic import (
    condensed_functions,
    pack_chi,
    parameter_vector,
    stage_zmp,
    state_rollout,
    state_size,
)
from ocp_preview.sim import body_reaction_id as bri
from ocp_preview.solvers.fast import FastOptions, FastSolver
from ocp_preview.solvers.ipopt import IpoptSolver

N = 20
BR = FecMode.BODY_REACTION


def _decision(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return 50.0 + 20.0 * rng.random(n), 14.0 + 4.0 * rng.random(n), rng.normal(size=(n, 2))


def _instance(seed: int, n: int = N, **changes) -> PreviewInstance:
    inst = random_instance(np.random.default_rng(seed), n, BR, force_scale_n=20.0)
    return inst.with_changes(**changes) if changes else inst


def test_state_size_is_a_property_of_the_mode() -> None:
    assert [state_size(m) for m in FecMode] == [15, 15, 15, 15, 19]
    inst = _instance(0)
    k, c, u = _decision(np.random.default_rng(0), N)
    assert state_rollout(inst, k, c, u).shape == (N, 19)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_casadi_cost_and_zmp_match_numpy(seed: int) -> None:
    rng = np.random.default_rng(seed + 10)
    inst = _instance(seed, body_state0_m=1e-3 * rng.normal(size=(2, 2)))
    k, c, u = _decision(rng, N)
    ev = evaluate_cost(inst, k, c, u)
    f, _ = condensed_functions(N, inst.fec_mode)
    assert float(f(pack_chi(k, c, u), parameter_vector(inst))) == pytest.approx(ev.total, rel=1e-12)
    np.testing.assert_allclose(stage_zmp(inst, k, c, u), ev.zmp_m, rtol=0, atol=1e-13)
    # the filter adds something the rigid-arm model has not (else the test could not tell them apart)
    rigid = evaluate_cost(inst.with_changes(fec_mode=FecMode.RIGID_ARM, body_reaction=None, body_state0_m=None),
                          k, c, u)
    assert np.max(np.abs(rigid.zmp_m - ev.zmp_m)) > 1e-4


@pytest.mark.parametrize("dt_s", [0.001, 0.005, 0.01])
def test_discretisation_is_the_1ms_arx_on_held_inputs(dt_s: float) -> None:
    """Eqs. B3-B4 at dt = n T against Eq. B1 simulated at T by lfilter with the sampled inputs held
    over [t_i, t_{i+1}), read at t_i; from a state s_0 that is the rest of a held u_0."""
    rng = np.random.default_rng(3)
    body = example_body_reaction(rng)
    n_per, steps = round(dt_s / body.sample_s), 30
    f = rng.normal(size=(steps + 1, 3)) * 5.0  # F_0, F_1, ..., F_N at t_i (N)
    edd = rng.normal(size=(steps + 1, 3))
    warm = 60000  # the filter settles under u_0 first: its state at t_0 is then the steady state
    out = np.zeros((steps, 2))
    for j in range(2):
        a = np.concatenate([[1.0], -body.a[j]])
        f_1ms = np.concatenate([np.full(warm, f[0, j]), np.repeat(f[:, j], n_per)])
        e_1ms = np.concatenate([np.full(warm, edd[0, j]), np.repeat(edd[:, j], n_per)])
        y = lfilter(body.b_force_m_n[j], a, f_1ms) + lfilter(body.b_acceleration_s2[j], a, e_1ms)
        out[:, j] = y[warm + n_per * np.arange(1, steps + 1)]
    step = discretise(body, dt_s)
    s0 = steady_state(body, f[0], edd[0])
    w = filter_states(step, first_step_state(step, s0, f[0], edd[0]), f[1:], edd[1:])
    np.testing.assert_allclose(filter_output(step, w, f[1:], edd[1:]), out, rtol=0,
                               atol=1e-9 * np.max(np.abs(out)))


def test_arx_output_from_rest_is_the_state_space_model() -> None:
    """Eq. B1 by lfilter from rest equals Eqs. B3-B4 at dt = T from s_0 = 0 with zero u_0."""
    rng = np.random.default_rng(8)
    body = example_body_reaction(rng)
    f, edd = rng.normal(size=(300, 3)), rng.normal(size=(300, 3))
    step = discretise(body, body.sample_s)
    w = filter_states(step, np.zeros((2, 2)), f, edd)
    y = filter_output(step, w, f, edd)
    for j in range(2):
        np.testing.assert_allclose(y[:, j], arx_output(body, j, f[:, j], edd[:, j]), rtol=0, atol=1e-12)


def test_zero_filter_is_the_rigid_arm_model() -> None:
    """With all taps zero the body-reaction mode gives the rigid-arm cost, ZMP, gradient and Eq. 14 exactly."""
    rng = np.random.default_rng(11)
    inst = _instance(11, body_reaction=BodyReaction.zero())
    rigid = inst.with_changes(fec_mode=FecMode.RIGID_ARM, body_reaction=None)
    k, c, u = _decision(rng, N)
    a, b = evaluate_cost(inst, k, c, u), evaluate_cost(rigid, k, c, u)
    assert a.total == b.total
    np.testing.assert_array_equal(a.zmp_m, b.zmp_m)
    for mode_inst in (inst, rigid):
        assert mode_inst.fec_mode in (BR, FecMode.RIGID_ARM)
    fa, ga = condensed_functions(N, BR)
    fb, gb = condensed_functions(N, FecMode.RIGID_ARM)
    chi = pack_chi(k, c, u)
    assert float(fa(chi, parameter_vector(inst))) == float(fb(chi, parameter_vector(rigid)))
    np.testing.assert_array_equal(np.asarray(ga(chi, parameter_vector(inst))),
                                  np.asarray(gb(chi, parameter_vector(rigid))))
    np.testing.assert_array_equal(reduced_cost(inst, k, c).u_m_s3, reduced_cost(rigid, k, c).u_m_s3)
    np.testing.assert_array_equal(state_rollout(inst, k, c, u)[:, :15], state_rollout(rigid, k, c, u))


def test_fast_solver_optimality_and_warm_start() -> None:
    """The fast solver's optimum on a body-reaction instance (its agreement with IPOPT:
    tests/test_fast_solver.py, parametrised over the fec_modes): the projected gradient of the
    numpy twin vanishes there and a warm start from it re-solves to the same cost."""
    inst = _instance(6)
    r = FastSolver().solve(inst)
    assert r.success, r.status
    g = projected_gradient(inst, r.k_s2, r.c_s1, r.u_m_s3)
    assert np.max(np.abs(g)) < 1e-6 * max(1.0, r.cost)
    # warm start: the shifted plan re-solves to the same optimum
    again = FastSolver().solve(inst, warm_start=r)
    assert abs(again.cost - r.cost) / r.cost < 1e-9


def test_fatrop_engine_and_constrained_engine_match_ipopt() -> None:
    """The fatrop oracle (19 states per step) and the constrained Newton engine (Eqs. C1, C3) on a
    body-reaction instance: IPOPT's optimum."""
    inst = _instance(7)
    r = FastSolver(FastOptions(engine="fatrop")).solve(inst)
    ref = IpoptSolver().solve(inst)
    assert r.success and r.extra["engine"] == "fatrop", r.detail
    assert abs(r.cost - ref.cost) / ref.cost < 1e-8
    boxed = with_box_constraints(inst)
    rc, refc = FastSolver().solve(boxed), IpoptSolver().solve(boxed)
    assert rc.success and refc.success, (rc.detail, refc.detail)
    assert rc.extra["active_constraints"] > 0
    assert abs(rc.cost - refc.cost) / refc.cost < 1e-7
    np.testing.assert_allclose(rc.k_s2, refc.k_s2, atol=1e-4 * (1 + np.max(np.abs(refc.k_s2))))


def test_closed_form_and_nelder_mead_take_the_mode() -> None:
    """Eq. 14 (closed form) and Nelder-Mead over it: their costs are the numpy cost of their decisions,
    Nelder-Mead at or below the closed form's."""
    from ocp_preview.solvers.registry import make_solver

    inst = _instance(12, 6)
    cf, nm = make_solver("closed-form").solve(inst), make_solver("nelder-mead").solve(inst)
    for r in (cf, nm):
        assert r.cost == pytest.approx(evaluate_cost(inst, r.k_s2, r.c_s1, r.u_m_s3).total, rel=1e-12)
    assert nm.cost <= cf.cost


def test_identification_recovers_a_known_filter() -> None:
    """Residuals made by a known Eq. B1 from random forces and hand motions: the fit returns it."""
    rng = np.random.default_rng(2)
    truth = example_body_reaction(rng)
    samples = []
    for _ in range(3):
        force = rng.normal(size=(800, 3))
        hand = np.cumsum(np.cumsum(rng.normal(size=(800, 3)), axis=0), axis=0) * 1e-6
        edd = bri.hand_acceleration(hand)
        res = np.column_stack([arx_output(truth, j, force[:, j], edd[:, j]) for j in range(2)])
        samples.append(bri.IdentificationSample(50.0, force, None, res, hand, res))
    fit = bri.fit_body_reaction(samples)
    np.testing.assert_allclose(fit.a, truth.a, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fit.b_force_m_n, truth.b_force_m_n, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fit.b_acceleration_s2, truth.b_acceleration_s2, rtol=0, atol=1e-9)


def test_instance_file_round_trip(tmp_path) -> None:
    inst = _instance(9, 5, body_state0_m=[[1e-3, -2e-3], [0.5e-3, 0.0]])
    save_instance(inst, tmp_path / "inst.json")
    back = load_instance(tmp_path / "inst.json")
    assert back.fec_mode is BR
    for name in ("sample_s", "a", "b_force_m_n", "b_acceleration_s2"):
        np.testing.assert_array_equal(getattr(back.body_reaction, name), getattr(inst.body_reaction, name))
    np.testing.assert_array_equal(back.body_state0_m, inst.body_state0_m)
    np.testing.assert_array_equal(parameter_vector(back), parameter_vector(inst))
    assert "body_reaction" not in random_instance(np.random.default_rng(9), 5, FecMode.RIGID_ARM).to_dict()


def _one_line(match: str, fn) -> None:
    with pytest.raises(InvalidInputError, match=match) as err:
        fn()
    assert "\n" not in str(err.value)


def test_bad_input_is_one_line_naming_the_field() -> None:
    d = _instance(9, 5).to_dict()
    br = d["body_reaction"]
    without = {k: v for k, v in d.items() if k != "body_reaction"}
    _one_line(r"^body_reaction", lambda: PreviewInstance.from_dict(without))
    _one_line(r"^body_reaction", lambda: PreviewInstance.from_dict({**d, "fec_mode": "rigid-arm"}))
    _one_line(r"^body_reaction\.a\[0\]", lambda: PreviewInstance.from_dict(
        {**d, "body_reaction": {**br, "a": [[2.0, -0.5], br["a"][1]]}}))  # a pole outside the unit circle
    _one_line(r"^body_reaction\.b_force", lambda: PreviewInstance.from_dict(
        {**d, "body_reaction": {**br, "b_force": [[1.0, 2.0]]}}))
    _one_line(r"^body_reaction\.sample_dt", lambda: PreviewInstance.from_dict(
        {**d, "body_reaction": {k: v for k, v in br.items() if k != "sample_dt"}}))
    _one_line(r"^body_reaction\.sample_dt", lambda: PreviewInstance.from_dict(
        {**d, "body_reaction": {**br, "sample_dt": 0.003}}))  # dt = 0.01 s is no whole multiple
    _one_line(r"^body_reaction\.extra", lambda: PreviewInstance.from_dict({**d, "body_reaction": {**br, "extra": 1}}))
    _one_line(r"^body_state0", lambda: PreviewInstance.from_dict({**d, "body_state0": [1.0, 2.0]}))
    rigid = random_instance(np.random.default_rng(9), 5, FecMode.RIGID_ARM).to_dict()
    _one_line(r"^body_state0", lambda: PreviewInstance.from_dict({**rigid, "body_state0": [[0.0, 0.0], [0.0, 0.0]]}))
