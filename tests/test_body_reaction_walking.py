"""The body-reaction filter identified on the walking robot: the fit recovers a known filter
through the walking code path (the replays replaced by a known plant), the contact masks, the
balance-model option's wiring and its bad inputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ocp_preview.errors import InvalidInputError
from ocp_preview.models.body_reaction import BodyReaction, arx_output
from ocp_preview.models.hand import FecMode
from ocp_preview.robots import load_robot
from ocp_preview.runs import modes
from ocp_preview.sim import body_reaction_id as bri
from ocp_preview.sim.qp_closed_loop import RigidWalk
from ocp_preview.studies import body_reaction as br
from ocp_preview.studies import walk_four_controllers as wf

TRUTH = BodyReaction(1e-3, np.array([[1.85, -0.86], [1.80, -0.81]]),
                     np.array([[-4e-3, 7e-3, -2e-3], [1e-3, -3e-3, 2.5e-3]]),
                     np.array([[2e-3, -5e-3, 3e-3], [-1e-3, 1.5e-3, -0.2e-3]]))


@pytest.fixture(scope="module")
def robot():
    return load_robot("icub")


def test_contact_match_pairs_the_landings():
    ok = bri.contact_match((0, 100, 500), (0, 103, 500), 600, 2)
    assert not ok[98:106].any() and ok[:98].all() and ok[106:].all()
    ok = bri.contact_match((0, 100), (0,), 200, 1)  # the bump replay never landed: to the end
    assert ok[:99].all() and not ok[99:].any()
    assert bri.contact_match((0, 5), (0, 5), 10, 3).all()


def test_walking_identification_recovers_a_known_filter(robot, monkeypatch):
    """A stand-in for the rigid walking replay whose ZMP is Eq. A2 on its hand plus the known
    filter's output, plus an answer across the push and a landing 4 ms late in each bump replay
    with a 50 mm ZMP spike there: the walking identification's own code path (forces, residuals,
    contact masks, the least squares on the bumps along each axis) gives the filter back."""
    arm, me = bri.identification_terms(robot)
    rng = np.random.default_rng(3)
    n, landing = 900, 600

    def replay(_robot, _params, _q0, _v0, inputs, force_n, _dt, _landing):
        f = np.asarray(force_n)
        if not f.any():
            return RigidWalk(np.tile(arm.hand_0, (n, 1)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 2)),
                             np.zeros((n, 3)), (0, landing))
        gain = rng.uniform(0.5, 2.0)  # a different hand per replay (the fit must not need the model's)
        dev = np.cumsum(np.cumsum(f, axis=0), axis=0) * 1e-6 * gain
        dev -= np.linspace(0, 1, n)[:, None] * dev[-1]  # brought back: not a pure function of F
        hand = arm.hand_0 + dev
        edd = bri.hand_acceleration(hand)
        zmp = bri.zmp_shift_a2(arm, hand, edd, f)
        for j in (0, 1):
            zmp[:, j] += arx_output(TRUTH, j, f[:, j], edd[:, j])
        zmp[landing: landing + 4] += 0.05  # the landing the bump moved
        push = int(np.argmax(np.abs(f[:, :2]).max(axis=0)))
        zmp[:, 1 - push] += 0.3 * dev[:, push] * gain  # an answer across the push: not the filter's
        return RigidWalk(hand, np.zeros((n, 3)), np.zeros((n, 3)), zmp, np.zeros((n, 3)), (0, landing + 4))

    monkeypatch.setattr(bri, "rigid_walking_replay", replay)
    segments = [bri.WalkSegment(k, np.zeros(robot.model.nq), np.zeros(robot.model.nv), (None,) * n, 0.3)
                for k in (20.0, 100.0)]
    samples = bri.walking_identification_samples(robot, None, segments, arm, me)
    assert len(samples) == 2 * len(bri.IDENT_BUMPS)
    assert all(not s.valid[landing - 20: landing + 25].any() and s.valid[:landing - 20].all() for s in samples)
    fitted = bri.identify_body_reaction_walking(robot, None, segments)
    for name in ("a", "b_force_m_n", "b_acceleration_s2"):
        np.testing.assert_allclose(getattr(fitted, name), getattr(TRUTH, name), rtol=0, atol=1e-6)
    # all the samples on each axis: the answer across the push corrupts the fit
    across = bri.fit_body_reaction(samples)
    assert np.abs(across.b_force_m_n - TRUTH.b_force_m_n).max() > 1e-4
    # without the masks the spike corrupts the fit
    unmasked = bri.fit_body_reaction([bri.IdentificationSample(s.k_s2, s.force_n, s.model_hand, s.zmp_closed_loop_m,
                                                               s.hand_closed_loop_m, s.residual_m) for s in samples],
                                     pushed_axis_only=True)
    assert np.abs(unmasked.b_force_m_n - TRUTH.b_force_m_n).max() > 1e-4
    with pytest.raises(InvalidInputError, match="segments"):
        bri.identify_body_reaction_walking(robot, None, [])
    with pytest.raises(InvalidInputError, match="bump_centre_s"):
        bri.segment_force(bri.WalkSegment(20.0, None, None, (None,) * 100, 0.05), 1, 0.5, 5.0)


def test_walking_balance_model_wiring(robot):
    """body-reaction-walking: C3/C4 preview with the body-reaction fec_mode and the filter given;
    without one it is an error (it needs DART walks), C1 and the paper mode are unchanged."""
    from ocp_preview.control.preview import PreviewSettings

    assert modes.BODY_REACTION_SOURCES["body-reaction-walking"] == "walking"
    for name in ("C3", "C4"):
        assert modes.mode_controller(name, "consistent", "body-reaction-walking").fec_mode is FecMode.BODY_REACTION
    assert modes.mode_controller("C1", "consistent", "body-reaction-walking").fec_mode is FecMode.NONE
    assert modes.uses_body_reaction("consistent", "body-reaction-walking")
    assert not modes.uses_body_reaction("paper", "body-reaction-walking")
    base = PreviewSettings.for_robot(robot.geometry, n_steps=10)
    assert modes.mode_settings(base, "consistent", robot, "body-reaction-walking", TRUTH).body_reaction is TRUTH
    assert modes.mode_settings(base, "paper", robot, "body-reaction-walking", TRUTH).body_reaction is None
    with pytest.raises(InvalidInputError, match="body_reaction"):
        modes.mode_settings(base, "consistent", robot, "body-reaction-walking")


def test_walk_study_identifies_once_and_passes_the_filter(tmp_path, monkeypatch):
    """study walk --balance-model body-reaction-walking: one identification per run, written to
    the output folder, handed to every controller's run."""
    calls, seen = [], []
    monkeypatch.setattr(wf, "identify_filter", lambda robot, source: calls.append(source) or TRUTH)

    class Stop(Exception):
        pass

    def run_one(name, scenario, args, out_npz, progress):
        seen.append((name, args.body_reaction))
        raise Stop

    monkeypatch.setattr(wf, "run_one", run_one)
    with pytest.raises(Stop):
        wf.main(["--quick", "--mode", "consistent", "--balance-model", "body-reaction-walking",
                 "--controllers", "C3", "--no-progress", "--out", str(tmp_path / "out")])
    assert calls == ["walking"] and seen == [("C3", TRUTH)]
    saved = json.loads((tmp_path / "out" / "body_reaction_filter.json").read_text())
    assert saved["source"] == "walking" and BodyReaction.from_dict(
        {k: v for k, v in saved.items() if k not in ("source", "identification_s")}).to_dict() == TRUTH.to_dict()
    # a filter file instead of the identification
    calls.clear()
    given = tmp_path / "given.json"
    given.write_text(json.dumps({**TRUTH.to_dict(), "source": "walking"}))
    seen.clear()
    with pytest.raises(Stop):
        wf.main(["--quick", "--mode", "consistent", "--balance-model", "body-reaction-walking",
                 "--body-reaction-filter", str(given), "--controllers", "C4", "--no-progress",
                 "--out", str(tmp_path / "out2")])
    assert calls == [] and seen[0][1].to_dict() == TRUTH.to_dict()
    # C1 alone needs no filter
    calls.clear()
    with pytest.raises(Stop):
        wf.main(["--quick", "--mode", "consistent", "--balance-model", "body-reaction-walking",
                 "--controllers", "C1", "--no-progress", "--out", str(tmp_path / "out1")])
    assert calls == []


@pytest.mark.parametrize("argv, field, names", [
    (["--balance-model", "bogus"], "--balance-model", "body-reaction-walking"),
    (["--mode", "consistent", "--body-reaction-filter", "f.json"], "--body-reaction-filter", "body-reaction"),
    # the paper mode (default) has no balance model to choose: the first error names --balance-model
    (["--balance-model", "body-reaction-walking", "--body-reaction-filter", "f.json"], "--balance-model",
     "consistent"),
])
def test_walk_bad_balance_model_is_one_line(tmp_path, capsys, argv, field, names):
    from ocp_preview.cli import main as cli_main

    with pytest.raises(SystemExit) as stop:
        cli_main(["study", "walk", *argv, "--out", str(tmp_path / "out")])
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and names in err[0], err
    assert not (tmp_path / "out").exists()


BAD_FILTERS = ["not json", json.dumps([1]), json.dumps({"sample_dt": 1e-3}),
               json.dumps({**TRUTH.to_dict(), "a": [[1.0, 0.5], [1.0, 0.5]]})]


@pytest.mark.parametrize("content", BAD_FILTERS)
def test_bad_body_reaction_filter_of_study_walk_is_one_line(tmp_path, capsys, content):
    from ocp_preview.cli import main as cli_main

    bad = tmp_path / "filter.json"
    bad.write_text(content)
    out = tmp_path / "out"
    assert cli_main(["study", "walk", "--quick", "--mode", "consistent", "--balance-model", "body-reaction-walking",
                     "--body-reaction-filter", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--body-reaction-filter" in err[0], err
    assert not out.exists()


@pytest.mark.parametrize("content", BAD_FILTERS)
def test_bad_walking_filter_is_one_line(tmp_path, capsys, content):
    from ocp_preview.cli import main as cli_main

    src = tmp_path / "cases.json"
    src.write_text(json.dumps({"robot": "icub", "cases": [
        {"plant": "walking", "mode": "consistent", "K": K, "fell": False} for K in (20.0, 50.0)]}))
    bad = tmp_path / "filter.json"
    bad.write_text(content)
    out = tmp_path / "out"
    assert cli_main(["study", "body-reaction", "--from", str(src), "--plant", "walking", "--walking-filter",
                     str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--walking-filter" in err[0], err
    assert not out.exists()


def test_plant_selects_the_cases(tmp_path):
    src = tmp_path / "cases.json"
    src.write_text(json.dumps({"robot": "icub", "cases": [
        {"plant": p, "mode": "consistent", "K": K, "fell": False} for p in ("walking", "standing")
        for K in (20.0, 50.0, 100.0)] + [{"plant": "walking", "mode": "paper", "K": 1.0, "fell": False}]}))
    assert len(br.load_cases(src, "walking")[1]) == 3
    assert {c["plant"] for c in br.load_cases(src, "walking")[1]} == {"walking"}
    with pytest.raises(InvalidInputError, match="--from"):
        br.load_cases(tmp_path / "missing.json", "walking")


def test_study_scores_walking_cases_with_the_given_filter(tmp_path):
    """study body-reaction --plant walking --walking-filter: the walking cases, the given filter's rows."""
    cases = [{"key": f"walking/consistent/single/{d}/0.5/5/{K:g}", "plant": "walking", "phase": "single", "K": K,
              "C": 2 * np.sqrt(K), "bump_s": 0.5, "direction": d, "peak_n": 5.0, "mode": "consistent",
              "fell": False, "zmp_shift_measured_m": m, "hand_dev_measured_m": 0.05}
             for d, ms in (("lateral", (0.020, 0.015)), ("forward", (0.016, 0.013)))
             for K, m in zip((50.0, 200.0), ms, strict=True)]
    src = tmp_path / "cases.json"
    src.write_text(json.dumps({"robot": "icub", "cases": cases}))
    filt = tmp_path / "filter.json"
    filt.write_text(json.dumps({**TRUTH.to_dict(), "source": "walking", "identification_s": 1.0}))
    out = tmp_path / "out"
    assert br.main(["--from", str(src), "--plant", "walking", "--walking-filter", str(filt), "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["plant"] == "walking" and res["n_cases"] == 4
    assert BodyReaction.from_dict(res["walking_filter"]).to_dict() == TRUTH.to_dict()
    for name in br.WALKING_MODELS:
        assert res["models"][name]["sign_pairs"] == 2 and np.isfinite(res["models"][name]["rel_error_median"])
    assert res["ocp_twin_vs_stage_max_m"] < 1e-12
