"""Whole-body consistency in DART: the standing iCub in ``consistent`` mode answers K as its model predicts."""

import json

import numpy as np
import pytest

from ocp_preview.robots import load_robot
from ocp_preview.scenario.scenario import ForceEvent
from ocp_preview.sim.dart import DartSimulator
from ocp_preview.sim.standing import StandingRunConfig, run_standing
from ocp_preview.studies import consistency as study

BUMP_S = 0.2
AXIS = 0  # forward


@pytest.fixture(scope="module")
def robot():
    return load_robot("icub")


@pytest.fixture(scope="module")
def runs(robot):
    """Two K values, one short 5 N forward bump, consistent mode (measured in the full sweep:
    peak forward ZMP shift 9.96 / 12.47 mm for K = 20 / 200, the closed-loop model 7.97 / 11.99 mm)."""
    sim = DartSimulator(robot.urdf_xml, robot.model, robot.right_hand_frame)
    out = {}
    for K in (20.0, 200.0):
        event = ForceEvent(study.BUMP_START_S + BUMP_S / 2, BUMP_S, (5.0, 0.0, 0.0))
        config = StandingRunConfig(duration_s=study.BUMP_START_S + BUMP_S + 0.4, stiffness=K,
                                   force_events=(event,), params=study.qp_params("consistent", robot.arm_joints))
        out[K] = run_standing(robot.model, sim, robot.wbc, robot.q_nominal,
                              robot.sole_frames, robot.root_frame, config)
    return out


@pytest.fixture(scope="module")
def terms(robot):
    return study.model_terms(robot)


def test_consistent_mode_sign_of_dzmp_dk(robot, runs, terms):
    balance, hand_mass = study.MODE_MODEL["consistent"]
    loops = study.ClosedLoops(robot)
    measured, predicted = {}, {}
    for K, log in runs.items():
        assert not log.fell, log.fall_reason
        measured[K] = study.measure(log, AXIS)["zmp_shift_measured_m"]
        predicted[K] = study.predict(K, 2 * np.sqrt(K), log.hand_force, AXIS, terms, balance, hand_mass,
                                     loop=loops("consistent", K, 2 * np.sqrt(K)))["zmp_shift_predicted_m"]
        assert measured[K] > 0 and predicted[K] > 0  # the push moves the ZMP forward
    dm = abs(measured[200.0]) - abs(measured[20.0])
    dp = abs(predicted[200.0]) - abs(predicted[20.0])
    assert np.sign(dm) == np.sign(dp), (measured, predicted)


def test_consistent_mode_realises_the_commanded_stiffness(robot, runs, terms):
    """Constant-mass fit within 20 %; the configuration-aware fit (the force adds Me_c(q)^-1 F to
    the hand acceleration the QP commands) within 5 % (measured 1.01 K, 1.01 C in the sweep)."""
    me = terms["me"][study.MODE_MODEL["consistent"][1]]
    m_axis = 1.0 / np.linalg.inv(me)[AXIS, AXIS]
    for K, log in runs.items():
        fit = study.realised_impedance(robot, log, AXIS, 1e-3, m_axis)
        assert fit["K_r"] == pytest.approx(K, rel=0.2), fit
        assert fit["K_r_accel"] == pytest.approx(K, rel=0.05), fit
        assert fit["C_r_accel"] == pytest.approx(2 * np.sqrt(K), rel=0.05), fit


def test_horizon_check_is_finite_and_depends_on_k(runs, terms):
    log = runs[20.0]
    checks = [study.horizon_check(log, AXIS, K, 2 * np.sqrt(K), terms, "rigid-arm", "constrained", 1e-3)
              for K in (20.0, 200.0)]
    for check in checks:
        assert set(check) == {"10", "25", "50"}
        assert all(np.isfinite(v) for row in check.values() for v in row.values())
    assert checks[0]["25"]["hand_rms_m"] != pytest.approx(checks[1]["25"]["hand_rms_m"], rel=1e-3)
    assert checks[0]["25"]["hand_rms_m"] < checks[1]["25"]["hand_rms_m"]  # the run's own K fits better


@pytest.mark.slow
@pytest.mark.parametrize("robot_name", ["icub", "talos"])
def test_study_quick_end_to_end(tmp_path, robot_name):
    from ocp_preview.cli import main

    out = tmp_path / "consistency"
    argv = ["study", "consistency", "--quick", "--out", str(out), "--no-progress", "--robot", robot_name]
    assert main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    keys = {"plant", "K", "C", "bump_s", "direction", "peak_n", "mode", "zmp_shift_measured_m",
            "zmp_shift_predicted_m", "hand_dev_measured_m", "hand_dev_predicted_m"}
    assert len(results["cases"]) == 12 and all(keys <= set(c) for c in results["cases"])
    assert {c["plant"] for c in results["cases"]} == {"standing", "walking"}
    assert results["robot"] == robot_name
    assert {c["peak_n"] for c in results["cases"]} == {round(5.0 * study.force_scale(robot_name), 2)}
    assert set(results["summary"]) == {"paper", "consistent"}
    standing = results["summary"]["consistent"]["plants"]["standing"]
    stood = sum(not c["fell"] for c in results["cases"] if c["plant"] == "standing" and c["mode"] == "consistent")
    assert standing["variants"]["rigid-closed-loop"]["n_cases"] == stood > 0  # --quick includes the rigid loop
    assert standing["linearisation"]["zmp_shift"]["rigid_vs_dart"]["n"] == stood
    assert (out / "zmp_vs_K_consistent.png").is_file()
    assert main([*argv, "--resume"]) == 0


def test_force_scale_is_the_mass_ratio():
    masses = {name: sum(inertia.mass for inertia in load_robot(name).model.inertias) for name in ("icub", "talos")}
    assert study.force_scale("icub") == 1.0
    assert study.force_scale("talos") == pytest.approx(masses["talos"] / masses["icub"], rel=1e-12)
    assert study.force_scale("talos") > 2.0  # Talos is the heavier robot
