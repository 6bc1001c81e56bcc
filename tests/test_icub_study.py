"""The iCub standing study runs end to end in its --quick form and writes its outputs."""

import json

from ocp_preview.studies.standing_push import build_parser, main


def test_parser_defaults():
    args = build_parser().parse_args([])
    assert args.stiffness == 50.0 and not args.quick


def test_quick_study_end_to_end(tmp_path):
    out = tmp_path / "study"
    assert main(["--quick", "--out", str(out), "--no-progress"]) == 0
    for name in ("results.json", "default_run.npz", "hand_error.png", "com.png", "zmp.png",
                 "zmp_support_polygon.png", "k_sweep.png", "force_sweep.png"):
        assert (out / name).is_file(), name
    results = json.loads((out / "results.json").read_text())
    default = results["default_run"]
    assert not default["fell"]
    assert default["zmp_margin_min_m"] > 0.0
    assert 0.0 < default["hand_error_max_m"] < 0.3
    assert len(results["k_sweep"]) == 2
    k_soft, k_stiff = results["k_sweep"]
    assert k_stiff["hand_error_max_m"] < k_soft["hand_error_max_m"]
    assert set(results["force_sweep"]["largest_survived_n"]) == {
        f"{c}_{d}" for c in ("balance", "upright") for d in ("lateral_y", "longitudinal_x")}
