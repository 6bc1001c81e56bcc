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
    return [umsgpack.unpackb(base64.b64decode(b)) for b in re.findall(r'ocpCommand\("([A-Za-z0-9+/=]+)"\)', html)]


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


# ------------------------------------------------------------------ geometry and framing
def _bent_icub_recording(n: int = 3):
    """The iCub in a bent posture (knees, elbows, head turned), held for n samples."""
    from ocp_preview.robots.icub import load_icub

    r = load_icub()
    q = r.q_nominal.copy()
    rng = np.random.default_rng(13)
    q[7:] += rng.uniform(-0.3, 0.3, r.model.nq - 7)
    q = np.clip(q, r.model.lowerPositionLimit, r.model.upperPositionLimit)
    f = np.zeros((n, 3))
    f[:, 1] = 20.0
    rec = Recording(np.arange(n) * 0.05, np.tile(q, (n, 1)), f, np.zeros((n, 3)), np.zeros((n, 2)),
                    r.right_hand_frame)
    return r, rec


def _expected_placements(visual, model, q):
    """Where each mesh must be: Pinocchio's oMg, turned by the mesh file's declared up axis."""
    import pinocchio as pin

    from ocp_preview.replay import collada_up_axis

    data, vdata = model.createData(), pin.GeometryData(visual)
    pin.forwardKinematics(model, data, q)
    pin.updateGeometryPlacements(model, data, visual, vdata)
    out = {}
    for i, g in enumerate(visual.geometryObjects):
        m = vdata.oMg[i].homogeneous.copy()
        m[:3, :3] = m[:3, :3] @ collada_up_axis(g.meshPath)
        out[g.name] = m
    return out, data


def test_static_scene_is_the_first_frame_and_meshes_keep_their_scale(tmp_path: Path) -> None:
    """Without a browser: every mesh's static transform is its first animation frame (before, the
    static scene held the meshes' placements relative to their joints, i.e. the robot in pieces
    wherever the animation was not applied), and the animation is the last command."""
    from ocp_preview.replay import load_urdf_models, replay_html
    from ocp_preview.robots.icub.urdf import example_robot_data_dir, icub_urdf_path

    r, rec = _bent_icub_recording()
    model, visual = load_urdf_models(icub_urdf_path(), [str(example_robot_data_dir().parent)])
    out = replay_html(rec, model, visual, tmp_path / "bent.html")
    cmds = _commands(out.read_text())
    assert cmds[-1]["type"] == "set_animation"
    expected, _ = _expected_placements(visual, model, rec.q[0])
    static = {c["path"]: np.array(c["matrix"]).reshape(4, 4).T for c in cmds if c["type"] == "set_transform"}
    for name, m in expected.items():
        got = static[f"/meshcat/robot/visuals/{name}"]
        assert np.allclose(got, m, atol=1e-6), name


@pytest.mark.skipif(__import__("shutil").which("chromium") is None, reason="needs chromium (apt-get install chromium)")
def test_replay_in_headless_chromium_puts_each_mesh_on_its_frame_and_frames_the_robot(tmp_path: Path) -> None:
    """The HTML rendered by Chromium: each mesh's world transform (read back from three.js) is
    Pinocchio's placement, each mesh's drawn extent is Pinocchio's triangles placed there, the
    robot is assembled (every joint sits on its parent's mesh), and the camera frames the robot."""
    from browser_probe import probe, screenshot, world_pose

    from ocp_preview.replay import load_urdf_models, replay_html
    from ocp_preview.robots.icub.urdf import example_robot_data_dir, icub_urdf_path

    r, rec = _bent_icub_recording()
    model, visual = load_urdf_models(icub_urdf_path(), [str(example_robot_data_dir().parent)])
    html = replay_html(rec, model, visual, tmp_path / "bent.html")
    seen = probe(html)
    expected, data = _expected_placements(visual, model, rec.q[0])
    boxes = {}
    for g in visual.geometryObjects:
        node = f"/meshcat/robot/visuals/{g.name}"
        rot, pos = world_pose(seen["nodes"][node])
        m = expected[g.name]
        assert np.allclose(pos, m[:3, 3], atol=1e-5), (g.name, pos, m[:3, 3])
        assert np.allclose(rot, m[:3, :3], atol=1e-5), g.name
        lo, hi = (np.array(v) for v in seen["boxes"][node])
        assert np.all(np.isfinite(lo)), f"{g.name} is not drawn"
        corners = np.array([[(lo, hi)[i >> k & 1][k] for k in range(3)] for i in range(8)])
        world = np.array([world_pose(_col(c))[1] for c in corners])
        drawn = np.array([world.min(axis=0), world.max(axis=0)])
        # three.js bounds an object by its local box moved to the world (Box3.setFromObject)
        v = np.asarray(g.geometry.vertices())
        local = np.array([[(v.min(axis=0), v.max(axis=0))[i >> k & 1][k] for k in range(3)] for i in range(8)])
        w = local @ m[:3, :3].T + m[:3, 3]
        assert np.allclose(drawn, [w.min(axis=0), w.max(axis=0)], atol=1e-3), g.name
        boxes.setdefault(g.parentJoint, []).append(drawn)
    # assembled: the joints lie on (within 4 cm of) a mesh of their parent's body; the floating
    # base's mesh is a small part of the pelvis (the hips and the torso hang off it) and a small
    # shoulder cylinder ends 10 cm short of its child joint: 90 % (with the meshes turned the
    # wrong way, thighs, shanks and forearms miss their joints by 10-17 cm)
    gaps = {}
    for j in range(2, model.njoints):
        parent = model.parents[j]
        if parent <= 1 or parent not in boxes:
            continue
        p = data.oMi[j].translation
        gaps[model.names[j]] = min(np.linalg.norm(np.maximum(0.0, np.maximum(b[0] - p, p - b[1])))
                                   for b in boxes[parent])
    far = {k: round(float(v), 3) for k, v in gaps.items() if v >= 0.04}
    assert len(gaps) > 20 and len(far) <= 0.1 * len(gaps), far
    # framed: every vertex of the robot on screen, the robot at least 40 % of the view's height
    lo, hi = (np.array(v) for v in seen["view"])
    assert np.all(lo >= -1.0) and np.all(hi <= 1.0), (lo, hi)
    assert hi[1] - lo[1] > 0.8, (lo, hi)
    png = screenshot(html, tmp_path / "bent.png")
    assert png.is_file() and png.stat().st_size > 10_000


def _col(p_three):
    """A translation-only three.js matrix (column-major elements) at the point p_three."""
    m = np.eye(4)
    m[:3, 3] = p_three
    return m.T.ravel().tolist()


def test_a_huge_hand_force_is_drawn_capped(tmp_path: Path) -> None:
    from ocp_preview.replay import MAX_ARROW_M, replay_html
    from ocp_preview.robots.icub import load_icub

    r = load_icub()
    n = 3
    f = np.zeros((n, 3))
    f[1] = [1e300, 1e300, 0.0]
    rec = Recording(np.arange(n) * 0.01, np.tile(r.q_nominal, (n, 1)), f, np.zeros((n, 3)), np.zeros((n, 2)),
                    r.right_hand_frame)
    out = replay_html(rec, r.model, None, tmp_path / "huge.html")
    (anim,) = [c for c in _commands(out.read_text()) if c["type"] == "set_animation"]
    clip = {a["path"]: a["clip"] for a in anim["animations"]}["/meshcat/markers/force"]
    lengths = [k["value"][1] for tr in clip["tracks"] if tr["name"] == ".scale" for k in tr["keys"]]
    assert max(lengths) == pytest.approx(MAX_ARROW_M)
