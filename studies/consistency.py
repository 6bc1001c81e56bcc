"""Study: does the DART whole-body robot answer the hand gains K, C as the preview's models say?

A robot (``--robot``, default the iCub) stands in DART under the whole-body QP; one half-cosine
bump pushes the right hand (lateral +y or forward +x, peak 5 or 10 N on the paper's robot, scaled
by the mass ratio on another robot as in the walking study, 0.2 or 0.5 s) with constant gains K,
C = 2 sqrt(K).
Per case: measured peak ZMP shift (median-filtered over 11 ms, against the quiet mean before the
bump), whole-body CoM deviation, hand deviation and the change of the horizontal ground force,
all along the push, against what the models predict for the same K, C, F
(:mod:`ocp_preview.models.standing_response`). Two modes, each a QP configuration plus a model:

- ``paper``: the walking loop's QP (whole-body CoM task 100/20 weight 100, hand weight 10);
  Eq. 1 with Fec = F - Me edd (Eq. 9) at CoM height, fixed-base Me (docs/formulation.md section 3).
- ``consistent``: the QP tracks the CoM of the body without the hand's arm (``Robot.arm_joints``,
  stiffer, 400/40),
  realises the hand impedance more closely (hand weight 1000) and holds the arm's redundant
  direction (elbow swivel) in the null space of the hand task (400/40, weight 10), so the hand
  mass stays what the model assumes; the model (``--consistent-model``) is the linearised closed
  loop of that QP (:mod:`ocp_preview.sim.qp_closed_loop`, default) or the still body with a
  moving arm (Eq. A2: full F at the hand, the arm's weight shift and moment of momentum from
  Pinocchio, the hand motion distributed over the arm by the pseudo-inverse the QP realises),
  hand mass Me of the contact-constrained robot.

Per case also the predictions of every balance model and hand mass (``variants``: the
issue's causes (b) point of application, (c) the joints Me counts; with
``--rigid-closed-loop`` or ``--quick`` the QP's closed loop on the rigid-body robot, not
linearised, and ``linearisation``: linear vs rigid vs DART), and the impedance the QP realised
along the push: the constant-mass fit m edd + k (e - e0) + c ed = F (K_r = k / m, or k over the
model's mass) and the configuration-aware one edd + K_r (e - e0) + C_r ed = [Me_c(q)^-1 F]
(``K_r_accel``: the force adds Me_c^-1 F, the contact-constrained inverse hand mass at each
sample's q, to the hand acceleration the QP commands).

The walking plant (``--plants walking``, :mod:`ocp_preview.studies.consistency_walking`): the
robot walks the paper's short scenario under a C1 preview with Kbar, Cbar = K, C that does not
know the bump; one bump centred in the middle of the first single support or of the second double
support (``--phases``); every shift is the bump run minus a no-bump baseline with the same K, C
and mode, sample by sample; predicted by the same models over the bump.

``results.json``: ``robot`` (its name), ``robot_terms`` (its mass, arm terms and hand masses),
``cases`` (the keys of docs/whole_body.md, ``plant`` standing or walking, ``phase``), ``summary``
per mode (and per plant under ``plants``) and variant (sign agreement of dZMP/dK between
consecutive K, median and worst relative error, falls, realised K / K for K in [20, 200]:
``realised_K_ratio_20_200`` of the configuration-aware fit, ``..._constant_mass`` of the other);
figures ``zmp_vs_K_<mode>.png``, ``hand_vs_K_<mode>.png``. ``--resume`` keeps the cases already
in results.json when the configuration is the same.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.signal import medfilt, savgol_filter
from tqdm import tqdm

from ocp_preview.argparsing import OneLineParser, non_negative_float, positive_float
from ocp_preview.io import json_safe, write_json_atomic
from ocp_preview.models.arm_reach import hand_reach_m
from ocp_preview.models.arm_zmp import arm_momentum_terms, constrained_hand_mass, constrained_inverse_hand_mass
from ocp_preview.models.standing_response import BALANCE_MODELS, predict_standing
from ocp_preview.robots import load_robot
from ocp_preview.runs import modes
from ocp_preview.runs.walking import QpInputRecorder
from ocp_preview.scenario.scenario import ForceEvent
from ocp_preview.sim.body_reaction_id import bump_force
from ocp_preview.sim.dart import DartSimulator
from ocp_preview.sim.qp_closed_loop import ClosedLoopResponse, StandingClosedLoop, rigid_closed_loop_response
from ocp_preview.sim.standing import StandingLog, StandingRunConfig, run_standing
from ocp_preview.studies import consistency_walking as cw
from ocp_preview.studies.common import PAPER_ROBOT, add_robot_option, same_config
from ocp_preview.wbc.operational_space import hand_operational_space
from ocp_preview.wbc.partial_com import partial_com_position
from ocp_preview.wbc.qp import WbcParams

MODES = ("paper", "consistent")
PLANTS = ("standing", "walking")
DIRECTIONS = {"lateral": 1, "forward": 0}
#: Quiet window before the bump (s) for the baselines, bump start (s), settle time after (s).
BASELINE_S = (0.15, 0.35)
BUMP_START_S = 0.4
SETTLE_S = 0.6


def qp_params(mode: str, arm_joints: tuple[str, ...]) -> WbcParams:
    """Whole-body QP of a mode (module docstring; :func:`ocp_preview.runs.modes.qp_params`);
    ``arm_joints``: the hand's arm, shoulder first (``Robot.arm_joints``)."""
    return modes.qp_params(mode, arm_joints)


#: Model of each mode: (balance model, hand mass).
MODE_MODEL = {"paper": ("serial", "fixed-base"), "consistent": ("closed-loop", "constrained")}
#: ``--consistent-model``: the consistent mode's model, the linearised closed loop of the QP
#: (:mod:`ocp_preview.sim.qp_closed_loop`) or the still body with a moving arm (Eq. A2).
CONSISTENT_MODELS = {"closed-loop": ("closed-loop", "constrained"), "still-body": ("rigid-arm", "constrained")}


class ClosedLoops:
    """The linearised closed loop of each (mode, K, C), built once per process."""

    def __init__(self, robot) -> None:
        self.robot = robot
        self._loops: dict[tuple, StandingClosedLoop] = {}

    def __call__(self, mode: str, K: float, C: float) -> StandingClosedLoop:
        key = (mode, float(K), float(C))
        if key not in self._loops:
            self._loops[key] = StandingClosedLoop(self.robot, qp_params(mode, self.robot.arm_joints), K, C)
        return self._loops[key]


def force_scale(robot_name: str) -> float:
    """Factor (-) on the bump peaks on ``robot_name``: its mass over the paper robot's (1 on it)."""
    if robot_name == PAPER_ROBOT:
        return 1.0
    return load_robot(robot_name).mass_kg / load_robot(PAPER_ROBOT).mass_kg


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="ocp-preview study consistency", description="A robot standing in DART: measured vs "
                      "predicted response to the hand gains.")
    p.add_argument("--out", type=Path, default=Path("results/consistency"))
    p.add_argument("--quick", action="store_true",
                   help="K in {20, 100, 500}, one 0.5 s lateral bump of 5 N (walking: in single support); "
                   "with --rigid-closed-loop")
    p.add_argument("--resume", action="store_true",
                   help="keep finished cases (every mode) of the same sweep configuration")
    p.add_argument("--mode", choices=(*MODES, "both"), default="both")
    p.add_argument("--k-values", type=positive_float, nargs="+", default=[10.0, 20.0, 50.0, 100.0, 200.0, 500.0])
    p.add_argument("--bumps", type=positive_float, nargs="+", default=[0.2, 0.5], help="bump durations (s)")
    p.add_argument("--directions", nargs="+", choices=tuple(DIRECTIONS), default=list(DIRECTIONS))
    p.add_argument("--peaks", type=positive_float, nargs="+", default=[5.0, 10.0],
                   help="bump peaks (N) on the paper's robot; on another robot scaled by the mass ratio "
                   "(to 0.01 N), as the walking study scales its forces")
    p.add_argument("--damping", type=non_negative_float, default=None, help="C (s^-1); default 2 sqrt(K)")
    p.add_argument("--plants", nargs="+", choices=PLANTS, default=list(PLANTS),
                   help="standing, walking (studies.consistency_walking) or both (default)")
    p.add_argument("--phases", nargs="+", choices=cw.PHASES, default=list(cw.PHASES),
                   help="walking: bump centred in the middle of the first single support or of the second "
                   "double support (--quick: single)")
    p.add_argument("--consistent-model", choices=tuple(CONSISTENT_MODELS), default="closed-loop",
                   help="the consistent mode's model: the linearised closed loop of its QP (default) or the "
                   "still body with a moving arm")
    p.add_argument("--rigid-closed-loop", action="store_true",
                   help="also the variant rigid-closed-loop: the QP on the rigid-body robot, not linearised "
                   "(standing: from rest, with the linearisation errors; walking: the no-bump walk's recorded QP "
                   "inputs replayed from its state before the bump, with and without the bump, contact-triggered "
                   "landings); about as slow as the simulation")
    p.add_argument("--no-progress", action="store_true")
    add_robot_option(p)
    return p


def fit_impedance(t_s: np.ndarray, dev_m: np.ndarray, force_n: np.ndarray, dt_s: float, m_model: float,
                  t_min_s: float) -> dict:
    """Constant-mass least-squares fit of m edd + k dev + c ded = F along one axis for t > ``t_min_s``:
    ``dev_m`` the hand deviation (m), ``force_n`` the hand force (N); K_r = k / m (m fitted) and
    K_r_model_mass = k / m_model (the model's hand mass along the axis)."""
    ed = savgol_filter(dev_m, 31, 3, deriv=1, delta=dt_s)
    edd = savgol_filter(dev_m, 31, 3, deriv=2, delta=dt_s)
    w = t_s > t_min_s
    A = np.column_stack([edd, dev_m, ed])[w]
    (m, k, c), *_ = np.linalg.lstsq(A, force_n[w], rcond=None)
    return {"m_kg": float(m), "k_n_m": float(k), "c_n_s_m": float(c), "K_r": float(k / m),
            "C_r": float(c / m), "K_r_model_mass": float(k / m_model), "C_r_model_mass": float(c / m_model)}


def fit_impedance_acceleration(t_s: np.ndarray, dev_m: np.ndarray, accel_force_m_s2: np.ndarray, dt_s: float,
                               t_min_s: float) -> dict:
    """Configuration-aware least-squares fit of edd + K_r dev + C_r ded = a_F along one axis for
    t > ``t_min_s``: ``dev_m`` the hand deviation (m), ``accel_force_m_s2`` a_F = [Me_c(q)^-1 F]
    along the axis at each sample's configuration (:func:`hand_force_acceleration`). K_r_accel
    (s^-2), C_r_accel (s^-1) and the rms residual (m/s^2)."""
    ed = savgol_filter(dev_m, 31, 3, deriv=1, delta=dt_s)
    edd = savgol_filter(dev_m, 31, 3, deriv=2, delta=dt_s)
    w = t_s > t_min_s
    A = np.column_stack([dev_m, ed])[w]
    rhs = (accel_force_m_s2 - edd)[w]
    (k, c), *_ = np.linalg.lstsq(A, rhs, rcond=None)
    rms = float(np.sqrt(np.mean(np.square(A @ np.array([k, c]) - rhs))))
    return {"K_r_accel": float(k), "C_r_accel": float(c), "accel_fit_rms_m_s2": rms}


def hand_force_acceleration(robot, q: np.ndarray, force_n: np.ndarray,
                            contacts: np.ndarray | None = None) -> np.ndarray:
    """(n, 3) a_F = Me_c(q_k)^-1 F_k (m/s^2): the hand acceleration the force adds to what the QP
    commands (the QP does not know F), with the contact-constrained inverse hand mass at each
    logged configuration ``q`` (n, nq); ``contacts`` (n, 2) bool, the soles in contact
    (``Robot.sole_frames`` order; default both)."""
    model = robot.model
    data = model.createData()
    hand_id = model.getFrameId(robot.hand_frame)
    sole_ids = [model.getFrameId(f) for f in robot.sole_frames]
    f = np.asarray(force_n, dtype=float)
    out = np.zeros_like(f)
    for k in np.flatnonzero(np.any(f != 0.0, axis=1)):
        ids = sole_ids if contacts is None else [i for i, on in zip(sole_ids, contacts[k], strict=True) if on]
        out[k] = constrained_inverse_hand_mass(model, data, q[k], hand_id, ids) @ f[k]
    return out


def realised_impedance(robot, log: StandingLog, axis: int, dt_s: float, m_model: float) -> dict:
    """The impedance the QP realised on a standing run (t > 0.1 s, e - e0): the constant-mass fit
    (``fit_impedance``) and the configuration-aware one (``fit_impedance_acceleration``)."""
    dev = log.hand[:, axis] - log.hand_ref[axis]
    a_f = hand_force_acceleration(robot, log.q, log.hand_force)[:, axis]
    return {**fit_impedance(log.t_s, dev, log.hand_force[:, axis], dt_s, m_model, 0.1),
            **fit_impedance_acceleration(log.t_s, dev, a_f, dt_s, 0.1)}


def measure(log: StandingLog, axis: int) -> dict:
    """Peak shifts along ``axis`` of a run (signed: the value of largest magnitude)."""
    t = log.t_s
    base = (t >= BASELINE_S[0]) & (t < BASELINE_S[1])
    zmp = medfilt(log.zmp_raw[:, axis], 11)  # 1 ms contact spikes (docs/whole_body.md)
    ground = medfilt(log.ground_force[:, axis], 11)
    after = t >= BASELINE_S[1]
    return {
        "zmp_shift_measured_m": cw.signed_peak((zmp - zmp[base].mean())[after]),
        "com_dev_measured_m": cw.signed_peak((log.com[:, axis] - log.com[base, axis].mean())[after]),
        "hand_dev_measured_m": cw.signed_peak((log.hand[:, axis] - log.hand_ref[axis])[after]),
        "ground_force_measured_n": cw.signed_peak((ground - ground[base].mean())[after]),
    }


def body_com_shift(robot, log: StandingLog, axis: int) -> float:
    """Peak shift (m) along ``axis`` of the CoM of the body without the arm (``Robot.arm_joints``),
    against its quiet mean before the bump (every 5th sample)."""
    t = log.t_s[::5]
    c = np.array([partial_com_position(robot.model, q, robot.arm_joints[0])[axis] for q in log.q[::5]])
    base = (t >= BASELINE_S[0]) & (t < BASELINE_S[1])
    return cw.signed_peak((c - c[base].mean())[t >= BASELINE_S[1]])


def response_peaks(r: ClosedLoopResponse, axis: int) -> dict:
    """Signed peaks along ``axis`` of a closed-loop response (linear or rigid), the predicted keys."""
    return {"zmp_shift_predicted_m": cw.signed_peak(r.zmp_shift_m[:, axis]),
            "com_dev_predicted_m": cw.signed_peak(r.com_shift_m[:, axis]),
            "body_com_dev_predicted_m": cw.signed_peak(r.body_com_shift_m[:, axis]),
            "hand_dev_predicted_m": cw.signed_peak(r.hand_dev_m[:, axis]),
            "ground_force_predicted_n": cw.signed_peak(r.ground_force_n[:, axis])}


def predict(K: float, C: float, force: np.ndarray, axis: int, terms: dict, balance: str,
            hand_mass: str, inverse: str = "euclidean", loop: StandingClosedLoop | None = None) -> dict:
    """Predicted peaks along ``axis`` of a balance model (``BALANCE_MODELS`` with a hand mass, or
    ``closed-loop``: the response of ``loop``, which models the hand too) under ``force`` (n, 3)."""
    if balance == "closed-loop":
        return response_peaks(loop.response(force, 1e-3), axis)
    pred = predict_standing(K, C, force, 1e-3, terms["me"][hand_mass], terms["arm"][inverse],
                            terms["z"], balance)
    return {
        "zmp_shift_predicted_m": cw.signed_peak(pred.zmp_shift_m[:, axis]),
        "com_dev_predicted_m": cw.signed_peak(pred.com_shift_m[:, axis]) if np.any(pred.com_shift_m) else 0.0,
        "hand_dev_predicted_m": cw.signed_peak(pred.hand_dev_m[:, axis]),
        "ground_force_predicted_n": cw.signed_peak(-pred.ground_force_n[:, axis]),
    }


HORIZON_STEPS = (10, 25, 50)
PREVIEW_DT_S = 0.01


def horizon_check(log: StandingLog, axis: int, K: float, C: float, terms: dict, balance: str,
                  hand_mass: str, dt_s: float) -> dict:
    """Horizon-long prediction check (on the standing robot): from every
    50 ms of the run, the preview's hand model (Eqs. 10-12 at the preview's dt = 0.01 s, from the
    measured e, ed, edd, with the known force) and the mode's ZMP model (increment from the
    measured ZMP at the start) predict steps i = 10, 25, 50; rms error against what DART then
    measured, along ``axis`` (m)."""
    from ocp_preview.models.arm_zmp import zmp_rigid_body_arm
    from ocp_preview.models.hand import preview_hand

    me = terms["me"][hand_mass]
    arm = terms["arm"]["euclidean"]
    stride = int(round(PREVIEW_DT_S / dt_s))
    n_max = max(HORIZON_STEPS)
    ed_all = savgol_filter(log.hand, 31, 3, deriv=1, delta=dt_s, axis=0)
    edd_all = savgol_filter(log.hand, 31, 3, deriv=2, delta=dt_s, axis=0)
    zmp_f = medfilt(log.zmp_raw[:, axis], 11)
    mg = arm.mass_kg * 9.81

    def zmp_model(e, edd, f):
        if balance == "rigid-arm":
            return zmp_rigid_body_arm(arm, e, edd, f)[:, axis]
        fec = f - edd @ me.T
        return terms["z"] * fec[:, axis] / (mg - fec[:, 2])

    err_hand = {i: [] for i in HORIZON_STEPS}
    err_zmp = {i: [] for i in HORIZON_STEPS}
    last = len(log.t_s) - 1 - n_max * stride
    for k in range(int(0.2 / dt_s), last, int(0.05 / dt_s)):
        steps = k + stride * np.arange(1, n_max + 1)
        f = log.hand_force[steps]
        e_ref = np.tile(log.hand_ref, (n_max, 1))
        zero = np.zeros((n_max, 3))
        a0 = K * (log.hand_ref - log.hand[k]) - C * ed_all[k]
        hp = preview_hand(np.full(n_max, K), np.full(n_max, C), e0_m=log.hand[k], ed0_m_s=ed_all[k],
                          edd0_m_s2=edd_all[k], a0_m_s2=a0, f0_n=log.hand_force[k], f_n=f,
                          eref_m=e_ref, edref_m_s=zero, eddref_m_s2=zero, me_kg=me,
                          g_s1=np.zeros((3, 3)), dt_s=PREVIEW_DT_S)
        p0 = zmp_model(log.hand[k][None], edd_all[k][None], log.hand_force[k][None])[0]
        p = zmp_f[k] + zmp_model(hp.e_m, hp.edd_m_s2, f) - p0
        for i in HORIZON_STEPS:
            err_hand[i].append(hp.e_m[i - 1, axis] - log.hand[steps[i - 1], axis])
            err_zmp[i].append(p[i - 1] - zmp_f[steps[i - 1]])
    rms = lambda x: float(np.sqrt(np.mean(np.square(x)))) if x else float("nan")  # noqa: E731
    return {str(i): {"hand_rms_m": rms(err_hand[i]), "zmp_rms_m": rms(err_zmp[i])} for i in HORIZON_STEPS}


def summarise(cases: list[dict], key_pred: str = "zmp_shift_predicted_m",
              key_meas: str = "zmp_shift_measured_m") -> dict:
    """Sign agreement of dZMP/dK between consecutive K per group, relative magnitude errors."""
    groups: dict[tuple, list[dict]] = {}
    for c in cases:
        groups.setdefault((c["plant"], c.get("phase"), c["direction"], c["bump_s"], c["peak_n"]), []).append(c)
    agree = total = 0
    for rows in groups.values():
        rows = sorted(rows, key=lambda r: r["K"])
        for a, b in zip(rows, rows[1:], strict=False):
            dm = abs(b[key_meas]) - abs(a[key_meas])
            dp = abs(b[key_pred]) - abs(a[key_pred])
            total += 1
            agree += int(np.sign(dm) == np.sign(dp))
    rel = [abs(c[key_pred] - c[key_meas]) / abs(c[key_meas]) for c in cases if abs(c[key_meas]) > 0]
    return {"sign_agreement": agree, "sign_pairs": total,
            "sign_fraction": agree / total if total else float("nan"),
            "rel_error_median": float(np.median(rel)) if rel else float("nan"),
            "rel_error_worst": float(np.max(rel)) if rel else float("nan"), "n_cases": len(cases)}


def _minimax_scale(peaks_n: np.ndarray, measured_m: np.ndarray) -> tuple[float, float]:
    """(a, e): the response per newton a of a force-linear model (prediction a * peak) that
    minimises the worst relative error e = max_j |a p_j - m_j| / |m_j| (exact: the optimum of this
    maximum of V-shaped functions of a is a vertex or the crossing of two of them)."""
    r, s = peaks_n / np.abs(measured_m), np.sign(measured_m)
    candidates = list(s / r) + [(s[i] + s[j]) / (r[i] + r[j]) for i in range(len(r)) for j in range(len(r)) if i != j]
    errors = [float(np.max(np.abs(a * r - s))) for a in candidates]
    k = int(np.argmin(errors))
    return float(candidates[k]), errors[k]


def force_linear_limits(cases: list[dict], key_meas: str = "zmp_shift_measured_m") -> dict:
    """What no model whose ZMP shift is linear in the force can beat on these measurements.

    Such a model scales its prediction with the bump's peak, so for one plant, phase, direction,
    bump duration and pair of consecutive K its sign of d|ZMP|/dK is the same at every peak: where
    the measured signs differ between peaks, it agrees with at most the larger count.
    ``sign_agreement_max`` of ``sign_pairs`` (as :func:`summarise` counts them) is that bound;
    ``sign_flips`` lists the pairs whose measured sign changes with the peak. Per (plant, phase,
    direction, bump, K) the best force-linear prediction has worst relative error
    ``rel_error_worst_min`` over its peaks (:func:`_minimax_scale`); the sweep's bound is the
    largest of these (``rel_error_worst_case``)."""
    groups: dict[tuple, dict[float, list[dict]]] = {}
    for c in cases:
        key = (c["plant"], c.get("phase"), c["direction"], c["bump_s"])
        groups.setdefault(key, {}).setdefault(float(c["peak_n"]), []).append(c)
    pair_signs: dict[tuple, list[tuple[float, float]]] = {}
    total = 0
    for key, by_peak in groups.items():
        for peak, rows in by_peak.items():
            rows = sorted(rows, key=lambda r: r["K"])
            for a, b in zip(rows, rows[1:], strict=False):
                total += 1
                dm = abs(b[key_meas]) - abs(a[key_meas])
                pair_signs.setdefault((*key, a["K"], b["K"]), []).append((peak, float(np.sign(dm))))
    best = 0
    flips = []
    for key, signs in pair_signs.items():
        counts = [sum(1 for _, sg in signs if sg == v) for v in (1.0, -1.0, 0.0)]
        best += max(counts)
        if max(counts) < len(signs):
            flips.append({"plant": key[0], "phase": key[1], "direction": key[2], "bump_s": key[3],
                          "K_pair": [key[4], key[5]], "measured_sign_by_peak": dict(signs)})
    worst, worst_case = 0.0, None
    for key, by_peak in groups.items():
        per_k: dict[float, list[tuple[float, float]]] = {}
        for peak, rows in by_peak.items():
            for r in rows:
                if abs(r[key_meas]) > 0:
                    per_k.setdefault(float(r["K"]), []).append((peak, float(r[key_meas])))
        for K, pm in per_k.items():
            if len(pm) < 2:
                continue
            _, e = _minimax_scale(np.array([p for p, _ in pm]), np.array([m for _, m in pm]))
            if e > worst:
                worst, worst_case = e, {"plant": key[0], "phase": key[1], "direction": key[2],
                                        "bump_s": key[3], "K": K, "measured_m_by_peak": dict(pm)}
    return {"sign_agreement_max": best, "sign_pairs": total, "sign_flips": flips,
            "rel_error_worst_min": worst, "rel_error_worst_case": worst_case}


def _plot(cases: list[dict], mode: str, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [c for c in cases if c["mode"] == mode]
    if not rows:
        return
    panels = sorted({(c["plant"], c.get("phase") or "", c["direction"], c["bump_s"]) for c in rows})
    for what, scale, unit in (("zmp_shift", 1e3, "mm"), ("hand_dev", 1e2, "cm")):
        fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), squeeze=False)
        for ax, (plant, phase, direction, bump) in zip(axes[0], panels, strict=True):
            for peak in sorted({c["peak_n"] for c in rows}):
                sel = sorted((c for c in rows if c["plant"] == plant and (c.get("phase") or "") == phase
                              and c["direction"] == direction and c["bump_s"] == bump and c["peak_n"] == peak),
                             key=lambda c: c["K"])
                if not sel:
                    continue
                K = [c["K"] for c in sel]
                line, = ax.plot(K, [abs(c[f"{what}_measured_m"]) * scale for c in sel], "o-",
                                label=f"DART {peak:g} N")
                ax.plot(K, [abs(c[f"{what}_predicted_m"]) * scale for c in sel], "x--",
                        color=line.get_color(), label=f"model {peak:g} N")
            ax.set_xscale("log")
            ax.set_xlabel("K [s^-2]")
            ax.set_ylabel(f"peak |{what}| [{unit}]")
            where = plant if plant == "standing" else f"walking, {phase} support"
            ax.set_title(f"{mode}, {where}: {direction}, {bump:g} s bump", fontsize=9)
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / f"{what.split('_')[0]}_vs_K_{mode}.png", dpi=110)
        plt.close(fig)


def model_terms(robot) -> dict:
    """Arm terms and the three hand masses at the nominal posture."""
    import pinocchio as pin

    model = robot.model
    q = robot.q_nominal
    arm = arm_momentum_terms(model, q, robot.hand_frame, robot.arm_joints)
    arm_qp = arm_momentum_terms(model, q, robot.hand_frame, robot.arm_joints, inverse="euclidean")
    fixed = hand_operational_space(model, model.createData(), q, np.zeros(model.nv),
                                   robot.hand_frame).Me
    me = {"fixed-base": fixed, "arm": arm.me_kg,
          "constrained": constrained_hand_mass(model, q, robot.hand_frame, robot.sole_frames)}
    z = float(pin.centerOfMass(model, model.createData(), q)[2])
    return {"arm": {"dynamic": arm, "euclidean": arm_qp}, "me": me, "z": z, "hand_reach_m": push_reach_m(robot)}


def push_reach_m(robot) -> dict[str, float]:
    """How far (m) the arm alone carries the hand from the nominal posture along each push
    direction (``DIRECTIONS``: +x forward, +y lateral), :func:`hand_reach_m`."""
    return {d: hand_reach_m(robot.model, robot.q_nominal, robot.hand_frame, robot.arm_joints, np.eye(3)[axis])
            for d, axis in DIRECTIONS.items()}


def split_by_reach(rows: list[dict], reach_m: dict[str, float]) -> tuple[list[dict], list[dict]]:
    """(within, beyond): the rows whose measured hand deviation stays within the arm's reach along
    their push and the others (rows without a measured hand deviation in neither)."""
    rows = [c for c in rows if "hand_dev_measured_m" in c]
    within = [c for c in rows if abs(c["hand_dev_measured_m"]) <= reach_m[c["direction"]]]
    return within, [c for c in rows if abs(c["hand_dev_measured_m"]) > reach_m[c["direction"]]]


def _variants(K: float, C: float, force: np.ndarray, axis: int, terms: dict, loop: StandingClosedLoop) -> dict:
    """The predictions of every balance model, hand mass (and arm inverse of ``rigid-arm``), and
    of the closed loop of the case's QP."""
    out = {f"{b}/{m}/{i}": predict(K, C, force, axis, terms, b, m, i)
           for b in BALANCE_MODELS for m in terms["me"]
           for i in (("euclidean", "dynamic") if b == "rigid-arm" else ("euclidean",))}
    out["closed-loop"] = predict(K, C, force, axis, terms, "closed-loop", "constrained", loop=loop)
    return out


def rigid_closed_loop_variant(robot, mode: str, K: float, C: float, force: np.ndarray, axis: int) -> dict:
    """Peaks of the rigid (not linearised) closed loop (``sim.qp_closed_loop.rigid_closed_loop_response``)."""
    r = rigid_closed_loop_response(robot, qp_params(mode, robot.arm_joints), K, C, force, 1e-3)
    return response_peaks(r, axis)


def _me_axis(terms: dict, hand_mass: str, axis: int) -> float:
    return float(1.0 / np.linalg.inv(terms["me"][hand_mass])[axis, axis])


def standing_force(case: dict) -> np.ndarray:
    """(n, 3) the hand force of a standing case at the simulator's samples (N)."""
    return bump_force(DIRECTIONS[case["direction"]], case["bump_s"], case["peak_n"], BUMP_START_S, SETTLE_S)


def standing_case(robot, sim, terms: dict, mode: str, axis: int, bump: float, peak: float, K: float,
                  C: float, model: tuple[str, str], loop: StandingClosedLoop) -> dict:
    """One standing case: the run, its measured peaks, the mode's and every variant's prediction."""
    vec = [0.0, 0.0, 0.0]
    vec[axis] = peak
    event = ForceEvent(BUMP_START_S + bump / 2, bump, tuple(vec))
    run = StandingRunConfig(duration_s=BUMP_START_S + bump + SETTLE_S, stiffness=K, damping=C,
                            force_events=(event,), params=qp_params(mode, robot.arm_joints))
    log = run_standing(robot.model, sim, robot.wbc, robot.q_nominal, robot.sole_frames, robot.root_frame, run)
    balance, hand_mass = model
    force = log.hand_force
    horizon_balance = "rigid-arm" if balance == "closed-loop" else balance  # the closed loop starts at rest
    return {"fell": log.fell, "fall_reason": log.fall_reason, **measure(log, axis),
            "body_com_dev_measured_m": body_com_shift(robot, log, axis),
            **predict(K, C, force, axis, terms, balance, hand_mass, loop=loop),
            "realised": realised_impedance(robot, log, axis, sim.dt_s, _me_axis(terms, hand_mass, axis)),
            "horizon_check": horizon_check(log, axis, K, C, terms, horizon_balance, hand_mass, sim.dt_s),
            "variants": _variants(K, C, force, axis, terms, loop), "real_time_factor": log.real_time_factor}


def walking_case(robot, sim, terms: dict, mode: str, case: cw.WalkingCase, scenario, baseline,
                 model: tuple[str, str], loop: StandingClosedLoop, record=None,
                 rigid_cache: dict | None = None) -> dict:
    """One walking case (``studies.consistency_walking``) against ``baseline`` (the no-bump walk of
    the same K, C and mode); with ``record`` (the baseline's QP inputs) also the variant
    rigid-closed-loop (``cw.rigid_walking_variant``, no-bump replays kept in ``rigid_cache``)."""
    event = cw.bump_event(scenario, case)
    log = cw.run_walk(robot, sim, scenario.with_changes(force_events=(event,)), case.k_s2, case.c_s1,
                      qp_params(mode, robot.arm_joints), cw.case_duration_s(scenario, case))
    t0 = event.t_center_s - event.duration_s / 2
    diff = cw.walking_difference(robot, log, baseline, t0, sim.dt_s)
    balance, hand_mass = model
    force = diff.hand_force_n
    axis, K, C = case.axis, case.k_s2, case.c_s1
    fit = fit_impedance(diff.t_s, diff.hand_m[:, axis], force[:, axis], sim.dt_s, _me_axis(terms, hand_mass, axis),
                        t0 - 0.1)
    n = len(diff.t_s)
    a_f = hand_force_acceleration(robot, log.q[:n], force, log.qp_contacts[:n])[:, axis]
    fit.update(fit_impedance_acceleration(diff.t_s, diff.hand_m[:, axis], a_f, sim.dt_s, t0 - 0.1))
    variants = _variants(K, C, force, axis, terms, loop)
    if record is not None:
        variants["rigid-closed-loop"] = cw.rigid_walking_variant(robot, qp_params(mode, robot.arm_joints), record,
                                                                 diff, t0, axis, sim.dt_s, rigid_cache, baseline,
                                                                 scenario)
    return {"fell": bool(log.fell or baseline.fell), "fall_reason": log.fall_reason or baseline.fall_reason,
            **cw.measure_walking(diff, axis), **predict(K, C, force, axis, terms, balance, hand_mass, loop=loop),
            "realised": fit, "variants": variants, "real_time_factor": log.real_time_factor}


def _ratio_stats(ratios: list[float]) -> dict | None:
    """min / max / median of realised K / K and how many lie within 20 % of 1."""
    if not ratios:
        return None
    r = np.asarray(ratios)
    return {"min": float(r.min()), "max": float(r.max()), "median": float(np.median(r)), "n": int(r.size),
            "within_20pct": int(np.sum(np.abs(r - 1.0) <= 0.2))}


def _realised_ratios(rows: list[dict], key: str) -> dict | None:
    """``_ratio_stats`` of realised[key] / K for K in [20, 200], over all rows and per bump duration."""
    mid = [c for c in rows if 20 <= c["K"] <= 200 and key in c["realised"]]
    out = _ratio_stats([c["realised"][key] / c["K"] for c in mid])
    if out is not None:
        out["by_bump_s"] = {f"{b:g}": _ratio_stats([c["realised"][key] / c["K"] for c in mid if c["bump_s"] == b])
                            for b in sorted({c["bump_s"] for c in mid})}
    return out


def _rel(pred: float, meas: float) -> float:
    return abs(pred - meas) / abs(meas) if meas else float("nan")


def linearisation_errors(case: dict) -> dict | None:
    """Per case with the rigid variant: relative errors of the peak ZMP shift and hand deviation,
    linear closed loop vs rigid closed loop, linear vs DART and rigid vs DART (|a - b| / |b|)."""
    v = case["variants"]
    if "rigid-closed-loop" not in v or "closed-loop" not in v:
        return None
    lin, rig = v["closed-loop"], v["rigid-closed-loop"]
    out = {}
    for what in ("zmp_shift", "hand_dev"):
        p, m = f"{what}_predicted_m", f"{what}_measured_m"
        out[what] = {"linear_vs_rigid": _rel(lin[p], rig[p]), "linear_vs_dart": _rel(lin[p], case[m]),
                     "rigid_vs_dart": _rel(rig[p], case[m])}
    return out


def _median_worst(x: list[float]) -> dict:
    return {"median": float(np.median(x)), "worst": float(np.max(x)), "n": len(x)} if x else None


def summarise_mode(cases: list[dict], mode: str, reach_m: dict[str, float] | None = None) -> dict:
    """Summary of one mode over every plant and per plant: ZMP and hand sign agreement and errors,
    falls, variants (each over the cases that carry it), realised K / K for K in [20, 200]
    (configuration-aware fit, and ``..._constant_mass``: k over the model's hand mass), the
    linearisation errors (cases with the rigid variant; cases that fell are left out), the bound of
    force-linear models (:func:`force_linear_limits`) and, given the arm's reach ``reach_m`` along
    each push direction (m, :func:`push_reach_m`), the errors of the cases
    whose measured hand deviation stays within it and of those beyond it (``by_reach``)."""
    def one(sel: list[dict]) -> dict:
        rows = [c for c in sel if not c["fell"]]
        s = summarise(rows)
        s["hand"] = summarise(rows, "hand_dev_predicted_m", "hand_dev_measured_m")
        s["force_linear_limit"] = force_linear_limits(rows)
        if reach_m is not None:
            within, beyond = split_by_reach(rows, reach_m)
            s["by_reach"] = {"reach_m": dict(reach_m), "within": summarise(within), "beyond": summarise(beyond)}
        s["falls"] = sum(c["fell"] for c in sel)
        names = dict.fromkeys(name for c in rows for name in c["variants"])
        s["variants"] = {}
        for name in names:
            vrows = [{**c, **c["variants"][name]} for c in rows if name in c["variants"]]
            s["variants"][name] = summarise(vrows)
            s["variants"][name]["hand"] = summarise(vrows, "hand_dev_predicted_m", "hand_dev_measured_m")
        s["realised_K_ratio_20_200"] = _realised_ratios(rows, "K_r_accel")
        s["realised_K_ratio_20_200_constant_mass"] = _realised_ratios(rows, "K_r_model_mass")
        lin = [e for e in (linearisation_errors(c) for c in rows) if e is not None]
        s["linearisation"] = {what: {k: _median_worst([e[what][k] for e in lin]) for k in lin[0][what]}
                              for what in lin[0]} if lin else None
        return s

    sel = [c for c in cases if c["mode"] == mode]
    out = one(sel)
    out["plants"] = {plant: one([c for c in sel if c["plant"] == plant]) for plant in PLANTS
                     if any(c["plant"] == plant for c in sel)}
    return out


def _fmt_ratio(r: dict | None) -> str:
    if r is None:
        return "-"
    return f"{r['min']:.2f}-{r['max']:.2f} (median {r['median']:.2f}, {r['within_20pct']} of {r['n']} within 20 %)"


def _print_summary(label: str, s: dict) -> None:
    print(f"{label}: dZMP/dK sign agrees {s['sign_agreement']}/{s['sign_pairs']}, ZMP rel. error "
          f"median {s['rel_error_median']:.0%} worst {s['rel_error_worst']:.0%}; hand median "
          f"{s['hand']['rel_error_median']:.0%} worst {s['hand']['rel_error_worst']:.0%}; falls {s['falls']}")
    print(f"  realised K / K (20..200): configuration-aware {_fmt_ratio(s['realised_K_ratio_20_200'])}; "
          f"constant mass {_fmt_ratio(s['realised_K_ratio_20_200_constant_mass'])}")
    by_reach = s.get("by_reach")
    if by_reach is not None:
        reach = ", ".join(f"{d} {r * 1e3:.0f} mm" for d, r in by_reach["reach_m"].items())
        parts = [f"{k} {v['n_cases']} case{'' if v['n_cases'] == 1 else 's'}, median {v['rel_error_median']:.0%} "
                 f"worst {v['rel_error_worst']:.0%}"
                 for k, v in (("within", by_reach["within"]), ("beyond", by_reach["beyond"])) if v["n_cases"]]
        print(f"  hand within / beyond the arm's reach ({reach}): " + "; ".join(parts))
    lim = s["force_linear_limit"]
    if lim["sign_flips"] or lim["rel_error_worst_min"] > 0:
        print(f"  any model linear in the force: sign at most {lim['sign_agreement_max']}/{lim['sign_pairs']} "
              f"({len(lim['sign_flips'])} K pairs change sign with the peak), ZMP worst error at least "
              f"{lim['rel_error_worst_min']:.0%}")
    for name in ("closed-loop", "rigid-closed-loop"):
        v = s["variants"].get(name)
        if v is not None:
            print(f"  variant {name}: sign {v['sign_agreement']}/{v['sign_pairs']}, ZMP median "
                  f"{v['rel_error_median']:.1%} worst {v['rel_error_worst']:.1%}; hand median "
                  f"{v['hand']['rel_error_median']:.1%} worst {v['hand']['rel_error_worst']:.1%}")
    if s["linearisation"]:
        for what, row in s["linearisation"].items():
            print(f"  {what}: " + ", ".join(f"{k} median {r['median']:.1%} worst {r['worst']:.1%}"
                                           for k, r in row.items()))


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    modes = MODES if args.mode == "both" else (args.mode,)
    if args.quick:
        k_values, bumps, directions, peaks = [20.0, 100.0, 500.0], [0.5], ["lateral"], [5.0]
        phases = ["single"]
    else:
        k_values, bumps, directions, peaks = args.k_values, args.bumps, args.directions, args.peaks
        phases = args.phases
    rigid = args.rigid_closed_loop or args.quick
    robot = load_robot(args.robot)
    scale = force_scale(robot.name)
    peaks = [round(pk * scale, 2) for pk in peaks]
    config = {"robot": robot.name, "consistent_model": args.consistent_model, "plants": args.plants,
              "phases": phases, "k_values": k_values,
              "bumps": bumps, "directions": directions, "peaks": peaks, "damping": args.damping}
    config_path = out / "config.json"
    results_path = out / "results.json"
    done: dict[str, dict] = {}
    if args.resume and same_config(config_path, config) and results_path.is_file():
        for c in json.loads(results_path.read_text()).get("cases", []):
            done[c["key"]] = c
    write_json_atomic(config_path, config)

    sim = DartSimulator(robot.urdf_xml, robot.model, robot.hand_frame)
    terms = model_terms(robot)
    arm = terms["arm"]["euclidean"]
    scenario = cw.walking_scenario(robot.name)
    todo = []
    for plant in [p for p in PLANTS if p in args.plants]:
        for phase in (phases if plant == "walking" else ["standing"]):
            todo += [(plant, phase, mode, d, b, pk, K) for mode in modes for d in directions for b in bumps
                     for pk in peaks for K in k_values]

    def key_of(plant, phase, mode, d, b, pk, K):
        middle = f"{phase}/" if plant == "walking" else ""
        return f"{plant}/{mode}/{middle}{d}/{b:g}/{pk:g}/{K:g}"

    keys = {key_of(*t) for t in todo}
    cases: list[dict] = [c for k, c in done.items() if k not in keys]  # other modes, kept
    t_wall = time.perf_counter()
    results: dict = {"config": config, "robot": robot.name, "force_scale": scale, "robot_terms": {
        "mass_kg": arm.mass_kg, "arm_mass_kg": arm.arm_mass_kg, "com_height_m": terms["z"],
        "arm_momentum_per_hand_velocity_kg": arm.momentum_per_hand_kg.tolist(),
        "arm_moment_per_hand_velocity_kg_m": arm.moment_per_hand_kg_m.tolist(),
        "com_per_hand": arm.com_per_hand.tolist(),
        "me_kg": {k: v.tolist() for k, v in terms["me"].items()},
        "hand_reach_m": terms["hand_reach_m"]},
        "walking": {"scenario": "paper_scenario(quick=True) without its force events",
                    "bump_centre_s": {ph: cw.bump_centre_s(scenario, ph) for ph in cw.PHASES},
                    "preview": "C1 with Kbar = K, Cbar = C, com_feedback = reference"}}
    baselines: dict[tuple, object] = {}
    loops = ClosedLoops(robot)
    models = {**MODE_MODEL, "consistent": CONSISTENT_MODELS[args.consistent_model]}
    for plant, phase, mode, direction, bump, peak, K in tqdm(todo, desc="cases", disable=args.no_progress):
        key = key_of(plant, phase, mode, direction, bump, peak, K)
        if key in done:
            case = done[key]
            if rigid and plant == "standing" and "rigid-closed-loop" not in case["variants"]:
                case["variants"]["rigid-closed-loop"] = rigid_closed_loop_variant(
                    robot, mode, case["K"], case["C"], standing_force(case), DIRECTIONS[direction])
                case["linearisation"] = linearisation_errors(case)
            cases.append(case)
            continue
        axis = DIRECTIONS[direction]
        C = 2.0 * np.sqrt(K) if args.damping is None else float(args.damping)
        case = {"key": key, "plant": plant, "phase": phase, "K": K, "C": C, "bump_s": bump,
                "direction": direction, "peak_n": peak, "mode": mode}
        if plant == "standing":
            case.update(standing_case(robot, sim, terms, mode, axis, bump, peak, K, C, models[mode],
                                      loops(mode, K, C)))
            if rigid:
                case["variants"]["rigid-closed-loop"] = rigid_closed_loop_variant(
                    robot, mode, K, C, standing_force(case), axis)
                case["linearisation"] = linearisation_errors(case)
        else:
            if (mode, K, C) not in baselines:
                recorder = QpInputRecorder() if args.rigid_closed_loop else None
                walk = cw.run_walk(robot, sim, scenario, K, C, qp_params(mode, robot.arm_joints), recorder=recorder)
                baselines[(mode, K, C)] = (walk, None if recorder is None else recorder.build(), {})
            wcase = cw.WalkingCase(phase, bump, axis, peak, K, C)
            walk, record, rigid_cache = baselines[(mode, K, C)]
            case.update(walking_case(robot, sim, terms, mode, wcase, scenario, walk, models[mode], loops(mode, K, C),
                                     record, rigid_cache))
        cases.append(case)
        results["cases"] = cases
        write_json_atomic(results_path, json_safe(results))
    results["cases"] = cases
    summary: dict = {}
    for mode in [m for m in MODES if any(c["mode"] == m for c in cases)]:
        s = summary[mode] = summarise_mode(cases, mode, results["robot_terms"]["hand_reach_m"])
        for plant, sp in s["plants"].items():
            _print_summary(f"{mode} {plant}", sp)
        _plot(cases, mode, out)
    results["summary"] = summary
    results["wall_time_s"] = time.perf_counter() - t_wall
    write_json_atomic(results_path, json_safe(results))
    print(f"wrote {results_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
