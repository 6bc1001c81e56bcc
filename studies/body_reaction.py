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

- ``ocp rigid-arm (dt 10 ms)``, ``ocp body-reaction (dt 10 ms)``: the preview OCP's own models
  (fec_modes rigid-arm and body-reaction, docs/formulation.md sections 10, 11) at the preview
  period with the case's K, C and force, the CoM held (u = 0): the numpy twin of the stage
  functions (checked against the CasADi stage function on every case), the filter discretised
  with held inputs.
- ``body-reaction walking-identified``, ``ocp body-reaction walking-identified (dt 10 ms)``: the
  same two with the filter identified on the rigid walking loop (``--walking-filter``, the
  ``body_reaction_filter.json`` of `study walk --balance-model body-reaction-walking`, or
  identified here: :func:`ocp_preview.studies.consistency_walking.walking_body_reaction`).

``--plant walking`` scores the walking consistent cases instead (their measured shifts are bump
run minus no-bump walk). Every model is driven as on the standing cases (the preview's hand from
rest under the case's bump; the models are linear and time-invariant, so the peak does not
depend on when in the walk the bump comes); the standing closed loops stay the standing robot's.

Every other model is driven by the preview's own hand (Eqs. 10-12 with K, C and the contact-constrained
hand mass, from rest) and identified on the closed loop's answers to 5 N bumps (both directions,
0.2 and 0.5 s) at every K of the file. ``results.json``: ``models`` (per model the sign agreement
of dZMP/dK, median and worst relative error of the peak, as the consistency study's summary),
``by_reach`` (the arm's reach along each push, m, and per model the same over the cases whose
measured hand deviation stays within it and over the others), ``force_linear_limit`` (what no
model linear in the force can beat on these measurements), ``identified`` (the filter
coefficients and their poles), ``cases`` (per case the peaks).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from ocp_preview.argparsing import OneLineParser
from ocp_preview.errors import InvalidInputError
from ocp_preview.io import json_safe, write_json_atomic
from ocp_preview.models.arm_balance import rigid_arm_from_terms
from ocp_preview.models.arm_zmp import ArmMomentumTerms
from ocp_preview.models.body_reaction import BodyReaction, arx_output
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.cost import evaluate_cost
from ocp_preview.problem.instance import PreviewInstance, Weights
from ocp_preview.problem.symbolic import stage_zmp
from ocp_preview.robots import load_robot
from ocp_preview.sim import body_reaction_id as bri
from ocp_preview.studies import consistency as cs
from ocp_preview.studies import consistency_walking as cw
from ocp_preview.studies.common import load_body_reaction

MODELS = ("still-body", "still-body/closed-loop-hand", "fitted-arm", "body-reaction", "body-reaction/force",
          "body-reaction/hand-acceleration")
#: The OCP's own balance models at the preview period (the numpy twin of the stage functions, the
#: hand by Eqs. 10-12 at PREVIEW_DT_S, the force sampled at t_i, the CoM held still: u = 0).
PREVIEW_DT_S = 0.01
OCP_MODELS = {"ocp rigid-arm (dt 10 ms)": FecMode.RIGID_ARM, "ocp body-reaction (dt 10 ms)": FecMode.BODY_REACTION}
#: The rows of the walking-identified filter: (1 ms, the OCP's at PREVIEW_DT_S).
WALKING_MODELS = ("body-reaction walking-identified", "ocp body-reaction walking-identified (dt 10 ms)")
PLANTS = ("standing", "walking")


#: The keys of a source case each model's row keeps.
CASE_KEYS = ("key", "plant", "phase", "K", "C", "bump_s", "direction", "peak_n", "zmp_shift_measured_m",
             "hand_dev_measured_m")


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="ocp-preview study body-reaction",
                      description="Reduced models of the consistent QP's closed loop against the DART "
                      "measurements of a consistency study.")
    p.add_argument("--from", dest="source", metavar="FILE", type=Path, required=True,
                   help="results.json of `ocp-preview study consistency` with consistent cases of the --plant scored")
    p.add_argument("--out", type=Path, default=Path("results/body_reaction"),
                   help="output folder (results.json), default results/body_reaction")
    p.add_argument("--plant", choices=PLANTS, default=PLANTS[0],
                   help="the consistent cases scored: standing (default) or walking")
    p.add_argument("--walking-filter", metavar="FILE", type=Path,
                   help="body-reaction filter identified on the walking robot (JSON: sample_dt, a, b_force, "
                   "b_acceleration), e.g. the body_reaction_filter.json of `study walk --balance-model "
                   "body-reaction-walking`; default: identified here (about 1.5 min)")
    return p


def load_cases(path: Path, plant: str = PLANTS[0]) -> tuple[str, list[dict]]:
    """(robot name, the ``plant`` ``consistent`` cases that stood) of a consistency results.json."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise InvalidInputError("--from", f"cannot read {path} as JSON ({err.__class__.__name__})") from None
    cases = data.get("cases") if isinstance(data, dict) else None
    if not isinstance(cases, list):
        raise InvalidInputError("--from", f"{path} has no 'cases' list (expected a consistency study's results.json)")
    rows = [c for c in cases if isinstance(c, dict) and c.get("plant") == plant
            and c.get("mode") == "consistent" and not c.get("fell")]
    if len({c["K"] for c in rows}) < 2:
        raise InvalidInputError("--from", f"{path} needs {plant} consistent cases at two K or more, "
                                f"found {len(rows)} cases")
    return str(data.get("robot", cs.PAPER_ROBOT)), rows


def with_arm_rows(arm: ArmMomentumTerms, theta: np.ndarray) -> ArmMomentumTerms:
    """``arm`` with rows x, y of Lc (theta[:6]) and of Ll (theta[6:])."""
    lc, ll = arm.com_per_hand.copy(), arm.moment_per_hand_kg_m.copy()
    lc[:2], ll[:2] = theta[:6].reshape(2, 3), theta[6:].reshape(2, 3)
    return dataclasses.replace(arm, com_per_hand=lc, moment_per_hand_kg_m=ll)


def arm_rows(arm: ArmMomentumTerms) -> np.ndarray:
    return np.concatenate([arm.com_per_hand[:2].ravel(), arm.moment_per_hand_kg_m[:2].ravel()])


def fit_arm_rows(arm: ArmMomentumTerms, samples: list[bri.IdentificationSample]) -> np.ndarray:
    """Least-squares rows of Lc, Ll so that Eq. A2 on the model's hand gives the closed loop's ZMP
    (Eq. A2 is affine in them: exact columns by unit perturbations; the hand moves mostly along
    the push, so lstsq's minimum-norm change fixes the rows the bumps do not excite)."""
    theta0 = arm_rows(arm)
    blocks, rhs = [], []
    for smp in samples:
        force, hand, zmp_cl = smp.force_n, smp.model_hand, smp.zmp_closed_loop_m
        base = bri.zmp_shift_a2(arm, hand.e_m, hand.edd_m_s2, force)
        cols = []
        for j in range(theta0.size):
            th = theta0.copy()
            th[j] += 1.0
            cols.append((bri.zmp_shift_a2(with_arm_rows(arm, th), hand.e_m, hand.edd_m_s2, force) - base).ravel())
        blocks.append(np.column_stack(cols))
        rhs.append((zmp_cl - base).ravel())
    delta, *_ = np.linalg.lstsq(np.vstack(blocks), np.concatenate(rhs), rcond=None)
    return theta0 + delta


def ocp_instance(k_s2: float, force_n: np.ndarray, arm: ArmMomentumTerms, me_kg: np.ndarray, fec_mode: FecMode,
                 body: BodyReaction) -> PreviewInstance:
    """The preview instance of a standing case at PREVIEW_DT_S: the robot at rest, the hand
    reference held, the 1 ms force sampled at t_i = i dt (F0 at t = 0), C = 2 sqrt(K) (via the
    gain references), no bounds."""
    every = int(round(PREVIEW_DT_S / bri.SAMPLE_S))
    n = (force_n.shape[0] - 1) // every
    f = force_n[every * np.arange(1, n + 1)]
    zero, e0 = np.zeros(3), arm.hand_0
    chat0 = np.vstack([arm.com_0[:2], np.zeros(2), np.zeros(2)])
    return PreviewInstance(
        dt_s=PREVIEW_DT_S, n_steps=n, mass_kg=arm.mass_kg, com_height_m=float(arm.com_0[2]), chat0=chat0, e0_m=e0,
        ed0_m_s=zero, edd0_m_s2=zero, a0_m_s2=zero, f0_n=force_n[0], me_kg=me_kg, g_s1=np.zeros((3, 3)),
        eref_m=np.tile(e0, (n, 1)), edref_m_s=np.zeros((n, 3)), eddref_m_s2=np.zeros((n, 3)), f_n=f,
        pref_m=np.tile(arm.com_0[:2], (n, 1)), weights=Weights(1.0, 1.0, 1.0, 1.0), kbar_s2=k_s2,
        cbar_s1=2.0 * np.sqrt(k_s2), fec_mode=fec_mode, bounds=None, arm=rigid_arm_from_terms(arm),
        body_reaction=body if fec_mode is FecMode.BODY_REACTION else None)


def ocp_zmp_shift(inst: PreviewInstance) -> tuple[np.ndarray, float]:
    """(ZMP shift (N, 2) of the numpy twin with K = Kbar, C = Cbar, u = 0; its largest difference
    to the CasADi stage function's ZMP, m)."""
    n = inst.n_steps
    k, c, u = np.full(n, inst.kbar_s2), np.full(n, inst.cbar_s1), np.zeros((n, 2))
    zmp = evaluate_cost(inst, k, c, u).zmp_m
    return zmp - inst.chat0[0], float(np.max(np.abs(stage_zmp(inst, k, c, u) - zmp)))


def _identified(body: BodyReaction) -> dict:
    """Per axis the filter's coefficients [a_1, a_2, (bF_m, bE_m) for m = 0..2] and its poles (1/s)."""
    out = {}
    for axis in (0, 1):
        coefficients = np.concatenate([body.a[axis], np.column_stack([body.b_force_m_n[axis],
                                                                      body.b_acceleration_s2[axis]]).ravel()])
        out["xy"[axis]] = {"coefficients": coefficients.tolist(), "inputs": list(bri.ARX_INPUTS),
                           "poles_s": [[float(p.real), float(p.imag)] for p in body.poles_s(axis)]}
    return out


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    robot_name, cases = load_cases(args.source, args.plant)
    walking_filter = (None if args.walking_filter is None
                      else load_body_reaction(args.walking_filter, "--walking-filter"))
    robot = load_robot(robot_name)
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if walking_filter is None:
        walking_filter = cw.walking_body_reaction(robot, cs.qp_params("consistent", robot.arm_joints))
    arm, me = bri.identification_terms(robot)
    k_values = sorted({float(c["K"]) for c in cases})
    loops = bri.closed_loops(robot, cs.qp_params("consistent", robot.arm_joints), k_values)
    samples = bri.identification_samples(loops, arm, me)
    fitted = with_arm_rows(arm, fit_arm_rows(arm, samples))
    body = bri.fit_body_reaction(samples)
    rows: dict[str, list[dict]] = {m: [] for m in (*MODELS, *OCP_MODELS, *WALKING_MODELS)}
    twin_vs_stage_m = 0.0
    for c in cases:
        axis = cs.DIRECTIONS[c["direction"]]
        force = cs.standing_force(c)
        hand = bri.model_hand(float(c["K"]), force, arm, me)
        base = bri.zmp_shift_a2(arm, hand.e_m, hand.edd_m_s2, force)[:, axis]
        f_ax, edd_ax = force[:, axis], hand.edd_m_s2[:, axis]
        hand_cl, edd_cl, _ = bri.closed_loop_hand(loops[float(c["K"])], arm, force)
        series = {
            "still-body": base,
            "still-body/closed-loop-hand": bri.zmp_shift_a2(arm, hand_cl, edd_cl, force)[:, axis],
            "fitted-arm": bri.zmp_shift_a2(fitted, hand.e_m, hand.edd_m_s2, force)[:, axis],
            "body-reaction": base + arx_output(body, axis, f_ax, edd_ax),
            "body-reaction/force": base + arx_output(body, axis, f_ax, edd_ax, (True, False)),
            "body-reaction/hand-acceleration": base + arx_output(body, axis, f_ax, edd_ax, (False, True)),
        }
        series[WALKING_MODELS[0]] = base + arx_output(walking_filter, axis, f_ax, edd_ax)
        for name, mode, filt in (*((n, m, body) for n, m in OCP_MODELS.items()),
                                 (WALKING_MODELS[1], FecMode.BODY_REACTION, walking_filter)):
            shift, diff = ocp_zmp_shift(ocp_instance(float(c["K"]), force, arm, me, mode, filt))
            series[name] = shift[:, axis]
            twin_vs_stage_m = max(twin_vs_stage_m, diff)
        for name, zmp in series.items():
            rows[name].append({**{k: c[k] for k in CASE_KEYS if k in c},
                               "zmp_shift_predicted_m": cw.signed_peak(zmp)})
    for variant, label in (("closed-loop", "closed-loop (linear, full)"),
                           ("rigid-closed-loop", "rigid closed loop (the plant's, full)")):
        if all(variant in (c.get("variants") or {}) for c in cases):
            rows[label] = [{**{k: c[k] for k in CASE_KEYS if k in c},
                            "zmp_shift_predicted_m": c["variants"][variant]["zmp_shift_predicted_m"]}
                           for c in cases]
    summary = {name: cs.summarise(r) for name, r in rows.items()}
    # the cases whose measured hand stays within the arm's reach along the push, and the others
    reach = cs.push_reach_m(robot)
    by_reach = {}
    for name, r in rows.items():
        inside, outside = cs.split_by_reach(r, reach)
        by_reach[name] = {"within": cs.summarise(inside), "beyond": cs.summarise(outside)}
    limit = cs.force_linear_limits(cases)
    identified = _identified(body)
    results = {"robot": robot.name, "source": str(args.source), "k_values": k_values, "n_cases": len(cases),
               "models": summary, "by_reach": {"reach_m": reach, "models": by_reach},
               "force_linear_limit": limit, "identified": identified, "filter": body.to_dict(),
               "plant": args.plant, "walking_identified": _identified(walking_filter),
               "walking_filter": walking_filter.to_dict(),
               "ocp_twin_vs_stage_max_m": twin_vs_stage_m,
               "fitted_arm_rows": {"Lc_xy": fitted.com_per_hand[:2].tolist(),
                                   "Ll_xy": fitted.moment_per_hand_kg_m[:2].tolist()},
               "cases": rows, "wall_time_s": time.perf_counter() - t0}
    path = args.out / "results.json"
    write_json_atomic(path, json_safe(results))
    print(f"{robot.name}: {len(cases)} {args.plant} consistent cases of {args.source}, K = {k_values}")
    reach_txt = ", ".join(f"{d} {r * 1e3:.0f} mm" for d, r in reach.items())
    print(f"{'model':<34} {'sign agrees':>12} {'median':>8} {'worst':>8}   "
          f"within / beyond the arm's reach ({reach_txt}): median, worst")
    for name, s in summary.items():
        w, b = by_reach[name]["within"], by_reach[name]["beyond"]
        print(f"{name:<34} {s['sign_agreement']:>5} / {s['sign_pairs']:<4} {s['rel_error_median']:>8.0%} "
              f"{s['rel_error_worst']:>8.0%}   {w['n_cases']} cases {w['rel_error_median']:.0%} "
              f"{w['rel_error_worst']:.0%} / {b['n_cases']} cases {b['rel_error_median']:.0%} "
              f"{b['rel_error_worst']:.0%}")
    print(f"any model linear in the force: sign at most {limit['sign_agreement_max']} / {limit['sign_pairs']}, "
          f"worst error at least {limit['rel_error_worst_min']:.0%}")
    for label, ident in (("body-reaction filter", identified), ("walking-identified filter", results[
            "walking_identified"])):
        for ax, d in ident.items():
            poles = ", ".join(f"{re:.1f}{im:+.1f}j" for re, im in d["poles_s"])
            print(f"{label} {ax}: poles {poles} 1/s")
    print(f"ocp rows: the numpy twin's ZMP and the CasADi stage function's differ by at most {twin_vs_stage_m:.1e} m")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
