"""iCub walking in DART under the consistent whole-body QP (CoM of the body without the arm,
arm posture in the null space of the hand task): the preview's whole-body CoM and the QP's
partial CoM are kept consistent, so the robot walks one step and keeps its CoM height."""

import numpy as np
import pinocchio as pin
import pytest

from ocp_preview.control.controllers import controller
from ocp_preview.control.preview import PreviewSettings
from ocp_preview.robots.icub import load_icub
from ocp_preview.runs.modes import qp_params
from ocp_preview.runs.walking import WalkingParams, run_walking
from ocp_preview.scenario import Scenario
from ocp_preview.sim.dart import DartSimulator
from ocp_preview.solvers.ipopt import IpoptSolver


def test_c1_walks_under_the_consistent_qp():
    r = load_icub()
    z0 = float(pin.centerOfMass(r.model, r.model.createData(), r.q_nominal)[2])
    sc = Scenario.quick(r.geometry)
    sim = DartSimulator(r.urdf_xml, r.model, r.right_hand_frame)
    settings = PreviewSettings(n_steps=100, mass_kg=r.mass_kg, com_height_m=z0)
    params = WalkingParams(wbc=qp_params("consistent", r.arm_joints))
    log = run_walking(r, sim, sc, controller("C1"), settings, IpoptSolver(), params, duration_s=1.5)
    assert not log.fell, log.fall_reason
    assert log.t_s[-1] == pytest.approx(1.5, abs=2e-3)
    assert np.nanmax(np.abs(log.com[:, 2] - z0)) < 5e-3
    single = log.qp_contacts.sum(axis=1) == 1  # a real step
    assert single.sum() * (log.t_s[1] - log.t_s[0]) > 0.4
    # the preview read the whole-body CoM (c_r + d0): it stays near the measured whole-body CoM
    n = len(log.control.t_s)
    step = int(round(sc.dt_s / (log.t_s[1] - log.t_s[0])))
    com_at_updates = np.vstack([log.com[0], log.com[step - 1::step]])[:n, :2]
    assert np.nanmax(np.abs(log.control.com[:, 0, :] - com_at_updates)) < 0.01
