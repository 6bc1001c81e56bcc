"""What the studies share: the robot's reduced terms, output folders, progress bars."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True)
class ReducedRobotTerms:
    """Robot data the reduced models need: mass (kg), hand Me (kg) and G = Jd J+ (1/s) at the
    nominal standing posture (at rest, so G = 0), nominal CoM (m) and hand position (m)."""

    mass_kg: float
    me_kg: np.ndarray
    g_s1: np.ndarray
    com_m: np.ndarray
    hand_m: np.ndarray


def icub_reduced_terms() -> ReducedRobotTerms:
    """Me, G of the iCub right hand at the nominal posture (Pinocchio, fixed-base reduction)."""
    import pinocchio as pin

    from ocp_preview.wbc.operational_space import hand_operational_space
    from robots.icub import load_icub

    robot = load_icub()
    data = robot.model.createData()
    v0 = np.zeros(robot.model.nv)
    h = hand_operational_space(robot.model, data, robot.q_nominal, v0, robot.right_hand_frame)
    com = pin.centerOfMass(robot.model, data, robot.q_nominal).copy()
    return ReducedRobotTerms(robot.mass_kg, h.Me.copy(), h.G.copy(), com, h.position.copy())


def json_safe(obj: Any) -> Any:
    """A copy of a results tree where non-finite floats become None (strict JSON)."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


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
