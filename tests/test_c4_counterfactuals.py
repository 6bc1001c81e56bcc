"""The C4 counterfactual study: its quick path, the first-order analysis, the feed-forward model."""

import json

import numpy as np
import pytest

from ocp_preview.control.controllers import controller
from ocp_preview.control.preview import PreviewController, PreviewSettings
from ocp_preview.problem.cost import constant_gains, evaluate_cost
from ocp_preview.robots import load_robot
from ocp_preview.runs.reduced_loop import preview_state
from ocp_preview.sim.reduced_plant import ReducedPlant
from ocp_preview.solvers.registry import make_solver
from ocp_preview.studies.c4_counterfactuals import feedforward_instance
from ocp_preview.studies.c4_counterfactuals import main as study_main
from ocp_preview.studies.common import paper_scenario


def test_quick_study_writes_rows_and_an_envelope_consistent_first_order_analysis(tmp_path, capsys):
    out = tmp_path / "cf"
    assert study_main(["--quick", "--out", str(out), "--no-progress"]) == 0
    assert "first-order conditions" in capsys.readouterr().out
    res = json.loads((out / "results.json").read_text())
    rows = {r["key"]: r for r in res["rows"]}
    assert set(rows) == {"C4", "w_ph-1e5-w_e-1e3"}
    for r in rows.values():
        assert np.isfinite(r["mean_K_under_force"]) and r["kbar_s2"] == 50.0
        assert r["first_order"]
        for f in r["first_order"]:
            # central differences of the reduced cost (u by Eq. 14) vs the CasADi gradient of Eq. 13
            # at (Kbar, u*): equal by the envelope theorem
            assert f["d_cost_dK"] == pytest.approx(f["gradient_sum_dK"], rel=1e-4, abs=1e-6)
    # the paper's C4 weights: the hand term dominates and pushes K up
    assert all(f["d_cost_dK"] < 0 for f in rows["C4"]["first_order"])


def test_feedforward_preview_matches_the_feedforward_plant():
    """The plant with Me^-1 F compensated, stepped with constant gains and zero jerk, against the
    preview of the feed-forward instance (hand exactly; ZMP to the O(Me edd_z / M g) of the shift)."""
    sc = paper_scenario("icub", quick=True)
    terms = load_robot("icub").reduced_terms()
    settings = PreviewSettings(n_steps=40, mass_kg=terms.mass_kg, com_height_m=sc.com_height_m)
    plant = ReducedPlant(sc, terms.mass_kg, sc.com_height_m, terms.me_kg, terms.g_s1, force_feedforward=True)
    state = plant.reset(settings.kbar_s2, settings.cbar_s1)
    u = np.zeros((settings.n_steps, 2))
    for _ in range(95):  # into the first force event (0.85-1.35 s)
        state = plant.step(state, u[0], settings.kbar_s2, settings.cbar_s1)
    inst = PreviewController(controller("C4"), sc, settings, make_solver("fast")).instance(
        preview_state(state, terms.me_kg, terms.g_s1))
    assert np.abs(inst.f_n).max() > 1.0
    ff = feedforward_instance(inst)
    k, c = constant_gains(ff)
    ev = evaluate_cost(ff, k, c, u)
    shift = sc.com_height_m * inst.f_n[:, :2] / (terms.mass_kg * 9.81)
    for i in range(settings.n_steps):
        state = plant.step(state, u[i], settings.kbar_s2, settings.cbar_s1)
        np.testing.assert_allclose(ev.hand_preview.e_m[i], state.e_m, atol=1e-12)
        np.testing.assert_allclose(ev.zmp_m[i] + shift[i], state.zmp_m, atol=1e-6)
    # the paper's instance sees the hand yield: its previewed hand differs
    assert np.abs(evaluate_cost(inst, k, c, u).hand_preview.e_m - ev.hand_preview.e_m).max() > 1e-4
