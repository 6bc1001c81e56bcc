"""The two modes of the DART studies (docs/whole_body.md, consistency; docs/formulation.md section 10).

- ``paper``: the walking loop's QP (whole-body CoM task 100/20 weight 100, hand weight 10), the
  controllers as the paper has them (C3, C4: Eq. 1 with Fec = F - Me edd, fixed-base Me).
- ``consistent``: the CoM task tracks the CoM of the body without the manipulating arm
  (:mod:`ocp_preview.wbc.partial_com`, stiffer 400/40), the hand task realises the impedance
  closely (weight 1000) and the arm's redundant direction is held in the null space of the hand
  task (400/40, weight 10, :mod:`ocp_preview.wbc.null_space`); C3 and C4 preview with the
  rigid-arm balance model (arm terms at the nominal posture) and the contact-constrained hand
  mass. C1 and C2 keep their models (Fec = 0, Fec = F at the CoM): they do not model the hand.

The consistent mode's balance model of C3 and C4 (``balance_model``): ``rigid-arm`` (the
default, docs/formulation.md section 10), ``body-reaction`` (section 11: the rigid-arm model
plus the body-reaction filter, identified once per run from the linear closed loop of the
consistent QP on the standing robot, :func:`ocp_preview.sim.body_reaction_id.identify_body_reaction`)
or ``body-reaction-walking`` (the same model, the filter identified on the rigid walking loop of
the consistent QP, :func:`ocp_preview.studies.consistency_walking.walking_body_reaction`, which
needs DART walks: the caller identifies it and passes it to :func:`mode_settings`).

Robot-agnostic: the arm is named by its joints (``Robot.arm_joints``, shoulder first: the root of
the excluded subtree).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from ocp_preview.control.controllers import ControllerConfig, controller
from ocp_preview.control.preview import PreviewSettings
from ocp_preview.errors import InvalidInputError
from ocp_preview.models.arm_balance import RigidArm, rigid_arm_from_terms
from ocp_preview.models.arm_zmp import arm_momentum_terms
from ocp_preview.models.body_reaction import BodyReaction
from ocp_preview.models.hand import FecMode
from ocp_preview.robot import Robot
from ocp_preview.runs.walking import WalkingParams
from ocp_preview.sim.body_reaction_id import identify_body_reaction
from ocp_preview.wbc.qp import WbcParams
from ocp_preview.wbc.tasks import TaskGains

MODES = ("paper", "consistent")
#: Balance models of C3, C4 in the consistent mode (module docstring); the first is the default.
BALANCE_MODELS = ("rigid-arm", "body-reaction", "body-reaction-walking")
#: Where the body-reaction filter of each body-reaction balance model is identified.
BODY_REACTION_SOURCES = {"body-reaction": "standing", "body-reaction-walking": "walking"}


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


def _check_balance_model(balance_model: str) -> FecMode:
    if balance_model not in BALANCE_MODELS:
        raise InvalidInputError("balance_model", f"expected one of {BALANCE_MODELS}, got {balance_model!r}")
    return FecMode.BODY_REACTION if balance_model in BODY_REACTION_SOURCES else FecMode(balance_model)


def mode_controller(name: str, mode: str, balance_model: str = BALANCE_MODELS[0]) -> ControllerConfig:
    """Controller ``name`` in ``mode``: the coupled controllers (C3, C4) preview with the
    ``balance_model`` (rigid-arm or body-reaction) in the consistent mode; the others are unchanged."""
    config = controller(name)
    if mode not in MODES:
        raise InvalidInputError("mode", f"expected one of {MODES}, got {mode!r}")
    fec_mode = _check_balance_model(balance_model)
    if mode == "consistent" and config.fec_mode is FecMode.COUPLED:
        return replace(config, fec_mode=fec_mode,
                       description=config.description.replace("coupled preview", f"{balance_model} preview"))
    return config


def rigid_arm_terms(robot: Robot) -> RigidArm:
    """Lc, Ll of the rigid-arm model at the nominal posture, the hand motion distributed over
    ``robot.arm_joints`` by the Euclidean pseudo-inverse (what the consistent QP realises)."""
    terms = arm_momentum_terms(robot.model, robot.q_nominal, robot.hand_frame, robot.arm_joints,
                               inverse="euclidean")
    return rigid_arm_from_terms(terms)


def mode_walking_params(params: WalkingParams, mode: str, robot: Robot) -> WalkingParams:
    """``params`` with the whole-body QP and the preview's hand mass of ``mode``."""
    if qp_params(mode, robot.arm_joints) == WalkingParams().wbc:  # paper: as given
        return params
    return replace(params, wbc=qp_params(mode, robot.arm_joints), hand_mass="constrained")


def body_reaction_filter(robot: Robot) -> BodyReaction:
    """The body-reaction filter of ``robot`` under the consistent QP, identified on the standing
    robot's linear closed loop (about 3 s; the walking one needs DART walks:
    :func:`ocp_preview.studies.consistency_walking.walking_body_reaction`)."""
    return identify_body_reaction(robot, qp_params("consistent", robot.arm_joints))


def uses_body_reaction(mode: str, balance_model: str) -> bool:
    """Whether C3, C4 of ``mode`` preview with a body-reaction filter under ``balance_model``."""
    return mode == "consistent" and _check_balance_model(balance_model) is FecMode.BODY_REACTION


def mode_settings(settings: PreviewSettings, mode: str, robot: Robot, balance_model: str = BALANCE_MODELS[0],
                  body_reaction: BodyReaction | None = None) -> PreviewSettings:
    """``settings`` with the arm terms of the rigid-arm model in the consistent mode (and with a
    body-reaction ``balance_model`` its filter: ``body_reaction`` if given; else the standing one
    is identified here, and ``body-reaction-walking`` needs it given)."""
    if mode not in MODES:
        raise InvalidInputError("mode", f"expected one of {MODES}, got {mode!r}")
    body = None
    if uses_body_reaction(mode, balance_model):
        body = body_reaction
        if body is None and BODY_REACTION_SOURCES[balance_model] != "standing":
            raise InvalidInputError("body_reaction", f"balance model {balance_model!r}: the filter identified on "
                                    "the walking robot must be given (studies.consistency_walking."
                                    "walking_body_reaction)")
        if body is None:
            body = body_reaction_filter(robot)
    return replace(settings, arm=rigid_arm_terms(robot) if mode == "consistent" else None, body_reaction=body)
