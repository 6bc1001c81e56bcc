"""iCub-specific configuration of the robot-agnostic whole-body QP."""

from __future__ import annotations

from ocp_preview.wbc.tasks import TaskGains

#: Frames whose world orientation the QP holds (pelvis and chest, docs/whole_body.md).
TRUNK_FRAMES = ("root_link", "chest")

#: Stiffer posture on the wrists. The iCub hand frame origin is the wrist centre, so the hand
#: task does not see the three wrist joints; with the default posture gains (20 s^-2, weight
#: 0.05) the light wrist swung 1.7 rad past its pitch limit under the default 5 N push
#: (DART limits not enforced). Holding the hand orientation instead made it worse (the wrist
#: counter-rotates the forearm's motion: 0.8 rad past the limit, larger hand error). With these
#: gains no joint leaves its limits in the default 6 s run (400 s^-2 still gave 0.05 rad).
WRIST_POSTURE = TaskGains(stiffness=1000.0, damping=63.0, weight=1.0)
WRIST_JOINTS = tuple(f"{side}_wrist_{j}" for side in "rl" for j in ("prosup", "pitch", "yaw"))


def icub_wbc_config(robot):
    """The iCub's whole-body QP description: ``robot.wbc`` of :func:`~ocp_preview.robots.icub.load_icub`
    (kept for callers written before the Robot carried it)."""
    return robot.wbc
