"""Scenario: exact derivatives of the hand path, the ZMP reference against the footsteps, forces."""

import json

import numpy as np
import pytest

from ocp_preview.errors import InvalidInputError
from ocp_preview.robots import load_robot
from ocp_preview.scenario import (
    ForceEvent,
    Scenario,
    feet_in_contact,
    footsteps,
    hand_force,
    hand_reference,
    support_margin,
    support_polygon,
    zmp_reference,
)
from ocp_preview.scenario.scenario import walked_distance_m

ICUB = load_robot("icub").geometry


@pytest.mark.parametrize("sc", [Scenario.for_robot(ICUB), Scenario.quick(ICUB)])
def test_hand_reference_derivatives_are_consistent(sc):
    t = np.linspace(0.05, sc.t_end_s - 0.05, 301)
    h = 1e-5  # central difference step (s)
    e_p, ed_p, _ = hand_reference(sc, t + h)
    e_m, ed_m, _ = hand_reference(sc, t - h)
    _, ed, edd = hand_reference(sc, t)
    np.testing.assert_allclose((e_p - e_m) / (2 * h), ed, atol=1e-8)
    np.testing.assert_allclose((ed_p - ed_m) / (2 * h), edd, atol=1e-6)


def test_hand_reference_values_and_hold():
    sc = Scenario.for_robot(ICUB)
    e, ed, edd = hand_reference(sc, np.array([0.0, 2.0, sc.t_end_s, sc.t_end_s + 3.0]))
    np.testing.assert_allclose(e[0], sc.hand_home_m)
    assert e[1, 1] == pytest.approx(sc.hand_home_m[1] + 0.10)  # top of the lateral wave
    assert e[2, 0] == pytest.approx(sc.hand_home_m[0] + walked_distance_m(sc))
    np.testing.assert_allclose(e[3], e[2])
    assert np.all(ed[3] == 0) and np.all(edd[3] == 0)


def test_default_timeline():
    sc = Scenario.for_robot(ICUB)
    assert sc.t_end_s == pytest.approx(7.0) and sc.n_control_steps == 700
    assert walked_distance_m(sc) == pytest.approx(0.30)
    steps = footsteps(sc)
    assert len(steps) == 9
    last = [f for f in steps if f.t_off_s == np.inf]
    assert {f.side for f in last} == {"left", "right"} and all(f.x_m == pytest.approx(0.30) for f in last)
    # double support at the landing instants, single support between
    assert len(feet_in_contact(sc, 2.0)) == 2 and len(feet_in_contact(sc, 2.5)) == 1
    assert feet_in_contact(sc, 2.5)[0].side == "left"  # the lateral force acts in left support
    assert len(feet_in_contact(sc, 4.5)) == 2  # the longitudinal one overlaps a transfer
    assert len(feet_in_contact(sc, 6.8)) == 2


def test_zmp_reference_is_inside_the_support_and_continuous():
    sc = Scenario.for_robot(ICUB)
    t = np.arange(0, sc.t_end_s + 1e-9, 0.005)
    p = zmp_reference(sc, t)
    assert np.abs(np.diff(p, axis=0)).max() < 0.136 / 0.2 * 0.005 + 1e-12  # bounded transfer speed
    for ti, pi in zip(t, p, strict=True):
        assert support_margin(support_polygon(sc, ti), pi) >= -1e-12
    # single support: the sole centre
    for f in footsteps(sc):
        ss = [ti for ti in t if f.t_on_s + sc.t_ds_s + 1e-6 < ti < f.t_off_s - 1e-6
              and len(feet_in_contact(sc, ti)) == 1]
        for ti in ss:
            np.testing.assert_allclose(zmp_reference(sc, np.array([ti]))[0],
                                       [f.x_m + sc.sole_centre_offset_m, f.y_m], atol=1e-12)


def test_force_events():
    sc = Scenario.for_robot(ICUB)
    f = hand_force(sc, np.array([2.25 - 1e-9, 2.5, 4.5, 3.5]))
    np.testing.assert_allclose(f[1], [0, 5, 0], atol=1e-12)
    np.testing.assert_allclose(f[2], [8, 0, 0], atol=1e-12)
    assert np.abs(f[[0, 3]]).max() < 1e-12
    delayed = hand_force(sc, np.array([2.6]), scale=2.0, time_shift_s=0.1)
    np.testing.assert_allclose(delayed[0], [0, 10, 0], atol=1e-12)


def test_scenario_json_roundtrip_and_errors():
    sc = Scenario.quick(ICUB)
    back = Scenario.from_dict(json.loads(json.dumps(sc.to_dict())))
    assert back == sc
    for key, value in [("dt_s", 0.0), ("n_walk_steps", -1), ("t_ds_s", 0.9), ("com_height_m", float("nan")),
                       ("unknown", 3)]:
        d = sc.to_dict()
        d[key] = value
        with pytest.raises(InvalidInputError, match=key):
            Scenario.from_dict(d)
    with pytest.raises(InvalidInputError, match="peak_n"):
        ForceEvent(1.0, 0.5, (0.0, float("inf"), 0.0))


def test_swing_foot_reference():
    from ocp_preview.scenario.swing import foot_reference

    sc = Scenario.for_robot(ICUB)
    t = np.linspace(0.0, sc.t_end_s + 0.5, 1500)
    h = 1e-6
    for side in ("left", "right"):
        ref = foot_reference(sc, side, t, clearance_m=0.025)
        plus, minus = foot_reference(sc, side, t + h), foot_reference(sc, side, t - h)
        np.testing.assert_allclose((plus.position_m - minus.position_m) / (2 * h), ref.velocity_m_s, atol=1e-6)
        np.testing.assert_allclose((plus.velocity_m_s - minus.velocity_m_s) / (2 * h), ref.acceleration_m_s2,
                                   atol=1e-4)
        assert ref.position_m[:, 2].max() == pytest.approx(0.025, rel=1e-3)
        assert np.all(ref.position_m[ref.planned_contact, 2] == 0)
        # planned contact agrees with the support schedule
        for ti, c in zip(t[::50], ref.planned_contact[::50], strict=True):
            assert c == any(f.side == side for f in feet_in_contact(sc, ti))
    # at every instant at least one foot is planned on the ground
    left, right = foot_reference(sc, "left", t), foot_reference(sc, "right", t)
    assert np.all(left.planned_contact | right.planned_contact)
