"""iCub-specific configuration of the robot-agnostic whole-body QP."""

from __future__ import annotations

from ocp_preview.wbc.qp import WbcRobotConfig
from robots.icub.model import IcubRobot

#: Frames whose world orientation the QP holds (pelvis and chest, SIM_NOTES.md).
TRUNK_FRAMES = ("root_link", "chest")


def icub_wbc_config(robot: IcubRobot) -> WbcRobotConfig:
    """QP description of the iCub: right hand, 4 sole corners per foot, trunk, nominal posture."""
    return WbcRobotConfig(
        hand_frame=robot.right_hand_frame,
        contact_points={robot.right_sole_frame: robot.sole_corners_local,
                        robot.left_sole_frame: robot.sole_corners_local},
        trunk_frames=TRUNK_FRAMES,
        q_posture=robot.q_nominal,
        torque_limits_nm=robot.torque_limits_nm,
    )
