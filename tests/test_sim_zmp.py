"""ZMP from contact forces, support polygon, Eq. 1, against hand computations."""

import numpy as np
import pytest

from ocp_preview.errors import InvalidInputError
from ocp_preview.sim.zmp import (
    MovingAverage,
    convex_hull_2d,
    lip_zmp,
    polygon_margin,
    static_zmp_with_hand_force,
    zmp_from_contacts,
)


def test_cop_is_force_weighted_mean_on_the_ground():
    rng = np.random.default_rng(0)
    points = np.c_[rng.uniform(-0.1, 0.1, (8, 2)), np.zeros(8)]
    forces = np.c_[rng.normal(size=(8, 2)), rng.uniform(1, 50, 8)]
    expected = (points[:, :2] * forces[:, 2:]).sum(axis=0) / forces[:, 2].sum()
    np.testing.assert_allclose(zmp_from_contacts(points, forces), expected, atol=1e-15)


def test_cop_has_no_horizontal_moment():
    """Off-plane points with tangential forces: the moment about the CoP has no x, y part."""
    rng = np.random.default_rng(1)
    points = np.c_[rng.uniform(-0.1, 0.1, (6, 2)), rng.uniform(-1e-3, 0, 6)]
    forces = np.c_[rng.normal(size=(6, 2)), rng.uniform(1, 50, 6)]
    p = np.r_[zmp_from_contacts(points, forces), 0.0]
    moment = np.cross(points - p, forces).sum(axis=0)
    np.testing.assert_allclose(moment[:2], 0.0, atol=1e-12)


def test_no_contact_gives_nan():
    assert np.all(np.isnan(zmp_from_contacts(np.zeros((0, 3)), np.zeros((0, 3)))))


def test_hull_and_margin():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]], dtype=float)
    hull = convex_hull_2d(square)
    assert len(hull) == 4
    assert polygon_margin([0.5, 0.5], hull) == pytest.approx(0.5)
    assert polygon_margin([0.9, 0.5], hull) == pytest.approx(0.1)
    assert polygon_margin([1.2, 0.5], hull) == pytest.approx(-0.2)


def test_moving_average():
    avg = MovingAverage(3, 1)
    outs = [avg(np.array([x]))[0] for x in (1.0, 2.0, 3.0, 4.0)]
    assert outs == pytest.approx([1.0, 1.5, 2.0, 3.0])
    assert avg(np.array([np.nan]))[0] == pytest.approx(3.5)


def test_eq1_and_static_zmp():
    M, z, g = 30.0, 0.5, 9.81
    c, cdd, F = np.array([0.1, -0.2]), np.array([0.3, 0.4]), np.array([2.0, -3.0, 5.0])
    alpha = 1 / (M * g - F[2])
    np.testing.assert_allclose(lip_zmp(c, cdd, F, M, z), c - M * z * alpha * cdd
                               + z * alpha * F[:2])
    # static formula with the force applied at the CoM and cdd = 0 equals Eq. 1
    com = np.r_[c, z]
    np.testing.assert_allclose(static_zmp_with_hand_force(com, com, F, M),
                               lip_zmp(c, np.zeros(2), F, M, z), atol=1e-15)
    with pytest.raises(InvalidInputError, match="Fec_z"):
        lip_zmp(c, cdd, np.array([0.0, 0.0, M * g + 1.0]), M, z)
