"""Smoke tests of the four robustness studies in their --quick forms, through the CLI.

Besides files and exit codes, each checks the headline its quick form already shows (they are
findings of the full studies too, see the README section "Robustness studies and sweeps").
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ocp_preview.cli import main as cli_main


def _run(name: str, out: Path, *extra: str) -> dict:
    assert cli_main(["study", name, "--quick", "--out", str(out), "--no-progress", *extra]) == 0
    return json.loads((out / "results.json").read_text())


def _figures_exist(res: dict) -> None:
    assert res["figures"]
    for f in res["figures"]:
        assert Path(f).stat().st_size > 5_000, f


def test_force_estimate_quick(tmp_path: Path) -> None:
    res = _run("force-estimate", tmp_path)
    _figures_exist(res)
    assert not res["failed_cases"]
    rows = {r["key"]: r for r in res["rows"]}
    for ctrl in ("C2", "C3", "C4"):
        exact = rows[f"{ctrl}_scale=1_shift=+0"]
        assert exact["balance_normalised"] < 1.0  # knowing the force beats C1 (which ignores it)
        # a wrong estimate costs balance: the exact force is the best of the scale sweep
        assert exact["balance_normalised"] <= min(rows[f"{ctrl}_scale={s:g}_shift=+0"]["balance_normalised"]
                                                  for s in (0.5, 1.5))


def test_horizon_quick(tmp_path: Path) -> None:
    res = _run("horizon", tmp_path)
    _figures_exist(res)
    rows = {r["key"]: r for r in res["rows"]}
    # docs/formulation.md section 6: C4 (w_p / w_ph = 1e7) is unstable at N = 100, stable at N = 150
    assert rows["C4_N=100_dt=0.01"]["balance_normalised"] > 3 * rows["C4_N=150_dt=0.01"]["balance_normalised"]
    assert rows["C4_N=150_dt=0.01"]["balance_normalised"] < 1.0


def test_horizon_quick_with_constraints(tmp_path: Path) -> None:
    """C4 at N = 100 leaves the support without the hard constraints and stays inside with them
    (the terminal DCM in every preview); every count the rows report comes from the run files."""
    res = _run("horizon", tmp_path, "--constraints", "off", "on", "--controllers", "C4", "--horizons", "100",
               "--periods", "--solver", "fast")
    assert res["constraints"] == ["off", "on"] and not res["failed_cases"]
    rows = {r["key"]: r for r in res["rows"]}
    assert set(rows) == {"C4_N=100_dt=0.01", "C4_N=100_dt=0.01_constraints=on"}
    off, on = rows["C4_N=100_dt=0.01"], rows["C4_N=100_dt=0.01_constraints=on"]
    assert off["constraints"] == "off" and on["constraints"] == "on"
    assert off["min_support_margin_m"] < 0 and off["steps_outside_support"] > 0
    assert on["min_support_margin_m"] > 0 and on["steps_outside_support"] == 0
    assert on["first_outside_support_t_s"] is None and off["first_outside_support_t_s"] > 0
    case = json.loads((tmp_path / "cases" / "C4_N=100_dt=0.01_constraints=on.json").read_text())
    assert case["params"]["constraints"] is True
    assert "constraints" not in json.loads((tmp_path / "cases" / "C4_N=100_dt=0.01.json").read_text())["params"]
    for r in (off, on):
        result = json.loads((tmp_path / "cases" / f"{r['key']}.json").read_text())["result"]
        assert (r["infeasible_previews"], r["fallbacks"]) == (result["infeasible_previews"], result["fallbacks"])
        assert r["infeasible_previews"] <= r["fallbacks"]  # no rescue: every infeasible preview falls back


def test_tradeoff_quick_and_resume(tmp_path: Path) -> None:
    res = _run("tradeoff", tmp_path)
    _figures_exist(res)
    rows = {r["key"]: r for r in res["rows"]}
    hand = [rows[f"r={r:g}"]["hand_normalised"] for r in (10.0, 1.0, 0.1)]
    bal = [rows[f"r={r:g}"]["balance_normalised"] for r in (10.0, 1.0, 0.1)]
    assert hand == sorted(hand) and bal == sorted(bal, reverse=True)  # a trade-off: one improves, the other pays
    assert set(res["pareto"]) >= {"r=10", "r=1", "r=0.1"}
    stamps = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cases").glob("*.json")}
    again = _run("tradeoff", tmp_path, "--resume")
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cases").glob("*.json")} == stamps  # nothing re-run
    assert all(r["status"] == "resumed" for r in again["rows"])
    strip = [{k: v for k, v in r.items() if k != "status"} for r in res["rows"]]
    assert [{k: v for k, v in r.items() if k != "status"} for r in again["rows"]] == strip


def test_max_force_quick(tmp_path: Path) -> None:
    res = _run("max-force", tmp_path)
    _figures_exist(res)
    by = {r["controller"]: r for r in res["rows"]}
    assert set(by) == {"C1", "C2", "C3", "C4"}
    assert by["C1"]["smallest_scale_failed"] is not None  # C1 (blind to the force) falls first
    for c in ("C2", "C3", "C4"):
        assert (by[c]["largest_scale_withstood"] or 0.0) > by["C1"]["largest_scale_withstood"]


def test_max_force_feasibility_bracket_from_the_runs() -> None:
    """With constraints, two brackets on the same runs: ZMP inside the support, and no preview
    reported infeasible; a run that raised counts as neither."""
    from ocp_preview.studies.max_force import Bracket, feasible, withstood
    from ocp_preview.sweeps import CaseOutcome

    def run(left: bool, infeasible: int, status: str = "ok") -> CaseOutcome:
        result = None if status == "error" else {"zmp_left_support": left, "infeasible_previews": infeasible}
        return CaseOutcome("k", {}, status, result, "boom" if status == "error" else None, 0.0)

    inside = Bracket()
    feas = Bracket()
    for scale, o in ((1.0, run(False, 0)), (4.0, run(False, 3)), (16.0, run(True, 40)), (2.5, run(False, 0))):
        inside.record(scale, withstood(o))
        feas.record(scale, feasible(o))
    assert (inside.ok, inside.fail) == (4.0, 16.0)  # the constraints kept the ZMP inside at x4 ...
    assert (feas.ok, feas.fail) == (2.5, 4.0)  # ... but a preview was already infeasible there
    assert feas.next_scale(0.25, 1 / 64) == pytest.approx(3.25) and inside.next_scale(0.25, 1 / 64) == 10.0
    failed = run(False, 0, "error")
    assert not withstood(failed) and not feasible(failed)


def test_max_force_quick_with_constraints_records_every_fallback(tmp_path: Path) -> None:
    res = _run("max-force", tmp_path, "--controllers", "C3", "--constraints", "on", "--max-rounds", "1")
    (row,) = res["rows"]
    assert row["controller"] == "C3" and row["constraints"] == "on" and res["constraints"] == ["on"]
    (entry,) = row["history"]
    case = json.loads((tmp_path / "cases" / "C3_x1_constraints=on.json").read_text())
    assert case["params"]["constraints"] is True
    for name in ("solver_failures", "infeasible_previews", "fallbacks"):
        assert entry[name] == case["result"][name]
    assert row["fallbacks_total"] == entry["fallbacks"]
    assert entry["feasible"] == (entry["infeasible_previews"] == 0)
    assert (row["largest_scale_feasible"] == 1.0) == entry["feasible"]


@pytest.mark.parametrize("name", ["force-estimate", "horizon", "tradeoff", "max-force"])
@pytest.mark.parametrize(("option", "value"), [("--horizon", "many"), ("--horizon", "0"), ("--workers", "-2"),
                                               ("--solver", "gurobi")])
def test_bad_option_is_one_line(name: str, option: str, value: str, tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit) as info:
        cli_main(["study", name, option, value, "--out", str(tmp_path / "out")])
    assert info.value.code == 2
    err = [x for x in capsys.readouterr().err.splitlines() if x.strip()]
    assert len(err) == 1 and option in err[0], err
    assert not (tmp_path / "out").exists()


def test_max_force_bad_tolerance(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit):
        cli_main(["study", "max-force", "--tol", "2", "--out", str(tmp_path / "out")])
    err = [x for x in capsys.readouterr().err.splitlines() if x.strip()]
    assert len(err) == 1 and "--tol" in err[0]


@pytest.mark.slow
def test_tradeoff_quick_on_the_dart_walk(tmp_path: Path) -> None:
    """--plant dart: the same cases on the iCub walking in DART (about 40 s)."""
    res = _run("tradeoff", tmp_path, "--plant", "dart")
    assert res["plant"] == "dart" and not res["failed_cases"]
    rows = {r["key"]: r for r in res["rows"]}
    assert all(r["fell"] is False for r in rows.values())
    assert rows["r=10"]["hand_normalised"] < rows["r=0.1"]["hand_normalised"] < 1.0
    case = json.loads((tmp_path / "cases" / "r=10.json").read_text())
    assert case["params"]["plant"] == "dart"
