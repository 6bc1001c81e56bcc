"""End-to-end: the reduced study and the CLI in their --quick forms."""

import json

import numpy as np

from ocp_preview.cli import main as cli_main
from ocp_preview.problem.examples import random_instance
from ocp_preview.problem.instance import save_instance
from ocp_preview.runs.reduced_loop import RunLog
from ocp_preview.studies.reduced_four_controllers import main as study_main


def test_reduced_study_quick_and_resume(tmp_path, capsys):
    out = tmp_path / "study"
    assert study_main(["--quick", "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "paper's claims" in text and "C4" in text
    res = json.loads((out / "results.json").read_text())
    assert set(res["rows"]) == {"C1", "C2", "C3", "C4", "C1-wp1e7", "C2-wp1e7"}  # the baselines by default
    assert res["rows"]["C1"]["hand_normalised"] == 1.0 and res["rows"]["C1"]["balance_normalised"] == 1.0
    assert len(res["claims"]) == 13 and all("margin" in c and "needs" in c["text"] for c in res["claims"])
    assert set(res["horizon_prediction"]["C4"]) == {"10", "25", "50"}
    for fig in ("fig2_cumulated_errors", "fig3_hand_force", "fig4_gains", "fig5_lateral_zmp"):
        assert (out / f"{fig}.png").stat().st_size > 10_000
    # --resume reuses every finished run
    assert study_main(["--quick", "--out", str(out), "--no-progress", "--resume"]) == 0
    assert capsys.readouterr().out.count("resumed from") == 6


def test_cli_solve_compare_export(tmp_path, capsys):
    inst = tmp_path / "inst.json"
    save_instance(random_instance(np.random.default_rng(2), 6), inst)
    sol = tmp_path / "sol.json"
    assert cli_main(["solve", str(inst), "--solver", "ipopt", "-o", str(sol)]) == 0
    d = json.loads(sol.read_text())
    assert d["solver"] == "ipopt" and len(d["K"]) == 6 and d["status"] == "converged"
    # Nelder-Mead stops at its 300-evaluation budget: compare says so and exits 3
    assert cli_main(["compare", str(inst), "--nm-budget", "300"]) == 3
    captured = capsys.readouterr()
    assert "nelder-mead" in captured.out and "closed-form" in captured.out
    assert "did not converge: nelder-mead" in captured.err
    assert cli_main(["compare", str(inst), "--solvers", "ipopt", "fast"]) == 0
    exported = tmp_path / "exp.json"
    assert cli_main(["export-instance", "--controller", "C2", "--time", "0.3", "--quick", "--horizon", "40",
                     "-o", str(exported)]) == 0
    e = json.loads(exported.read_text())
    assert e["N"] == 40 and e["fec_mode"] == "direct"
    assert cli_main(["export-instance", "--controller", "C9", "--time", "0.3", "-o", str(tmp_path / "x.json")]) == 2
    assert not (tmp_path / "x.json").exists()


def test_cli_bench_quick(tmp_path):
    out = tmp_path / "bench.json"
    assert cli_main(["bench", "--quick", "-o", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert {r["n_steps"] for r in rows} == {25, 50}
    ipopt = [r for r in rows if r["solver"].startswith("ipopt")]
    assert all(r["successes"] == r["samples"] for r in ipopt)
    assert all(abs(r["max_cost_gap"]) < 1e-8 for r in ipopt)


def test_study_rejects_a_lifting_scenario_force_by_event(tmp_path, capsys):
    scenario = tmp_path / "lift.json"
    scenario.write_text(json.dumps({"force_events": [{"t_center_s": 1.0, "duration_s": 0.5,
                                                      "peak_n": [0.0, 0.0, 500.0]}]}))
    out = tmp_path / "never"
    assert cli_main(["study", "reduced", "--scenario", str(scenario), "--out", str(out)]) == 2
    assert "force_events[0].peak_n[2]" in capsys.readouterr().err
    assert not out.exists()


def test_reduced_study_quick_with_constraints(tmp_path, capsys):
    """--constraints: every controller's previews carry the hard constraints (C1, C2 through the
    solver, not Eq. 14); the measured ZMP of C3 and C4 (their coupled model is the reduced plant's)
    stays inside the real support; the counts are printed. (C1 and C2 leave it here: at N = 50 their
    pinned-gain fast solves stall just above tol from t = 0.64 s and the fallbacks drift, see README.)"""
    out = tmp_path / "study"
    assert study_main(["--quick", "--constraints", "--solver", "fast", "--horizon", "50", "--out", str(out),
                       "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "constraints on" in text and "infeas" in text and "fallbk" in text
    res = json.loads((out / "results.json").read_text())
    assert res["constraints"] is True and res["config"]["settings"]["constraints"] is True
    for name, row in res["rows"].items():
        assert row["infeasible_previews"] <= row["fallbacks"], name
        if name in ("C3", "C4"):
            assert row["min_support_margin_m"] > 0.0 and row["fallbacks"] == 0, name
    c1 = RunLog.load(out / "runs" / "C1.npz")
    assert "not_optimised" not in set(c1.status.astype(str))  # C1 solved its fixed-gain problem, not Eq. 14
    assert np.all(c1.k_s2 == c1.k_s2[0])  # at Kbar
