"""Open a replay HTML in headless Chromium and read the rendered scene back (tests only).

``probe(html)`` appends a script to a copy of the page that, after the scene commands, reports
the world transform (three.js, y-up) of every node under ``/meshcat/robot``, the camera, and the
extent of the robot's vertices in normalised device coordinates (``view``, [-1, 1] on screen); Chromium's ``--dump-dom``
returns it. ``screenshot(html, png)`` takes a picture. Both need ``chromium`` on the PATH.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

#: meshcat's scene root turns its z-up world into three.js's y-up: p_three = THREE_FROM_MESHCAT p.
THREE_FROM_MESHCAT = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])

_PROBE = """
<script>
(function () {  // synchronous: the scene commands above have run; no timer, no virtual time
  viewer.scene.updateMatrixWorld(true);
  var out = {nodes: {}, boxes: {}};
  var T = MeshCat.THREE;
  var robot = viewer.scene_tree.find(["meshcat", "robot"]);
  function walk(node, path) {
    for (var k in node.children) {
      var o = node.children[k].object;
      out.nodes[path + "/" + k] = Array.from(o.matrixWorld.elements);
      var b = new T.Box3().setFromObject(o);
      out.boxes[path + "/" + k] = [b.min.toArray(), b.max.toArray()];
      walk(node.children[k], path + "/" + k);
    }
  }
  walk(robot, "/meshcat/robot");
  var cam = viewer.camera;
  cam.updateMatrixWorld(true);
  out.camera = Array.from(cam.matrixWorld.elements);
  out.target = viewer.controls.target.toArray();
  var box = new T.Box3().setFromObject(robot.object);
  var ndc = [];
  for (var i = 0; i < 8; i++) {
    var v = new T.Vector3(i & 1 ? box.max.x : box.min.x, i & 2 ? box.max.y : box.min.y,
                          i & 4 ? box.max.z : box.min.z);
    ndc.push(v.project(cam).toArray());
  }
  out.box = [box.min.toArray(), box.max.toArray()];
  var lo = [Infinity, Infinity], hi = [-Infinity, -Infinity], v = new T.Vector3();
  robot.object.traverse(function (o) {  // every drawn vertex of the robot, in the camera's view
    if (!o.isMesh) return;
    var pos = o.geometry.attributes.position;
    for (var i = 0; i < pos.count; i++) {
      v.fromBufferAttribute(pos, i).applyMatrix4(o.matrixWorld).project(cam);
      lo = [Math.min(lo[0], v.x), Math.min(lo[1], v.y)];
      hi = [Math.max(hi[0], v.x), Math.max(hi[1], v.y)];
    }
  });
  out.view = [lo, hi];
  out.ndc = ndc;
  var pre = document.createElement("pre");
  pre.id = "probe";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
})();
</script>
"""


def chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _run(args: list[str], page: Path, timeout_s: float = 120.0, attempts: int = 3) -> str:
    """Chromium once per attempt (a fresh profile each; headless Chromium on a loaded machine
    now and then never exits: such an attempt is killed and retried)."""
    for attempt in range(attempts):
        with tempfile.TemporaryDirectory() as profile:
            cmd = [chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                   "--disable-component-update", "--no-first-run", f"--user-data-dir={profile}",
                   "--window-size=900,700", *args, page.as_uri()]
            try:
                return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s).stdout
            except subprocess.TimeoutExpired:
                if attempt == attempts - 1:
                    raise
    return ""


def probe(html: Path) -> dict:
    """The rendered scene of a replay page (see the module docstring)."""
    with tempfile.TemporaryDirectory() as tmp:
        page = Path(tmp) / "probe.html"
        page.write_text(html.read_text().replace("</body>", _PROBE + "</body>", 1))
        dom = _run(["--dump-dom"], page)
    m = re.search(r'<pre id="probe">(.*?)</pre>', dom, re.S)
    assert m, "the probe did not report (viewer not drawn?)"
    text = m.group(1).replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&").replace("&quot;", '"')
    return json.loads(text)


def screenshot(html: Path, png: Path) -> Path:
    _run([f"--screenshot={png}"], html)
    return png


def world_pose(matrix_elements: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """(rotation, translation) in meshcat's z-up world of a three.js matrixWorld (column-major)."""
    m = np.array(matrix_elements, dtype=float).reshape(4, 4).T
    return THREE_FROM_MESHCAT.T @ m[:3, :3], THREE_FROM_MESHCAT.T @ m[:3, 3]
