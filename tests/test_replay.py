"""3D replay, headless: a real (short) DART run recorded with QRecorder, replayed to HTML.

No browser: the HTML is decoded (meshcat's base64 msgpack commands) and checked for the robot,
the markers (hand force, CoM, ZMP), the animation covering every frame, and self-containment.
"""

from __future__ import annotations

import base64
import re
from pathlib import Path

import numpy as np
import pytest
import umsgpack

from ocp_preview.cli import main as cli_main
from ocp_preview.replay import Recorder, Recording
from ocp_preview.robots import load_robot

ICUB = load_robot("icub").geometry

pytest.importorskip("meshcat")


def _commands(html: str) -> list[dict]:
    return [umsgpack.unpackb(base64.b64decode(b)) for b in re.findall(r'data:application/octet-binary;base64,'
                                                                       r'([A-Za-z0-9+/=]+)"', html)]


@pytest.fixture(scope="module")
def dart_recording(tmp_path_factory) -> Path:
    """0.15 s of the iCub standing in DART under a lateral hand force, q recorded every step."""
    from ocp_preview.replay import QRecorder
    from ocp_preview.robots.icub import load_icub
    from ocp_preview.scenario.scenario import ForceEvent
    from ocp_preview.sim.dart import DartSimulator
    from ocp_preview.sim.standing import StandingRunConfig, run_standing

    robot = load_icub()
    sim = DartSimulator(robot.urdf_xml, robot.model, robot.right_hand_frame)
    rec = QRecorder(sim)
    config = StandingRunConfig(duration_s=0.15, force_events=(ForceEvent(0.075, 0.15, (0.0, 20.0, 0.0)),))
    log = run_standing(robot.model, sim, robot.wbc, robot.q_nominal, robot.sole_frames,
                       robot.root_frame, config, on_step=rec)
    assert not log.fell
    recording = Recording.from_log(log.as_arrays(), rec.q, robot.right_hand_frame)
    assert recording.q.shape == (150, robot.model.nq)
    path = tmp_path_factory.mktemp("run") / "standing_run.npz"
    recording.save(path)
    return path


def test_replay_dart_run_with_meshes(dart_recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "replay.html"
    assert cli_main(["replay", str(dart_recording), "--html", str(out), "--max-frames", "60"]) == 0
    html = out.read_text()
    assert "MeshCat.Viewer" in html and "<script src" not in html and "<link" not in html  # self-contained
    cmds = _commands(html)
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    assert {"/meshcat/markers/force", "/meshcat/markers/com", "/meshcat/markers/zmp"} <= objects
    robot_meshes = [c for c in cmds if c["type"] == "set_object" and c["path"].startswith("/meshcat/robot/")]
    assert len(robot_meshes) >= 20  # the iCub's visual meshes, inline
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    tracks = {a["path"]: a["clip"] for a in anim["animations"]}
    assert set(tracks) <= objects and "/meshcat/markers/force" in tracks
    frames = {len(tr["keys"]) for clip in tracks.values() for tr in clip["tracks"]}
    assert len(frames) == 1 and 40 <= frames.pop() <= 60  # 150 samples evenly decimated to <= 60 frames
    # the force arrow grows and shrinks with the bump: its length (scale track) follows |F|
    force = {tr["name"]: [k["value"] for k in tr["keys"]] for tr in tracks["/meshcat/markers/force"]["tracks"]}
    lengths = np.array([v[1] for v in force[".scale"]])
    assert lengths.max() == pytest.approx(0.02 * 20.0, rel=0.05) and lengths[0] < 0.01 * lengths.max()


def test_replay_stick_figure_and_recorder(tmp_path: Path) -> None:
    from ocp_preview.robots.icub import load_icub

    robot = load_icub()
    r = Recorder(robot.right_hand_frame)
    for k in range(5):
        q = robot.q_nominal.copy()
        q[10] += 0.1 * k
        r.add(0.01 * k, q, [0.0, 2.0 * k, 0.0], [0.04, 0.0, 0.47], [0.03, 0.0])
    path = tmp_path / "rec.npz"
    r.recording().save(path)
    out = tmp_path / "stick.html"
    assert cli_main(["replay", str(path), "--html", str(out), "--stick"]) == 0
    cmds = _commands(out.read_text())
    assert any(c["type"] == "set_animation" for c in cmds)
    assert sum(c["path"].startswith("/meshcat/robot/joint_") for c in cmds if c["type"] == "set_object") > 30


def test_recording_without_q_is_one_clear_error(tmp_path: Path, capsys) -> None:
    """What the DART studies save today (no q): the replay says what is missing, writes nothing."""
    path = tmp_path / "default_run.npz"
    np.savez(path, t_s=np.arange(3.0), com=np.zeros((3, 3)), hand_force=np.zeros((3, 3)),
             zmp_filtered=np.zeros((3, 2)))
    out = tmp_path / "x.html"
    assert cli_main(["replay", str(path), "--html", str(out)]) == 2
    err = [x for x in capsys.readouterr().err.splitlines() if x.strip()]
    assert len(err) == 1 and "q" in err[0] and "Pinocchio order" in err[0]
    assert not out.exists()
    with pytest.raises(ValueError, match="nq"):
        from ocp_preview.replay import replay_html
        from ocp_preview.robots.icub import load_icub

        bad = Recording(np.arange(2.0), np.zeros((2, 5)), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 2)))
        replay_html(bad, load_icub().model, None, tmp_path / "y.html")
    assert not (tmp_path / "y.html").exists()


def test_walk_recorder_with_a_stand_in_simulator(tmp_path: Path) -> None:
    from types import SimpleNamespace

    from ocp_preview.replay import WalkRecorder
    from ocp_preview.robots.icub import load_icub

    robot = load_icub()
    state = SimpleNamespace(t_s=0.0, q=robot.q_nominal.copy())
    sim = SimpleNamespace(state=lambda: state)
    rec = WalkRecorder(sim, robot.model, lambda t: np.array([0.0, 10.0 * t, 0.0]), robot.right_hand_frame)
    for k in range(4):
        state.t_s = 0.01 * k
        rec(k, None)
    log = SimpleNamespace(t_s=np.arange(0.0, 0.05, 0.001), zmp_filtered=np.tile([0.02, np.nan], (50, 1)))
    r = rec.recording(log)
    assert r.q.shape == (4, robot.model.nq) and r.hand_force_n[3, 1] == pytest.approx(0.3)
    assert np.all(r.zmp_m[:, 0] == 0.02) and np.all(np.isnan(r.zmp_m[:, 1])) and abs(r.com_m[0, 2] - 0.47) < 0.05
    with pytest.raises(ValueError, match="zmp_m"):
        Recording(r.t_s, r.q, r.hand_force_n, r.com_m, np.full((4, 2), np.inf))
    html = tmp_path / "w.html"
    from ocp_preview.replay import replay_html

    replay_html(r, robot.model, None, html)  # a NaN ZMP (no contact) is hidden, not an error
    (anim,) = [c for c in _commands(html.read_text()) if c["type"] == "set_animation"]
    zmp = {a["path"]: a["clip"] for a in anim["animations"]}["/meshcat/markers/zmp"]
    scales = [k["value"] for tr in zmp["tracks"] if tr["name"] == ".scale" for k in tr["keys"]]
    assert all(v[0] < 1e-3 for v in scales)


@pytest.mark.slow
def test_replay_of_a_dart_walk(tmp_path: Path) -> None:
    """A real walk (quick scenario, C3, about 15 s) recorded with WalkRecorder and replayed."""
    import pinocchio as pin

    from ocp_preview.control.controllers import controller
    from ocp_preview.control.preview import PreviewSettings
    from ocp_preview.replay import WalkRecorder
    from ocp_preview.robots.icub import load_icub
    from ocp_preview.runs.walking import WalkingParams, run_walking
    from ocp_preview.scenario.scenario import Scenario, hand_force
    from ocp_preview.sim.dart import DartSimulator
    from ocp_preview.solvers.registry import make_solver

    r = load_icub()
    robot = r
    z0 = float(pin.centerOfMass(r.model, r.model.createData(), r.q_nominal)[2])
    sim = DartSimulator(r.urdf_xml, r.model, r.right_hand_frame)
    sc = Scenario.quick(ICUB)
    rec = WalkRecorder(sim, r.model, lambda t: hand_force(sc, np.array([t]))[0], r.right_hand_frame)
    log = run_walking(robot, sim, sc, controller("C3"), PreviewSettings(n_steps=150, mass_kg=r.mass_kg,
                      com_height_m=z0), make_solver("ipopt"), WalkingParams(), on_update=rec)
    npz = tmp_path / "walk.npz"
    rec.recording(log).save(npz)
    out = tmp_path / "walk.html"
    assert cli_main(["replay", str(npz), "--html", str(out)]) == 0
    (anim,) = [c for c in _commands(out.read_text()) if c["type"] == "set_animation"]
    assert len(anim["animations"]) > 20


@pytest.mark.parametrize("visuals", [False, True])
def test_replay_of_talos_takes_its_model_and_meshes(tmp_path: Path, visuals: bool) -> None:
    """--robot talos: the replay loads Talos's visual URDF and meshes; a recording saved without
    a hand frame (as WalkLog.save does) gets the robot's."""
    from ocp_preview.robots import load_robot

    robot = load_robot("talos")
    path = tmp_path / "talos.npz"
    n = 3
    np.savez(path, t_s=0.01 * np.arange(n), q=np.tile(robot.q_nominal, (n, 1)), hand_force=np.zeros((n, 3)),
             com=np.tile(robot.com_nominal_m(), (n, 1)), zmp_filtered=np.zeros((n, 2)))
    out = tmp_path / "talos.html"
    assert cli_main(["replay", str(path), "--robot", "talos", "--html", str(out),
                     *(() if visuals else ("--stick",))]) == 0
    cmds = _commands(out.read_text())
    meshes = [c for c in cmds if c["type"] == "set_object" and c["path"].startswith("/meshcat/robot/")]
    assert len(meshes) >= (20 if visuals else 30)
