"""Metrics of the paper's Fig. 2 (docs/formulation.md section 7) and checks of its claims (section 6)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np

from ocp_preview.control.controllers import PAPER_CONTROLLERS
from ocp_preview.runs.reduced_loop import RunLog
from ocp_preview.scenario.scenario import Scenario, hand_force, support_margin, support_polygon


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
    """The paper's qualitative findings (docs/formulation.md section 6) on normalised final errors.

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


#: A hand force counts as "on" above this norm (N), for the gains "under the force".
FORCE_ON_N = 1e-3


def force_on(scenario: Scenario, t_s: np.ndarray) -> np.ndarray:
    """Control steps t_s[:-1] -> [t_s[k], t_s[k+1]] during which the scenario's hand force is on."""
    return np.linalg.norm(hand_force(scenario, t_s[:-1]), axis=1) > FORCE_ON_N


def run_metrics(log: RunLog, scenario: Scenario) -> dict:
    """The metrics of one closed-loop run (the one set every study reports).

    Cumulated errors over the control steps after the first (m s; NaN once a sample is undefined,
    with the undefined samples counted), the worst errors (m), the measured ZMP's smallest signed
    distance to the real support (m; its time, whether it left the support, the samples outside and
    the first time outside, None if never), the gains under
    the force (NaN where the scenario has no force), solver statistics, and the number of steps run.
    """
    dt, t = scenario.dt_s, log.t_s
    on = force_on(scenario, t)
    margins = np.array([support_margin(support_polygon(scenario, min(tk, scenario.t_end_s)), p)
                        if np.all(np.isfinite(p)) else np.nan for tk, p in zip(t, log.zmp_m, strict=True)])
    worst = int(np.nanargmin(margins)) if np.isfinite(margins).any() else 0
    outside = margins < 0.0  # NaN (undefined ZMP) is not counted outside
    zmp_finite = np.isfinite(log.zmp_error_m).any()
    return {
        "hand_cumulated_m_s": float(cumulated_error(log.hand_error_m[1:], dt)[-1]),
        "balance_cumulated_m_s": float(cumulated_error(log.zmp_error_m[1:], dt)[-1]),
        "hand_undefined_samples": undefined_samples(log.hand_error_m[1:]),
        "balance_undefined_samples": undefined_samples(log.zmp_error_m[1:]),
        "max_hand_error_m": float(np.nanmax(log.hand_error_m)),
        "max_zmp_error_m": float(np.nanmax(log.zmp_error_m)) if zmp_finite else float("nan"),
        "min_support_margin_m": float(margins[worst]),
        "min_support_margin_t_s": float(t[worst]),
        "zmp_left_support": bool(margins[worst] < 0.0),
        "steps_outside_support": int(outside.sum()),
        "first_outside_support_t_s": float(t[np.argmax(outside)]) if outside.any() else None,
        "mean_K_under_force": float(np.mean(log.k_s2[on])) if on.any() else float("nan"),
        "K_range": [float(log.k_s2.min()), float(log.k_s2.max())],
        "solve_time_median_s": float(np.median(log.solve_time_s)),
        "solve_time_p95_s": float(np.percentile(log.solve_time_s, 95)),
        "solver_failures": int((~log.success).sum()),
        "fallbacks": int((log.fallback != "").sum()),
        "infeasible_previews": int((np.char.find(log.status.astype(str), "infeasible") >= 0).sum()),
        "n_steps_run": int(len(t) - 1),
    }


def summarise(logs: dict[str, RunLog], scenario: Scenario, kbar_s2: float) -> dict:
    """Normalised cumulated errors (C1 = 1), per-run maxima and solver statistics, and the paper's
    claims, of a set of closed-loop runs of one scenario (keys: controller names, C1 required)."""
    dt = scenario.dt_s
    hand_cum = {k: cumulated_error(v.hand_error_m[1:], dt) for k, v in logs.items()}
    bal_cum = {k: cumulated_error(v.zmp_error_m[1:], dt) for k, v in logs.items()}
    hand_n = normalised(hand_cum)
    bal_n = normalised(bal_cum)
    t = logs["C1"].t_s
    per_run = {k: run_metrics(v, scenario) for k, v in logs.items()}
    mean_k = {k: r["mean_K_under_force"] for k, r in per_run.items()}
    near = np.zeros(t.size - 1, dtype=bool)
    for ev in scenario.force_events:
        near |= np.abs(t[1:] - ev.t_center_s) <= ev.duration_s
    walking = t[1:] >= scenario.t_first_s
    c1 = logs["C1"]
    lat_err = np.abs(c1.zmp_m[1:, 1] - c1.zmp_ref_m[1:, 1])
    ratio = (float(lat_err[near & walking].mean() / lat_err[~near & walking].mean())
             if (near & walking).any() and (~near & walking).any() else None)
    rows = {k: {"hand_normalised": float(hand_n[k][-1]), "balance_normalised": float(bal_n[k][-1]), **r}
            for k, r in per_run.items()}
    claims = []
    if all(c in logs for c in PAPER_CONTROLLERS):
        claims = check_claims({k: r["hand_normalised"] for k, r in rows.items()},
                              {k: r["balance_normalised"] for k, r in rows.items()}, mean_k, kbar_s2, ratio)
    return {"rows": rows, "claims": [asdict(c) for c in claims], "hand_norm": hand_n, "balance_norm": bal_n}
