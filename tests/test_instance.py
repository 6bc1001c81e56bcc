"""Instance: JSON round trip in the docs/formulation.md section 8 format, and errors naming the field."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from ocp_preview.cli import main as cli_main
from ocp_preview.errors import InvalidInputError
from ocp_preview.problem.examples import random_instance
from ocp_preview.problem.instance import PreviewInstance, load_instance, save_instance

KEYS = {"dt", "N", "M", "z", "g", "chat0", "e0", "ed0", "edd0", "a0", "F0", "Me", "G", "eref", "edref",
        "eddref", "F", "pref", "weights", "Kbar", "Cbar", "fec_mode", "bounds"}


def test_json_roundtrip(tmp_path, rng):
    inst = random_instance(rng, 9)
    path = tmp_path / "inst.json"
    save_instance(inst, path)
    d = json.loads(path.read_text())
    assert set(d) == KEYS
    assert set(d["weights"]) == {"w_e", "w_p", "w_eh", "w_ph", "w_pos", "w_vel", "w_acc"}
    assert set(d["bounds"]) == {"K_min", "K_max", "C_min", "C_max"}
    assert np.asarray(d["F"]).shape == (9, 3) and np.asarray(d["chat0"]).shape == (3, 2)
    back = load_instance(path)
    for key, value in inst.to_dict().items():
        assert back.to_dict()[key] == value, key
    d["bounds"] = None
    assert PreviewInstance.from_dict(d).bounds is None


def _mutate(d, key, value):
    d = json.loads(json.dumps(d))
    target = d
    parts = key.split(".")
    for p in parts[:-1]:
        target = target[p]
    if value is _DELETE:
        del target[parts[-1]]
    else:
        target[parts[-1]] = value
    return d


_DELETE = object()


def _bad_cases(n):
    g = 9.81
    return [
        ("dt", 0.0, "dt"), ("dt", -0.01, "dt"), ("N", 0, "N"), ("N", -3, "N"), ("N", 2.5, "N"),
        ("M", 0.0, "M"), ("z", -0.4, "z"), ("F", [[float("nan"), 0, 0]] + [[0, 0, 0]] * (n - 1), r"F\[0, 0\]"),
        ("eref", [[0, 0, 0]] * (n + 1), "eref"), ("pref", [[0, 0, 0]] * n, "pref"),
        ("Me", [[1, 0, 0], [0, -1, 0], [0, 0, 1]], "Me"), ("Me", [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]], "Me"),
        ("chat0", [[0, 0]] * 2, "chat0"), ("weights.w_p", 0.0, "weights.w_p"),
        ("weights.w_e", -1.0, "weights.w_e"), ("weights.w_pos", _DELETE, "weights.w_pos"),
        ("fec_mode", "magic", "fec_mode"), ("bounds.K_min", 600.0, "bounds.K_min"),
        ("bounds.C_max", 150.0, "bounds.C_max"), ("Kbar", "fifty", "Kbar"), ("G", _DELETE, "G"),
        ("F", [[0, 0, 30.0 * g + 1.0]] * n, r"F\[0, 2\]"), ("extra_field", 1, "extra_field"),
        ("e0", [0, 0, float("inf")], r"e0\[2\]"),
        # a negative stiffness or damping is no impedance (the formerly hanging probe's bounds)
        ("bounds", {"K_min": -500.0, "K_max": -10.0, "C_min": -100.0, "C_max": -10.0}, "bounds.K_min"),
        ("bounds", {"K_min": 0.0, "K_max": 500.0, "C_min": -1.0, "C_max": 10.0}, "bounds.C_min"),
    ]


@pytest.mark.parametrize("case", range(len(_bad_cases(5))))
def test_bad_field_is_named(case, rng):
    inst = random_instance(rng, 5)
    d = inst.to_dict()
    d["M"] = 30.0
    key, value, pattern = _bad_cases(5)[case]
    with pytest.raises(InvalidInputError, match=pattern):
        PreviewInstance.from_dict(_mutate(d, key, value))


def test_missing_file_and_bad_json(tmp_path):
    with pytest.raises(InvalidInputError, match="not found"):
        load_instance(tmp_path / "nope.json")
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(InvalidInputError, match="not valid JSON"):
        load_instance(p)


def test_cli_solve_on_broken_file_fails_cleanly(tmp_path, rng, capsys):
    d = random_instance(rng, 5).to_dict()
    d["F"][2][1] = math.nan
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))  # Python writes NaN as a bare token, which json.loads accepts
    out = tmp_path / "sol.json"
    rc = cli_main(["solve", str(bad), "--solver", "closed-form", "-o", str(out)])
    assert rc == 2
    assert "F[2, 1]" in capsys.readouterr().err
    assert not out.exists()
    assert list(tmp_path.iterdir()) == [bad]


def test_cli_exit_code_in_a_subprocess(tmp_path):
    out = tmp_path / "sol.json"
    proc = subprocess.run([sys.executable, "-m", "ocp_preview.cli", "solve", str(tmp_path / "missing.json"),
                           "-o", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "missing.json" in proc.stderr and "not found" in proc.stderr
    assert not out.exists()
