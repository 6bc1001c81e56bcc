"""The whole-body QP of the two modes of the DART studies (docs/whole_body.md, consistency).

- ``paper``: the walking loop's QP (whole-body CoM task 100/20 weight 100, hand weight 10).
- ``consistent``: the CoM task tracks the CoM of the body without the manipulating arm
  (:mod:`ocp_preview.wbc.partial_com`, stiffer 400/40), the hand task realises the impedance
  closely (weight 1000) and the arm's redundant direction is held in the null space of the hand
  task (400/40, weight 10, :mod:`ocp_preview.wbc.null_space`).

Robot-agnostic: the arm is named by its joints (``Robot.arm_joints``, shoulder first: the root of
the excluded subtree).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from ocp_preview.errors import InvalidInputError
from ocp_preview.runs.walking import WalkingParams
from ocp_preview.wbc.qp import WbcParams
from ocp_preview.wbc.tasks import TaskGains

MODES = ("paper", "consistent")


def qp_params(mode: str, arm_joints: Sequence[str]) -> WbcParams:
    """Whole-body QP parameters of ``mode`` (module docstring) for the arm ``arm_joints``."""
    if mode not in MODES:
        raise InvalidInputError("mode", f"expected one of {MODES}, got {mode!r}")
    paper = WalkingParams().wbc
    if mode == "paper":
        return paper
    if not arm_joints:
        raise InvalidInputError("arm_joints", "expected at least one joint")
    return replace(paper, com=TaskGains(400.0, 40.0, 100.0), hand_weight=1000.0,
                   com_exclude_joint=arm_joints[0], null_space_joints=tuple(arm_joints),
                   null_space_posture=TaskGains(400.0, 40.0, 10.0))
