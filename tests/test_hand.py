"""Hand impedance preview: Eq. 12 (as implemented) vs the paper's Eqs. 10-11 stepped literally."""

import math

import numpy as np
import pytest

from ocp_preview.models.hand import FecMode, desired_acceleration, preview_hand
from ocp_preview.problem.examples import random_spd


def _literal_eqs_10_11(k, c, e0, ed0, edd0, a0, f0, f, eref, edref, eddref, me, g, dt):
    """Eq. 10 with nu_k from Eq. 11 (needs G invertible), independent of Eq. 12's telescoped form."""
    e_prev, ed_prev, edd_prev, a_prev, f_prev = e0, ed0, edd0, a0, f0
    out = []
    for i in range(len(k)):
        nu = ed_prev + np.linalg.solve(me @ g, me @ (edd_prev - a_prev) - f_prev)  # Eq. 11
        e = e_prev + dt * ed_prev + dt**2 / 2 * edd_prev
        ed = ed_prev + dt * edd_prev
        a = k[i] * (eref[i] - e) + c[i] * (edref[i] - ed) + eddref[i]
        edd = np.linalg.solve(me, f[i]) + a - g @ (ed - nu)  # Eq. 10, third line
        out.append((e, ed, edd))
        e_prev, ed_prev, edd_prev, a_prev, f_prev = e, ed, edd, a, f[i]
    return [np.array(x) for x in zip(*out, strict=True)]


def _random_case(rng, n):
    me = random_spd(rng, 0.3, 1.5)
    g = rng.normal(size=(3, 3)) + 2 * np.eye(3)
    k = rng.uniform(10, 200, n)
    c = rng.uniform(1, 40, n)
    e0, ed0, edd0 = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    eref, edref, eddref, f = (rng.normal(size=(n, 3)) for _ in range(4))
    a0 = desired_acceleration(50.0, 14.0, e0, ed0, eref[0] * 0.9, edref[0] * 0.9, eddref[0] * 0.9)
    f0 = rng.normal(size=3)
    return dict(k=k, c=c, e0=e0, ed0=ed0, edd0=edd0, a0=a0, f0=f0, f=f, eref=eref, edref=edref,
                eddref=eddref, me=me, g=g, dt=0.01)


@pytest.mark.parametrize("n", [1, 5, 40])
def test_eq12_equals_literal_eqs_10_11(rng, n):
    case = _random_case(rng, n)
    e, ed, edd = _literal_eqs_10_11(**case)
    hp = preview_hand(case["k"], case["c"], e0_m=case["e0"], ed0_m_s=case["ed0"], edd0_m_s2=case["edd0"],
                      a0_m_s2=case["a0"], f0_n=case["f0"], f_n=case["f"], eref_m=case["eref"],
                      edref_m_s=case["edref"], eddref_m_s2=case["eddref"], me_kg=case["me"], g_s1=case["g"],
                      dt_s=case["dt"])
    scale = 1 + np.abs(edd).max()
    np.testing.assert_allclose(hp.e_m, e, atol=1e-10 * scale)
    np.testing.assert_allclose(hp.ed_m_s, ed, atol=1e-10 * scale)
    np.testing.assert_allclose(hp.edd_m_s2, edd, atol=1e-10 * scale)
    # Eq. 9 as Fec = F - Me edd
    np.testing.assert_allclose(hp.fec_n, case["f"] - edd @ case["me"].T, atol=1e-10 * scale)


def _bump_response(k, c, me, n=200, dt=0.01):
    t = dt * np.arange(1, n + 1)
    s = np.clip((t - 1.0) / 0.5 + 0.5, 0, 1)
    f = np.outer(0.5 * (1 - np.cos(2 * math.pi * s)), [0.0, 5.0, 0.0])
    z3 = np.zeros(3)
    zn = np.zeros((n, 3))
    return f, preview_hand(np.full(n, k), np.full(n, c), e0_m=z3, ed0_m_s=z3, edd0_m_s2=z3, a0_m_s2=z3,
                           f0_n=z3, f_n=f, eref_m=zn, edref_m_s=zn, eddref_m_s2=zn, me_kg=me,
                           g_s1=np.zeros((3, 3)), dt_s=dt)


def test_rigid_hand_transmits_the_force_free_hand_none(rng):
    me = random_spd(rng, 0.3, 1.5)
    f, stiff = _bump_response(2000.0, 2 * math.sqrt(2000.0), me)
    _, soft = _bump_response(0.0, 0.0, me)
    peak = np.abs(f).max()
    assert np.abs(stiff.fec_n - f).max() < 0.1 * peak  # rigid: Fec ~ F
    assert np.abs(soft.fec_n).max() < 1e-12 * peak  # free: Fec = 0 (Eq. 9 with edd = Me^-1 F)
    # and the stiff hand deviates much less
    assert np.abs(stiff.e_m).max() < 0.05 * np.abs(soft.e_m).max()


def test_fec_modes(rng):
    case = _random_case(rng, 4)
    kw = dict(e0_m=case["e0"], ed0_m_s=case["ed0"], edd0_m_s2=case["edd0"], a0_m_s2=case["a0"], f0_n=case["f0"],
              f_n=case["f"], eref_m=case["eref"], edref_m_s=case["edref"], eddref_m_s2=case["eddref"],
              me_kg=case["me"], g_s1=case["g"], dt_s=0.01)
    assert np.all(preview_hand(case["k"], case["c"], fec_mode=FecMode.NONE, **kw).fec_n == 0)
    np.testing.assert_array_equal(preview_hand(case["k"], case["c"], fec_mode="direct", **kw).fec_n, case["f"])
