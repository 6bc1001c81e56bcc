"""Hard constraints in the reduced closed loop: the controllers' ``constraints`` switch."""

import numpy as np
import pytest

from ocp_preview.control.controllers import controller
from ocp_preview.control.preview import PreviewController, PreviewSettings
from ocp_preview.problem.constraints import edge_distances
from ocp_preview.robots import load_robot
from ocp_preview.runs.reduced_loop import run_reduced
from ocp_preview.scenario import Scenario
from ocp_preview.scenario.scenario import support_polygon
from ocp_preview.solvers.closed_form import ClosedFormSolver
from ocp_preview.solvers.fast import FastSolver

ME = np.diag([0.31, 0.32, 1.44])
G0 = np.zeros((3, 3))
ICUB = load_robot("icub").geometry
MASS = ICUB.mass_kg


@pytest.mark.parametrize("name", ["C1", "C3"])
def test_constrained_loop_keeps_the_measured_zmp_in_the_shrunk_support(name):
    sc = Scenario.quick(ICUB)
    settings = PreviewSettings(n_steps=50, mass_kg=MASS, com_height_m=sc.com_height_m, constraints=True)
    ctrl = PreviewController(controller(name), sc, settings, FastSolver())
    assert not isinstance(ctrl.solver, ClosedFormSolver)  # C1 too: Eq. 14 cannot hold constraints
    log, (inst,) = run_reduced(controller(name), sc, settings, FastSolver(), ME, G0, n_control_steps=60,
                               capture_times_s=[0.3])
    assert inst.constraints is not None and inst.constraints.n_steps == 50
    if name == "C1":
        assert inst.bounds.k_min == inst.bounds.k_max == inst.kbar_s2
    assert log.success.all() and (log.fallback == "").all(), set(log.status)
    # the first previewed ZMP is applied; in the reduced plant the C3 preview is exact, so the measured ZMP
    # of every step holds Eq. C1 (C1's model ignores the hand force, which is zero before t = 0.85 s)
    for k in range(1, len(log.t_s)):
        margin = np.min(edge_distances(support_polygon(sc, log.t_s[k]), log.zmp_m[k]))
        assert margin >= 0.005 - 1e-7, (k, margin)
