"""3D replay of a recorded whole-body run in meshcat, exported as one self-contained HTML file.

A recording (``Recording``, npz) holds, per recorded instant: time ``t_s`` (n,), the configuration
``q`` (n, nq) in Pinocchio order (free flyer first: x, y, z, quaternion x, y, z, w, then joints),
the hand force ``hand_force_n`` (n, 3, world frame), the CoM ``com_m`` (n, 3) and the ZMP
``zmp_m`` (n, 2), plus the hand frame's name. The DART loops' logs hold all but q: pass
``QRecorder(simulator)`` as their ``on_step`` hook and build
``Recording.from_log(log.as_arrays(), recorder.q, hand_frame)`` (standing loop), pass ``WalkRecorder`` as the
walking loop's ``on_update`` hook, or record sample by sample with
``Recorder.add(t, q, hand_force, com, zmp)``. ``Recording.load`` also reads a run log saved with
an added ``q`` array (keys ``t_s``, ``q``, ``hand_force``, ``com``, ``zmp_filtered``).

``replay_html`` draws the robot (the visual meshes of a Pinocchio ``GeometryModel``, loaded by
pinocchio's ``MeshcatVisualizer``; without one, a stick figure from the joint placements), the
hand force as an arrow at the hand (``FORCE_SCALE_M_PER_N`` m per N), the CoM (red sphere) and
its ground projection, and the ZMP (green disc), animates them with a meshcat ``Animation`` and
writes ``Visualizer.static_html()``. The meshcat visualizer runs on ``StaticSceneWindow``, an
in-process stand-in for meshcat's ZMQ server that keeps the scene tree the way the server does,
so no server process, port or browser is needed (headless). The HTML carries meshcat's viewer
script and every mesh inline: it opens offline.

Robot-agnostic: takes a Pinocchio model (and optionally its visual model) and a frame name.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from ocp_preview.errors import InvalidInputError
from ocp_preview.io import save_npz_atomic
from ocp_preview.problem.validation import as_array

#: Length of the force arrow per newton (m / N).
FORCE_SCALE_M_PER_N = 0.02
#: Aliases accepted when reading a run log saved by the DART loops (their field names).
_ALIASES = {"hand_force_n": ("hand_force",), "com_m": ("com",), "zmp_m": ("zmp_filtered", "zmp_raw")}


@dataclass(frozen=True)
class Recording:
    """A recorded run (SI units, world frame): t_s (n,), q (n, nq) Pinocchio order,
    hand_force_n (n, 3), com_m (n, 3), zmp_m (n, 2; NaN where undefined, i.e. no contact);
    hand_frame: the frame the force acts on ("" when the file does not say: the replay then takes
    the robot's, ``replay_html(..., hand_frame=...)``)."""

    t_s: np.ndarray
    q: np.ndarray
    hand_force_n: np.ndarray
    com_m: np.ndarray
    zmp_m: np.ndarray
    hand_frame: str = ""

    def __post_init__(self) -> None:
        try:
            q = np.asarray(self.q, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError("q", f"expected numbers of shape (n, nq): {exc}") from None
        if q.ndim != 2 or q.shape[0] < 1:
            raise InvalidInputError("q", f"expected shape (n, nq) with n >= 1, got {q.shape}")
        n = q.shape[0]
        object.__setattr__(self, "q", as_array("q", q, q.shape))
        for name, shape in (("t_s", (n,)), ("hand_force_n", (n, 3)), ("com_m", (n, 3))):
            object.__setattr__(self, name, as_array(name, getattr(self, name), shape))
        # the measured ZMP is undefined (NaN) without contact: kept as NaN, hidden in the replay
        try:
            zmp = np.array(self.zmp_m, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError("zmp_m", f"expected numbers of shape ({n}, 2): {exc}") from None
        known = as_array("zmp_m", np.where(np.isnan(zmp), 0.0, zmp), (n, 2))
        zmp = np.where(np.isnan(zmp), np.nan, known)
        zmp.setflags(write=False)
        object.__setattr__(self, "zmp_m", zmp)
        if n > 1 and np.any(np.diff(self.t_s) <= 0):
            raise InvalidInputError("t_s", "must be strictly increasing")

    def save(self, path: str | os.PathLike) -> None:
        """npz, atomically (temporary file, then rename)."""
        save_npz_atomic(path, {f.name: getattr(self, f.name) for f in fields(self)})

    @classmethod
    def load(cls, path: str | os.PathLike) -> Recording:
        """Read a recording, or a run log with the same content under the DART loops' names
        (``hand_force``, ``com``, ``zmp_filtered``); errors name the file and the missing key."""
        p = Path(path)
        if p.is_dir():
            raise InvalidInputError(str(p), "is a directory, expected a recorded run (.npz)")
        if not p.is_file():
            raise InvalidInputError(str(p), "recorded run not found")
        try:
            with np.load(p, allow_pickle=False) as d:
                data = {k: d[k] for k in d.files}
        except (OSError, ValueError) as exc:
            raise InvalidInputError(str(p), f"not a readable .npz recording ({exc})") from None
        kw: dict[str, Any] = {}
        for f in fields(cls):
            keys = (f.name, *_ALIASES.get(f.name, ()))
            key = next((k for k in keys if k in data), None)
            if key is None:
                if f.name == "hand_frame":
                    continue
                what = "the configurations q (n, nq) in Pinocchio order" if f.name == "q" else f.name
                raise InvalidInputError(f"{p}: {f.name}", f"missing from the recording: it must store {what}")
            kw[f.name] = str(data[key]) if f.name == "hand_frame" else data[key]
        return cls(**kw)

    @classmethod
    def from_log(cls, arrays: Any, q: np.ndarray, hand_frame: str) -> Recording:
        """A recording from a DART run log (an object or mapping with t_s, hand_force, com and
        zmp_filtered, e.g. ``StandingLog.as_arrays()``) and the q recorded alongside."""
        get = arrays.get if isinstance(arrays, dict) else (lambda k, default=None: getattr(arrays, k, default))
        zmp = get("zmp_filtered")
        return cls(np.asarray(get("t_s")), q, np.asarray(get("hand_force")), np.asarray(get("com")),
                   np.asarray(zmp if zmp is not None else get("zmp_raw")), hand_frame)

    def decimated(self, max_frames: int) -> Recording:
        """Every k-th sample so that at most ``max_frames`` remain (the last one kept)."""
        n = self.t_s.shape[0]
        if n <= max_frames:
            return self
        idx = np.unique(np.r_[np.arange(0, n, int(np.ceil(n / max_frames))), n - 1])
        return Recording(self.t_s[idx], self.q[idx], self.hand_force_n[idx], self.com_m[idx], self.zmp_m[idx],
                         self.hand_frame)


class Recorder:
    """Collects a run sample by sample (call ``add`` after each simulator step or every k-th)."""

    def __init__(self, hand_frame: str) -> None:
        self.hand_frame = hand_frame
        self._rows: list[tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def add(self, t_s: float, q: np.ndarray, hand_force_n: np.ndarray, com_m: np.ndarray, zmp_m: np.ndarray) -> None:
        self._rows.append((float(t_s), np.array(q, dtype=float), np.array(hand_force_n, dtype=float),
                           np.array(com_m, dtype=float), np.array(zmp_m, dtype=float)[:2]))

    def recording(self) -> Recording:
        if not self._rows:
            raise InvalidInputError("recorder", "nothing recorded")
        t, q, f, c, z = (np.array(col) for col in zip(*self._rows, strict=True))
        return Recording(t, q, f, c, z, self.hand_frame)


class QRecorder:
    """``on_step`` hook for the DART loops (``run_standing(..., on_step=QRecorder(sim))``): stores
    the simulator's q after each step, so that a run log (t_s, hand_force, com, zmp_filtered)
    plus ``recorder.q`` makes a ``Recording`` (``Recording.from_log``)."""

    def __init__(self, simulator: Any) -> None:
        self.simulator = simulator
        self._q: list[np.ndarray] = []

    def __call__(self, _k: int) -> None:
        self._q.append(np.array(self.simulator.state().q, dtype=float))

    @property
    def q(self) -> np.ndarray:
        return np.array(self._q)


class WalkRecorder:
    """``on_update`` hook for the walking loop (``run_walking(..., on_update=WalkRecorder(sim, model,
    force))``): at every preview update it stores t, q, the hand force ``force_n(t)`` (N) and the
    CoM (Pinocchio, at q); ``recording(log)`` adds the measured ZMP of the walk log (``t_s``,
    ``zmp_filtered``, sampled at the update times)."""

    def __init__(self, simulator: Any, model: Any, force_n: Any, hand_frame: str) -> None:
        self.simulator = simulator
        self.model = model
        self.data = model.createData()
        self.force_n = force_n
        self._rec = Recorder(hand_frame)

    def __call__(self, _k: int, _decision: Any = None) -> None:
        import pinocchio as pin

        s = self.simulator.state()
        com = pin.centerOfMass(self.model, self.data, s.q)
        self._rec.add(s.t_s, s.q, self.force_n(s.t_s), com, np.zeros(2))

    def recording(self, log: Any) -> Recording:
        r = self._rec.recording()
        t_log = np.asarray(log.t_s)
        idx = np.clip(np.searchsorted(t_log, r.t_s), 0, len(t_log) - 1)
        return Recording(r.t_s, r.q, r.hand_force_n, r.com_m, np.asarray(log.zmp_filtered)[idx], r.hand_frame)


class StaticSceneWindow:
    """In-process stand-in for meshcat's ZMQ server window: keeps the scene tree exactly as
    ``meshcat.servers.zmqserver`` does and renders it with ``get_scene()`` (what
    ``Visualizer.static_html()`` calls) into the same self-contained HTML."""

    def __init__(self) -> None:
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()

    def send(self, command: Any) -> None:
        import umsgpack
        from meshcat.servers.tree import SceneTree, find_node

        data = command.lower()
        path = [p for p in data["path"].split("/") if p]
        packed = umsgpack.packb(data)
        kind = data["type"]
        if kind == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree = SceneTree()
            return
        node = find_node(self.tree, path)
        if kind == "set_transform":
            node.transform = packed
        elif kind == "set_object":
            node.object = packed
            node.properties = []
        elif kind == "set_property":
            node.properties.append(packed)
        elif kind == "set_animation":
            node.animation = packed
        else:
            raise InvalidInputError("meshcat command", f"unsupported in a static scene: {kind!r}")

    def get_scene(self) -> str:
        from meshcat.servers.tree import walk
        from meshcat.servers.zmqserver import VIEWER_ROOT, create_command

        commands = []
        for node in walk(self.tree):
            if node.object is not None:
                commands.append(create_command(node.object))
            commands.extend(create_command(p) for p in node.properties)
            if node.transform is not None:
                commands.append(create_command(node.transform))
            if node.animation is not None:
                commands.append(create_command(node.animation))
        script = Path(VIEWER_ROOT, "main.min.js").read_text()
        return ("<!DOCTYPE html>\n<html>\n<head><meta charset=utf-8><title>ocp-preview replay</title></head>\n<body>\n"
                "<div id=\"meshcat-pane\"></div>\n<script>\n" + script + "\n</script>\n<script>\n"
                "var viewer = new MeshCat.Viewer(document.getElementById(\"meshcat-pane\"));\n"
                + "".join(commands) + "\n</script>\n<style>body {margin: 0;} #meshcat-pane {width: 100vw; "
                "height: 100vh; overflow: hidden;}</style>\n</body>\n</html>\n")

    # meshcat's Visualizer calls these on a real window; a static scene has nothing to do
    def open(self) -> StaticSceneWindow:
        return self

    def close(self) -> None:
        pass


def load_urdf_models(urdf: str | os.PathLike, package_dirs: list[str], visuals: bool = True) -> tuple[Any, Any]:
    """(pinocchio Model with a free flyer, visual GeometryModel or None) of a URDF file."""
    import pinocchio as pin

    p = Path(urdf)
    if not p.is_file():
        raise InvalidInputError(str(p), "URDF file not found")
    try:
        if not visuals:
            return pin.buildModelFromUrdf(str(p), pin.JointModelFreeFlyer()), None
        model, _collision, visual = pin.buildModelsFromUrdf(str(p), package_dirs, pin.JointModelFreeFlyer())
    except (RuntimeError, ValueError, OSError) as exc:
        raise InvalidInputError(str(p), f"cannot build the robot model: {' '.join(str(exc).split())}") from None
    return model, visual


def _arrow_pose(origin: np.ndarray, vector: np.ndarray, scale: float) -> tuple[np.ndarray, list[float]]:
    """(rigid transform, scale) taking a unit-height cylinder along +y (meshcat's axis), centred
    at its origin, to a shaft from ``origin`` along ``vector`` of length scale |vector|.

    meshcat animations carry position and quaternion only, so the length is a separate ``scale``
    property track (a zero-length arrow is shrunk to nothing).
    """
    length = scale * float(np.linalg.norm(vector))
    t = np.eye(4)
    t[:3, 3] = origin
    if length < 1e-9:
        return t, [1e-6, 1e-6, 1e-6]
    y = np.asarray(vector, dtype=float) / np.linalg.norm(vector)
    helper = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = np.cross(y, helper)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    t[:3, 0], t[:3, 1], t[:3, 2] = x, y, z
    t[:3, 3] = origin + 0.5 * length * y
    return t, [1.0, length, 1.0]


def _translation(p: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = p
    return t


def replay_html(recording: Recording, model: Any, visual_model: Any | None, path: str | os.PathLike, *,
                max_frames: int = 400, title: str = "", hand_frame: str | None = None) -> Path:
    """Write the animated replay of ``recording`` as one self-contained HTML file (atomically).

    model: pinocchio.Model of the recorded robot (q in its order); visual_model: its visual
    pinocchio.GeometryModel (None: stick figure). ``max_frames`` caps the animation length
    (the recording is decimated evenly); playback runs at real time. ``hand_frame``: the frame
    the force acts on when the recording does not name one.
    """
    import meshcat
    import meshcat.geometry as mg
    import pinocchio as pin
    from meshcat.animation import Animation

    if recording.q.shape[1] != model.nq:
        raise InvalidInputError("q", f"recording has nq = {recording.q.shape[1]}, the model has nq = {model.nq}")
    frame = recording.hand_frame or hand_frame or ""
    if not model.existFrame(frame):
        raise InvalidInputError("hand_frame", f"the model has no frame {frame!r}")
    rec = recording.decimated(max_frames)
    vis = meshcat.Visualizer(window=StaticSceneWindow())
    data = model.createData()
    hand_id = model.getFrameId(frame)

    robot_nodes: list[tuple[str, Any]] = []  # (meshcat path, () -> transform or (transform, scale))
    if visual_model is not None:
        from pinocchio.visualize import MeshcatVisualizer

        viz = MeshcatVisualizer(model, pin.GeometryModel(), visual_model)
        viz.initViewer(viewer=vis)
        viz.loadViewerModel(rootNodeName="robot")
        vdata = viz.visual_data
        for i, geom in enumerate(visual_model.geometryObjects):
            robot_nodes.append((viz.getViewerNodeName(geom, pin.GeometryType.VISUAL),
                                lambda i=i: vdata.oMg[i].homogeneous))

        def update(q: np.ndarray) -> None:
            pin.forwardKinematics(model, data, q)
            pin.updateFramePlacements(model, data)
            pin.updateGeometryPlacements(model, data, visual_model, vdata)
    else:
        bone = mg.MeshLambertMaterial(color=0x4A6FA5)
        for j in range(1, model.njoints):
            vis["robot"][f"joint_{j}"].set_object(mg.Sphere(0.012), bone)
            robot_nodes.append((f"robot/joint_{j}", lambda j=j: data.oMi[j].homogeneous))
            parent = model.parents[j]
            if parent > 0:
                vis["robot"][f"bone_{j}"].set_object(mg.Cylinder(1.0, 0.006), bone)
                robot_nodes.append((f"robot/bone_{j}", lambda j=j, parent=parent: _arrow_pose(
                    data.oMi[parent].translation, data.oMi[j].translation - data.oMi[parent].translation, 1.0)))

        def update(q: np.ndarray) -> None:
            pin.forwardKinematics(model, data, q)
            pin.updateFramePlacements(model, data)

    vis["markers/com"].set_object(mg.Sphere(0.02), mg.MeshLambertMaterial(color=0xD62728))
    vis["markers/com_ground"].set_object(mg.Sphere(0.008), mg.MeshLambertMaterial(color=0xD62728, opacity=0.5))
    vis["markers/zmp"].set_object(mg.Cylinder(0.002, 0.015), mg.MeshLambertMaterial(color=0x2CA02C))
    vis["markers/force"].set_object(mg.Cylinder(1.0, 0.006), mg.MeshLambertMaterial(color=0xFF7F0E))
    vis["markers/force_tip"].set_object(mg.Sphere(0.012), mg.MeshLambertMaterial(color=0xFF7F0E))
    # the ZMP disc: meshcat cylinders run along y; turn it to lie on the ground
    flat = np.eye(4)
    flat[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

    fps = max(1, int(round((rec.t_s.shape[0] - 1) / max(rec.t_s[-1] - rec.t_s[0], 1e-9)))) if rec.t_s.size > 1 else 30
    anim = Animation(default_framerate=fps)
    for k in range(rec.t_s.shape[0]):
        update(rec.q[k])
        hand = data.oMf[hand_id].translation.copy()
        f = rec.hand_force_n[k]
        with anim.at_frame(vis, k) as frame:
            for node, placement in robot_nodes:
                pose = placement()
                if isinstance(pose, tuple):
                    frame[node].set_transform(pose[0])
                    frame[node].set_property("scale", "vector3", pose[1])
                else:
                    frame[node].set_transform(pose)
            frame["markers/com"].set_transform(_translation(rec.com_m[k]))
            frame["markers/com_ground"].set_transform(_translation(np.r_[rec.com_m[k, :2], 0.0]))
            zmp_known = bool(np.all(np.isfinite(rec.zmp_m[k])))
            frame["markers/zmp"].set_transform(_translation(np.r_[np.nan_to_num(rec.zmp_m[k]), 0.001]) @ flat)
            frame["markers/zmp"].set_property("scale", "vector3", [1.0] * 3 if zmp_known else [1e-6] * 3)
            shaft, length = _arrow_pose(hand, f, FORCE_SCALE_M_PER_N)
            frame["markers/force"].set_transform(shaft)
            frame["markers/force"].set_property("scale", "vector3", length)
            frame["markers/force_tip"].set_transform(_translation(hand + FORCE_SCALE_M_PER_N * f))
            frame["markers/force_tip"].set_property("scale", "vector3", [1.0] * 3 if length[1] > 1e-6 else [1e-6] * 3)
    vis.set_animation(anim, play=True, repetitions=1)
    html = vis.static_html()
    if title:
        html = html.replace("<title>ocp-preview replay</title>", f"<title>{title}</title>", 1)
    out = Path(path)
    if out.is_dir():
        raise InvalidInputError(str(out), "output path is a directory, expected a file name")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        tmp.write_text(html)
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out
