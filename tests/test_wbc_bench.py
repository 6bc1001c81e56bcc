"""The whole-body benchmark runs (quick form, ``python -m ocp_preview.bench.wbc``) and writes its
table and JSON."""

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_bench_quick(tmp_path):
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, "-m", "ocp_preview.bench.wbc", "--quick", "--out", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=300, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "targets:" in proc.stdout
    results = json.loads(out.read_text())
    for loop in ("lean", "logged"):
        assert results[loop]["steps"] == 500
        assert results[loop]["real_time_factor"] > 0
        assert results[loop]["qp_build"]["median_ms"] > 0
    # the walk's compiled work is part of its wall time: the real-time factor with all Python
    # free is above the measured one, and every compiled stage took time (C3 calls the fast solver)
    walk = results["walk"]
    compiled = walk["compiled_ms_per_simulated_ms"]
    for key in ("dart_step", "qp_solve", "pinocchio", "preview_compiled"):
        assert compiled[key] > 0, key
    assert compiled["total"] == sum(v for k, v in compiled.items() if k != "total")
    assert walk["real_time_factor_bound_compiled_only"] > walk["real_time_factor"]
