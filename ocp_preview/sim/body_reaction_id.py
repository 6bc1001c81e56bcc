"""Identification of the body-reaction filter (Eq. B1, docs/formulation.md section 11) from the
linear closed loop of a whole-body QP (:mod:`ocp_preview.sim.qp_closed_loop`).

For every stiffness K of ``k_values`` (damping 2 sqrt(K)) the linear closed loop answers 5 N hand
force bumps (both horizontal directions, 0.2 and 0.5 s long, at the simulator's 1 ms step). The
filter is fitted to the closed loop's ZMP minus the rigid-arm ZMP (Eq. A2, the body held still)
on the closed loop's own hand: a least-squares ARX fit, per horizontal axis, from the hand force
and the hand acceleration (Savitzky-Golay second derivative of the hand position) along that
axis, zero initial conditions, one filter for every K. Robot-agnostic: a robot, the QP's
parameters and the arm terms at the nominal posture. Building the closed loops (2 nv QP solves
per K) takes most of the time: :func:`identify_body_reaction` measured 3.3 s for the 6 default K
on the iCub (2 shared cores, load 2.2), once per run, so it is not cached.

From a walk (:func:`identify_body_reaction_walking`): the same bumps and fit on the rigid walking
loop (:func:`~ocp_preview.sim.qp_closed_loop.rigid_walking_replay`): stretches of recorded
no-bump walks (:class:`WalkSegment`, one per K and support phase) replayed with each bump and
without, the residual the replay's ZMP difference minus Eq. A2 on its own hand difference, left
out of the fit where the two replays do not have the same soles in contact (a landing the bump
moved); each axis fitted on the bumps along it. 85-90 s on the iCub (4 K, 2 phases), so the
walk study identifies it once per run and can read it from a file.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from ocp_preview.errors import InvalidInputError
from ocp_preview.models.arm_zmp import ArmMomentumTerms, arm_momentum_terms, constrained_hand_mass, zmp_rigid_body_arm
from ocp_preview.models.body_reaction import TAPS, BodyReaction
from ocp_preview.models.hand import HandPreview, preview_hand
from ocp_preview.robot import Robot
from ocp_preview.scenario.scenario import ForceEvent
from ocp_preview.sim.qp_closed_loop import LandingDetection, StandingClosedLoop, rigid_walking_replay
from ocp_preview.wbc.qp import WbcInput, WbcParams

#: ARX orders of Eq. B1: poles, input taps per input.
ARX_POLES, ARX_TAPS = 2, TAPS
#: The filter's inputs in the order of its coefficients.
ARX_INPUTS = ("force", "hand-acceleration")
#: Sample period of the closed loop and of the filter (s).
SAMPLE_S = 1e-3
#: Identification bumps: (axis, duration s) with peak IDENT_PEAK_N, starting at BUMP_START_S and
#: followed by SETTLE_S of rest.
IDENT_BUMPS = ((1, 0.2), (1, 0.5), (0, 0.2), (0, 0.5))
IDENT_PEAK_N = 5.0
BUMP_START_S = 0.4
SETTLE_S = 0.6
#: Stiffnesses (1/s^2) of the closed loops the default identification uses (the standing sweep's).
DEFAULT_K_VALUES = (10.0, 20.0, 50.0, 100.0, 200.0, 500.0)
#: Savitzky-Golay window (samples) and order of the hand acceleration.
SAVGOL_WINDOW, SAVGOL_ORDER = 31, 3
#: Walking: samples within this time (s) of a step where the bump replay and the no-bump one do
#: not have the same soles in contact are left out of the fit.
CONTACT_GUARD_S = 0.02


@dataclass(frozen=True)
class IdentificationSample:
    """One closed-loop answer: force (n, 3) N; model_hand: the preview's hand (Eqs. 10-12, 1 ms)
    under it; zmp_closed_loop_m (n, 2) the closed loop's ZMP shift; hand_closed_loop_m (n, 3) its
    hand; residual_m (n, 2) its ZMP minus Eq. A2 on its hand; valid (n,) bool or None (every
    sample): the samples the fit may use (a fit row needs its sample and the two before valid)."""

    k_s2: float
    force_n: np.ndarray
    model_hand: HandPreview
    zmp_closed_loop_m: np.ndarray
    hand_closed_loop_m: np.ndarray
    residual_m: np.ndarray
    valid: np.ndarray | None = None


def bump_force(axis: int, duration_s: float, peak_n: float, start_s: float = BUMP_START_S,
               settle_s: float = SETTLE_S) -> np.ndarray:
    """(n, 3) a 1 - cos bump along ``axis`` at the 1 ms samples (N): rest, the bump, ``settle_s`` of rest."""
    n = int(round((start_s + duration_s + settle_s) / SAMPLE_S))
    return _sampled_bump(axis, start_s + duration_s / 2, duration_s, peak_n, n)


def _sampled_bump(axis: int, centre_s: float, duration_s: float, peak_n: float, n: int) -> np.ndarray:
    """(n, 3) the 1 - cos bump of ``peak_n`` (N) along ``axis`` centred at ``centre_s``, at the n
    samples k SAMPLE_S."""
    vec = [0.0, 0.0, 0.0]
    vec[axis] = peak_n
    event = ForceEvent(centre_s, duration_s, tuple(vec))
    return np.array([event.value(k * SAMPLE_S) for k in range(n)])


def hand_acceleration(hand_m: np.ndarray) -> np.ndarray:
    """(n, 3) second derivative of a 1 ms hand trajectory (Savitzky-Golay)."""
    return savgol_filter(hand_m, SAVGOL_WINDOW, SAVGOL_ORDER, deriv=2, delta=SAMPLE_S, axis=0)


def model_hand(k_s2: float, force_n: np.ndarray, arm: ArmMomentumTerms, me_kg: np.ndarray) -> HandPreview:
    """The preview's hand (Eqs. 10-12, from rest, reference held, C = 2 sqrt(K)) under ``force_n`` (n, 3)."""
    n = force_n.shape[0]
    e0, zero = arm.hand_0, np.zeros((n, 3))
    return preview_hand(np.full(n, k_s2), np.full(n, 2.0 * np.sqrt(k_s2)), e0_m=e0, ed0_m_s=np.zeros(3),
                        edd0_m_s2=np.zeros(3), a0_m_s2=np.zeros(3), f0_n=np.zeros(3), f_n=force_n,
                        eref_m=np.tile(e0, (n, 1)), edref_m_s=zero, eddref_m_s2=zero, me_kg=me_kg,
                        g_s1=np.zeros((3, 3)), dt_s=SAMPLE_S)


def zmp_shift_a2(arm: ArmMomentumTerms, e_m: np.ndarray, edd_m_s2: np.ndarray, force_n: np.ndarray) -> np.ndarray:
    """Eq. A2's ZMP (n, 2) minus its value at rest."""
    rest = zmp_rigid_body_arm(arm, arm.hand_0[None], np.zeros((1, 3)), np.zeros((1, 3)))[0]
    return zmp_rigid_body_arm(arm, e_m, edd_m_s2, force_n) - rest


def closed_loop_hand(loop: StandingClosedLoop, arm: ArmMomentumTerms, force_n: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The linear closed loop's (hand position, hand acceleration, ZMP shift) under ``force_n``."""
    r = loop.response(force_n, SAMPLE_S)
    hand = arm.hand_0 + r.hand_dev_m
    return hand, hand_acceleration(hand), r.zmp_shift_m


def identification_samples(loops: dict[float, StandingClosedLoop], arm: ArmMomentumTerms, me_kg: np.ndarray
                           ) -> list[IdentificationSample]:
    """Per K (the keys of ``loops``) and identification bump the closed loop's answer."""
    out = []
    for k_s2, loop in loops.items():
        for axis, duration in IDENT_BUMPS:
            force = bump_force(axis, duration, IDENT_PEAK_N)
            hand_cl, edd_cl, zmp_cl = closed_loop_hand(loop, arm, force)
            residual = zmp_cl - zmp_shift_a2(arm, hand_cl, edd_cl, force)
            out.append(IdentificationSample(float(k_s2), force, model_hand(k_s2, force, arm, me_kg), zmp_cl,
                                            hand_cl, residual))
    return out


def _arx_rows(y: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Regressors [y_{k-1..k-na}, u_k, u_{k-1}, ...] and targets y_k (zero initial conditions)."""
    n = len(y)
    ypad = np.concatenate([np.zeros(ARX_POLES), y])
    upad = np.vstack([np.zeros((ARX_TAPS - 1, u.shape[1])), u])
    past = np.column_stack([ypad[ARX_POLES - j - 1: ARX_POLES - j - 1 + n] for j in range(ARX_POLES)])
    taps = np.column_stack([upad[ARX_TAPS - 1 - j: ARX_TAPS - 1 - j + n] for j in range(ARX_TAPS)])
    return np.column_stack([past, taps]), y


def fit_arx(samples: Iterable[IdentificationSample], axis: int) -> np.ndarray:
    """Eq. B1's coefficients [a_1, a_2, (bF_m, bE_m) for m = 0, 1, 2] of the residual along ``axis``."""
    xs, ys = [], []
    for s in samples:
        edd = hand_acceleration(s.hand_closed_loop_m)
        x, y = _arx_rows(s.residual_m[:, axis], np.column_stack([s.force_n[:, axis], edd[:, axis]]))
        if s.valid is not None:
            ok = np.concatenate([np.ones(ARX_POLES, dtype=bool), np.asarray(s.valid, dtype=bool)])
            rows = np.all([ok[ARX_POLES - j: ARX_POLES - j + len(y)] for j in range(ARX_POLES + 1)], axis=0)
            x, y = x[rows], y[rows]
        xs.append(x)
        ys.append(y)
    theta, *_ = np.linalg.lstsq(np.vstack(xs), np.concatenate(ys), rcond=None)
    return theta


def body_reaction_from_arx(theta_x: np.ndarray, theta_y: np.ndarray) -> BodyReaction:
    """The filter of two coefficient vectors of :func:`fit_arx` (axes x, y)."""
    th = np.vstack([theta_x, theta_y])
    return BodyReaction(SAMPLE_S, th[:, :ARX_POLES], th[:, ARX_POLES::2], th[:, ARX_POLES + 1::2])


def push_axis(sample: IdentificationSample) -> int:
    """The horizontal axis (0 x, 1 y) the sample's force pushes along (its largest |F|)."""
    return int(np.argmax(np.abs(sample.force_n[:, :2]).max(axis=0)))


def fit_body_reaction(samples: list[IdentificationSample], pushed_axis_only: bool = False) -> BodyReaction:
    """Eq. B1 per axis fitted to the samples (one filter for every K); ``pushed_axis_only``: each
    axis on the samples pushed along it (the other samples' answer along it, which has no input
    of that axis, left out)."""
    def on(axis: int) -> list[IdentificationSample]:
        return [s for s in samples if push_axis(s) == axis] if pushed_axis_only else samples

    return body_reaction_from_arx(fit_arx(on(0), 0), fit_arx(on(1), 1))


def closed_loops(robot: Robot, params: WbcParams, k_values: Iterable[float]) -> dict[float, StandingClosedLoop]:
    """The linear closed loop of ``params`` at each K (C = 2 sqrt(K))."""
    ks = sorted({float(k) for k in k_values})
    if len(ks) < 1 or any(not np.isfinite(k) or k <= 0.0 for k in ks):
        raise InvalidInputError("k_values", f"expected positive stiffnesses, got {ks}")
    return {k: StandingClosedLoop(robot, params, k, 2.0 * np.sqrt(k)) for k in ks}


def identification_terms(robot: Robot) -> tuple[ArmMomentumTerms, np.ndarray]:
    """(arm terms with the Euclidean inverse, the contact-constrained hand mass) at the nominal posture."""
    arm = arm_momentum_terms(robot.model, robot.q_nominal, robot.hand_frame, robot.arm_joints, inverse="euclidean")
    me = constrained_hand_mass(robot.model, robot.q_nominal, robot.hand_frame, robot.sole_frames)
    return arm, me


def identify_body_reaction(robot: Robot, params: WbcParams, k_values: Iterable[float] = DEFAULT_K_VALUES
                           ) -> BodyReaction:
    """The body-reaction filter of ``robot`` under the QP ``params`` (module docstring)."""
    arm, me = identification_terms(robot)
    return fit_body_reaction(identification_samples(closed_loops(robot, params, k_values), arm, me))


@dataclass(frozen=True)
class WalkSegment:
    """A stretch of a recorded no-bump walk to replay (:func:`rigid_walking_replay`): ``k_s2`` the
    walk's hand stiffness (1/s^2, C = 2 sqrt(K) in its QP inputs); ``q0`` (nq,), ``v0`` (nv,) the
    state at its start; ``inputs`` the QP inputs recorded from there (one per 1 ms step);
    ``bump_centre_s`` the centre of the identification bumps after its start (s); ``landing``
    the contact-triggered landings of the replay (None: the record's contact sets)."""

    k_s2: float
    q0: np.ndarray
    v0: np.ndarray
    inputs: tuple[WbcInput, ...]
    bump_centre_s: float
    landing: LandingDetection | None = None


def segment_force(segment: WalkSegment, axis: int, duration_s: float, peak_n: float) -> np.ndarray:
    """(n, 3) a 1 - cos bump along ``axis`` centred at ``segment.bump_centre_s`` (N, 1 ms samples)."""
    half = duration_s / 2
    if not (half <= segment.bump_centre_s and segment.bump_centre_s + half <= len(segment.inputs) * SAMPLE_S):
        raise InvalidInputError("bump_centre_s", f"a {duration_s} s bump centred at {segment.bump_centre_s} s "
                                f"does not fit in the {len(segment.inputs) * SAMPLE_S:.3f} s segment")
    return _sampled_bump(axis, segment.bump_centre_s, duration_s, peak_n, len(segment.inputs))


def contact_match(base_impacts: tuple[int, ...], bump_impacts: tuple[int, ...], n: int, guard: int) -> np.ndarray:
    """(n,) bool: the steps where two replays have the same soles in contact, ``guard`` steps
    either side of a mismatch left out. Lift-offs are the record's in both, so they differ only
    by when a sole lands: the impacts one of them has and the other not, paired in time order,
    bound the mismatches (an unpaired last one lasts to the end)."""
    odd = sorted(set(base_impacts) ^ set(bump_impacts))
    ok = np.ones(n, dtype=bool)
    for i in range(0, len(odd), 2):
        stop = odd[i + 1] if i + 1 < len(odd) else n
        ok[max(0, odd[i] - guard): min(n, stop + guard + 1)] = False
    return ok


def walking_identification_samples(robot: Robot, params: WbcParams, segments: Sequence[WalkSegment],
                                   arm: ArmMomentumTerms, me_kg: np.ndarray,
                                   bumps: Iterable[tuple[int, float]] = IDENT_BUMPS,
                                   peak_n: float = IDENT_PEAK_N) -> list[IdentificationSample]:
    """Per segment and bump (axis, duration s) the rigid walking loop's answer: the replay with the
    bump minus without it, the residual its ZMP minus Eq. A2 on its own hand (``arm`` terms at the
    nominal posture), valid where both have the same soles in contact (:func:`contact_match`,
    CONTACT_GUARD_S either side)."""
    out = []
    guard = int(round(CONTACT_GUARD_S / SAMPLE_S))
    for seg in segments:
        n = len(seg.inputs)
        base = rigid_walking_replay(robot, params, seg.q0, seg.v0, seg.inputs, np.zeros((n, 3)), SAMPLE_S,
                                    seg.landing)
        for axis, duration in bumps:
            force = segment_force(seg, axis, duration, peak_n)
            bump = rigid_walking_replay(robot, params, seg.q0, seg.v0, seg.inputs, force, SAMPLE_S, seg.landing)
            hand = arm.hand_0 + (bump.hand_m - base.hand_m)
            zmp = bump.zmp_m - base.zmp_m
            residual = zmp - zmp_shift_a2(arm, hand, hand_acceleration(hand), force)
            out.append(IdentificationSample(float(seg.k_s2), force, model_hand(seg.k_s2, force, arm, me_kg), zmp,
                                            hand, residual, contact_match(base.impacts, bump.impacts, n, guard)))
    return out


def identify_body_reaction_walking(robot: Robot, params: WbcParams, segments: Sequence[WalkSegment]
                                   ) -> BodyReaction:
    """The body-reaction filter of ``robot`` under the QP ``params`` identified on the rigid
    walking loop over ``segments`` (module docstring; :func:`fit_body_reaction`, each axis on the
    bumps along it: on the walking robot a push moves the hand and the ZMP across it too, and
    that answer, with no input of its own axis, is not the filter's: docs/formulation.md
    section 11)."""
    if not segments:
        raise InvalidInputError("segments", "expected at least one walk segment")
    arm, me = identification_terms(robot)
    return fit_body_reaction(walking_identification_samples(robot, params, segments, arm, me),
                             pushed_axis_only=True)
