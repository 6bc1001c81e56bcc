"""The claim checks: margins against the stated rule, the baselines' claim, Kbar from the caller."""

import pytest

from ocp_preview.claims import ClaimRules, check_claims


def _runs(c2_balance: float, c4_k: float = 50.0, baselines: bool = True) -> dict:
    hand = {"C1": 1.0, "C2": 1.0, "C3": 0.3, "C4": 0.5}
    balance = {"C1": 1.0, "C2": c2_balance, "C3": 0.9 * c2_balance * 1.1, "C4": 0.4}
    if baselines:
        hand |= {"C1-wp1e7": 1.0, "C2-wp1e7": 1.0}
        balance |= {"C1-wp1e7": 0.9, "C2-wp1e7": 0.45}
    k = {"C1": 50.0, "C2": 50.0, "C3": 60.0, "C4": c4_k}
    return {"hand": hand, "balance": balance, "balance_in_force": dict(balance), "mean_k_during_force": k}


def _claim(checks, start):
    (c,) = [c for c in checks if c.claim == start]
    return c


@pytest.mark.parametrize(("c2_balance", "holds"), [(0.985, False), (0.975, True), (1.01, False)])
def test_better_needs_the_stated_margin(c2_balance, holds):
    checks = check_claims(**_runs(c2_balance), kbar_s2=50.0, c1_zmp_error_in_force_ratio=None)
    c = _claim(checks, "C2 balances better than C1")
    assert c.holds is holds
    assert c.margin == pytest.approx(1.0 - c2_balance) and c.required == ClaimRules().better_margin
    assert f"{c.margin:+.2%}" in c.describe()


def test_c4_against_the_baselines_uses_the_better_baseline_per_task():
    checks = check_claims(**_runs(0.6), kbar_s2=50.0, c1_zmp_error_in_force_ratio=2.0)
    c = _claim(checks, "C4 gains on both tasks vs the w_p = 1e7 baselines")
    # hand 0.5 vs 1.0 (margin 0.5), balance 0.4 vs the better baseline 0.45 (margin 1/9): the smaller
    assert c.margin == pytest.approx(1.0 - 0.4 / 0.45) and c.holds
    names = [c.claim for c in check_claims(**_runs(0.6, baselines=False), kbar_s2=50.0,
                                           c1_zmp_error_in_force_ratio=None)]
    assert not any("baselines" in n for n in names)


@pytest.mark.parametrize(("k4", "kbar", "holds"), [(50.7, 50.0, False), (48.0, 50.0, True), (58.0, 61.0, True)])
def test_c4_lowers_k_is_judged_against_the_given_kbar(k4, kbar, holds):
    checks = check_claims(**_runs(0.6, c4_k=k4), kbar_s2=kbar, c1_zmp_error_in_force_ratio=None)
    c = _claim(checks, "C4 lowers K below Kbar while the force acts")
    assert c.holds is holds and c.margin == pytest.approx(1.0 - k4 / kbar)
    assert f"Kbar {kbar:g}" in c.evidence


def test_small_price_is_a_band():
    for c3_over_c2, holds in ((1.01, False), (1.2, True), (1.6, False), (0.8, False)):
        runs = _runs(0.6)
        runs["balance"]["C3"] = 0.6 * c3_over_c2
        c = _claim(check_claims(**runs, kbar_s2=50.0, c1_zmp_error_in_force_ratio=None),
                   "C3 pays a small price in balance vs C2")
        assert c.holds is holds and c.margin == pytest.approx(c3_over_c2 - 1.0)


# ------------------------------------------------------------------ force windows, horizon check
def _log(scenario, zmp_error_m: float):
    import numpy as np

    from ocp_preview.runs.reduced_loop import PREDICTION_STEPS, RunLog

    t = scenario.dt_s * np.arange(scenario.n_control_steps + 1)
    n, k = len(t), len(t) - 1
    rng = np.random.default_rng(3)
    hand = rng.normal(size=(n, 3))
    zmp = rng.normal(size=(n, 2))
    zmp_ref = zmp - np.array([zmp_error_m, 0.0])
    # previews equal to what follows, plus a known offset at each step i
    zh = np.full((k, len(PREDICTION_STEPS), 2), np.nan)
    hh = np.full((k, len(PREDICTION_STEPS), 3), np.nan)
    for row, i in enumerate(PREDICTION_STEPS):
        zh[: k - i + 1, row] = zmp[i:] + np.array([0.0, 1e-3 * i])
        hh[: k - i + 1, row] = hand[i:] + np.array([2e-3 * i, 0.0, 0.0])
    z = np.zeros(k)
    return RunLog("C1", t, np.zeros((n, 3, 2)), hand, hand, zmp, zmp_ref, np.zeros((n, 3)), np.zeros((n, 3)),
                  z + 50.0, z, np.zeros((k, 2)), np.zeros((k, 2)), z, z, z.astype(int), np.ones(k, bool),
                  np.full(k, ""), np.full(k, "converged"), predicted_zmp_horizon_m=zh, predicted_hand_horizon_m=hh)


def test_balance_in_force_windows_counts_the_samples_inside_the_events():
    import numpy as np

    from ocp_preview.metrics import balance_in_force
    from ocp_preview.robots import load_robot
    from ocp_preview.scenario.scenario import Scenario

    sc = Scenario.quick(load_robot("icub").geometry)
    log = _log(sc, 1e-3)
    t = log.t_s[1:]
    inside = np.zeros(t.size, bool)
    for ev in sc.force_events:  # the half-cosine is zero at both ends of an event
        inside |= np.abs(t - ev.t_center_s) < ev.duration_s / 2 - 1e-9
    assert inside.sum() > 50
    assert balance_in_force(log, sc) == pytest.approx(1e-3 * sc.dt_s * inside.sum(), rel=1e-12)


def test_horizon_prediction_compares_step_i_with_the_sample_i_steps_later():
    from ocp_preview.metrics import horizon_prediction
    from ocp_preview.robots import load_robot
    from ocp_preview.scenario.scenario import Scenario

    sc = Scenario.quick(load_robot("icub").geometry)
    log = _log(sc, 0.0)
    check = horizon_prediction(log)
    for i in (10, 25, 50):
        assert check[str(i)]["zmp_rms_m"] == pytest.approx(1e-3 * i, rel=1e-9)
        assert check[str(i)]["hand_rms_m"] == pytest.approx(2e-3 * i, rel=1e-9)
        assert check[str(i)]["samples"] == len(log.k_s2) - i + 1
