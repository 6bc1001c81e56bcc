"""The two modes of the DART studies: which controller previews with which model, the QP of each
mode, and the arm terms the consistent instances carry."""

import numpy as np
import pytest

from ocp_preview.control.controllers import controller
from ocp_preview.control.preview import PreviewSettings, PreviewState, build_instance
from ocp_preview.errors import InvalidInputError
from ocp_preview.models.hand import FecMode
from ocp_preview.robots.icub import load_icub
from ocp_preview.runs.modes import mode_controller, mode_settings, mode_walking_params, qp_params, rigid_arm_terms
from ocp_preview.runs.walking import WalkingParams
from ocp_preview.scenario import Scenario


@pytest.fixture(scope="module")
def robot():
    return load_icub()


def test_controllers_of_each_mode():
    for name in ("C1", "C2", "C3", "C4"):
        assert mode_controller(name, "paper") == controller(name)
    assert mode_controller("C1", "consistent").fec_mode is FecMode.NONE
    assert mode_controller("C2", "consistent").fec_mode is FecMode.DIRECT
    for name in ("C3", "C4"):
        c = mode_controller(name, "consistent")
        assert c.fec_mode is FecMode.RIGID_ARM and c.weights == controller(name).weights
    with pytest.raises(InvalidInputError, match="mode"):
        mode_controller("C3", "other")


def test_qp_and_walking_params_of_each_mode(robot):
    assert qp_params("paper", robot.arm_joints) == WalkingParams().wbc
    wbc = qp_params("consistent", robot.arm_joints)
    assert wbc.com_exclude_joint == robot.arm_joints[0] and wbc.null_space_joints == robot.arm_joints
    base = WalkingParams(com_feedback="measured")
    assert mode_walking_params(base, "paper", robot) == base
    cons = mode_walking_params(base, "consistent", robot)
    assert cons.hand_mass == "constrained" and cons.wbc == wbc and cons.com_feedback == "measured"


def test_consistent_instances_carry_the_arm_terms(robot):
    sc = Scenario.quick(robot.geometry)
    settings = mode_settings(PreviewSettings.for_robot(robot.geometry, n_steps=10), "consistent", robot)
    arm = rigid_arm_terms(robot)
    np.testing.assert_array_equal(settings.arm.com_per_hand, arm.com_per_hand)
    assert 0.0 < arm.com_per_hand[1, 1] < 0.1  # the arm's share of the mass, per hand displacement
    state = PreviewState(0.0, np.zeros((3, 2)), np.array(sc.hand_home_m), np.zeros(3), np.zeros(3), np.zeros(3),
                         50.0, 14.0, 0.3 * np.eye(3), np.zeros((3, 3)))
    c3 = build_instance(sc, mode_controller("C3", "consistent"), settings, state)
    assert c3.fec_mode is FecMode.RIGID_ARM and c3.arm is settings.arm
    c1 = build_instance(sc, mode_controller("C1", "consistent"), settings, state)
    assert c1.arm is None
    assert mode_settings(settings, "paper", robot).arm is None


def test_body_reaction_balance_model(robot):
    """--balance-model body-reaction: C3/C4 of the consistent mode preview with the identified
    filter, whose state the controller runs on the measured (F, edd) from update to update."""
    from ocp_preview.control.preview import PreviewController
    from ocp_preview.models.body_reaction import discretise, first_step_state
    from ocp_preview.solvers.closed_form import ClosedFormSolver

    for name in ("C3", "C4"):
        assert mode_controller(name, "consistent", "body-reaction").fec_mode is FecMode.BODY_REACTION
        assert mode_controller(name, "paper", "body-reaction") == controller(name)
    assert mode_controller("C1", "consistent", "body-reaction").fec_mode is FecMode.NONE
    with pytest.raises(InvalidInputError, match="balance_model"):
        mode_controller("C3", "consistent", "bogus")
    sc = Scenario.quick(robot.geometry)
    base = PreviewSettings.for_robot(robot.geometry, n_steps=10)
    assert mode_settings(base, "consistent", robot).body_reaction is None
    settings = mode_settings(base, "consistent", robot, "body-reaction")
    body = settings.body_reaction
    assert all(np.all(body.poles_s(j).real < 0) for j in (0, 1))  # the body held by the CoM task: stable
    cfg = mode_controller("C3", "consistent", "body-reaction")
    ctrl = PreviewController(cfg, sc, settings, ClosedFormSolver())
    f1, edd1 = np.array([2.0, -1.0, 0.5]), np.array([0.3, 0.1, 0.0])
    states = [PreviewState(t, np.zeros((3, 2)), np.array(sc.hand_home_m), np.zeros(3), edd, f, 50.0, 14.0,
                           0.3 * np.eye(3), np.zeros((3, 3)))
              for t, f, edd in ((0.0, np.zeros(3), np.zeros(3)), (sc.dt_s, f1, edd1), (2 * sc.dt_s, f1, edd1))]
    insts = [ctrl.update(s).instance for s in states]
    assert insts[0].fec_mode is FecMode.BODY_REACTION and insts[0].body_reaction is body
    np.testing.assert_array_equal(insts[0].body_state0_m, np.zeros((2, 2)))  # rest: the steady state of 0
    np.testing.assert_array_equal(insts[1].body_state0_m, np.zeros((2, 2)))  # the inputs at t_0 were 0
    step = discretise(body, sc.dt_s)
    np.testing.assert_array_equal(insts[2].body_state0_m, first_step_state(step, np.zeros((2, 2)), f1, edd1))
