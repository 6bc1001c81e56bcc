"""Schedules of the fast solver's interior-point iterations, shared by its unconstrained and
constrained Newton engines (docs/solvers.md section 4): the primal regularisation applied when the
Riccati recursion reports a wrong inertia, and the barrier-parameter updates."""

from __future__ import annotations

from collections.abc import Callable

DELTA_FIRST = 1e-4  # first regularisation after a step that needed none
DELTA_MAX = 1e6  # largest regularisation tried; beyond it the solve fails (NUMERICAL_FAILURE)
DELTA_DECREASE = 1.0 / 3.0  # next iteration starts from this fraction of the last accepted one
DELTA_INCREASE = 8.0  # growth per retry when the last iteration was regularised too
DELTA_INCREASE_FIRST = 100.0  # growth per retry otherwise
KAPPA_EPSILON = 10.0  # the barrier problem counts as solved when its error <= this times mu
KAPPA_MU, THETA_MU = 0.2, 1.5  # monotone barrier decrease mu <- min(KAPPA_MU mu, mu^THETA_MU)


class InertiaCorrection:
    """Primal regularisation delta of the Newton step (IPOPT's rule, Waechter & Biegler 2006,
    Alg. IC, without its first attempt at delta = 0 once a regularisation was needed): a wrong
    inertia raises delta to max(DELTA_FIRST, DELTA_DECREASE delta_last), then multiplies it by
    DELTA_INCREASE (DELTA_INCREASE_FIRST if the last step needed none) until the inertia is right;
    each accepted step lets the next start from DELTA_DECREASE of it. The fixed ladder this
    replaces (1e-4, 1e-2, ..., then delta / 100 after a success) alternated between the too large
    delta = 100 and a failing 1 on the walk's hard instances (41 retries in 40 iterations)."""

    def __init__(self) -> None:
        self.delta = 0.0
        self.last = 0.0
        self.retries = 0

    def wrong_inertia(self) -> bool:
        """Raise delta for a retry of the same step; False when DELTA_MAX is exhausted."""
        if self.delta >= DELTA_MAX:
            return False
        if self.delta == 0.0:
            self.delta = max(DELTA_FIRST, DELTA_DECREASE * self.last)
        else:
            self.delta = min(DELTA_MAX, self.delta * (DELTA_INCREASE if self.last > 0.0 else DELTA_INCREASE_FIRST))
        self.retries += 1
        return True

    def accepted(self) -> None:
        """The step at the current delta was taken: the next one starts unregularised, or from a
        fraction of this delta when the next inertia is wrong again."""
        self.last = self.delta if self.delta > 0.0 else DELTA_DECREASE * self.last
        if self.last < DELTA_FIRST:
            self.last = 0.0
        self.delta = 0.0


def step_length_barrier(mu: float, alpha: float, mu_target: float, mu_max: float) -> float:
    """The step-length barrier rule: cut to max(mu_target, min(mu / 10, mu^1.5)) after a step
    longer than 0.5, raised tenfold (at most ``mu_max``) after one shorter than 0.05."""
    if alpha >= 0.5:
        return max(mu_target, min(0.1 * mu, mu**1.5))
    if alpha < 0.05:
        return min(mu_max, 10.0 * mu)
    return mu


def monotone_barrier(mu: float, barrier_error: Callable[[float], float], mu_target: float) -> float:
    """Fiacco-McCormick (IPOPT's monotone mode): while the error of the barrier problem at mu,
    ``barrier_error(mu)``, is at most KAPPA_EPSILON mu, mu <- max(mu_target, min(KAPPA_MU mu,
    mu^THETA_MU)); never raised."""
    while mu > mu_target * (1 + 1e-12) and barrier_error(mu) <= KAPPA_EPSILON * mu:
        mu = max(mu_target, min(KAPPA_MU * mu, mu**THETA_MU))
    return mu
