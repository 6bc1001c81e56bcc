"""Bad input end to end: every case of ``ocp_preview.cli_catalog`` through the CLI.

Each must exit non-zero with exactly one stderr line that starts with ``error:`` and names the
field, print no traceback, and leave no output file (nor a temporary one) behind.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ocp_preview.cli import main as cli_main
from ocp_preview.cli_catalog import cases, good_instance_dict, run_case
from ocp_preview.errors import InfeasibleModelError, InvalidInputError
from ocp_preview.robots import load_robot
from ocp_preview.scenario.scenario import Scenario, check_vertical_force, load_scenario

ICUB = load_robot("icub").geometry

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("case", cases(), ids=lambda c: c.name)
def test_bad_input_gives_one_line_naming_the_field(case, tmp_path: Path) -> None:
    ans = run_case(case, tmp_path)
    assert ans.status != 0, case.name
    assert len(ans.lines) == 1, ans.lines
    line = ans.lines[0]
    assert line.startswith("error: "), line
    assert case.field in line, (case.field, line)
    assert "Traceback" not in line
    for rel in case.outputs:
        target = tmp_path / rel
        assert not target.exists() or (target.is_dir() and not any(target.iterdir())), (rel, ans.left_behind)
    temporaries = [p for p in ans.left_behind if Path(p).name.startswith(".") or p.endswith(".tmp")]
    assert not temporaries, temporaries


def test_catalog_covers_every_kind() -> None:
    kinds = {c.kind for c in cases()}
    assert kinds == {"instance", "file", "scenario", "names"}
    assert len(cases()) >= 40


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root reads files whatever their mode")
def test_real_permission_denied(tmp_path: Path, capsys) -> None:
    p = tmp_path / "inst.json"
    p.write_text(json.dumps(good_instance_dict()))
    p.chmod(0)
    assert cli_main(["solve", str(p), "-o", str(tmp_path / "out.json")]) == 2
    assert "Permission denied" in capsys.readouterr().err
    assert not (tmp_path / "out.json").exists()


def test_subprocess_exit_status_and_single_line(tmp_path: Path) -> None:
    """The installed entry point, as a user runs it: status 2, one line, no traceback, no file."""
    d = good_instance_dict()
    d["F"][2][1] = math.nan
    inst = tmp_path / "inst.json"
    inst.write_text(json.dumps(d))
    out = tmp_path / "out.json"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    for argv in (["solve", str(inst), "-o", str(out)], ["solve", str(inst), "--solver", "gurobi", "-o", str(out)]):
        proc = subprocess.run([sys.executable, "-m", "ocp_preview.cli", *argv], capture_output=True, text=True,
                              cwd=REPO, env=env, timeout=120)
        assert proc.returncode == 2, proc.stderr
        lines = [x for x in proc.stderr.splitlines() if x.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
        assert "Traceback" not in proc.stderr
        assert not out.exists()


def test_interrupted_write_leaves_no_partial_file(tmp_path: Path) -> None:
    """A failure while writing (here: a value JSON cannot hold) leaves neither the file nor a temporary."""
    from ocp_preview.io import write_json_atomic

    with pytest.raises(ValueError):
        write_json_atomic(tmp_path / "x.json", {"a": [1.0, math.inf]})
    assert list(tmp_path.iterdir()) == []


def test_scenario_vertical_force_check_names_the_event(tmp_path: Path) -> None:
    sc = Scenario.quick(ICUB)
    check_vertical_force(sc, 30.0, horizon_s=1.5)  # the default events are horizontal
    heavy = sc.with_changes(force_events=(*sc.force_events, type(sc.force_events[0])(2.0, 0.5, (0.0, 0.0, 400.0))))
    with pytest.raises(InfeasibleModelError) as info:
        check_vertical_force(heavy, 30.0, horizon_s=1.5)
    assert info.value.field == "force_events[2].peak_n[2]"
    # a scaled estimate (mis-estimate studies) can cross M g where the true force does not
    mild = sc.with_changes(force_events=(type(sc.force_events[0])(2.0, 0.5, (0.0, 0.0, 250.0)),))
    check_vertical_force(mild, 30.0)
    with pytest.raises(InfeasibleModelError):
        check_vertical_force(mild, 30.0, scale=1.5)
    p = tmp_path / "sc.json"
    p.write_text("[]")
    with pytest.raises(InvalidInputError, match="sc.json"):
        load_scenario(p)
    p.write_text(json.dumps(sc.to_dict()))
    assert load_scenario(p) == sc
