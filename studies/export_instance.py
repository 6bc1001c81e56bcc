"""The preview instance a controller faces at time t of the default reduced closed loop."""

from __future__ import annotations

from ocp_preview.control.controllers import controller
from ocp_preview.control.preview import PreviewSettings
from ocp_preview.errors import InvalidInputError
from ocp_preview.problem.instance import PreviewInstance
from ocp_preview.robots import load_robot
from ocp_preview.runs.reduced_loop import run_reduced
from ocp_preview.scenario.support import DEFAULT_ZMP_MARGIN_M, preview_constraints
from ocp_preview.solvers.registry import make_solver
from ocp_preview.studies.common import paper_scenario


def export_instance(name: str, t_s: float, n_steps: int = 150, solver: str = "ipopt",
                    quick: bool = False, constraints: bool = False,
                    zmp_margin_m: float = DEFAULT_ZMP_MARGIN_M, robot: str = "icub") -> PreviewInstance:
    """Run ``name`` on the default (or quick) scenario of ``robot`` up to ``t_s`` and return its instance there.

    ``constraints``: add the scenario's support polygons of the horizon (Eq. C1) and the terminal
    DCM constraint (Eq. C3) on the support at t + N dt, shrunk by ``zmp_margin_m``; the
    loop up to ``t_s`` itself runs the controller as configured.
    """
    sc = paper_scenario(robot, quick)
    if not 0.0 <= t_s < sc.t_end_s:
        raise InvalidInputError("time", f"must be in [0, {sc.t_end_s:g}) s, got {t_s}")
    terms = load_robot(robot).reduced_terms()
    settings = PreviewSettings(n_steps=n_steps, mass_kg=terms.mass_kg, com_height_m=sc.com_height_m)
    _, captured = run_reduced(controller(name), sc, settings, make_solver(solver), terms.me_kg, terms.g_s1,
                              capture_times_s=[t_s])
    inst = captured[0]
    if constraints:
        inst = inst.with_changes(constraints=preview_constraints(sc, t_s, n_steps, inst.dt_s, zmp_margin_m))
    return inst
