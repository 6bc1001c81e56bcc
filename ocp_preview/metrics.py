"""Metrics of the paper's Fig. 2 (FORMULATION section 7) and checks of its claims (section 6)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np

from ocp_preview.control.controllers import PAPER_CONTROLLERS
from ocp_preview.runs.reduced_loop import RunLog
from ocp_preview.scenario.scenario import Scenario, hand_force


def cumulated_error(error: np.ndarray, dt_s: float) -> np.ndarray:
    """E(t_k) = sum_{j <= k} |error_j| dt over control steps (same unit as error times s).

    An undefined sample (NaN: a measured ZMP with no contact force) is not an error of zero: the
    cumulated error is undefined (NaN) from that sample on. ``undefined_samples`` counts them;
    ``summarise`` reports the count beside each metric.
    """
    return np.cumsum(np.abs(np.asarray(error, dtype=float))) * dt_s


def undefined_samples(error: np.ndarray) -> int:
    """How many samples of an error series are undefined (non-finite)."""
    return int((~np.isfinite(np.asarray(error, dtype=float))).sum())


def normalised(cumulated: Mapping[str, np.ndarray], reference: str = "C1") -> dict[str, np.ndarray]:
    """E / E_ref(T_end) for every run, so the reference ends at 1."""
    if reference not in cumulated:
        raise KeyError(f"normalisation needs the reference run {reference!r}")
    scale = float(cumulated[reference][-1])
    if np.isnan(scale):  # the reference has undefined samples: every normalised error is undefined
        return {k: np.full(np.shape(v), np.nan) for k, v in cumulated.items()}
    if not scale > 0:
        raise ValueError(f"reference run {reference!r} has zero cumulated error: cannot normalise")
    return {k: np.asarray(v) / scale for k, v in cumulated.items()}


@dataclass(frozen=True)
class ClaimCheck:
    """One of the paper's findings, checked on a set of runs."""

    claim: str
    holds: bool
    evidence: str


def check_claims(hand: Mapping[str, float], balance: Mapping[str, float],
                 mean_k_during_force: Mapping[str, float], kbar_s2: float,
                 c1_zmp_error_near_events_ratio: float | None) -> list[ClaimCheck]:
    """The paper's qualitative findings (FORMULATION section 6) on normalised final errors.

    hand, balance: normalised cumulated errors at T_end per controller (C1 = 1);
    mean_k_during_force: mean applied K while the hand force is non-zero;
    c1_zmp_error_near_events_ratio: C1's mean lateral ZMP error near the force events divided
    by its mean elsewhere (None to skip that claim).
    """
    out = [
        ClaimCheck("C2 balances better than C1", balance["C2"] < balance["C1"],
                   f"balance C2 {balance['C2']:.3f} vs C1 {balance['C1']:.3f}"),
        ClaimCheck("C3 tracks the hand much better than C1 and C2 (< 0.8 of both)",
                   hand["C3"] < 0.8 * min(hand["C1"], hand["C2"]),
                   f"hand C3 {hand['C3']:.3f} vs C1 {hand['C1']:.3f}, C2 {hand['C2']:.3f}"),
        ClaimCheck("C3 pays a small price in balance vs C2 (worse, within +50 %)",
                   balance["C2"] < balance["C3"] <= 1.5 * balance["C2"],
                   f"balance C3 {balance['C3']:.3f} vs C2 {balance['C2']:.3f}"),
        ClaimCheck("C4 gains on both tasks vs C1 (hand and balance both < C1)",
                   hand["C4"] < hand["C1"] and balance["C4"] < balance["C1"],
                   f"C4 hand {hand['C4']:.3f}, balance {balance['C4']:.3f}"),
        ClaimCheck("C4 gains more modestly on the hand than C3",
                   hand["C3"] < hand["C4"], f"hand C3 {hand['C3']:.3f} vs C4 {hand['C4']:.3f}"),
        ClaimCheck("C3 raises K above Kbar while the force acts",
                   mean_k_during_force["C3"] > kbar_s2,
                   f"mean K under force C3 {mean_k_during_force['C3']:.1f} vs Kbar {kbar_s2:g}"),
        ClaimCheck("C4 lowers K below Kbar while the force acts",
                   mean_k_during_force["C4"] < kbar_s2,
                   f"mean K under force C4 {mean_k_during_force['C4']:.1f} vs Kbar {kbar_s2:g}"),
    ]
    if c1_zmp_error_near_events_ratio is not None:
        out.append(ClaimCheck("C1's lateral ZMP error is worst around the force events",
                              c1_zmp_error_near_events_ratio > 1.0,
                              f"C1 lateral ZMP error near events / elsewhere = "
                              f"{c1_zmp_error_near_events_ratio:.2f}"))
    return out


def summarise(logs: dict[str, RunLog], scenario: Scenario, kbar_s2: float) -> dict:
    """Normalised cumulated errors (C1 = 1), per-run maxima and solver statistics, and the paper's
    claims, of a set of closed-loop runs of one scenario (keys: controller names, C1 required)."""
    dt = scenario.dt_s
    hand_cum = {k: cumulated_error(v.hand_error_m[1:], dt) for k, v in logs.items()}
    bal_cum = {k: cumulated_error(v.zmp_error_m[1:], dt) for k, v in logs.items()}
    hand_n = normalised(hand_cum)
    bal_n = normalised(bal_cum)
    t = logs["C1"].t_s
    force_on = np.linalg.norm(hand_force(scenario, t[:-1]), axis=1) > 1e-3
    mean_k = {k: float(np.mean(v.k_s2[force_on])) if force_on.any() else float("nan")
              for k, v in logs.items()}
    near = np.zeros(t.size - 1, dtype=bool)
    for ev in scenario.force_events:
        near |= np.abs(t[1:] - ev.t_center_s) <= ev.duration_s
    walking = t[1:] >= scenario.t_first_s
    c1 = logs["C1"]
    lat_err = np.abs(c1.zmp_m[1:, 1] - c1.zmp_ref_m[1:, 1])
    ratio = (float(lat_err[near & walking].mean() / lat_err[~near & walking].mean())
             if (near & walking).any() and (~near & walking).any() else None)
    rows = {}
    for k, v in logs.items():
        rows[k] = {
            "hand_normalised": float(hand_n[k][-1]), "balance_normalised": float(bal_n[k][-1]),
            "hand_cumulated_m_s": float(hand_cum[k][-1]), "balance_cumulated_m_s": float(bal_cum[k][-1]),
            "hand_undefined_samples": undefined_samples(v.hand_error_m[1:]),
            "balance_undefined_samples": undefined_samples(v.zmp_error_m[1:]),
            "max_hand_error_m": float(np.nanmax(v.hand_error_m)),
            "max_zmp_error_m": float(np.nanmax(v.zmp_error_m)),
            "mean_K_under_force": mean_k[k], "K_range": [float(v.k_s2.min()), float(v.k_s2.max())],
            "solve_time_median_s": float(np.median(v.solve_time_s)),
            "solve_time_p95_s": float(np.percentile(v.solve_time_s, 95)),
            "solver_failures": int((~v.success).sum()), "fallbacks": int((v.fallback != "").sum()),
            "infeasible_previews": int((np.char.find(v.status.astype(str), "infeasible") >= 0).sum()),
        }
    claims = []
    if all(c in logs for c in PAPER_CONTROLLERS):
        claims = check_claims({k: r["hand_normalised"] for k, r in rows.items()},
                              {k: r["balance_normalised"] for k, r in rows.items()}, mean_k, kbar_s2, ratio)
    return {"rows": rows, "claims": [asdict(c) for c in claims], "hand_norm": hand_n, "balance_norm": bal_n}
