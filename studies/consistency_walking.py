"""The walking plant of the consistency study: the robot walks, one hand bump, against a no-bump baseline.

The robot walks the paper's short scenario (``studies.common.paper_scenario(robot, quick=True)``:
two steps; the hand follows the scenario's path) under a C1-like preview whose gain references
Kbar, Cbar are the case's K, C (held constant: C1 does not optimise them) and whose balance model
sees no hand force (Fec = 0), so the preview does not know the bump. The preview reads the CoM
reference it integrated itself (``com_feedback="reference"``): the CoM reference is then the same
in the bump run and in the baseline, and every difference between them is the passive response of
the whole-body QP and the robot to the bump, as on the standing robot (whose CoM reference is
constant).

One half-cosine bump, centred at a chosen instant of the walk (``PHASES``): ``single`` the middle
of the first single support, ``double`` the middle of the second double support. The scenario's
own force events are removed. Walking moves the ZMP, CoM and hand by themselves, so every
measured shift is the bump run minus the baseline run with the same K, C and QP, sample by
sample; samples where the two runs do not have the same feet in QP contact (a landing detected a
step apart), widened by ``CONTACT_GUARD_S``, and the run's last half window of the ZMP's median
filter are left out of the peaks. The ground force is the
momentum rate: the horizontal contact force is M cdd - F (CoM from the model at the simulated
state, second derivative by a Savitzky-Golay filter).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin
from scipy.signal import medfilt, savgol_filter

from ocp_preview.control.controllers import controller
from ocp_preview.control.preview import PreviewSettings
from ocp_preview.models.body_reaction import BodyReaction
from ocp_preview.robot import Robot
from ocp_preview.runs.walking import QpInputRecord, QpInputRecorder, WalkLog, run_walking
from ocp_preview.scenario.scenario import ForceEvent, Scenario
from ocp_preview.scenario.swing import foot_reference
from ocp_preview.sim import body_reaction_id as bri
from ocp_preview.sim.base import Simulator
from ocp_preview.sim.qp_closed_loop import LandingDetection, RigidWalk, rigid_walking_replay
from ocp_preview.solvers.registry import make_solver
from ocp_preview.studies.common import paper_scenario
from ocp_preview.studies.walk_four_controllers import horizon_for, walking_params
from ocp_preview.wbc.qp import WbcParams

PHASES = ("single", "double")
#: Samples within this time (s) of a contact mismatch between the bump run and the baseline are left out.
CONTACT_GUARD_S = 0.02
#: Time (s) measured after the end of the bump.
SETTLE_S = 0.6
#: Savitzky-Golay window (samples) of the CoM acceleration.
SAVGOL_WINDOW = 31
#: Median filter (samples, 1 ms each) of the raw ZMP: 1 ms contact spikes. The last half window of a
#: run is left out of the peaks: the filter pads there, and a spike in it passed as a shift.
ZMP_MEDIAN = 11
#: The rigid replay (``rigid_walking_variant``) starts this long (s) before the bump.
REPLAY_LEAD_S = 0.05


@dataclass(frozen=True)
class WalkingCase:
    """One walking bump: ``phase`` (PHASES), ``bump_s`` duration (s), ``axis`` (0 forward, 1
    lateral), ``peak_n`` peak (N), gains ``k_s2``, ``c_s1``."""

    phase: str
    bump_s: float
    axis: int
    peak_n: float
    k_s2: float
    c_s1: float


def walking_scenario(robot_name: str) -> Scenario:
    """The short paper walk on the robot, without its own force events."""
    return paper_scenario(robot_name, quick=True).with_changes(force_events=())


def bump_centre_s(scenario: Scenario, phase: str) -> float:
    """Centre (s) of the bump of ``phase``: middle of the first single support (``single``) or of
    the second double support (``double``)."""
    if phase == "single":
        return scenario.t_first_s + scenario.t_ds_s + 0.5 * (scenario.t_step_s - scenario.t_ds_s)
    if phase == "double":
        return scenario.t_first_s + scenario.t_step_s + 0.5 * scenario.t_ds_s
    raise ValueError(f"phase must be one of {PHASES}, got {phase!r}")


def bump_event(scenario: Scenario, case: WalkingCase) -> ForceEvent:
    vec = [0.0, 0.0, 0.0]
    vec[case.axis] = case.peak_n
    return ForceEvent(bump_centre_s(scenario, case.phase), case.bump_s, tuple(vec))


def case_duration_s(scenario: Scenario, case: WalkingCase) -> float:
    """Simulated time of a bump run (s): to the end of the bump plus SETTLE_S, within the walk."""
    end = bump_centre_s(scenario, case.phase) + 0.5 * case.bump_s + SETTLE_S
    return min(scenario.t_end_s, round(end / scenario.dt_s) * scenario.dt_s)


def run_walk(robot: Robot, sim: Simulator, scenario: Scenario, k_s2: float, c_s1: float, wbc: WbcParams,
             duration_s: float | None = None, recorder: QpInputRecorder | None = None) -> WalkLog:
    """One walk with constant gains (C1 with Kbar = k_s2, Cbar = c_s1), the CoM reference fed back;
    ``recorder``: keeps what the QP was given at every step."""
    settings = PreviewSettings.for_robot(robot.geometry, n_steps=horizon_for(robot), kbar_s2=k_s2, cbar_s1=c_s1)
    params = replace(walking_params(robot, "reference"), wbc=wbc)
    return run_walking(robot, sim, scenario, controller("C1"), settings, make_solver("fast"), params,
                       duration_s=duration_s, recorder=recorder)


def hand_positions(robot: Robot, q: np.ndarray) -> np.ndarray:
    """(n, 3) hand frame position (m) at each configuration of ``q`` (n, nq)."""
    model = robot.model
    data = model.createData()
    fid = model.getFrameId(robot.hand_frame)
    out = np.empty((q.shape[0], 3))
    for i, qi in enumerate(q):
        pin.forwardKinematics(model, data, qi)
        out[i] = pin.updateFramePlacement(model, data, fid).translation
    return out


@dataclass(frozen=True)
class WalkingDifference:
    """Bump run minus baseline over the bump run's samples (n): ``t_s``, ``zmp_m`` (n, 2, the raw
    ZMP median-filtered over ZMP_MEDIAN ms), ``com_m``, ``hand_m`` (n, 3), ``ground_force_n`` (n, 3,
    momentum rate minus the hand force), ``hand_force_n`` (n, 3) the bump, ``valid`` (n,) the
    samples with the same feet in QP contact in both runs (guarded), and not in the filter's
    padded end, ``window`` (n,) from the bump start on."""

    t_s: np.ndarray
    zmp_m: np.ndarray
    com_m: np.ndarray
    hand_m: np.ndarray
    ground_force_n: np.ndarray
    hand_force_n: np.ndarray
    valid: np.ndarray
    window: np.ndarray


def walking_difference(robot: Robot, bump: WalkLog, base: WalkLog, t_bump_start_s: float,
                       dt_s: float) -> WalkingDifference:
    """The sample-by-sample difference of a bump run and its baseline (module docstring)."""
    n = min(len(bump.t_s), len(base.t_s))
    if not np.allclose(bump.t_s[:n], base.t_s[:n]):
        raise ValueError("bump run and baseline are not on the same time grid")
    zmp = np.column_stack([medfilt(np.nan_to_num(x.zmp_raw[:n, j]), ZMP_MEDIAN) for x in (bump, base)
                           for j in (0, 1)])
    d_zmp = zmp[:, :2] - zmp[:, 2:]
    d_com = bump.com[:n] - base.com[:n]
    d_hand = hand_positions(robot, bump.q[:n]) - hand_positions(robot, base.q[:n])
    d_cdd = savgol_filter(d_com, SAVGOL_WINDOW, 3, deriv=2, delta=dt_s, axis=0)
    d_force = bump.hand_force[:n] - base.hand_force[:n]
    ground = robot.mass_kg * d_cdd - d_force
    mismatch = np.any(bump.qp_contacts[:n] != base.qp_contacts[:n], axis=1)
    guard = int(round(CONTACT_GUARD_S / dt_s))
    bad = np.convolve(mismatch.astype(float), np.ones(2 * guard + 1), mode="same") > 0
    bad[n - ZMP_MEDIAN // 2:] = True  # the median filter's padded end
    return WalkingDifference(bump.t_s[:n], d_zmp, d_com, d_hand, ground, d_force, ~bad,
                             bump.t_s[:n] >= t_bump_start_s)


def signed_peak(x: np.ndarray) -> float:
    """The value of largest magnitude (its sign kept), NaN samples skipped."""
    i = int(np.nanargmax(np.abs(x)))
    return float(x[i])


def measure_walking(diff: WalkingDifference, axis: int) -> dict:
    """Peak shifts along ``axis`` (signed), over the valid samples from the bump start on."""
    sel = diff.valid & diff.window
    return {
        "zmp_shift_measured_m": signed_peak(diff.zmp_m[sel, axis]),
        "com_dev_measured_m": signed_peak(diff.com_m[sel, axis]),
        "hand_dev_measured_m": signed_peak(diff.hand_m[sel, axis]),
        "ground_force_measured_n": signed_peak(diff.ground_force_n[sel, axis]),
        "contact_mismatch_samples": int(np.sum(diff.window & ~diff.valid)),
    }


def landing_detection(robot: Robot, scenario: Scenario, k0: int, n: int, dt_s: float) -> LandingDetection:
    """Contact-triggered landings for a rigid replay of steps k0..n-1 of a walk of ``run_walk``: the
    plan's contact phases on the walking loop's grid, its landing threshold and descent."""
    p = walking_params(robot, "reference")
    t = dt_s * np.arange(1, n + 1)
    planned = {robot.right_sole_frame: foot_reference(scenario, "right", t, p.swing_clearance_m).planned_contact[k0:],
               robot.left_sole_frame: foot_reference(scenario, "left", t, p.swing_clearance_m).planned_contact[k0:]}
    return LandingDetection(planned, p.landing_min_contacts, p.landing_descent_m_s)


def rigid_walking_variant(robot: Robot, params: WbcParams, record: QpInputRecord, diff: WalkingDifference,
                          t_bump_start_s: float, axis: int, dt_s: float,
                          cache: dict[tuple, RigidWalk] | None = None, baseline: WalkLog | None = None,
                          scenario: Scenario | None = None) -> dict:
    """Peaks along ``axis`` of the rigid walking loop (``sim.qp_closed_loop.rigid_walking_replay``):
    the baseline's recorded QP inputs (``record``) replayed on the rigid-body robot from the
    baseline's state REPLAY_LEAD_S before the bump, with the bump (``diff.hand_force_n``) minus
    without, the ZMP median-filtered as the measured one, over the samples the measurement uses
    (valid, from the bump start on). ``cache`` keeps the no-bump replays of this ``record``
    (keyed by start and length). With ``baseline`` (the DART walk ``record`` is from) also the
    replay's own drift from it over those samples: largest |CoM| and |ZMP| difference (m). With
    ``scenario`` (the walk's) the replays land by themselves (``landing_detection``), else on the
    record's landings."""
    n = len(diff.t_s)
    k0 = int(round((t_bump_start_s - REPLAY_LEAD_S) / dt_s))
    if not (0 <= k0 < n and abs(record.t_s[k0] - k0 * dt_s) < 1e-9 and len(record.inputs) >= n):
        raise ValueError(f"the record does not cover steps {k0}..{n} of the bump run")
    q0, v0, inputs = record.q[k0], record.v[k0], record.inputs[k0:n]
    landing = None if scenario is None else landing_detection(robot, scenario, k0, n, dt_s)
    key = (k0, n, landing is not None)
    base = None if cache is None else cache.get(key)
    if base is None:
        base = rigid_walking_replay(robot, params, q0, v0, inputs, np.zeros((n - k0, 3)), dt_s, landing)
        if cache is not None:
            cache[key] = base
    bump = rigid_walking_replay(robot, params, q0, v0, inputs, diff.hand_force_n[k0:], dt_s, landing)
    zmp = medfilt(bump.zmp_m[:, axis], ZMP_MEDIAN) - medfilt(base.zmp_m[:, axis], ZMP_MEDIAN)  # as measured
    sel = (diff.valid & diff.window)[k0:]
    out = {"zmp_shift_predicted_m": signed_peak(zmp[sel]),
           "zmp_shift_unfiltered_predicted_m": signed_peak((bump.zmp_m - base.zmp_m)[sel, axis]),
           "com_dev_predicted_m": signed_peak((bump.com_m - base.com_m)[sel, axis]),
           "body_com_dev_predicted_m": signed_peak((bump.body_com_m - base.body_com_m)[sel, axis]),
           "hand_dev_predicted_m": signed_peak((bump.hand_m - base.hand_m)[sel, axis]),
           "ground_force_predicted_n": signed_peak((bump.ground_force_n - base.ground_force_n)[sel, axis]),
           "replay_start_s": k0 * dt_s, "impact_steps": [k0 + i for i in base.impacts],
           "bump_impact_steps": [k0 + i for i in bump.impacts], "landing": "detected" if landing else "recorded"}
    if baseline is not None:
        switch = np.flatnonzero(np.any(baseline.qp_contacts[1:n] & ~baseline.qp_contacts[:n - 1], axis=1)) + 1
        out["dart_landing_steps"] = [int(i) for i in switch if i >= k0]  # the walking loop's QP landings
        dart_zmp = medfilt(np.nan_to_num(baseline.zmp_raw[k0:n, axis]), ZMP_MEDIAN)
        out["replay_drift_com_m"] = float(np.abs(base.com_m - baseline.com[k0:n])[sel].max())
        out["replay_drift_zmp_m"] = float(np.abs(medfilt(base.zmp_m[:, axis], ZMP_MEDIAN) - dart_zmp)[sel].max())
    return out


#: Stiffnesses (1/s^2) of the walks :func:`walking_body_reaction` identifies on.
IDENT_K_VALUES = (20.0, 50.0, 100.0, 200.0)


def identification_segments(robot: Robot, sim: Simulator, scenario: Scenario, params: WbcParams,
                            k_values: tuple[float, ...] = IDENT_K_VALUES,
                            phases: tuple[str, ...] = PHASES) -> list[bri.WalkSegment]:
    """Per K one no-bump walk of :func:`run_walk` (its QP inputs recorded) and per phase the stretch
    a replay with the identification bumps needs: from REPLAY_LEAD_S before the longest bump to
    SETTLE_S after it (within the walk), contact-triggered landings (:func:`landing_detection`)."""
    dt = sim.dt_s
    if abs(dt - bri.SAMPLE_S) > 1e-12:
        raise ValueError(f"the simulator's step must be the filter's {bri.SAMPLE_S} s, got {dt}")
    longest = max(d for _, d in bri.IDENT_BUMPS)
    centres = {ph: bump_centre_s(scenario, ph) for ph in phases}
    t_end = min(scenario.t_end_s, max(centres.values()) + longest / 2 + SETTLE_S)
    out = []
    for K in k_values:
        recorder = QpInputRecorder()
        run_walk(robot, sim, scenario, K, 2.0 * np.sqrt(K), params, t_end, recorder)
        record = recorder.build()
        for ph in phases:
            k0 = int(round((centres[ph] - longest / 2 - REPLAY_LEAD_S) / dt))
            n = min(len(record.inputs), int(round((centres[ph] + longest / 2 + SETTLE_S) / dt)))
            out.append(bri.WalkSegment(float(K), record.q[k0], record.v[k0], record.inputs[k0:n],
                                       centres[ph] - k0 * dt, landing_detection(robot, scenario, k0, n, dt)))
    return out


def walking_body_reaction(robot: Robot, params: WbcParams, k_values: tuple[float, ...] = IDENT_K_VALUES,
                          phases: tuple[str, ...] = PHASES) -> BodyReaction:
    """The body-reaction filter identified on the walking robot (``bri.identify_body_reaction_walking``
    on :func:`identification_segments` of the short paper walk in DART)."""
    from ocp_preview.sim.dart import DartSimulator

    sim = DartSimulator(robot.urdf_xml, robot.model, robot.hand_frame)
    segments = identification_segments(robot, sim, walking_scenario(robot.name), params, k_values, phases)
    return bri.identify_body_reaction_walking(robot, params, segments)
