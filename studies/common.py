"""What the studies share: output folders and the --resume config check."""

from __future__ import annotations

import json
from pathlib import Path


def prepare_out_dir(out: str | Path) -> Path:
    p = Path(out)
    p.mkdir(parents=True, exist_ok=True)
    return p


def same_config(path: Path, config: dict) -> bool:
    """True if ``path`` holds exactly this JSON config (for --resume)."""
    if not path.is_file():
        return False
    try:
        return json.loads(path.read_text()) == json.loads(json.dumps(config))
    except (OSError, json.JSONDecodeError):
        return False


#: The robot the paper's experiment (FORMULATION section 9) was set up for: its numbers are scaled
#: from this robot to the others.
PAPER_ROBOT = "icub"


def paper_scenario(robot: str, quick: bool = False):
    """The paper's experiment (``quick``: the short walk) on the registered ``robot``: feet, soles,
    CoM height and hand home from the robot; step length, hand path amplitude and force peaks
    scaled from the paper's robot by the rules of ``Scenario.for_robot`` (the identity on it)."""
    from ocp_preview.robots import load_robot
    from ocp_preview.scenario.scenario import Scenario

    return Scenario.for_robot(load_robot(robot).geometry, reference=load_robot(PAPER_ROBOT).geometry, quick=quick)


def add_robot_option(parser) -> None:
    """``--robot NAME`` (default icub), one of the registry's robots."""
    from ocp_preview.robots import DEFAULT_ROBOT, ROBOT_NAMES

    parser.add_argument("--robot", choices=ROBOT_NAMES, default=DEFAULT_ROBOT, help="robot (default %(default)s)")
