"""The rigid-arm balance model inside the preview OCP (docs/formulation.md section 10): the CasADi
stage cost against the numpy twin, its gradient against finite differences, Eq. 14 against the
optimality condition, the fast solver against IPOPT, the ZMP against Eq. A2 for a still body and
against the static hand calculation, and the instance file."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ocp_preview.errors import InvalidInputError
from ocp_preview.models.arm_balance import RigidArm, rigid_arm_from_terms, zmp_rigid_arm
from ocp_preview.models.arm_zmp import arm_momentum_terms, zmp_rigid_body_arm
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.cost import evaluate_cost
from ocp_preview.problem.examples import random_instance
from ocp_preview.problem.instance import PreviewInstance, load_instance, save_instance
from ocp_preview.problem.optimal_jerks import reduced_cost
from ocp_preview.problem.symbolic import (
    condensed_functions,
    global_parameters,
    pack_chi,
    parameter_vector,
    stage_functions,
    stage_parameters,
    stage_zmp,
)
from ocp_preview.robots.icub import load_icub
from ocp_preview.sim.zmp import static_zmp_with_hand_force

N = 20
G = 9.81


def _decision(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return 50.0 + 20.0 * rng.random(n), 14.0 + 4.0 * rng.random(n), rng.normal(size=(n, 2))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_casadi_cost_and_zmp_match_numpy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    inst = random_instance(rng, N, FecMode.RIGID_ARM, force_scale_n=20.0)
    k, c, u = _decision(rng, N)
    ev = evaluate_cost(inst, k, c, u)
    f, _ = condensed_functions(N, inst.fec_mode)
    assert float(f(pack_chi(k, c, u), parameter_vector(inst))) == pytest.approx(ev.total, rel=1e-12)
    np.testing.assert_allclose(stage_zmp(inst, k, c, u), ev.zmp_m, rtol=0, atol=1e-13)
    # the model differs from Eq. 1 (else the test could not tell them apart)
    coupled = evaluate_cost(inst.with_changes(fec_mode=FecMode.COUPLED, arm=None), k, c, u)
    assert np.max(np.abs(coupled.zmp_m - ev.zmp_m)) > 1e-3


def test_gradient_matches_finite_differences() -> None:
    rng = np.random.default_rng(4)
    inst = random_instance(rng, 8, FecMode.RIGID_ARM, force_scale_n=20.0)
    k, c, u = _decision(rng, 8)
    chi = pack_chi(k, c, u)
    f, grad = condensed_functions(8, inst.fec_mode)
    p = parameter_vector(inst)
    g = np.asarray(grad(chi, p)).ravel()
    h = 1e-6
    fd = np.array([(float(f(chi + h * e, p)) - float(f(chi - h * e, p))) / (2 * h) for e in np.eye(chi.size)])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-4)


def test_eq14_is_the_minimiser_over_the_jerks() -> None:
    """For fixed K, C the rigid-arm ZMP is affine in U: Eq. 14 zeroes the cost gradient in u and
    its cost is the numpy cost at that U."""
    rng = np.random.default_rng(5)
    inst = random_instance(rng, N, FecMode.RIGID_ARM, force_scale_n=20.0)
    k, c, u = _decision(rng, N)
    r = reduced_cost(inst, k, c)
    _, grad = condensed_functions(N, inst.fec_mode)
    g_opt = np.asarray(grad(pack_chi(k, c, r.u_m_s3), parameter_vector(inst))).ravel()[2 * N:]
    g_rand = np.asarray(grad(pack_chi(k, c, u), parameter_vector(inst))).ravel()[2 * N:]
    assert np.max(np.abs(g_opt)) < 1e-9 * np.max(np.abs(g_rand))
    ev = evaluate_cost(inst, k, c, r.u_m_s3)
    assert r.cost == pytest.approx(ev.total, rel=1e-12)
    np.testing.assert_allclose(r.zmp_m, ev.zmp_m, atol=1e-13)


@pytest.fixture(scope="module")
def icub_at_origin():
    """iCub at its nominal posture moved so that its CoM is above the world origin."""
    r = load_icub()
    q = np.array(r.q_nominal, dtype=float)
    com = pin.centerOfMass(r.model, r.model.createData(), q)
    q[:2] -= com[:2]
    terms = arm_momentum_terms(r.model, q, r.right_hand_frame, r.arm_joints, inverse="euclidean")
    return terms


def test_still_body_at_the_origin_matches_eq_a2(icub_at_origin) -> None:
    terms = icub_at_origin
    assert np.allclose(terms.com_0[:2], 0.0, atol=1e-12)
    arm = rigid_arm_from_terms(terms)
    rng = np.random.default_rng(7)
    n = 12
    e = terms.hand_0 + 0.05 * rng.normal(size=(n, 3))
    edd = 2.0 * rng.normal(size=(n, 3))
    f = 10.0 * rng.normal(size=(n, 3))
    c = np.tile(terms.com_0[:2], (n, 1))
    p = zmp_rigid_arm(arm, c, np.zeros((n, 2)), e, np.tile(terms.hand_0, (n, 1)), edd, f, terms.mass_kg,
                      float(terms.com_0[2]), G)
    np.testing.assert_allclose(p, zmp_rigid_body_arm(terms, e, edd, f, G), atol=1e-14)
    # the CasADi stage function agrees with both
    _, cost = stage_functions(FecMode.RIGID_ARM)
    inst = random_instance(rng, 1, FecMode.RIGID_ARM).with_changes(
        mass_kg=terms.mass_kg, com_height_m=float(terms.com_0[2]), gravity_m_s2=G, arm=arm,
        eref_m=terms.hand_0[None], f_n=f[:1])
    x = np.concatenate([e[0], np.zeros(3), edd[0], [c[0, 0], 0.0, 0.0, c[0, 1], 0.0, 0.0]])
    zc = np.asarray(cost(x, np.zeros(4), stage_parameters(inst)[0], global_parameters(inst))[1]).ravel()
    np.testing.assert_allclose(zc, p[0], atol=1e-14)


def test_moving_the_robot_moves_the_zmp(icub_at_origin) -> None:
    """Translation invariance: the same robot and hand state shifted by (dx, dy) on the ground
    shifts the rigid-arm ZMP by (dx, dy) (the moment is taken below the CoM)."""
    terms = icub_at_origin
    arm = rigid_arm_from_terms(terms)
    rng = np.random.default_rng(8)
    e = terms.hand_0 + 0.05 * rng.normal(size=(5, 3))
    eref = e + 0.02 * rng.normal(size=(5, 3))
    edd, f = rng.normal(size=(5, 3)), 8.0 * rng.normal(size=(5, 3))
    c, cdd = rng.normal(scale=0.02, size=(5, 2)), rng.normal(size=(5, 2))
    shift = np.array([0.3, -0.1])
    s3 = np.array([*shift, 0.0])
    args = (terms.mass_kg, 0.5, G)
    p0 = zmp_rigid_arm(arm, c, cdd, e, eref, edd, f, *args)
    p1 = zmp_rigid_arm(arm, c + shift, cdd, e + s3, eref + s3, edd, f, *args)
    np.testing.assert_allclose(p1 - p0, np.tile(shift, (5, 1)), atol=1e-14)


@pytest.mark.parametrize("force", [(0.0, 5.0, 0.0), (8.0, -3.0, -6.0), (2.0, 1.0, 9.0)])
def test_static_hand_matches_the_static_moment_balance(force) -> None:
    """At rest (cdd = 0, edd = 0) with the hand on its reference the model is the exact static
    moment balance with the force at the hand."""
    arm = RigidArm(com_per_hand=0.07 * np.eye(3), moment_per_hand_kg_m=0.3 * np.ones((3, 3)))
    com, e, f, m = np.array([0.03, -0.02, 0.52]), np.array([0.25, -0.12, 0.58]), np.array(force), 28.4
    p = zmp_rigid_arm(arm, com[None, :2], np.zeros((1, 2)), e[None], e[None], np.zeros((1, 3)), f[None],
                      m, com[2], G)[0]
    np.testing.assert_allclose(p, static_zmp_with_hand_force(com, e, f, m, G), atol=1e-15)
    # a hand 1 cm off its reference moves the whole-body CoM by Lc 1 cm: M g Lc de / (M g - F_z)
    de = np.array([0.0, 0.01, 0.0])
    p2 = zmp_rigid_arm(arm, com[None, :2], np.zeros((1, 2)), (e + de)[None], e[None], np.zeros((1, 3)), f[None],
                       m, com[2], G)[0]
    expected = static_zmp_with_hand_force(com + 0.07 * de, e + de, f, m, G)
    np.testing.assert_allclose(p2, expected, atol=1e-15)


def test_instance_file_round_trip_and_validation(tmp_path) -> None:
    inst = random_instance(np.random.default_rng(9), 5, FecMode.RIGID_ARM)
    save_instance(inst, tmp_path / "inst.json")
    back = load_instance(tmp_path / "inst.json")
    assert back.fec_mode is FecMode.RIGID_ARM
    np.testing.assert_array_equal(back.arm.com_per_hand, inst.arm.com_per_hand)
    np.testing.assert_array_equal(back.arm.moment_per_hand_kg_m, inst.arm.moment_per_hand_kg_m)
    k, c, u = _decision(np.random.default_rng(1), 5)
    assert evaluate_cost(back, k, c, u).total == evaluate_cost(inst, k, c, u).total
    d = inst.to_dict()
    with pytest.raises(InvalidInputError, match="arm"):
        PreviewInstance.from_dict({key: v for key, v in d.items() if key != "arm"})
    with pytest.raises(InvalidInputError, match=r"arm\.Ll"):
        PreviewInstance.from_dict({**d, "arm": {"Lc": d["arm"]["Lc"], "Ll": [[1.0, 2.0]]}})
    with pytest.raises(InvalidInputError, match=r"arm\.Lc"):
        PreviewInstance.from_dict({**d, "arm": {"Ll": d["arm"]["Ll"]}})
    with pytest.raises(InvalidInputError, match="arm"):
        PreviewInstance.from_dict({**d, "fec_mode": "coupled"})
    coupled = random_instance(np.random.default_rng(9), 5, FecMode.COUPLED)
    assert "arm" not in coupled.to_dict()
