"""LIP3D balance model: matrix form of Eq. 3 vs the recursion of Eqs. 1-2."""

import numpy as np
import pytest

from ocp_preview.errors import InfeasibleModelError
from ocp_preview.models.balance import com_step, preview_matrices, zmp, zmp_alpha, zmp_disturbance


@pytest.mark.parametrize("n", [1, 2, 7, 60])
def test_matrix_form_equals_recursion(rng, n):
    dt, mass, z, g = 0.01, 28.4, 0.47, 9.81
    fec = rng.normal(scale=8.0, size=(n, 3))
    alpha = zmp_alpha(mass, fec[:, 2], g)
    chat0 = rng.normal(size=(3, 2))
    u = rng.normal(scale=5.0, size=(n, 2))
    px, pu = preview_matrices(n, dt, mass, z, alpha)
    p_matrix = px @ chat0 + pu @ u + zmp_disturbance(z, alpha, fec)
    chat = chat0.copy()
    p_rec = np.empty((n, 2))
    for i in range(n):
        chat = com_step(chat, u[i], dt)
        p_rec[i] = zmp(chat[0], chat[2], fec[i], mass, z, g)
    np.testing.assert_allclose(p_matrix, p_rec, rtol=0, atol=1e-12 * (1 + np.abs(p_rec).max()))


def test_corrected_last_row_entry():
    """The paper prints (1 + 3N^2) dt^3/6; expanding Eq. 2 gives (1 + 3(N-1) + 3(N-1)^2) dt^3/6."""
    n, dt, mass, z = 10, 0.01, 30.0, 0.5
    alpha = np.full(n, 1 / (mass * 9.81))
    _, pu = preview_matrices(n, dt, mass, z, alpha)
    expected = (1 + 3 * (n - 1) + 3 * (n - 1) ** 2) * dt**3 / 6 - dt * mass * z * alpha[-1]
    assert pu[-1, 0] == pytest.approx(expected, rel=1e-14)
    assert pu[-1, 0] != pytest.approx((1 + 3 * n**2) * dt**3 / 6 - dt * mass * z * alpha[-1], rel=1e-3)
    assert np.all(np.triu(pu, 1) == 0)


def test_alpha_rejects_lifting_force():
    with pytest.raises(InfeasibleModelError, match=r"Fec_z\[2\]"):
        zmp_alpha(10.0, np.array([0.0, 50.0, 100.0, 0.0]))


def test_static_zmp_under_horizontal_force():
    # at rest, p = c + z F_xy / (M g - F_z): a +y push moves the ZMP to +y
    p = zmp(np.zeros(2), np.zeros(2), np.array([0.0, 10.0, 5.0]), 30.0, 0.5)
    assert p == pytest.approx([0.0, 0.5 * 10.0 / (30 * 9.81 - 5.0)])
