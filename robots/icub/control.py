"""iCub-specific configuration of the robot-agnostic whole-body QP."""

from __future__ import annotations

from ocp_preview.wbc.tasks import TaskGains

#: Frames whose world orientation the QP holds (pelvis and chest, docs/whole_body.md).
TRUNK_FRAMES = ("root_link", "chest")

#: Stiffer posture on the wrists: the hand frame origin is the wrist centre, so the hand task does
#: not see the wrist joints (measured: docs/whole_body.md section 13, row 1).
WRIST_POSTURE = TaskGains(stiffness=1000.0, damping=63.0, weight=1.0)
WRIST_JOINTS = tuple(f"{side}_wrist_{j}" for side in "rl" for j in ("prosup", "pitch", "yaw"))


def icub_wbc_config(robot):
    """The iCub's whole-body QP description: ``robot.wbc`` of :func:`~ocp_preview.robots.icub.load_icub`
    (kept for callers written before the Robot carried it)."""
    return robot.wbc
