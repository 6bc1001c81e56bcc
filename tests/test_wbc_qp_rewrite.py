"""The whole-body QP build with preallocated, per-mode structure  assembles exactly the
QP of the original build, and gives the same solution, on seeded random states and sequences
that switch contact modes (stale buffers would show there)."""

import numpy as np
import pinocchio as pin
import proxsuite
import pytest

from ocp_preview.robots.icub import load_icub
from ocp_preview.robots.icub.control import icub_wbc_config
from ocp_preview.wbc.qp import WbcInput, WholeBodyQP
from ocp_preview.wbc.tasks import LWA, ComReference, FrameReference, HandReference


def _skew_batch(r):
    out = np.zeros((r.shape[0], 3, 3))
    out[:, 0, 1], out[:, 0, 2] = -r[:, 2], r[:, 1]
    out[:, 1, 0], out[:, 1, 2] = r[:, 2], -r[:, 0]
    out[:, 2, 0], out[:, 2, 1] = -r[:, 1], r[:, 0]
    return out


def _reference_build(wbc, q, v, inp):
    """The build of WholeBodyQP.solve before the real-time rewrite (vstack / concatenate every step), on its
    own Data: returns (P, g, A, b, C, lo, up, H, h, Jc, points, frames)."""
    model, nv = wbc.model, wbc.model.nv
    data = model.createData()
    params = wbc.params
    contacts = tuple(c for c in wbc.contact_ids if c in inp.contacts)
    n_points = sum(len(wbc.contact_local[c]) for c in contacts)
    n_f, n_act = 3 * n_points, wbc.n_act
    n = nv + n_f
    n_eq, n_in = 6 + 6 * len(contacts), n_act + 5 * n_points
    P, g, A, b = np.zeros((n, n)), np.zeros(n), np.zeros((n_eq, n)), np.zeros(n_eq)
    C, lo, up = np.zeros((n_in, n)), np.full(n_in, -1e20), np.full(n_in, 1e20)
    mu = params.mu
    block = np.array([[1.0, 0.0, -mu], [-1.0, 0.0, -mu], [0.0, 1.0, -mu], [0.0, -1.0, -mu], [0.0, 0.0, 1.0]])
    C[n_act:, nv:] = np.kron(np.eye(n_points), block)
    up[n_act:] = np.tile([0.0, 0.0, 0.0, 0.0, 1e20], n_points)
    lo[n_act:] = np.tile([-1e20, -1e20, -1e20, -1e20, params.fz_min_n], n_points)
    reg = np.where(np.arange(n) < nv, params.reg_vdot, params.reg_force)

    pin.computeAllTerms(model, data, q, v)
    pin.centerOfMass(model, data, q, v, np.zeros(nv))
    pin.updateFramePlacements(model, data)
    H = data.M.copy()
    lower = np.tril_indices(nv, -1)
    H[lower] = H.T[lower]
    h = data.nle
    Jc_blocks, points_world, frames = [], [], []
    for k, c in enumerate(contacts):
        fid = wbc.contact_ids[c]
        J6 = pin.getFrameJacobian(model, data, fid, LWA)
        drift6 = pin.getFrameClassicalAcceleration(model, data, fid, LWA).vector
        oMf = data.oMf[fid]
        r = wbc.contact_local[c] @ oMf.rotation.T
        Jp = J6[None, :3, :] - _skew_batch(r) @ J6[3:]
        Jc_blocks.append(Jp.reshape(-1, nv))
        points_world.append(r + oMf.translation)
        frames.extend([c] * len(r))
        rows = slice(6 + 6 * k, 12 + 6 * k)
        A[rows, :nv] = J6
        b[rows] = -drift6 - params.sole_damping_per_s * (J6 @ v)
    Jc = np.vstack(Jc_blocks) if Jc_blocks else np.zeros((0, nv))
    A[:6, :nv] = H[:6]
    A[:6, nv:] = -Jc[:, :6].T
    b[:6] = -h[:6]
    C[:n_act, :nv] = H[6:]
    C[:n_act, nv:] = -Jc[:, 6:].T
    lo[:n_act] = -wbc.tau_max - h[6:]
    up[:n_act] = wbc.tau_max - h[6:]
    rows = [wbc.com_task.rows(data, data.acom[0], inp.com), wbc.hand_task.rows(model, data, v, inp.hand)]
    rows.extend(t.rows(model, data, v) for t in wbc.trunk_tasks)
    for c, ref in inp.swing.items():
        if c not in contacts:
            rows.append(wbc.swing_tasks[c].rows(model, data, v, ref))
    A_t = np.vstack([r.A for r in rows])
    b_t = np.concatenate([r.b for r in rows])
    w_t = np.concatenate([np.full(len(r.b), r.weight) for r in rows])
    Aw = A_t.T * w_t
    P[:nv, :nv] = Aw @ A_t
    g[:nv] = -Aw @ b_t
    posture = wbc.posture_task.rows(q, v)
    P[(np.arange(6, nv), np.arange(6, nv))] += posture.weight
    g[6:nv] -= posture.weight * posture.b
    P[np.diag_indices(n)] += reg
    points = np.vstack(points_world) if points_world else np.zeros((0, 3))
    return P, g, A, b, C, lo, up, H, h, Jc, points, tuple(frames)


def _reference_solve(wbc, q, v, inp):
    """Cold proxsuite solve of the reference QP, torques and residual as before the real-time rewrite."""
    P, g, A, b, C, lo, up, H, h, Jc, points, frames = _reference_build(wbc, q, v, inp)
    p = wbc.params
    qp = proxsuite.proxqp.dense.QP(P.shape[0], A.shape[0], C.shape[0])
    qp.settings.eps_abs, qp.settings.eps_rel = p.eps_abs, 0.0
    qp.settings.eps_primal_inf, qp.settings.max_iter = p.eps_primal_inf, p.max_iter
    qp.settings.compute_timings, qp.settings.verbose = True, False
    qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
    qp.init(P, g, A, b, C, lo, up)
    qp.solve()
    x = np.array(qp.results.x)
    nv = wbc.model.nv
    vdot, f = x[:nv], x[nv:]
    tau = H[6:] @ vdot + h[6:] - Jc[:, 6:].T @ f
    residual = H @ vdot + h - Jc.T @ f
    residual[6:] -= tau
    return tau, vdot, f.reshape(-1, 3), points, frames, float(np.abs(residual).max())


@pytest.fixture(scope="module")
def icub():
    r = load_icub()
    return r, icub_wbc_config(r)


def _case(r, rng, contacts, scale=1.0):
    model, data = r.model, r.model.createData()
    q = pin.integrate(model, r.q_nominal, 0.02 * scale * rng.normal(size=model.nv))
    v = 0.1 * scale * rng.normal(size=model.nv)
    pin.framesForwardKinematics(model, data, q)
    com = pin.centerOfMass(model, data, q)
    hand = data.oMf[model.getFrameId(r.right_hand_frame)].translation
    swing = {}
    for sole in r.sole_frames:
        if sole not in contacts:
            oMf = data.oMf[model.getFrameId(sole)]
            swing[sole] = FrameReference(pin.SE3(oMf.rotation, oMf.translation + [0.0, 0.0, 0.02]),
                                         0.1 * rng.normal(size=6), rng.normal(size=6))
    k = float(rng.uniform(20, 500))
    inp = WbcInput(ComReference(com + 0.01 * rng.normal(size=3), 0.05 * rng.normal(size=3), 0.2 * rng.normal(size=3)),
                   HandReference(hand + 0.03 * rng.normal(size=3), 0.1 * rng.normal(size=3), rng.normal(size=3),
                                 k, 2 * np.sqrt(k)),
                   contacts, swing)
    return q, v, inp


def _modes(r):
    right, left = r.sole_frames
    return [(right, left), (right,), (left,), (left, right), ()]


def _assert_build_matches(wbc, q, v, inp):
    mode = wbc._build(q, v, inp)
    ref = _reference_build(wbc, q, v, inp)
    for name, new, old in zip(("P", "g", "A", "b", "C", "lo", "up"),
                              (mode.P, mode.g, mode.A, mode.b, mode.C, mode.lo, mode.up), ref[:7], strict=True):
        np.testing.assert_array_equal(new, old, err_msg=name)


@pytest.mark.parametrize("seed", range(3))
def test_build_is_the_original_qp(icub, seed):
    r, cfg = icub
    rng = np.random.default_rng(seed)
    wbc = WholeBodyQP(r.model, cfg)
    for contacts in _modes(r):
        _assert_build_matches(wbc, *_case(r, rng, contacts))


def test_build_matches_over_a_mode_switching_sequence(icub):
    """One QP object reused: modes switch back and forth, buffers are rewritten in place."""
    r, cfg = icub
    rng = np.random.default_rng(7)
    wbc = WholeBodyQP(r.model, cfg)
    modes = _modes(r)
    for _ in range(25):
        contacts = modes[int(rng.integers(len(modes)))]
        _assert_build_matches(wbc, *_case(r, rng, contacts))


@pytest.mark.parametrize("seed", range(3))
def test_solution_is_the_original_solution(icub, seed):
    """Cold solves (a fresh QP per case) of the new build and of the original one agree.

    The QP data are bitwise equal (tests above); the solutions only to rounding, because proxsuite
    itself is not bitwise reproducible: the same matrices solved twice by two fresh QP objects in
    one process differ by ~1e-14 in vdot and ~1e-12 N in the forces (its work buffers' alignment).
    """
    r, cfg = icub
    rng = np.random.default_rng(100 + seed)
    for contacts in _modes(r)[:3]:
        q, v, inp = _case(r, rng, contacts, scale=0.5)
        res = WholeBodyQP(r.model, cfg).solve(q, v, inp)
        tau, vdot, forces, points, frames, residual = _reference_solve(WholeBodyQP(r.model, cfg), q, v, inp)
        np.testing.assert_allclose(res.tau, tau, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(res.vdot, vdot, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(res.contact_forces, forces, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(res.contact_points, points)
        assert res.contact_frames == frames
        assert res.dynamics_residual == pytest.approx(residual, abs=1e-9)


def test_results_do_not_alias_the_buffers(icub):
    r, cfg = icub
    rng = np.random.default_rng(3)
    wbc = WholeBodyQP(r.model, cfg)
    q, v, inp = _case(r, rng, r.sole_frames, scale=0.3)
    first = wbc.solve(q, v, inp)
    kept = {k: np.array(getattr(first, k)) for k in ("tau", "vdot", "contact_forces", "contact_points")}
    q2, v2, inp2 = _case(r, rng, r.sole_frames, scale=0.3)
    wbc.solve(q2, v2, inp2)
    for k, value in kept.items():
        np.testing.assert_array_equal(getattr(first, k), value, err_msg=k)


def test_a_task_weight_change_is_not_cached_away(icub):
    """The task-row layout is cached per mode; a changed task weight must reach the QP."""
    r, cfg = icub
    rng = np.random.default_rng(11)
    wbc = WholeBodyQP(r.model, cfg)
    q, v, inp = _case(r, rng, r.sole_frames)
    _assert_build_matches(wbc, q, v, inp)
    wbc.hand_task.weight = 3.0 * wbc.hand_task.weight
    _assert_build_matches(wbc, q, v, inp)
