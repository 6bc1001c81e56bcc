"""What the studies share: output folders and the --resume checks."""

from __future__ import annotations

import json
from pathlib import Path

from ocp_preview.errors import InvalidInputError
from ocp_preview.io import checked_output_dir
from ocp_preview.models.body_reaction import BodyReaction


def prepare_out_dir(out: str | Path) -> Path:
    """The checked output folder (``ocp_preview.io.checked_output_dir``: not empty, not an existing
    file, not an input). Not created here: the writers create it with the first file, so a study
    refused before its first result leaves no empty folder behind."""
    return checked_output_dir(out)


def out_folder(text: str) -> Path:
    """argparse type of ``--out``: the folder checked as ``prepare_out_dir`` does, so that an
    empty name or an existing file is refused before any work, in one line naming ``--out``."""
    import argparse

    try:
        return checked_output_dir(text)
    except InvalidInputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def same_config(path: Path, config: dict) -> bool:
    """True if ``path`` holds exactly this JSON config (for --resume)."""
    if not path.is_file():
        return False
    try:
        return json.loads(path.read_text()) == json.loads(json.dumps(config))
    except (OSError, ValueError):
        return False


#: The robot the paper's experiment (docs/formulation.md section 9) was set up for: its numbers are scaled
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
def check_resumed_controller(path: Path, expected: str, recorded: str) -> None:
    """--resume: a run file must hold the run of the controller it is named after (the run file
    records its controller); another controller's run is refused in one line."""
    if recorded != expected:
        raise InvalidInputError(str(path), f"holds the run of controller {recorded!r}, not {expected!r}; "
                                "remove it or run without --resume")


#: Keys a filter file may carry besides the filter's own (``study walk`` writes them).
FILTER_FILE_EXTRAS = ("source", "identification_s")


def load_body_reaction(path: Path, option: str) -> BodyReaction:
    """A body-reaction filter from a JSON file (``BodyReaction.to_dict`` keys, and FILTER_FILE_EXTRAS);
    bad input is an InvalidInputError naming ``option``."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as err:
        raise InvalidInputError(option, f"cannot read {path} as JSON ({err.__class__.__name__})") from None
    if not isinstance(data, dict):
        raise InvalidInputError(option, f"{path}: expected an object, got {type(data).__name__}")
    try:
        return BodyReaction.from_dict({k: v for k, v in data.items() if k not in FILTER_FILE_EXTRAS})
    except InvalidInputError as err:
        raise InvalidInputError(option, f"{path}: {err}") from None
