"""Cost of Eq. 13: CasADi graph vs numpy twin, gradients vs finite differences, Eq. 14 vs argmin,
and the classic LQ ZMP preview (dynamic programming) as an analytic reference."""

import casadi as ca
import numpy as np
import pytest

from ocp_preview.models.hand import FecMode
from ocp_preview.problem.cost import constant_gains, evaluate_cost
from ocp_preview.problem.examples import random_instance
from ocp_preview.problem.optimal_jerks import optimal_jerks, preview_hand_for, reduced_cost, zmp_preview
from ocp_preview.problem.symbolic import (
    condensed_functions,
    lifted_nlp,
    pack_chi,
    parameter_vector,
    state_rollout,
    unpack_chi,
)

MODES = list(FecMode)


def _random_decision(rng, n):
    return rng.uniform(0, 200, n), rng.uniform(0, 40, n), rng.normal(scale=2.0, size=(n, 2))


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("seed", range(4))
def test_casadi_cost_equals_numpy(mode, seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 30))
    inst = random_instance(rng, n, mode, g_scale_s1=1.0)
    k, c, u = _random_decision(rng, n)
    f_np = evaluate_cost(inst, k, c, u).total
    cost_fn, _ = condensed_functions(n, mode)
    f_ca = float(cost_fn(pack_chi(k, c, u), parameter_vector(inst)))
    assert f_ca == pytest.approx(f_np, rel=1e-11)
    # the lifted NLP at the rolled-out states: same cost, zero defects
    nlp = lifted_nlp(n, mode)
    x = np.hstack([np.column_stack([k, c, u]), state_rollout(inst, k, c, u)]).ravel()
    fg = ca.Function("fg", [nlp.x, nlp.p], [nlp.f, nlp.g])
    f_l, g_l = fg(x, parameter_vector(inst))
    assert float(f_l) == pytest.approx(f_np, rel=1e-11)
    assert np.abs(np.asarray(g_l)).max() < 1e-10


def test_pack_unpack_roundtrip(rng):
    k, c, u = _random_decision(rng, 6)
    k2, c2, u2 = unpack_chi(pack_chi(k, c, u), 6)
    np.testing.assert_array_equal(k, k2)
    np.testing.assert_array_equal(u, u2)
    assert pack_chi(k, c, u)[1] == c[0]  # paper's order: K_1, C_1, K_2, ...


@pytest.mark.parametrize("mode", MODES)
def test_casadi_gradient_vs_central_differences(mode):
    rng = np.random.default_rng(7)
    n = 12
    inst = random_instance(rng, n, mode)
    k, c, u = _random_decision(rng, n)
    chi = pack_chi(k, c, u)
    _, grad_fn = condensed_functions(n, mode)
    grad = np.asarray(grad_fn(chi, parameter_vector(inst))).ravel()

    def f(x):
        kk, cc, uu = unpack_chi(x, n)
        return evaluate_cost(inst, kk, cc, uu).total

    fd = np.empty_like(chi)
    for j in range(chi.size):
        h = 1e-6 * max(1.0, abs(chi[j]))  # explicit step
        e = np.zeros_like(chi)
        e[j] = h
        fd[j] = (f(chi + e) - f(chi - e)) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=0, atol=1e-6 * np.abs(grad).max())


@pytest.mark.parametrize("mode", MODES)
def test_eq14_is_the_argmin_over_u(mode):
    rng = np.random.default_rng(11)
    n = 25
    inst = random_instance(rng, n, mode)
    k, c = rng.uniform(20, 100, n), rng.uniform(5, 20, n)
    u = reduced_cost(inst, k, c).u_m_s3
    _, grad_fn = condensed_functions(n, mode)
    p = parameter_vector(inst)
    g_opt = np.asarray(grad_fn(pack_chi(k, c, u), p)).ravel()[2 * n:]
    g_zero = np.asarray(grad_fn(pack_chi(k, c, np.zeros((n, 2))), p)).ravel()[2 * n:]
    assert np.abs(g_opt).max() < 1e-8 * np.abs(g_zero).max()
    # and the reduced cost and ZMP are those of the numpy cost at that u (every mode's offset D_i of
    # Eq. 14 included: the rigid-arm terms, the body-reaction filter's output)
    r, ev = reduced_cost(inst, k, c), evaluate_cost(inst, k, c, u)
    assert r.cost == pytest.approx(ev.total, rel=1e-12)
    np.testing.assert_allclose(r.zmp_m, ev.zmp_m, rtol=0, atol=1e-12)


def _lq_preview_dp(inst):
    """Finite-horizon LQ tracking by backward Riccati recursion (Kajita/Wieber preview without force)."""
    dt, w_p, w_ph = inst.dt_s, inst.weights.w_p, inst.weights.w_ph
    a = np.array([[1, dt, dt**2 / 2], [0, 1, dt], [0, 0, 1]])
    b = np.array([[dt**3 / 6], [dt**2 / 2], [dt]])
    cz = np.array([[1.0, 0.0, -inst.com_height_m / inst.gravity_m_s2]])
    n = inst.n_steps
    u = np.zeros((n, 2))
    for axis in range(2):
        r = inst.pref_m[:, axis]
        p_mat, q = np.zeros((3, 3)), np.zeros((3, 1))
        gains = [None] * n
        for i in range(n - 1, -1, -1):
            s = w_p * cz.T @ cz + p_mat
            sv = w_p * cz.T * r[i] + q
            h = (b.T @ s @ b).item() + w_ph
            kx = (b.T @ s @ a) / h
            kr = (b.T @ sv) / h
            gains[i] = (kx, kr)
            p_mat = a.T @ s @ a - a.T @ s @ b @ kx
            q = a.T @ sv - a.T @ s @ b * kr.item()
        x = inst.chat0[:, axis:axis + 1]
        for i in range(n):
            kx, kr = gains[i]
            u[i, axis] = (-kx @ x + kr).item()
            x = a @ x + b * u[i, axis]
    return u


@pytest.mark.parametrize("n", [1, 10, 150])
def test_closed_form_equals_lq_preview_without_force(rng, n):
    inst = random_instance(rng, n, FecMode.NONE, force_scale_n=0.0)
    k, c = constant_gains(inst)
    zp = zmp_preview(inst, preview_hand_for(inst, k, c))
    u_eq14 = optimal_jerks(inst, zp)
    u_dp = _lq_preview_dp(inst)
    np.testing.assert_allclose(u_eq14, u_dp, rtol=1e-6, atol=1e-8 * (1 + np.abs(u_dp).max()))
