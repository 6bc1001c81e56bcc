"""Robot registry: name -> loader. A robot is one folder here whose package has ``load() -> Robot``
(:class:`ocp_preview.robot.Robot`) plus one line in ``ROBOTS``.

    from ocp_preview.robots import load_robot
    robot = load_robot("icub")
"""

from __future__ import annotations

import functools
import importlib
import importlib.metadata
from pathlib import Path

from ocp_preview.errors import InvalidInputError
from ocp_preview.robot import Robot

#: Registered robots: name -> module with ``load() -> Robot``.
ROBOTS = {
    "icub": "ocp_preview.robots.icub",
    "talos": "ocp_preview.robots.talos",
}
ROBOT_NAMES = tuple(ROBOTS)
DEFAULT_ROBOT = "icub"


@functools.cache
def load_robot(name: str = DEFAULT_ROBOT) -> Robot:
    """The registered robot ``name`` (built once per process; the Robot is frozen)."""
    if name not in ROBOTS:
        raise InvalidInputError("--robot", f"unknown robot {name!r} (expected one of {', '.join(ROBOT_NAMES)})")
    return importlib.import_module(ROBOTS[name]).load()


def example_robot_data_dir() -> Path:
    """Share directory of the installed example-robot-data (the ``package://example-robot-data`` root),
    located through the distribution's file list (no hard-coded site-packages path)."""
    dist = importlib.metadata.distribution("example-robot-data")
    path = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data")))
    if not (path / "robots").is_dir():
        raise FileNotFoundError(f"example-robot-data robots directory not found under {path}")
    return path
