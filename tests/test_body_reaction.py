"""The body-reaction study: its filter against scipy, the arm-row fit against a known model, end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ocp_preview.models.body_reaction import arx_output
from ocp_preview.robots import load_robot
from ocp_preview.sim import body_reaction_id as bri
from ocp_preview.studies import body_reaction as br
from ocp_preview.studies import consistency as cs


def _difference_equation(theta: np.ndarray, f: np.ndarray, edd: np.ndarray) -> np.ndarray:
    """y_k = a1 y_{k-1} + a2 y_{k-2} + sum_j (bF_j f_{k-j} + be_j edd_{k-j}), zero before k = 0."""
    b = theta[2:].reshape(3, 2)
    y = np.zeros(len(f))
    for k in range(len(f)):
        y[k] = sum(theta[j] * y[k - 1 - j] for j in range(2) if k - 1 - j >= 0)
        y[k] += sum(b[j, 0] * f[k - j] + b[j, 1] * edd[k - j] for j in range(3) if k - j >= 0)
    return y


def test_filter_is_the_arx_difference_equation():
    """Eq. B1 (arx_output) is the ARX difference equation, one step at a time; the masks keep one input."""
    rng = np.random.default_rng(0)
    theta = np.array([1.6, -0.7, 0.3, -0.2, 0.1, 0.05, -0.4, 0.02])
    body = bri.body_reaction_from_arx(theta, theta)
    f, edd = rng.standard_normal(200), rng.standard_normal(200)
    zero = np.zeros_like(f)
    np.testing.assert_allclose(arx_output(body, 0, f, edd), _difference_equation(theta, f, edd), atol=1e-12)
    np.testing.assert_allclose(arx_output(body, 0, f, edd, (True, False)), _difference_equation(theta, f, zero),
                               atol=1e-12)
    np.testing.assert_allclose(arx_output(body, 1, f, edd, (False, True)), _difference_equation(theta, zero, edd),
                               atol=1e-12)
    # and the regressors of the fit reproduce it: y_k = rows_k . theta exactly
    y = arx_output(body, 0, f, edd)
    x, target = bri._arx_rows(y, np.column_stack([f, edd]))
    np.testing.assert_allclose(x @ theta, target, atol=1e-12)


def test_the_study_reads_the_library_bumps():
    """The consistency study's standing force is the identification's bump (one definition)."""
    np.testing.assert_array_equal(cs.standing_force({"direction": "lateral", "bump_s": 0.2, "peak_n": 5.0}),
                                  bri.bump_force(1, 0.2, 5.0))


def test_arm_row_fit_recovers_a_known_model():
    """ZMP made by Eq. A2 with other arm rows: the least-squares fit reproduces it exactly (the
    rows themselves only as far as the bumps excite them: lstsq's minimum-norm answer)."""
    robot = load_robot("icub")
    terms = cs.model_terms(robot)
    arm, me = terms["arm"]["euclidean"], terms["me"]["constrained"]
    truth = br.arm_rows(arm) * (1.0 + 0.3 * np.random.default_rng(1).standard_normal(12))
    samples = []
    for axis, bump in bri.IDENT_BUMPS:
        force = bri.bump_force(axis, bump, 5.0)
        hand = bri.model_hand(50.0, force, arm, me)
        zmp = bri.zmp_shift_a2(br.with_arm_rows(arm, truth), hand.e_m, hand.edd_m_s2, force)
        samples.append(bri.IdentificationSample(50.0, force, hand, zmp, hand.e_m, zmp))
    fitted = br.with_arm_rows(arm, br.fit_arm_rows(arm, samples))
    for s in samples:  # exact in the output (the rows the bumps excite)
        np.testing.assert_allclose(bri.zmp_shift_a2(fitted, s.model_hand.e_m, s.model_hand.edd_m_s2, s.force_n),
                                   s.zmp_closed_loop_m, rtol=0, atol=1e-9 * np.abs(s.zmp_closed_loop_m).max())


def _results_file(tmp_path: Path) -> Path:
    cases = [{"key": f"standing/consistent/{d}/0.5/5/{K:g}", "plant": "standing", "phase": "standing", "K": K,
              "C": 2 * np.sqrt(K), "bump_s": 0.5, "direction": d, "peak_n": 5.0, "mode": "consistent",
              "fell": False, "zmp_shift_measured_m": m, "hand_dev_measured_m": 0.03 if d == "lateral" else 0.2}
             for d, ms in (("lateral", (0.020, 0.015)), ("forward", (0.016, 0.013)))
             for K, m in zip((50.0, 200.0), ms, strict=True)]
    path = tmp_path / "consistency.json"
    path.write_text(json.dumps({"robot": "icub", "cases": cases}))
    return path


def test_study_end_to_end(tmp_path, capsys):
    out = tmp_path / "out"
    walking = tmp_path / "walking_filter.json"
    walking.write_text(json.dumps(bri.fit_body_reaction(bri.identification_samples(
        bri.closed_loops(load_robot("icub"), cs.qp_params("consistent", load_robot("icub").arm_joints), [50.0]),
        *bri.identification_terms(load_robot("icub")))).to_dict()))
    assert br.main(["--from", str(_results_file(tmp_path)), "--out", str(out), "--walking-filter", str(walking)]) == 0
    res = json.loads((out / "results.json").read_text())
    assert set(res["models"]) == {*br.MODELS, *br.OCP_MODELS, *br.WALKING_MODELS} and res["n_cases"] == 4
    assert res["plant"] == "standing" and set(res["walking_identified"]) == {"x", "y"}
    assert res["ocp_twin_vs_stage_max_m"] < 1e-12
    for s in res["models"].values():
        assert s["sign_pairs"] == 2 and np.isfinite(s["rel_error_median"])
    # the filter's poles: a stable pair (the body held by the CoM task)
    for d in res["identified"].values():
        assert all(re < 0 for re, _ in d["poles_s"])
    assert "body-reaction filter x" in capsys.readouterr().out
    # the iCub's arm reaches 46 mm forward and 97 mm laterally: the lateral cases (hand 30 mm) are
    # within, the forward ones (200 mm) beyond
    reach = res["by_reach"]["reach_m"]
    assert 0.03 < reach["forward"] < 0.06 and 0.08 < reach["lateral"] < 0.12
    for split in res["by_reach"]["models"].values():
        assert split["within"]["n_cases"] == 2 and split["beyond"]["n_cases"] == 2
    assert res["force_linear_limit"]["sign_pairs"] == 2


@pytest.mark.parametrize("content", ["not json", json.dumps({"cases": []}), json.dumps([1, 2])])
def test_bad_source_is_one_line_naming_from(tmp_path, capsys, content):
    from ocp_preview.cli import main as cli_main

    src = tmp_path / "bad.json"
    src.write_text(content)
    out = tmp_path / "out"
    assert cli_main(["study", "body-reaction", "--from", str(src), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--from" in err[0], err
    assert not out.exists()
