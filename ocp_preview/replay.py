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
from ocp_preview.io import load_npz, save_npz_atomic, write_text_atomic
from ocp_preview.validation import as_array

#: Length of the force arrow per newton (m / N).
FORCE_SCALE_M_PER_N = 0.02
#: Longest force arrow drawn (m): larger forces keep their direction, the arrow is capped.
MAX_ARROW_M = 2.0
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
        data = load_npz(p, "recorded run")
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
        """Every k-th sample so that at most ``max_frames`` (>= 1) remain (the last one kept)."""
        if isinstance(max_frames, bool) or not isinstance(max_frames, (int, np.integer)) or max_frames < 1:
            raise InvalidInputError("max_frames", f"expected an integer >= 1, got {max_frames!r}")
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
        #: where the camera looks (meshcat's z-up world, m); None: meshcat's default (the origin)
        self.camera_target: np.ndarray | None = None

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
        """The HTML page. Commands run synchronously and in order (``ocpCommand``): meshcat's own
        static page wraps each in an asynchronous ``fetch`` whose completion order is arbitrary,
        so a static transform could land after the animation it should precede."""
        import base64

        from meshcat.servers.tree import walk
        from meshcat.servers.zmqserver import VIEWER_ROOT

        def create_command(packed: bytes) -> str:
            return f'ocpCommand("{base64.b64encode(packed).decode()}");\n'

        commands, animations = [], []
        for node in walk(self.tree):
            if node.object is not None:
                commands.append(create_command(node.object))
            commands.extend(create_command(p) for p in node.properties)
            if node.transform is not None:
                commands.append(create_command(node.transform))
            if node.animation is not None:
                animations.append(create_command(node.animation))
        # animations last, as a live viewer receives them: the animation (stored at the root, which
        # the walk visits first) must bind after every object and static transform it animates; the
        # static transforms sent after it would otherwise override its first frame
        commands.extend(animations)
        if self.camera_target is not None:  # this meshcat has no command for the orbit target
            x, y, z = (float(v) for v in self.camera_target)
            commands.append(f"\nviewer.controls.target.set({x!r}, {z!r}, {-y!r});\nviewer.controls.update();\n")
        script = Path(VIEWER_ROOT, "main.min.js").read_text()
        return ("<!DOCTYPE html>\n<html>\n<head><meta charset=utf-8><title>ocp-preview replay</title></head>\n<body>\n"
                "<div id=\"meshcat-pane\"></div>\n<script>\n" + script + "\n</script>\n<script>\n"
                "var viewer = new MeshCat.Viewer(document.getElementById(\"meshcat-pane\"));\n"
                "function ocpCommand(b64) {\n  var s = atob(b64), a = new Uint8Array(s.length);\n"
                "  for (var i = 0; i < s.length; i++) a[i] = s.charCodeAt(i);\n"
                "  viewer.handle_command_bytearray(a);\n}\n"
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


def collada_up_axis(path: str | os.PathLike) -> np.ndarray:
    """Rotation (3 x 3) from a mesh file's own axes to a z-up mesh frame.

    A Collada file declares its up axis (``<asset><up_axis>``, default ``Y_UP``): its vertices are
    meant to be turned so that axis points up. URDF visual origins place z-up mesh frames;
    meshcat's loader (three.js, y-up) and Pinocchio's geometry (coal) read the raw vertices and
    ignore the declaration, so a ``Y_UP`` file (the iCub's meshes) would be drawn turned by a
    quarter turn about x (the legs along the ground, the head above the torso). Other formats
    (STL, OBJ) have no up axis: identity.
    """
    import re

    p = Path(path)
    if p.suffix.lower() != ".dae":
        return np.eye(3)
    try:
        head = p.read_text(errors="replace")[:20000]
    except OSError:
        return np.eye(3)
    m = re.search(r"<up_axis>\s*([XYZ])_UP\s*</up_axis>", head)
    axis = m.group(1) if m else "Y"  # the Collada default
    if axis == "Y":  # y up -> z up: a quarter turn about x
        return np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    if axis == "X":  # x up -> z up: a quarter turn about y
        return np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    return np.eye(3)


def _diffuse_rgb(path: str | os.PathLike) -> tuple[float, float, float] | None:
    """The first diffuse colour of a Collada file's effects (0..1), or None."""
    import re

    try:
        text = Path(path).read_text(errors="replace")
    except OSError:
        return None
    m = re.search(r"<diffuse>\s*<color[^>]*>\s*([0-9.eE+-]+)\s+([0-9.eE+-]+)\s+([0-9.eE+-]+)", text)
    return (float(m.group(1)), float(m.group(2)), float(m.group(3))) if m else None


def _pinocchio_mesh(geom: Any) -> tuple[Any, Any] | None:
    """(meshcat geometry, material) of a visual geometry loaded as a triangle mesh by Pinocchio
    (coal BVH: its vertices in the mesh file's axes and its triangles), or None otherwise.

    The replay draws Pinocchio's own triangles rather than letting meshcat's Collada loader
    re-read the file: that loader drops some of the iCub's materials (the thighs, shanks, feet
    and arms were not drawn at all) and one mesh (the chest) entirely.
    """
    import meshcat.geometry as mg

    bvh = geom.geometry
    if not (hasattr(bvh, "num_tris") and hasattr(bvh, "tri_indices") and bvh.num_tris > 0):
        return None
    vertices = np.asarray(bvh.vertices(), dtype=float)
    faces = np.array([[bvh.tri_indices(i)[k] for k in range(3)] for i in range(bvh.num_tris)], dtype=np.uint32)
    rgba = np.asarray(geom.meshColor, dtype=float)
    rgb = _diffuse_rgb(geom.meshPath) if geom.meshPath else None
    if rgb is None:
        rgb = tuple(rgba[:3]) if np.any(rgba[:3] > 0) else (0.6, 0.6, 0.65)
    color = int(255 * rgb[0]) * 65536 + int(255 * rgb[1]) * 256 + int(255 * rgb[2])
    material = mg.MeshPhongMaterial(color=color, side=2)  # double-sided: open meshes stay visible
    return mg.TriangularMeshGeometry(vertices, faces), material


def _arrow_pose(origin: np.ndarray, vector: np.ndarray, scale: float) -> tuple[np.ndarray, list[float]]:
    """(rigid transform, scale) taking a unit-height cylinder along +y (meshcat's axis), centred
    at its origin, to a shaft from ``origin`` along ``vector`` of length scale |vector|.

    meshcat animations carry position and quaternion only, so the length is a separate ``scale``
    property track (a zero-length arrow is shrunk to nothing). The length is capped at
    ``MAX_ARROW_M``; the direction is computed without overflow (any finite vector).
    """
    v = np.asarray(vector, dtype=float)
    big = float(np.max(np.abs(v))) if v.size else 0.0
    t = np.eye(4)
    t[:3, 3] = origin
    if not big > 0.0:
        return t, [1e-6, 1e-6, 1e-6]
    y = v / big
    norm = float(np.linalg.norm(y))
    y /= norm
    length = min(MAX_ARROW_M, scale * big * norm)
    if length < 1e-9:
        return t, [1e-6, 1e-6, 1e-6]
    helper = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = np.cross(y, helper)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    t[:3, 0], t[:3, 1], t[:3, 2] = x, y, z
    t[:3, 3] = origin + 0.5 * length * y
    return t, [1.0, length, 1.0]


def _frame_camera(vis: Any, low: np.ndarray, high: np.ndarray) -> None:
    """Aim meshcat's camera at the box the robot's joints sweep (world frame, m), from the front
    right and slightly above, far enough to see all of it (vertical field of view 75 deg).

    meshcat's camera node ``/Cameras/default/rotated`` is three.js's y-up world (the scene root
    turns meshcat's z-up world into it): a world point (x, y, z) is (x, z, -y) there, for the
    camera position as for the orbit target (``StaticSceneWindow.camera_target``)."""
    low = np.asarray(low, dtype=float)
    high = np.asarray(high, dtype=float)
    low[2] = min(low[2], 0.0)  # the feet and the ground
    centre = 0.5 * (low + high)
    radius = 0.5 * float(np.linalg.norm(high - low))
    distance = max(1.0, 1.25 * radius / np.tan(np.radians(75.0) / 2.0))
    view = np.array([0.75, -0.6, 0.28])
    offset = distance * view / np.linalg.norm(view)
    eye = centre + offset
    vis["/Cameras/default/rotated/<object>"].set_property("position", [eye[0], eye[2], -eye[1]])
    vis.window.camera_target = centre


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

    # (meshcat path, () -> transform or (transform, scale)); meshes: their constant meshScale
    robot_nodes: list[tuple[str, Any]] = []
    mesh_scale: dict[str, np.ndarray] = {}
    if visual_model is not None:
        from pinocchio.visualize import MeshcatVisualizer

        viz = MeshcatVisualizer(model, pin.GeometryModel(), visual_model)
        viz.initViewer(viewer=vis)
        viz.loadViewerModel(rootNodeName="robot")
        vdata = viz.visual_data
        for i, geom in enumerate(visual_model.geometryObjects):
            # oMg = oMi(parent joint) * geometry placement (the placement is relative to the
            # joint, not to the frame: pin.updateGeometryPlacements composes it), then the mesh
            # file's own up axis (collada_up_axis), which meshcat's loader ignores
            name = viz.getViewerNodeName(geom, pin.GeometryType.VISUAL)
            up = np.eye(4)
            up[:3, :3] = collada_up_axis(geom.meshPath) if geom.meshPath else np.eye(3)
            robot_nodes.append((name, lambda i=i, up=up: vdata.oMg[i].homogeneous @ up))
            mesh = _pinocchio_mesh(geom)
            if mesh is not None:
                vis[name].set_object(*mesh)
            mesh_scale[name] = np.asarray(geom.meshScale, dtype=float).copy()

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

    def poses(k: int) -> list[tuple[str, np.ndarray, list[float] | None]]:
        """(node, rigid transform, scale track or None) of every animated node at frame k."""
        update(rec.q[k])
        out: list[tuple[str, np.ndarray, list[float] | None]] = []
        for node, placement in robot_nodes:
            pose = placement()
            out.append((node, pose[0], list(pose[1])) if isinstance(pose, tuple) else (node, pose, None))
        hand = data.oMf[hand_id].translation.copy()
        zmp_known = bool(np.all(np.isfinite(rec.zmp_m[k])))
        shaft, length = _arrow_pose(hand, rec.hand_force_n[k], FORCE_SCALE_M_PER_N)
        out += [
            ("markers/com", _translation(rec.com_m[k]), None),
            ("markers/com_ground", _translation(np.r_[rec.com_m[k, :2], 0.0]), None),
            ("markers/zmp", _translation(np.r_[np.nan_to_num(rec.zmp_m[k]), 0.001]) @ flat,
             [1.0] * 3 if zmp_known else [1e-6] * 3),
            ("markers/force", shaft, length),
            ("markers/force_tip", shaft @ _translation([0.0, 0.5 * length[1], 0.0]),
             [1.0] * 3 if length[1] > 1e-6 else [1e-6] * 3),
        ]
        return out

    # the static scene is the first frame (what a viewer shows before, or without, the animation);
    # a static transform carries the scale (meshScale of a mesh), which animation tracks keep
    for node, pose, scale in poses(0):
        s = mesh_scale.get(node) if scale is None else np.asarray(scale, dtype=float)
        vis[node].set_transform(pose if s is None else pose @ np.diag(np.r_[s, 1.0]))
    fps = max(1, int(round((rec.t_s.shape[0] - 1) / max(rec.t_s[-1] - rec.t_s[0], 1e-9)))) if rec.t_s.size > 1 else 30
    anim = Animation(default_framerate=fps)
    lows, highs = [], []
    for k in range(rec.t_s.shape[0]):
        frame_poses = poses(k)
        joints = np.array([data.oMi[j].translation for j in range(1, model.njoints)])
        lows.append(joints.min(axis=0))
        highs.append(joints.max(axis=0))
        with anim.at_frame(vis, k) as frame:
            for node, pose, scale in frame_poses:
                frame[node].set_transform(pose)
                if scale is not None:
                    frame[node].set_property("scale", "vector3", scale)
    _frame_camera(vis, np.min(lows, axis=0), np.max(highs, axis=0))
    vis.set_animation(anim, play=True, repetitions=1)
    html = vis.static_html()
    if title:
        html = html.replace("<title>ocp-preview replay</title>", f"<title>{title}</title>", 1)
    return write_text_atomic(path, html)
