"""The paper's findings (docs/formulation.md section 6) judged with stated margins, for every study.

A claim "X is better (lower) than Y" holds only if X is at least ``ClaimRules.better_margin``
(2 %) below Y; each check reports the relative margin it measured next to the one it needs, so a
claim that holds by 0.3 % is not read as evidence. The balance claims are judged twice: on the
whole run and inside the force windows only (``ocp_preview.metrics.force_windows``). C4's
"gains on both tasks" is judged against C1 (the paper) and against the w_p = 1e7 baselines
C1-wp1e7, C2-wp1e7 (C4's own ZMP weight), when they were run.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from ocp_preview.control.controllers import BASELINE_CONTROLLERS, PAPER_CONTROLLERS


@dataclass(frozen=True)
class ClaimRules:
    """better_margin: "X better than Y" needs X <= (1 - better_margin) Y (fraction);
    much_better_ratio: "much better" needs X < ratio * Y; small_price_max: "a small price"
    is at least better_margin worse and at most this factor of the reference."""

    better_margin: float = 0.02
    much_better_ratio: float = 0.8
    small_price_max: float = 1.5


@dataclass(frozen=True)
class ClaimCheck:
    """One finding on a set of runs: whether it holds, the numbers, the relative margin measured
    (positive in the claim's direction; a fraction) and the margin the rule needs."""

    claim: str
    holds: bool
    evidence: str
    margin: float
    required: float
    required_max: float | None = None  # "small price": the largest margin that still holds

    def describe(self) -> str:
        """One line: [holds/FAILS] claim: evidence (margin +x.x %, needs >= y %)."""
        need = f">= {self.required:+.0%}" if self.required_max is None else (
            f"in [{self.required:+.0%}, {self.required_max:+.0%}]")
        return (f"[{'holds' if self.holds else 'FAILS'}] {self.claim}: {self.evidence} "
                f"(margin {self.margin:+.2%}, needs {need})")


def _lower(claim: str, x: float, y: float, required: float, evidence: str) -> ClaimCheck:
    """X lower than Y by at least ``required`` (fraction of Y)."""
    margin = 1.0 - x / y
    return ClaimCheck(claim, bool(margin >= required), evidence, float(margin), required)


def _both_lower(claim: str, hand: float, balance: float, hand_ref: float, balance_ref: float, required: float,
                evidence: str) -> ClaimCheck:
    """Both tasks lower than the reference by the margin: the smaller of the two margins counts."""
    margin = min(1.0 - hand / hand_ref, 1.0 - balance / balance_ref)
    return ClaimCheck(claim, bool(margin >= required), evidence, float(margin), required)


def check_claims(hand: Mapping[str, float], balance: Mapping[str, float], balance_in_force: Mapping[str, float],
                 mean_k_during_force: Mapping[str, float], kbar_s2: float,
                 c1_zmp_error_in_force_ratio: float | None, rules: ClaimRules | None = None) -> list[ClaimCheck]:
    """The paper's findings on normalised final errors (C1 = 1) of the runs named C1-C4 (and
    the baselines if present).

    hand, balance: normalised cumulated errors at T_end; balance_in_force: the same over the
    force windows only; mean_k_during_force: mean applied K in the force windows (s^-2);
    kbar_s2: the settings' Kbar; c1_zmp_error_in_force_ratio: C1's mean lateral ZMP error in
    the force windows over its mean elsewhere, while walking (None to skip that claim).
    """
    r = ClaimRules() if rules is None else rules
    m = r.better_margin
    if not all(c in hand for c in PAPER_CONTROLLERS):
        return []
    out: list[ClaimCheck] = []
    for bal, where in ((balance, ""), (balance_in_force, " (force windows)")):
        out.append(_lower(f"C2 balances better than C1{where}", bal["C2"], bal["C1"], m,
                          f"balance C2 {bal['C2']:.3f} vs C1 {bal['C1']:.3f}"))
    ref = min(hand["C1"], hand["C2"])
    out.append(_lower(f"C3 tracks the hand much better than C1 and C2 (< {r.much_better_ratio:g} of both)",
                      hand["C3"], ref, 1.0 - r.much_better_ratio,
                      f"hand C3 {hand['C3']:.3f} vs C1 {hand['C1']:.3f}, C2 {hand['C2']:.3f}"))
    for bal, where in ((balance, ""), (balance_in_force, " (force windows)")):
        price = bal["C3"] / bal["C2"] - 1.0
        out.append(ClaimCheck(f"C3 pays a small price in balance vs C2{where}",
                              bool(m <= price <= r.small_price_max - 1.0),
                              f"balance C3 {bal['C3']:.3f} vs C2 {bal['C2']:.3f}", float(price), m,
                              r.small_price_max - 1.0))
    for bal, where in ((balance, ""), (balance_in_force, " (force windows)")):
        out.append(_both_lower(f"C4 gains on both tasks vs C1{where}", hand["C4"], bal["C4"], hand["C1"], bal["C1"],
                               m, f"C4 hand {hand['C4']:.3f}, balance {bal['C4']:.3f} vs C1 1, {bal['C1']:.3f}"))
    if all(b in hand for b in BASELINE_CONTROLLERS):
        best_hand = min(hand[b] for b in BASELINE_CONTROLLERS)
        for bal, where in ((balance, ""), (balance_in_force, " (force windows)")):
            best_bal = min(bal[b] for b in BASELINE_CONTROLLERS)
            names = ", ".join(f"{b} {hand[b]:.3f}/{bal[b]:.3f}" for b in BASELINE_CONTROLLERS)
            out.append(_both_lower(f"C4 gains on both tasks vs the w_p = 1e7 baselines{where}", hand["C4"], bal["C4"],
                                   best_hand, best_bal, m,
                                   f"C4 hand/balance {hand['C4']:.3f}/{bal['C4']:.3f} vs the better of {names}"))
    out.append(_lower("C4 gains more modestly on the hand than C3", hand["C3"], hand["C4"], m,
                      f"hand C3 {hand['C3']:.3f} vs C4 {hand['C4']:.3f}"))
    k3, k4 = mean_k_during_force["C3"], mean_k_during_force["C4"]
    out.append(ClaimCheck("C3 raises K above Kbar while the force acts", bool(k3 / kbar_s2 - 1.0 >= m),
                          f"mean K under force C3 {k3:.1f} vs Kbar {kbar_s2:g}", float(k3 / kbar_s2 - 1.0), m))
    out.append(_lower("C4 lowers K below Kbar while the force acts", k4, kbar_s2, m,
                      f"mean K under force C4 {k4:.1f} vs Kbar {kbar_s2:g}"))
    if c1_zmp_error_in_force_ratio is not None:
        ratio = c1_zmp_error_in_force_ratio
        out.append(ClaimCheck("C1's lateral ZMP error is worst in the force windows", bool(ratio - 1.0 >= m),
                              f"C1 lateral ZMP error in the force windows / elsewhere = {ratio:.2f}",
                              float(ratio - 1.0), m))
    return out
