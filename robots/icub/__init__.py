"""The iCub of example-robot-data: sanitised model, frames, contacts, posture, QP configuration."""

from ocp_preview.robots.icub.model import load_icub

load = load_icub

__all__ = ["load", "load_icub"]
