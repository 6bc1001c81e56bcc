"""Horizon-long prediction check: the logged previews of p_i, e_i against the plant at t_k + i dt."""

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from ocp_preview.control.controllers import controller
from ocp_preview.control.preview import PreviewSettings
from ocp_preview.metrics import horizon_prediction
from ocp_preview.robots import load_robot
from ocp_preview.runs.reduced_loop import PREDICTION_STEPS, RunLog, run_reduced
from ocp_preview.solvers.registry import make_solver
from ocp_preview.studies.common import paper_scenario

#: Through the first force event of the quick walk (0.85-1.35 s).
STEPS = 130


def _run(kbar_s2: float, force_scale: float) -> RunLog:
    scenario = paper_scenario("icub", quick=True)
    terms = load_robot("icub").reduced_terms()
    settings = PreviewSettings(n_steps=60, mass_kg=terms.mass_kg, com_height_m=scenario.com_height_m,
                               kbar_s2=kbar_s2, cbar_s1=2.0 * np.sqrt(kbar_s2), force_scale=force_scale)
    with threadpool_limits(1):
        log, _ = run_reduced(controller("C1"), scenario, settings, make_solver("fast"), terms.me_kg, terms.g_s1,
                             n_control_steps=STEPS)
    return log


def test_constant_gains_exact_model_predict_the_hand_exactly():
    # C1 holds K, C and the reduced plant is the preview's hand model: the previewed e_i is where
    # the hand is i steps later (an index shift by one step would show as mm of error)
    check = horizon_prediction(_run(50.0, 1.0))
    for i in PREDICTION_STEPS:
        assert check[str(i)]["samples"] == STEPS - i + 1
        assert check[str(i)]["hand_rms_m"] < 1e-9
        assert np.isfinite(check[str(i)]["zmp_rms_m"])


@pytest.fixture(scope="module")
def misestimated_force_runs():
    # the preview sees half of the hand force: the hand yields more than previewed, less when stiffer
    return {k: horizon_prediction(_run(k, 0.5)) for k in (20.0, 200.0)}


def test_horizon_check_is_finite_and_depends_on_k(misestimated_force_runs):
    soft, stiff = misestimated_force_runs[20.0], misestimated_force_runs[200.0]
    for i in PREDICTION_STEPS:
        for run in (soft, stiff):
            assert np.isfinite(run[str(i)]["hand_rms_m"]) and np.isfinite(run[str(i)]["zmp_rms_m"])
            assert run[str(i)]["hand_rms_m"] > 1e-4
    # static yield to the unforeseen force ~ Me^-1 dF / K: a tenth of K, several times the error
    for i in (25, 50):
        assert soft[str(i)]["hand_rms_m"] > 2.0 * stiff[str(i)]["hand_rms_m"]
    assert soft["10"]["zmp_rms_m"] != pytest.approx(stiff["10"]["zmp_rms_m"], rel=1e-3)
