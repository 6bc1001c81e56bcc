"""Scenario: footsteps -> ZMP reference, hand path and the known hand force."""

from ocp_preview.scenario.scenario import (
    ForceEvent,
    Scenario,
    feet_in_contact,
    footsteps,
    hand_force,
    hand_reference,
    support_margin,
    support_polygon,
    support_y_limits,
    zmp_reference,
)

__all__ = [
    "ForceEvent", "Scenario", "feet_in_contact", "footsteps", "hand_force", "hand_reference",
    "support_margin", "support_polygon", "support_y_limits", "zmp_reference",
]
