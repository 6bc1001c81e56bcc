"""Hard constraints, instance format: the optional ``constraints`` object, its validation, the DCM formula
and the support polygons built from the scenario's footstep plan."""

import json
import math

import numpy as np
import pytest

from ocp_preview.errors import InvalidInputError
from ocp_preview.problem.constraints import (
    PreviewConstraints,
    TerminalDcm,
    check_constraints,
    constraint_parameters,
    dcm,
    dcm_omega,
    edge_distances,
    validate_polygon,
)
from ocp_preview.problem.cost import constant_gains
from ocp_preview.problem.examples import random_instance, with_box_constraints
from ocp_preview.problem.instance import PreviewInstance, load_instance, save_instance
from ocp_preview.robots import load_robot
from ocp_preview.scenario.scenario import Scenario, support_polygon
from ocp_preview.scenario.support import preview_constraints, preview_support_polygons

ICUB = load_robot("icub").geometry

SQUARE = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]


def test_json_round_trip_with_and_without_constraints(tmp_path, rng):
    plain = random_instance(rng, 7)
    path = tmp_path / "plain.json"
    save_instance(plain, path)
    d = json.loads(path.read_text())
    assert "constraints" not in d  # files without constraints stay as they were
    assert load_instance(path).constraints is None
    d["constraints"] = None
    assert PreviewInstance.from_dict(d).constraints is None

    inst = with_box_constraints(plain)
    path = tmp_path / "constrained.json"
    save_instance(inst, path)
    d = json.loads(path.read_text())
    assert set(d["constraints"]) == {"zmp_margin_m", "support_polygons", "terminal"}
    assert d["constraints"]["terminal"]["kind"] == "dcm"
    assert len(d["constraints"]["support_polygons"]) == 7
    back = load_instance(path)
    assert back.to_dict() == inst.to_dict()
    assert back.constraints.zmp_margin_m == 0.005
    np.testing.assert_array_equal(back.constraints.support_polygons_m[3], inst.constraints.support_polygons_m[3])
    d["constraints"]["terminal"] = None
    assert PreviewInstance.from_dict(d).constraints.terminal is None
    # truncation keeps N polygons
    assert inst.truncated(4).constraints.n_steps == 4


@pytest.mark.parametrize(("polygon", "field", "words"), [
    ([[0, 0], [0, 1], [1, 1], [1, 0]], "constraints.support_polygons[2]", "clockwise"),
    ([[0, 0], [1, 0], [0.2, 0.2], [0, 1]], "constraints.support_polygons[2]", "not convex"),
    ([[0, 0], [1, 0], [float("nan"), 1], [0, 1]], "constraints.support_polygons[2][2][0]", "finite"),
    ([[0, 0], [1, 0]], "constraints.support_polygons[2]", "3 to 8 vertices"),
    ([[0, 0], [1, 0], [2, 0], [1, 1]], "constraints.support_polygons[2]", "collinear"),
    ([[0, 0], [1, 0], [1, 0], [0, 1]], "constraints.support_polygons[2]", "repeated"),
    # a pentagram: every turn to the left, but it winds twice
    ([[math.cos(a), math.sin(a)] for a in 2 * np.pi * np.array([0, 2, 4, 1, 3]) / 5],
     "constraints.support_polygons[2]", "winds"),
    ("square", "constraints.support_polygons[2]", "vertices"),
])
def test_malformed_polygons_refused_naming_the_field(rng, polygon, field, words):
    d = with_box_constraints(random_instance(rng, 5)).to_dict()
    d["constraints"]["support_polygons"][2] = polygon
    with pytest.raises(InvalidInputError) as err:
        PreviewInstance.from_dict(d)
    assert err.value.field == field
    assert words in str(err.value)


def test_wrong_count_and_bad_fields_refused(rng):
    d = with_box_constraints(random_instance(rng, 5)).to_dict()
    bad = json.loads(json.dumps(d))
    bad["constraints"]["support_polygons"].pop()
    with pytest.raises(InvalidInputError, match="expected N = 5 polygons, got 4") as err:
        PreviewInstance.from_dict(bad)
    assert err.value.field == "constraints.support_polygons"
    for key, value, field in (("zmp_margin_m", -0.01, "constraints.zmp_margin_m"),
                              ("zmp_margin_m", float("nan"), "constraints.zmp_margin_m"),
                              ("terminal", {"kind": "cp", "polygon": SQUARE}, "constraints.terminal.kind"),
                              ("terminal", {"kind": "dcm", "polygon": SQUARE[::-1]},
                               "constraints.terminal.polygon"),
                              ("extra", 1, "constraints.extra")):
        bad = json.loads(json.dumps(d))
        bad["constraints"][key] = value
        with pytest.raises(InvalidInputError) as err:
            PreviewInstance.from_dict(bad)
        assert err.value.field == field, (key, value)
    bad = json.loads(json.dumps(d))
    del bad["constraints"]["support_polygons"]
    with pytest.raises(InvalidInputError, match="missing"):
        PreviewInstance.from_dict(bad)
    bad["constraints"] = [1, 2]
    with pytest.raises(InvalidInputError) as err:
        PreviewInstance.from_dict(bad)
    assert err.value.field == "constraints"


def test_constraints_are_frozen_and_read_only():
    c = PreviewConstraints(0.01, (SQUARE, SQUARE), TerminalDcm(SQUARE))
    with pytest.raises(AttributeError):
        c.zmp_margin_m = 0.0
    with pytest.raises(ValueError):
        c.support_polygons_m[0][0, 0] = 5.0


def test_dcm_against_a_hand_calculation():
    # g = 9.81, z = 0.47: omega = sqrt(20.8723...) = 4.568626 1/s
    omega = dcm_omega(9.81, 0.47)
    assert omega == pytest.approx(4.568626, abs=1e-6)
    # c = (0.10, -0.02) m, cd = (0.30, 0.05) m/s: xi = c + cd / omega
    xi = dcm([0.10, -0.02], [0.30, 0.05], omega)
    assert xi == pytest.approx([0.10 + 0.30 / 4.568626, -0.02 + 0.05 / 4.568626], abs=1e-7)
    assert xi == pytest.approx([0.165665, -0.009056], abs=1e-6)


def test_edge_distances_and_parameters():
    poly = validate_polygon("p", SQUARE)
    assert edge_distances(poly, [0.25, 0.5]) == pytest.approx([0.5, 0.75, 0.5, 0.25])
    assert np.min(edge_distances(poly, [1.5, 0.5])) == pytest.approx(-0.5)
    c = PreviewConstraints(0.1, (poly, poly), TerminalDcm(poly))
    par = constraint_parameters(c)
    assert par.shape == (2, 48)
    normals, offsets = par[:, :32].reshape(2, 16, 2), par[:, 32:]
    # rows 0-3: the square's edges with the margin subtracted; 4-7 padding (0 . q <= 1)
    p = np.array([0.25, 0.5])
    assert offsets[0, :4] - normals[0, :4] @ p == pytest.approx([0.4, 0.65, 0.4, 0.15])
    assert np.all(normals[0, 4:] == 0) and np.all(offsets[0, 4:] == 1)
    assert np.any(normals[1, 8:12] != 0, axis=1).all() and np.all(normals[0, 8:] == 0)  # terminal at step N only


def test_check_constraints_matches_eq1(rng):
    inst = with_box_constraints(random_instance(rng, 10))
    k, c = constant_gains(inst)
    u = np.zeros((10, 2))
    chk = check_constraints(inst, k, c, u)
    from ocp_preview.problem.cost import evaluate_cost

    p = evaluate_cost(inst, k, c, u).zmp_m
    for i in range(10):
        poly = inst.constraints.support_polygons_m[i]
        assert chk.zmp_slack_m[i] == pytest.approx(np.min(edge_distances(poly, p[i])) - 0.005)
    assert np.isfinite(chk.dcm_slack_m)


def test_support_polygons_from_the_footstep_plan():
    sc = Scenario.for_robot(ICUB)
    # t in (0, 1.2]: double support on both feet side by side: one rectangle hull
    polys = preview_support_polygons(sc, 0.0, 150)
    assert len(polys) == 150
    hull = polys[0]
    assert hull.shape == (4, 2)
    assert hull[:, 0].min() == pytest.approx(-0.030) and hull[:, 0].max() == pytest.approx(0.086)
    assert hull[:, 1].min() == pytest.approx(-0.093) and hull[:, 1].max() == pytest.approx(0.093)
    # t = 1.45 (step 1, single support on the right foot in place)
    single = preview_support_polygons(sc, 1.44, 1)[0]
    assert single[:, 1].max() == pytest.approx(-0.043) and single[:, 1].min() == pytest.approx(-0.093)
    # t = 2.05 (step 2's transfer: right foot at x = 0, left foot landed at x = 0.05): a hexagon
    transfer = preview_support_polygons(sc, 2.04, 1)[0]
    assert len(transfer) == 6
    assert transfer[:, 0].max() == pytest.approx(0.136)
    c = preview_constraints(sc, 1.0, 100)
    assert c.zmp_margin_m == 0.005 and c.terminal is not None
    np.testing.assert_array_equal(c.terminal.polygon_m, c.support_polygons_m[-1])
    # beyond the end of the run: the closing stance holds
    late = preview_support_polygons(sc, sc.t_end_s + 1.0, 2)
    np.testing.assert_array_equal(late[0], late[1])


def test_export_instance_with_constraints(tmp_path):
    from ocp_preview.cli import main as cli_main

    out = tmp_path / "c.json"
    assert cli_main(["export-instance", "--controller", "C2", "--time", "0.3", "--quick", "--horizon", "40",
                     "--constraints", "-o", str(out)]) == 0
    inst = load_instance(out)
    assert inst.constraints.n_steps == 40 and inst.constraints.terminal is not None
    sc = Scenario.quick(ICUB)
    np.testing.assert_allclose(inst.constraints.support_polygons_m[5], preview_support_polygons(sc, 0.3, 6)[5])
    plain = tmp_path / "p.json"
    assert cli_main(["export-instance", "--controller", "C2", "--time", "0.3", "--quick", "--horizon", "40",
                     "-o", str(plain)]) == 0
    assert "constraints" not in json.loads(plain.read_text())


def test_horizon_polygons_are_the_support_polygon_of_each_step():
    """The per-contact-set hulls of a horizon equal ``support_polygon`` evaluated at every step
    (walk start, transfers, landings, the end of the run)."""
    sc = Scenario.for_robot(ICUB)
    for t_k in (0.0, 1.17, 2.04, 3.333, sc.t_end_s - 0.5):
        polys = preview_support_polygons(sc, t_k, 150)
        for i, p in enumerate(polys, start=1):
            np.testing.assert_array_equal(p, support_polygon(sc, t_k + sc.dt_s * i))


def test_a_repeated_bad_polygon_is_named_at_its_first_step():
    good = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1]])
    bad = good[::-1].copy()  # clockwise
    with pytest.raises(InvalidInputError, match=r"support_polygons\[1\].*clockwise"):
        PreviewConstraints(0.005, (good, bad, bad, good))
