"""The iCub of example-robot-data: sanitised model, frames, contacts, posture, QP configuration."""

from ocp_preview.robots.icub.model import IcubRobot, load_icub
from ocp_preview.wbc.operational_space import ReducedRobotTerms, reduced_terms


def icub_reduced_terms() -> ReducedRobotTerms:
    """Me, G of the iCub right hand at the nominal posture (Pinocchio, fixed-base reduction)."""
    robot = load_icub()
    return reduced_terms(robot.model, robot.q_nominal, robot.right_hand_frame)


__all__ = ["IcubRobot", "icub_reduced_terms", "load_icub"]
