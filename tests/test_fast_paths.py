"""The real-time fast paths give the same results as the validated / original paths: the trusted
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
from ocp_preview.robots import load_robot
from ocp_preview.scenario import Scenario

ICUB = load_robot("icub").geometry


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
    sc = Scenario.quick(ICUB)
    settings = PreviewSettings.for_robot(ICUB, n_steps=30)
    me = np.diag([0.3, 0.32, 1.4])
    for name in ("C1", "C3", "C4"):
        for t in (0.0, 0.37, 1.234):
            state = PreviewState(t, rng.normal(size=(3, 2)), rng.normal(size=3), rng.normal(size=3),
                                 rng.normal(size=3), rng.normal(size=3), 50.0, 14.0, me, 0.1 * rng.normal(size=(3, 3)))
            inst = build_instance(sc, controller(name), settings, state)
            _assert_same_instance(inst, PreviewInstance(**_values(inst)))


class _ReferenceMovingAverage:
    """The moving average before the real-time rewrite (a validity scan and a mean per sample)."""

    def __init__(self, window: int, dim: int) -> None:
        self._buf = np.full((window, dim), np.nan)
        self._k = 0

    def __call__(self, x: np.ndarray) -> np.ndarray:
        self._buf[self._k % len(self._buf)] = x
        self._k += 1
        valid = np.isfinite(self._buf[:, 0])
        if valid.all():
            return self._buf.mean(axis=0)
        if not valid.any():
            return np.full(self._buf.shape[1], np.nan)
        return self._buf[valid].mean(axis=0)


@pytest.mark.parametrize("window, dim", [(1, 2), (3, 4), (10, 2), (10, 3)])
def test_moving_average_is_bitwise_the_plain_mean(rng, window, dim):
    from ocp_preview.sim.zmp import MovingAverage

    new, old = MovingAverage(window, dim), _ReferenceMovingAverage(window, dim)
    for k in range(400):
        x = rng.normal(size=dim) * 10.0 ** rng.integers(-3, 4)
        if rng.random() < 0.15 or 100 <= k < 100 + 2 * window:  # gaps, and a gap longer than the window
            x[0] = np.nan if rng.random() < 0.8 else np.inf
        np.testing.assert_array_equal(new(x), old(x))


def test_reference_checks_reject_what_they_rejected():
    from ocp_preview.wbc.tasks import ComReference, FrameReference, HandReference

    z = np.zeros(3)
    ok = ComReference([0.0, 0.1, 0.5], (0, 0, 0), z)
    assert ok.position.dtype == np.float64 and ok.velocity.shape == (3,)
    assert ComReference(z, z, z).position is z  # float arrays are not copied
    for bad in ([0.0, np.nan, 0.0], [0.0, 0.0, np.inf], [0.0, 0.0], [[0.0, 0.0, 0.0]], ["a", 0, 0]):
        with pytest.raises((InvalidInputError, ValueError)):
            ComReference(bad, z, z)
    with pytest.raises(InvalidInputError, match="HandReference.stiffness"):
        HandReference(z, z, z, np.nan, 1.0)
    import pinocchio as pin

    with pytest.raises(InvalidInputError, match="FrameReference.acceleration"):
        FrameReference(pin.SE3.Identity(), np.zeros(6), np.array([0, 0, 0, 0, 0, np.nan]))
    assert FrameReference(pin.SE3.Identity(), [0] * 6, np.zeros(6)).velocity.dtype == np.float64


def test_hand_operational_space_single_pass_is_the_previous_result(rng):
    """computeJointJacobiansTimeVariation fills data.J: dropping the separate computeJointJacobians
    pass leaves Me, J, Jd v, G bitwise unchanged."""
    import pinocchio as pin

    from ocp_preview.robots.icub import load_icub
    from ocp_preview.wbc.operational_space import hand_operational_space

    r = load_icub()
    m = r.model
    fid = m.getFrameId(r.right_hand_frame)
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for _ in range(5):
        q = pin.integrate(m, r.q_nominal, 0.1 * rng.normal(size=m.nv))
        v = rng.normal(size=m.nv)
        new = hand_operational_space(m, m.createData(), q, v, r.right_hand_frame)
        d = m.createData()
        pin.forwardKinematics(m, d, q, v, np.zeros(m.nv))
        pin.computeJointJacobians(m, d, q)
        pin.computeJointJacobiansTimeVariation(m, d, q, v)
        pin.updateFramePlacements(m, d)
        H = pin.crba(m, d, q)
        H = np.triu(H) + np.triu(H, 1).T
        J = pin.getFrameJacobian(m, d, fid, lwa)[:3]
        Jdot = pin.getFrameJacobianTimeVariation(m, d, fid, lwa)[:3]
        HinvJt = np.linalg.solve(H[6:, 6:], J[:, 6:].T)
        me = np.linalg.inv(J[:, 6:] @ HinvJt)
        me = 0.5 * (me + me.T)
        np.testing.assert_array_equal(new.Me, me)
        np.testing.assert_array_equal(new.J, J)
        np.testing.assert_array_equal(new.G, Jdot[:, 6:] @ (HinvJt @ me))
        np.testing.assert_array_equal(new.Jdot_v, pin.getFrameClassicalAcceleration(m, d, fid, lwa).linear)


def _numpy_hand_recursion(k, c, drive, eref, edref, g, e0, ed0, edd0, dt):
    """Eqs. 10 and 12 stepped with numpy 3-vectors (preview_hand before the float loop)."""
    e_prev, ed_prev, edd_prev = e0, ed0, edd0
    out = np.empty((3, len(k), 3))
    for i in range(len(k)):
        e_prev = e_prev + dt * ed_prev + dt**2 / 2.0 * edd_prev
        ed_prev = ed_prev + dt * edd_prev
        edd_prev = drive[i] + k[i] * (eref[i] - e_prev) + c[i] * (edref[i] - ed_prev) - g @ ed_prev
        out[:, i] = e_prev, ed_prev, edd_prev
    return out


def test_hand_recursion_on_floats_is_the_numpy_recursion(rng):
    from ocp_preview.models.hand import _hand_recursion

    for n in (1, 7, 150):
        k, c = rng.uniform(10.0, 200.0, n), rng.uniform(1.0, 30.0, n)
        args = (rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(3, 3)),
                rng.normal(size=3), rng.normal(size=3), rng.normal(size=3), 0.01)
        new = _hand_recursion(k, c, *args)
        ref = _numpy_hand_recursion(k, c, *args)
        for x, y in zip(new, ref, strict=True):
            assert x.shape == (n, 3) and x.flags.c_contiguous
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)


def test_com_rollout_and_reference_on_floats_are_com_step(rng):
    from types import SimpleNamespace

    from ocp_preview.models.balance import com_step
    from ocp_preview.problem.cost import rollout_com
    from ocp_preview.runs.walking import _com_reference

    chat0, u = rng.normal(size=(3, 2)), 10.0 * rng.normal(size=(60, 2))
    ref, chat = np.empty((60, 3, 2)), chat0
    for i in range(60):
        chat = com_step(chat, u[i], 0.01)
        ref[i] = chat
    np.testing.assert_allclose(rollout_com(SimpleNamespace(chat0=chat0, n_steps=60, dt_s=0.01), u), ref,
                               rtol=1e-13, atol=1e-13)
    for tau in (0.0, 0.004, 0.01):
        s = com_step(chat0, u[0], tau)
        r = _com_reference(chat0, u[0], tau, 0.5)
        np.testing.assert_allclose(r.position, [*s[0], 0.5], rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(r.velocity, [*s[1], 0.0], rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(r.acceleration, [*s[2], 0.0], rtol=1e-15, atol=1e-15)


def test_first_step_from_the_horizon_evaluation_is_predicted_first_step(rng):
    """The walking loop takes p_1, e_1 from the plan's horizon evaluation (step i = 1)."""
    from ocp_preview.control.preview import PreviewDecision
    from ocp_preview.runs.reduced_loop import PREDICTION_STEPS, predicted_first_step, predicted_horizon
    from ocp_preview.solvers.closed_form import ClosedFormSolver

    for _ in range(5):
        inst = random_instance(rng)
        plan = ClosedFormSolver().solve(inst)
        d = PreviewDecision(plan.u_m_s3[0].copy(), float(plan.k_s2[0]), float(plan.c_s1[0]), plan, inst, None,
                            applied=plan)
        zmp_h, hand_h = predicted_horizon(d, (1, *PREDICTION_STEPS))
        p1, e1 = predicted_first_step(inst, d.k_s2, d.c_s1, d.u_m_s3)
        np.testing.assert_allclose(zmp_h[0], p1, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(hand_h[0], e1, rtol=1e-12, atol=1e-12)
        for x, y in zip((zmp_h[1:], hand_h[1:]), predicted_horizon(d), strict=True):
            np.testing.assert_array_equal(x, y)
