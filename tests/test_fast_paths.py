"""Issue 12 fast paths give the same results as the validated / original paths: the trusted
preview-instance constructor, the scenario reference caches, the moving average and the
reference dataclasses' checks."""

from dataclasses import fields

import numpy as np
import pytest

from ocp_preview.control.controllers import controller
from ocp_preview.control.preview import PreviewSettings, PreviewState, build_instance
from ocp_preview.errors import InfeasibleModelError, InvalidInputError
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.examples import random_instance
from ocp_preview.problem.instance import GainBounds, PreviewInstance
from ocp_preview.scenario import Scenario


def _assert_same_instance(a: PreviewInstance, b: PreviewInstance) -> None:
    assert type(a) is type(b)
    for f in fields(PreviewInstance):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert type(x) is type(y), f.name
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, f.name
            assert not x.flags.writeable and not y.flags.writeable, f.name
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        else:
            assert x == y, f.name
    assert a.to_dict() == b.to_dict()


def _values(inst: PreviewInstance) -> dict:
    return {f.name: getattr(inst, f.name) for f in fields(PreviewInstance)}


def test_trusted_constructor_builds_the_validated_instance(rng):
    for n in (1, 7, 40):
        inst = random_instance(rng, n)
        # lists, ints and a string mode: the validated path converts them, the trusted one must too
        raw = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in _values(inst).items()}
        raw["fec_mode"] = FecMode(inst.fec_mode).value
        raw["n_steps"] = float(n)
        raw["mass_kg"] = int(round(inst.mass_kg))
        _assert_same_instance(PreviewInstance.trusted(**raw), PreviewInstance(**raw))
        # defaults filled the same way
        short = {k: v for k, v in raw.items() if k not in ("kbar_s2", "cbar_s1", "fec_mode", "bounds", "gravity_m_s2")}
        _assert_same_instance(PreviewInstance.trusted(**short), PreviewInstance(**short))


def test_trusted_instance_does_not_alias_its_inputs(rng):
    inst = random_instance(rng, 5)
    values = {k: (np.array(v) if isinstance(v, np.ndarray) else v) for k, v in _values(inst).items()}
    trusted = PreviewInstance.trusted(**values)
    values["chat0"][0, 0] += 1.0
    values["eref_m"][:] = 0.0
    assert trusted.chat0[0, 0] == inst.chat0[0, 0]
    np.testing.assert_array_equal(trusted.eref_m, inst.eref_m)


def test_truncated_equals_the_validated_slice(rng):
    inst = random_instance(rng, 12)
    for n in (1, 5, 12):
        rows = slice(0, n)
        validated = PreviewInstance(**{**_values(inst), "n_steps": n, "eref_m": inst.eref_m[rows],
                                       "edref_m_s": inst.edref_m_s[rows], "eddref_m_s2": inst.eddref_m_s2[rows],
                                       "f_n": inst.f_n[rows], "pref_m": inst.pref_m[rows]})
        _assert_same_instance(inst.truncated(n), validated)
    with pytest.raises(InvalidInputError):
        inst.truncated(13)


def test_trusted_constructor_keeps_the_scalar_and_eq1_checks(rng):
    inst = random_instance(rng, 4)
    values = _values(inst)
    f = np.array(inst.f_n)
    f[2, 2] = 2.0 * inst.mass_kg * inst.gravity_m_s2
    with pytest.raises(InfeasibleModelError, match=r"F\[2, 2\]"):
        PreviewInstance.trusted(**{**values, "f_n": f})
    with pytest.raises(InvalidInputError, match="C_max"):
        PreviewInstance.trusted(**{**values, "dt_s": 0.02, "bounds": GainBounds(c_max=100.0)})
    with pytest.raises(InvalidInputError, match="weights"):
        PreviewInstance.trusted(**{**values, "weights": {"w_e": 1.0}})
    with pytest.raises(TypeError, match="unknown"):
        PreviewInstance.trusted(**values, speed=1.0)
    with pytest.raises(TypeError, match="missing"):
        PreviewInstance.trusted(**{k: v for k, v in values.items() if k != "me_kg"})


def test_build_instance_is_the_validated_instance(rng):
    sc = Scenario.quick()
    settings = PreviewSettings(n_steps=30)
    me = np.diag([0.3, 0.32, 1.4])
    for name in ("C1", "C3", "C4"):
        for t in (0.0, 0.37, 1.234):
            state = PreviewState(t, rng.normal(size=(3, 2)), rng.normal(size=3), rng.normal(size=3),
                                 rng.normal(size=3), rng.normal(size=3), 50.0, 14.0, me, 0.1 * rng.normal(size=(3, 3)))
            inst = build_instance(sc, controller(name), settings, state)
            _assert_same_instance(inst, PreviewInstance(**_values(inst)))
