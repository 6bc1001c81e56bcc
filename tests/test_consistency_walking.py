"""The walking plant of the consistency study: a bump run against its no-bump baseline (short DART walks)."""

import numpy as np
import pytest

from ocp_preview.robots import load_robot
from ocp_preview.scenario.scenario import ForceEvent
from ocp_preview.sim.dart import DartSimulator
from ocp_preview.studies import consistency_walking as cw
from ocp_preview.studies.consistency import qp_params

DURATION_S = 0.7
BUMP = ForceEvent(0.5, 0.2, (0.0, 10.0, 0.0))  # in the first transfer (double support 0.4-0.6 s)


@pytest.fixture(scope="module")
def diffs():
    robot = load_robot("icub")
    sim = DartSimulator(robot.urdf_xml, robot.model, robot.hand_frame)
    scenario = cw.walking_scenario("icub")
    out = {}
    for K in (20.0, 500.0):
        C = 2 * np.sqrt(K)
        params = qp_params("paper", robot.arm_joints)
        base = cw.run_walk(robot, sim, scenario, K, C, params, DURATION_S)
        bump = cw.run_walk(robot, sim, scenario.with_changes(force_events=(BUMP,)), K, C, params, DURATION_S)
        assert not (base.fell or bump.fell)
        out[K] = cw.walking_difference(robot, bump, base, BUMP.t_center_s - BUMP.duration_s / 2, sim.dt_s)
    return out


def test_baseline_subtraction(diffs):
    for d in diffs.values():
        before = d.t_s < BUMP.t_center_s - BUMP.duration_s / 2
        # same K, same QP, same references: the runs are identical until the bump
        assert np.abs(d.zmp_m[before]).max() < 1e-9 and np.abs(d.hand_m[before]).max() < 1e-9
        assert np.all(np.isfinite(d.zmp_m)) and np.all(np.isfinite(d.hand_m)) and np.all(np.isfinite(d.com_m))
        np.testing.assert_allclose(d.hand_force_n, np.array([BUMP.value(t - 1e-3) for t in d.t_s]), atol=1e-9)
        assert not d.valid[-(cw.ZMP_MEDIAN // 2):].any()  # the ZMP filter's padded end is left out


def test_measured_peaks_follow_the_push(diffs):
    m = {K: cw.measure_walking(d, 1) for K, d in diffs.items()}
    for row in m.values():
        assert row["zmp_shift_measured_m"] > 0 and row["hand_dev_measured_m"] > 0  # pushed towards +y
        assert row["ground_force_measured_n"] < 0  # the ground pushes back
    assert m[20.0]["hand_dev_measured_m"] > 3 * m[500.0]["hand_dev_measured_m"]  # the soft hand yields


def test_bump_centres_are_in_their_phase():
    sc = cw.walking_scenario("icub")
    t_single, t_double = cw.bump_centre_s(sc, "single"), cw.bump_centre_s(sc, "double")
    assert sc.t_first_s + sc.t_ds_s < t_single < sc.t_first_s + sc.t_step_s
    assert sc.t_first_s + sc.t_step_s < t_double < sc.t_first_s + sc.t_step_s + sc.t_ds_s
    assert not sc.force_events
