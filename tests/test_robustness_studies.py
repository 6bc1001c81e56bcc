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
