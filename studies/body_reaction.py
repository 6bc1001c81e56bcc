"""Study: which reduced model of the consistent QP's closed loop could the preview OCP carry?

The standing consistency sweep (``ocp-preview study consistency``) measured in DART that the
linearised closed loop of the consistent QP (:mod:`ocp_preview.sim.qp_closed_loop`) predicts the
ZMP's answer to K, while the still-body model (Eq. A2, docs/formulation.md section 10) that C3
and C4 preview with in the consistent mode does not as well. The closed loop has 2 nv states and
depends on K, C through the QP; the OCP has the hand's and the CoM's 15. This study compares, on
the DART measurements of a consistency ``results.json`` (its standing ``consistent`` cases that
stood), reduced models that keep the OCP's structure:

- ``still-body``: Eq. A2 with the arm terms Lc, Ll at the nominal posture (the OCP's rigid-arm
  model); ``still-body/closed-loop-hand``: the same on the linear closed loop's own hand
  trajectory (the error of the balance part alone);
- ``fitted-arm``: Eq. A2 with Lc, Ll (rows x, y) re-identified by least squares from the closed
  loop's ZMP: a static model;
- ``body-reaction``: Eq. A2 plus, per horizontal axis, a linear filter from the hand force and
  the hand acceleration along that axis to the ZMP (ARX with 2 poles and 3 input taps at the
  simulator step), identified from the closed loop's ZMP minus Eq. A2 on the closed loop's own
  hand, one filter for every K (the body, held by the CoM task, reacting to the arm);
- ``body-reaction/force``, ``body-reaction/hand-acceleration``: that filter's force part or
  hand-acceleration part alone (the force part is K-independent: an offset the OCP could
  take as known over the horizon).

Every other model is driven by the preview's own hand (Eqs. 10-12 with K, C and the contact-constrained
hand mass, from rest) and identified on the closed loop's answers to 5 N bumps (both directions,
0.2 and 0.5 s) at every K of the file. ``results.json``: ``models`` (per model the sign agreement
of dZMP/dK, median and worst relative error of the peak, as the consistency study's summary),
``identified`` (the filter coefficients and their poles), ``cases`` (per case the peaks).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
from scipy.signal import lfilter, savgol_filter

from ocp_preview.argparsing import OneLineParser
from ocp_preview.errors import InvalidInputError
from ocp_preview.io import json_safe, write_json_atomic
from ocp_preview.models.arm_zmp import ArmMomentumTerms, zmp_rigid_body_arm
from ocp_preview.models.hand import HandPreview, preview_hand
from ocp_preview.robots import load_robot
from ocp_preview.sim.qp_closed_loop import StandingClosedLoop
from ocp_preview.studies import consistency as cs
from ocp_preview.studies import consistency_walking as cw

#: ARX orders of the body-reaction filter: poles, input taps (each input).
ARX_POLES, ARX_TAPS = 2, 3
#: Inputs of the filter, in the order of its coefficients.
ARX_INPUTS = ("force", "hand-acceleration")
DT_S = 1e-3
#: Bumps the models are identified on: (direction, duration s), peak IDENT_PEAK_N.
IDENT_BUMPS = (("lateral", 0.2), ("lateral", 0.5), ("forward", 0.2), ("forward", 0.5))
IDENT_PEAK_N = 5.0
MODELS = ("still-body", "still-body/closed-loop-hand", "fitted-arm", "body-reaction", "body-reaction/force",
          "body-reaction/hand-acceleration")


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="ocp-preview study body-reaction",
                      description="Reduced models of the consistent QP's closed loop against the DART "
                      "measurements of a consistency study.")
    p.add_argument("--from", dest="source", metavar="FILE", type=Path, required=True,
                   help="results.json of `ocp-preview study consistency` with standing consistent cases")
    p.add_argument("--out", type=Path, default=Path("results/body_reaction"),
                   help="output folder (results.json), default results/body_reaction")
    return p


def load_cases(path: Path) -> tuple[str, list[dict]]:
    """(robot name, the standing ``consistent`` cases that stood) of a consistency results.json."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise InvalidInputError("--from", f"cannot read {path} as JSON ({err.__class__.__name__})") from None
    cases = data.get("cases") if isinstance(data, dict) else None
    if not isinstance(cases, list):
        raise InvalidInputError("--from", f"{path} has no 'cases' list (expected a consistency study's results.json)")
    rows = [c for c in cases if isinstance(c, dict) and c.get("plant") == "standing"
            and c.get("mode") == "consistent" and not c.get("fell")]
    if len({c["K"] for c in rows}) < 2:
        raise InvalidInputError("--from", f"{path} needs standing consistent cases at two K or more, "
                                f"found {len(rows)} cases")
    return str(data.get("robot", cs.PAPER_ROBOT)), rows


def model_hand(K: float, force_n: np.ndarray, arm: ArmMomentumTerms, me_kg: np.ndarray) -> HandPreview:
    """The preview's hand (Eqs. 10-12, from rest, reference held) under ``force_n`` (n, 3)."""
    n = force_n.shape[0]
    e0, zero = arm.hand_0, np.zeros((n, 3))
    return preview_hand(np.full(n, K), np.full(n, 2.0 * np.sqrt(K)), e0_m=e0, ed0_m_s=np.zeros(3),
                        edd0_m_s2=np.zeros(3), a0_m_s2=np.zeros(3), f0_n=np.zeros(3), f_n=force_n,
                        eref_m=np.tile(e0, (n, 1)), edref_m_s=zero, eddref_m_s2=zero, me_kg=me_kg,
                        g_s1=np.zeros((3, 3)), dt_s=DT_S)


def zmp_shift_a2(arm: ArmMomentumTerms, e_m: np.ndarray, edd_m_s2: np.ndarray, force_n: np.ndarray) -> np.ndarray:
    """Eq. A2's ZMP (n, 2) minus its value at rest."""
    rest = zmp_rigid_body_arm(arm, arm.hand_0[None], np.zeros((1, 3)), np.zeros((1, 3)))[0]
    return zmp_rigid_body_arm(arm, e_m, edd_m_s2, force_n) - rest


def with_arm_rows(arm: ArmMomentumTerms, theta: np.ndarray) -> ArmMomentumTerms:
    """``arm`` with rows x, y of Lc (theta[:6]) and of Ll (theta[6:])."""
    lc, ll = arm.com_per_hand.copy(), arm.moment_per_hand_kg_m.copy()
    lc[:2], ll[:2] = theta[:6].reshape(2, 3), theta[6:].reshape(2, 3)
    return dataclasses.replace(arm, com_per_hand=lc, moment_per_hand_kg_m=ll)


def arm_rows(arm: ArmMomentumTerms) -> np.ndarray:
    return np.concatenate([arm.com_per_hand[:2].ravel(), arm.moment_per_hand_kg_m[:2].ravel()])


def fit_arm_rows(arm: ArmMomentumTerms, samples: list[tuple]) -> np.ndarray:
    """Least-squares rows of Lc, Ll so that Eq. A2 on the model's hand gives the closed loop's ZMP
    (Eq. A2 is affine in them: exact columns by unit perturbations; the hand moves mostly along
    the push, so lstsq's minimum-norm change fixes the rows the bumps do not excite)."""
    theta0 = arm_rows(arm)
    blocks, rhs = [], []
    for force, hand, zmp_cl, _ in samples:
        base = zmp_shift_a2(arm, hand.e_m, hand.edd_m_s2, force)
        cols = []
        for j in range(theta0.size):
            th = theta0.copy()
            th[j] += 1.0
            cols.append((zmp_shift_a2(with_arm_rows(arm, th), hand.e_m, hand.edd_m_s2, force) - base).ravel())
        blocks.append(np.column_stack(cols))
        rhs.append((zmp_cl - base).ravel())
    delta, *_ = np.linalg.lstsq(np.vstack(blocks), np.concatenate(rhs), rcond=None)
    return theta0 + delta


def _arx_rows(y: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Regressors [y_{k-1..k-na}, u_k, u_{k-1}, ...] and targets y_k (zero initial conditions)."""
    n = len(y)
    ypad = np.concatenate([np.zeros(ARX_POLES), y])
    upad = np.vstack([np.zeros((ARX_TAPS - 1, u.shape[1])), u])
    past = np.column_stack([ypad[ARX_POLES - j - 1: ARX_POLES - j - 1 + n] for j in range(ARX_POLES)])
    taps = np.column_stack([upad[ARX_TAPS - 1 - j: ARX_TAPS - 1 - j + n] for j in range(ARX_TAPS)])
    return np.column_stack([past, taps]), y


def fit_body_filter(samples: list[tuple], axis: int) -> np.ndarray:
    """ARX coefficients [a_1..a_na, (b_F, b_edd) per tap] of the residual along ``axis``."""
    xs, ys = [], []
    for force, _, _, (hand_cl, zmp_res) in samples:
        edd = savgol_filter(hand_cl, 31, 3, deriv=2, delta=DT_S, axis=0)
        x, y = _arx_rows(zmp_res[:, axis], np.column_stack([force[:, axis], edd[:, axis]]))
        xs.append(x)
        ys.append(y)
    theta, *_ = np.linalg.lstsq(np.vstack(xs), np.concatenate(ys), rcond=None)
    return theta


def run_filter(theta: np.ndarray, force: np.ndarray, edd: np.ndarray, keep: tuple[bool, bool] = (True, True)
               ) -> np.ndarray:
    """The filter's output (n,) for inputs along one axis; ``keep`` masks the force or the
    hand-acceleration taps."""
    b = theta[ARX_POLES:].reshape(ARX_TAPS, 2) * np.array(keep, dtype=float)
    a = np.concatenate([[1.0], -theta[:ARX_POLES]])
    return lfilter(b[:, 0], a, np.asarray(force, dtype=float)) + lfilter(b[:, 1], a, np.asarray(edd, dtype=float))


def closed_loop_hand(loop: StandingClosedLoop, arm: ArmMomentumTerms, force: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The linear closed loop's (hand position, hand acceleration, ZMP shift) under ``force``."""
    r = loop.response(force, DT_S)
    hand = arm.hand_0 + r.hand_dev_m
    return hand, savgol_filter(hand, 31, 3, deriv=2, delta=DT_S, axis=0), r.zmp_shift_m


def identification_samples(loops: dict[float, StandingClosedLoop], terms: dict) -> list[tuple]:
    """Per K and identification bump: (force, the model's hand, the closed loop's ZMP shift,
    (the closed loop's hand position, its ZMP minus Eq. A2 on that hand))."""
    arm, me = terms["arm"]["euclidean"], terms["me"]["constrained"]
    out = []
    for K, loop in loops.items():
        for direction, bump in IDENT_BUMPS:
            force = cs.standing_force({"direction": direction, "bump_s": bump, "peak_n": IDENT_PEAK_N})
            hand_cl, edd_cl, zmp_cl = closed_loop_hand(loop, arm, force)
            residual = zmp_cl - zmp_shift_a2(arm, hand_cl, edd_cl, force)
            out.append((force, model_hand(K, force, arm, me), zmp_cl, (hand_cl, residual)))
    return out


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    robot_name, cases = load_cases(args.source)
    robot = load_robot(robot_name)
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    terms = cs.model_terms(robot)
    arm, me = terms["arm"]["euclidean"], terms["me"]["constrained"]
    k_values = sorted({float(c["K"]) for c in cases})
    loops = {K: StandingClosedLoop(robot, cs.qp_params("consistent", robot.arm_joints), K, 2.0 * np.sqrt(K))
             for K in k_values}
    samples = identification_samples(loops, terms)
    fitted = with_arm_rows(arm, fit_arm_rows(arm, samples))
    filters = {axis: fit_body_filter(samples, axis) for axis in (0, 1)}
    rows: dict[str, list[dict]] = {m: [] for m in MODELS}
    for c in cases:
        axis = cs.DIRECTIONS[c["direction"]]
        force = cs.standing_force(c)
        hand = model_hand(float(c["K"]), force, arm, me)
        base = zmp_shift_a2(arm, hand.e_m, hand.edd_m_s2, force)[:, axis]
        f_ax, edd_ax = force[:, axis], hand.edd_m_s2[:, axis]
        hand_cl, edd_cl, _ = closed_loop_hand(loops[float(c["K"])], arm, force)
        series = {
            "still-body": base,
            "still-body/closed-loop-hand": zmp_shift_a2(arm, hand_cl, edd_cl, force)[:, axis],
            "fitted-arm": zmp_shift_a2(fitted, hand.e_m, hand.edd_m_s2, force)[:, axis],
            "body-reaction": base + run_filter(filters[axis], f_ax, edd_ax),
            "body-reaction/force": base + run_filter(filters[axis], f_ax, edd_ax, (True, False)),
            "body-reaction/hand-acceleration": base + run_filter(filters[axis], f_ax, edd_ax, (False, True)),
        }
        for name, zmp in series.items():
            rows[name].append({**{k: c[k] for k in ("key", "plant", "phase", "K", "C", "bump_s", "direction",
                                                   "peak_n", "zmp_shift_measured_m") if k in c},
                               "zmp_shift_predicted_m": cw.signed_peak(zmp)})
    summary = {name: cs.summarise(r) for name, r in rows.items()}
    if "closed-loop" in (cases[0].get("variants") or {}):
        summary["closed-loop (linear, full)"] = cs.summarise(
            [{**c, "zmp_shift_predicted_m": c["variants"]["closed-loop"]["zmp_shift_predicted_m"]} for c in cases])
    identified = {}
    for axis, theta in filters.items():
        poles = np.roots(np.concatenate([[1.0], -theta[:ARX_POLES]]))
        s_poles = np.log(poles.astype(complex)) / DT_S
        identified["xy"[axis]] = {"coefficients": theta.tolist(), "inputs": list(ARX_INPUTS),
                                  "poles_s": [[float(p.real), float(p.imag)] for p in s_poles]}
    results = {"robot": robot.name, "source": str(args.source), "k_values": k_values, "n_cases": len(cases),
               "models": summary, "identified": identified,
               "fitted_arm_rows": {"Lc_xy": fitted.com_per_hand[:2].tolist(),
                                   "Ll_xy": fitted.moment_per_hand_kg_m[:2].tolist()},
               "cases": rows, "wall_time_s": time.perf_counter() - t0}
    path = args.out / "results.json"
    write_json_atomic(path, json_safe(results))
    print(f"{robot.name}: {len(cases)} standing consistent cases of {args.source}, K = {k_values}")
    print(f"{'model':<34} {'sign agrees':>12} {'median':>8} {'worst':>8}")
    for name, s in summary.items():
        print(f"{name:<34} {s['sign_agreement']:>5} / {s['sign_pairs']:<4} {s['rel_error_median']:>8.0%} "
              f"{s['rel_error_worst']:>8.0%}")
    for ax, d in identified.items():
        poles = ", ".join(f"{re:.1f}{im:+.1f}j" for re, im in d["poles_s"])
        print(f"body-reaction filter {ax}: poles {poles} 1/s")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
