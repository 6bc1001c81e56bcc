"""Talos in DART under the whole-body QP: it stands under a mass-scaled hand push (short, default
suite) and walks the quick scenario scaled to it (slow)."""

import numpy as np
import pytest

from ocp_preview.robots import load_robot
from ocp_preview.scenario.scenario import ForceEvent
from ocp_preview.sim.dart import DartSimulator
from ocp_preview.sim.standing import StandingRunConfig, run_standing


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos")


def test_talos_stands_under_a_push(talos):
    sim = DartSimulator(talos.urdf_xml, talos.model, talos.hand_frame)
    peak = round(5.0 * talos.mass_kg / load_robot("icub").mass_kg, 2)  # the paper's 5 N, scaled by the mass
    config = StandingRunConfig(duration_s=0.3, force_events=(ForceEvent(0.15, 0.2, (0.0, peak, 0.0)),))
    log = run_standing(talos.model, sim, talos.wbc, talos.q_nominal, talos.sole_frames, talos.root_frame, config)
    assert not log.fell, log.fall_reason
    settled = log.t_s > 0.02
    assert np.nanmin(log.zmp_margin[settled]) > 0.02
    assert np.nanmax(log.sole_slip) < 1e-4
    assert np.nanmax(np.linalg.norm(log.com - log.com_ref, axis=1)) < 5e-3
    assert np.nanmax(log.tau_ratio) < 1.0
    assert 0.0 < np.nanmax(log.hand_error) < 0.1  # the push moves the hand, the impedance holds it


@pytest.mark.slow
def test_talos_walks_the_quick_scenario(talos):
    from ocp_preview.control.controllers import controller
    from ocp_preview.control.preview import PreviewSettings
    from ocp_preview.runs.walking import run_walking
    from ocp_preview.solvers.registry import make_solver
    from ocp_preview.studies.common import paper_scenario
    from ocp_preview.studies.walk_four_controllers import quality, walking_params

    sc = paper_scenario("talos", quick=True)
    sim = DartSimulator(talos.urdf_xml, talos.model, talos.hand_frame)
    log = run_walking(talos, sim, sc, controller("C3"), PreviewSettings.for_robot(talos.geometry),
                      make_solver("fast"), walking_params(talos, "measured-pv"), rescue=make_solver("ipopt"))
    q = quality(log, sc, talos.mass_kg, talos.geometry.com_height_m)
    assert not q["fell"], q["fall_reason"]
    assert q["landings"] == 2 and q["max_stance_slip_m"] < 1e-3 and abs(q["com_height_min_m"]) < 0.01
