"""The interior-point schedules of the fast solver (ocp_preview.solvers.ipm_schedule) against
hand-computed sequences, and the monotone barrier rule inside the solver against IPOPT."""

import numpy as np
import pytest

from ocp_preview.problem.examples import random_instance
from ocp_preview.solvers.fast import FastOptions, FastSolver
from ocp_preview.solvers.ipm_schedule import (
    DELTA_FIRST,
    DELTA_MAX,
    InertiaCorrection,
    monotone_barrier,
    step_length_barrier,
)
from ocp_preview.solvers.ipopt import IpoptSolver


def test_inertia_correction_follows_ipopts_rule() -> None:
    ic = InertiaCorrection()
    assert ic.delta == 0.0
    assert ic.wrong_inertia() and ic.delta == DELTA_FIRST  # first regularisation
    assert ic.wrong_inertia() and ic.delta == pytest.approx(100 * DELTA_FIRST)  # x100: none needed before
    ic.accepted()
    assert ic.delta == 0.0 and ic.last == pytest.approx(1e-2)  # each step starts unregularised
    assert ic.wrong_inertia() and ic.delta == pytest.approx(1e-2 / 3)  # from a third of the last one
    assert ic.wrong_inertia() and ic.delta == pytest.approx(8e-2 / 3)  # x8 once regularised before
    ic.accepted()
    ic.accepted()  # an unregularised step: the memory decays by 3 ...
    assert ic.last == pytest.approx(8e-2 / 9)
    for _ in range(10):
        ic.accepted()
    assert ic.last == 0.0  # ... and is forgotten below DELTA_FIRST
    while ic.wrong_inertia():
        assert ic.delta <= DELTA_MAX
    assert ic.delta == DELTA_MAX and ic.retries > 5  # bounded: the solve then fails


def test_monotone_barrier_decreases_only_on_a_solved_barrier_problem() -> None:
    assert monotone_barrier(1e-2, lambda mu: 1.0, 1e-9) == 1e-2  # not solved: unchanged, never raised
    assert monotone_barrier(1e-2, lambda mu: 0.0, 1e-9) == 1e-9  # solved at every mu: down to the target
    mu = monotone_barrier(1e-2, lambda mu: 5e-3, 1e-9)  # error 5e-3 <= 10 mu while mu >= 5e-4
    assert mu == pytest.approx(1e-3**1.5)  # 1e-2 -> min(2e-3, 1e-3) -> min(2e-4, 3.2e-5), then 5e-3 > 3.2e-4
    assert step_length_barrier(1e-6, 0.9, 1e-9, 1e-6) == pytest.approx(1e-9)
    assert step_length_barrier(1e-8, 0.01, 1e-9, 1e-6) == pytest.approx(1e-7)
    assert step_length_barrier(1e-8, 0.2, 1e-9, 1e-6) == 1e-8


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("mu_update", ["monotone", "step-length"])
def test_both_barrier_updates_reach_ipopts_optimum(seed: int, mu_update: str) -> None:
    inst = random_instance(np.random.default_rng(seed), 20, force_scale_n=20.0)
    ref = IpoptSolver().solve(inst)
    r = FastSolver(FastOptions(mu_update=mu_update)).solve(inst)
    assert ref.success and r.success, (r.status, r.detail)
    assert r.kkt_residual <= 1e-9
    assert r.cost == pytest.approx(ref.cost, rel=1e-7)


def test_mu_update_is_validated() -> None:
    from ocp_preview.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="mu_update"):
        FastOptions(mu_update="adaptive")
