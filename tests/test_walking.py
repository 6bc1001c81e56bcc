"""iCub walking in DART with the preview in the loop: stays up, lands softly, and the
controller's instance round-trips through the instance file."""

import numpy as np
import pinocchio as pin
import pytest

from ocp_preview.control.controllers import controller
from ocp_preview.control.preview import PreviewSettings
from ocp_preview.problem.instance import load_instance, save_instance
from ocp_preview.robots import load_robot
from ocp_preview.robots.icub import load_icub
from ocp_preview.runs.walking import WalkLog, run_walking
from ocp_preview.scenario import Scenario
from ocp_preview.sim.dart import DartSimulator
from ocp_preview.solvers.ipopt import IpoptSolver

ICUB = load_robot("icub").geometry


@pytest.fixture(scope="module")
def icub():
    r = load_icub()
    robot = r
    z0 = float(pin.centerOfMass(r.model, r.model.createData(), r.q_nominal)[2])
    return r, robot, z0


@pytest.fixture(scope="module")
def c1_walk(icub):
    """C1, no hand force, one full step of the quick walk (lift-off 0.6 s, landing 1.2 s)."""
    r, robot, z0 = icub
    sc = Scenario.quick(ICUB).with_changes(force_events=())
    sim = DartSimulator(r.urdf_xml, r.model, r.right_hand_frame)
    settings = PreviewSettings(n_steps=150, mass_kg=r.mass_kg, com_height_m=z0)
    log = run_walking(robot, sim, sc, controller("C1"), settings, IpoptSolver(), duration_s=1.5)
    return log, sc, r.mass_kg, z0


def test_c1_walk_stays_up(c1_walk):
    log, sc, mass, z0 = c1_walk
    assert not log.fell, log.fall_reason
    assert log.t_s[-1] == pytest.approx(1.5, abs=2e-3)
    assert np.nanmax(np.abs(log.com[:, 2] - z0)) < 0.01
    assert np.nanmax(log.stance_slip_m) < 1e-3
    assert log.landing_peaks_n.size >= 1 and log.landing_peaks_n.max() < 2 * mass * 9.81
    # the swing foot really left the ground and came back: one sole alone in contact for a while
    single = log.qp_contacts.sum(axis=1) == 1
    assert single.sum() * (log.t_s[1] - log.t_s[0]) > 0.4


def test_walk_log_roundtrip(c1_walk, tmp_path):
    log = c1_walk[0]
    log.save(tmp_path / "walk.npz")
    back = WalkLog.load(tmp_path / "walk.npz")
    np.testing.assert_array_equal(back.zmp_filtered, log.zmp_filtered)
    np.testing.assert_array_equal(back.control.k_s2, log.control.k_s2)
    assert back.fell == log.fell


def test_first_preview_step_matches_the_exported_instance(icub, tmp_path):
    """The instance the controller faced in the loop, written and read back, gives the same
    first step (K_1, C_1, u_1) when solved again."""
    r, robot, z0 = icub
    sc = Scenario.quick(ICUB)
    sim = DartSimulator(r.urdf_xml, r.model, r.right_hand_frame)
    settings = PreviewSettings(n_steps=150, mass_kg=r.mass_kg, com_height_m=z0)
    seen = {}

    def keep(k, decision):
        if k == 60:  # t = 0.6 s: lift-off of the first swing, hand moving
            seen["decision"] = decision

    run_walking(robot, sim, sc, controller("C3"), settings, IpoptSolver(), duration_s=0.62, on_update=keep)
    d = seen["decision"]
    path = tmp_path / "inst.json"
    save_instance(d.instance, path)
    res = IpoptSolver().solve(load_instance(path))
    assert res.success and d.fallback is None
    assert res.k_s2[0] == pytest.approx(d.k_s2, rel=1e-5)
    assert res.c_s1[0] == pytest.approx(d.c_s1, rel=1e-5)
    np.testing.assert_allclose(res.u_m_s3[0], d.u_m_s3, rtol=1e-4, atol=1e-6)


def test_walk_log_replays_as_html(c1_walk, icub, tmp_path):
    """A walking run saved by the study opens in the 3D replay (robot, force arrow, CoM, ZMP)."""
    from ocp_preview.replay import Recording

    log = c1_walk[0]
    log.save(tmp_path / "walk.npz")
    rec = Recording.load(tmp_path / "walk.npz")
    assert rec.q.shape == (len(log.t_s), icub[0].model.nq)
    np.testing.assert_array_equal(rec.zmp_m, log.zmp_filtered)


def test_icub_walk_study_quick(tmp_path, capsys):
    """`ocp-preview study icub --quick`: the paper's four controllers walk the short scenario in
    DART (the default also runs the baselines C1-wp1e7, C2-wp1e7: checked on the parser)."""
    import json

    from ocp_preview.cli import main as cli_main
    from ocp_preview.studies.walk_four_controllers import build_parser

    assert build_parser().parse_args([]).controllers == ["C1", "C2", "C3", "C4", "C1-wp1e7", "C2-wp1e7"]
    out = tmp_path / "walk"
    four = ["--controllers", "C1", "C2", "C3", "C4"]
    assert cli_main(["study", "icub", "--quick", "--out", str(out), "--no-progress", *four]) == 0
    text = capsys.readouterr().out
    assert "paper's claims" in text and "acceptance" in text
    res = json.loads((out / "results.json").read_text())
    assert set(res["quality"]) == {"C1", "C2", "C3", "C4"}
    for name, q in res["quality"].items():
        assert not q["fell"], (name, q["fall_reason"])
        # timings of the whole 1 kHz step and of the update, the solver build apart
        assert 0 < q["step_median_s"] <= q["step_p99_s"] <= q["step_max_s"], name
        assert 0 < q["preview_update_median_s"] <= q["preview_update_p99_s"] <= q["preview_update_max_s"], name
        assert q["solver_build_s"] > 0 and q["real_time_factor"] > 0, name
        assert q["max_stance_slip_m"] < 1e-3 and abs(q["com_height_min_m"]) < 0.01
    for fig in ("fig2_cumulated_errors", "fig4_gains", "fig5_lateral_zmp"):
        assert (out / f"{fig}.png").is_file()
    assert cli_main(["study", "icub", "--quick", "--out", str(out), "--no-progress", "--resume", *four]) == 0
    assert capsys.readouterr().out.count("resumed from") == 4


@pytest.mark.parametrize("feedback", ["measured", "measured-pv-filtered"])
def test_averaged_feedbacks_read_their_averages(icub, feedback):
    """The force and CoM averages are computed only for the feedback that reads them: "measured"
    gets a non-zero cdd from the averaged forces, "measured-pv-filtered" the CoM averaged over the
    last preview period (the logged whole-body CoM after each step)."""
    from ocp_preview.runs.walking import WalkingParams
    from ocp_preview.solvers.closed_form import ClosedFormSolver

    r, robot, z0 = icub
    sc = Scenario.quick(ICUB)
    sim = DartSimulator(r.urdf_xml, r.model, r.right_hand_frame)
    settings = PreviewSettings(n_steps=150, mass_kg=r.mass_kg, com_height_m=z0)
    log = run_walking(robot, sim, sc, controller("C1"), settings, ClosedFormSolver(),
                      WalkingParams(com_feedback=feedback), duration_s=0.06)
    chat = log.control.com  # (K, 3, 2): c, cd, cdd at each update
    assert chat.shape[0] == 6 and np.isfinite(chat).all()
    if feedback == "measured":
        assert np.abs(chat[1:, 2]).max() > 0.0
    else:
        for k in range(1, chat.shape[0]):
            np.testing.assert_allclose(chat[k, 0], log.com[10 * (k - 1): 10 * k, :2].mean(axis=0), rtol=0, atol=1e-12)


def test_walk_with_a_newton_budget_counts_the_budgeted_updates(tmp_path):
    """`study icub --newton-budget 1`: C3's warm-started updates stop after one Newton-step call
    unless converged; they are applied (no rescue, no fallback) and counted."""
    import json

    from ocp_preview.cli import main as cli_main
    from ocp_preview.runs.walking import WalkLog

    out = tmp_path / "walk"
    assert cli_main(["study", "icub", "--quick", "--duration", "0.4", "--horizon", "50", "--controllers", "C3",
                     "--newton-budget", "1", "--out", str(out), "--no-progress"]) == 0
    q = json.loads((out / "results.json").read_text())["quality"]["C3"]
    status = WalkLog.load(out / "runs" / "C3.npz").control.status.astype(str)
    assert q["preview_budget_limited"] == int((status == "budget").sum()) > 0
    assert q["preview_rescued"] == 0 and q["preview_shifted_or_closed_form"] == 0 and not q["fell"]
    assert set(status) <= {"budget", "converged"}


def _c3_loop(icub, **params):
    """A C3 walk of the quick scenario (N = 50) with WalkingParams(**params), not yet run."""
    from ocp_preview.runs.walking import WalkingLoop, WalkingParams
    from ocp_preview.solvers.fast import FastSolver

    r, robot, z0 = icub
    sim = DartSimulator(r.urdf_xml, r.model, r.right_hand_frame)
    settings = PreviewSettings(n_steps=50, mass_kg=r.mass_kg, com_height_m=z0)
    return WalkingLoop(robot, sim, Scenario.quick(ICUB), controller("C3"), settings, FastSolver(),
                       WalkingParams(**params), duration_s=0.1)


@pytest.mark.parametrize("timing", ["immediate", "preview-indexed"])
def test_gain_timing(icub, timing):
    """"preview-indexed": over each preview period the QP holds the previous plan's K_1, C_1
    (Eqs. 10-12 let K_1 act from t_k + dt); "immediate": the new plan's."""
    loop = _c3_loop(icub, gain_timing=timing)
    seen = []
    loop.run(on_update=lambda k, d: seen.append((d.k_s2, d.c_s1, loop.k_now, loop.c_now)))
    assert len(seen) == 10 and len({round(s[0], 9) for s in seen}) > 1  # C3 changes K
    for k, (k1, c1, k_qp, c_qp) in enumerate(seen):
        if timing == "immediate":
            assert (k_qp, c_qp) == (k1, c1)
        else:
            prev = seen[k - 1][:2] if k else (loop.settings.kbar_s2, loop.settings.cbar_s1)
            assert (k_qp, c_qp) == prev


@pytest.mark.parametrize("offset", ["measured", "period-average", "none"])
def test_hand_offset(icub, offset):
    """The Eq. 12 offset b the preview holds: "none" gives b = 0 (edd0 the model's own);
    "period-average" reads edd0 over the last preview period, not the last 1 ms."""
    loop = _c3_loop(icub, hand_offset=offset)
    b, edd0 = [], []
    loop.run(on_update=lambda k, d: (b.append(d.instance.hand_offset_m_s2), edd0.append(d.instance.edd0_m_s2)))
    b, edd0 = np.array(b[1:]), np.array(edd0[1:])
    if offset == "none":
        assert np.abs(b).max() < 1e-9
    else:
        assert np.abs(b).max() > 1e-3 and np.isfinite(b).all()
    if offset == "period-average":
        plain = _c3_loop(icub)
        ref = []
        plain.run(on_update=lambda k, d: ref.append(d.instance.edd0_m_s2))
        assert np.abs(edd0[0] - ref[1]).max() > 1e-6  # same state at the second update, other estimate
