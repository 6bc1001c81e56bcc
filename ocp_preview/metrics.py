"""Metrics of the paper's Fig. 2 (docs/formulation.md section 7); the claims are judged in ``ocp_preview.claims``."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict

import numpy as np

from ocp_preview.claims import check_claims
from ocp_preview.runs.reduced_loop import PREDICTION_STEPS, RunLog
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


#: A hand force counts as "on" above this norm (N), for the gains "under the force".
FORCE_ON_N = 1e-3


def force_on(scenario: Scenario, t_s: np.ndarray) -> np.ndarray:
    """Control steps t_s[:-1] -> [t_s[k], t_s[k+1]] during which the scenario's hand force is on."""
    return force_windows(scenario, t_s[:-1])


def force_windows(scenario: Scenario, t_s: np.ndarray) -> np.ndarray:
    """The force windows: the samples t_s during the scenario's force events (hand force on,
    ``FORCE_ON_N``), the one definition of "under the force" for every metric (bool, len(t_s))."""
    return np.linalg.norm(hand_force(scenario, np.asarray(t_s, dtype=float)), axis=1) > FORCE_ON_N


def horizon_prediction(log: RunLog, steps: tuple[int, ...] = PREDICTION_STEPS) -> dict[str, dict]:
    """Horizon-long prediction check: for i in ``steps``, the rms over the decisions k of
    |previewed p_i - measured ZMP at t_k+i| and |previewed e_i - measured hand at t_k+i| (m), with
    the number of (finite) pairs. The previews are the log's ``predicted_*_horizon_m`` (the applied
    plans, ``ocp_preview.runs.reduced_loop.predicted_horizon``), ``steps`` a subset of theirs."""
    out = {}
    n_dec = len(log.k_s2)
    for i in steps:
        row = PREDICTION_STEPS.index(i)
        k = np.arange(max(n_dec - i + 1, 0))  # decisions whose t_k + i dt was measured
        if k.size == 0:
            out[str(i)] = {"zmp_rms_m": float("nan"), "hand_rms_m": float("nan"), "samples": 0}
            continue
        dz = np.linalg.norm(log.predicted_zmp_horizon_m[k, row] - log.zmp_m[k + i], axis=1)
        dh = np.linalg.norm(log.predicted_hand_horizon_m[k, row] - log.hand_m[k + i], axis=1)
        ok = np.isfinite(dz) & np.isfinite(dh)
        out[str(i)] = {"zmp_rms_m": float(np.sqrt(np.mean(dz[ok] ** 2))) if ok.any() else float("nan"),
                       "hand_rms_m": float(np.sqrt(np.mean(dh[ok] ** 2))) if ok.any() else float("nan"),
                       "samples": int(ok.sum())}
    return out


def balance_in_force(log: RunLog, scenario: Scenario) -> float:
    """The cumulated ZMP error over the samples after the first that lie in the force windows (m s;
    NaN if one of them is undefined, 0 without force)."""
    inside = force_windows(scenario, log.t_s[1:])
    return float(np.sum(np.abs(log.zmp_error_m[1:][inside])) * scenario.dt_s)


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
        "balance_in_force_cumulated_m_s": balance_in_force(log, scenario),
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
    """Normalised cumulated errors (C1 = 1; balance also inside the force windows only), per-run
    maxima and solver statistics, and the paper's claims judged with margins
    (``ocp_preview.claims``), of a set of closed-loop runs of one scenario (keys: controller
    names, C1 required)."""
    dt = scenario.dt_s
    hand_cum = {k: cumulated_error(v.hand_error_m[1:], dt) for k, v in logs.items()}
    bal_cum = {k: cumulated_error(v.zmp_error_m[1:], dt) for k, v in logs.items()}
    hand_n = normalised(hand_cum)
    bal_n = normalised(bal_cum)
    t = logs["C1"].t_s
    per_run = {k: run_metrics(v, scenario) for k, v in logs.items()}
    mean_k = {k: r["mean_K_under_force"] for k, r in per_run.items()}
    in_force_n = normalised({k: np.array([r["balance_in_force_cumulated_m_s"]]) for k, r in per_run.items()}) \
        if per_run["C1"]["balance_in_force_cumulated_m_s"] > 0 else {k: np.array([np.nan]) for k in per_run}
    inside = force_windows(scenario, t[1:])
    walking = t[1:] >= scenario.t_first_s
    c1 = logs["C1"]
    lat_err = np.abs(c1.zmp_m[1:, 1] - c1.zmp_ref_m[1:, 1])
    ratio = (float(lat_err[inside & walking].mean() / lat_err[~inside & walking].mean())
             if (inside & walking).any() and (~inside & walking).any() else None)
    rows = {k: {"hand_normalised": float(hand_n[k][-1]), "balance_normalised": float(bal_n[k][-1]),
                "balance_in_force_normalised": float(in_force_n[k][-1]), **r}
            for k, r in per_run.items()}
    claims = check_claims({k: r["hand_normalised"] for k, r in rows.items()},
                          {k: r["balance_normalised"] for k, r in rows.items()},
                          {k: r["balance_in_force_normalised"] for k, r in rows.items()}, mean_k, kbar_s2, ratio)
    return {"rows": rows, "claims": [asdict(c) | {"text": c.describe()} for c in claims],
            "hand_norm": hand_n, "balance_norm": bal_n}
