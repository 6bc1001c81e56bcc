"""iCub from example-robot-data: one sanitised URDF for Pinocchio and DART, frames, posture."""

from robots.icub.model import IcubRobot, load_icub

__all__ = ["IcubRobot", "load_icub"]
