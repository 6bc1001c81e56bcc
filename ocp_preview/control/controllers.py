"""The paper's four controllers (Sec. 4, docs/formulation.md section 6) as configurations of one preview.

Every controller is the same receding-horizon preview; they differ only in which force the
balance model sees (``fec_mode``), whether K, C are optimised, and the weights of Eq. 13.
"""

from __future__ import annotations

from dataclasses import dataclass

from ocp_preview.errors import InvalidInputError
from ocp_preview.models.hand import FecMode
from ocp_preview.problem.instance import Weights


@dataclass(frozen=True)
class ControllerConfig:
    """name: label; fec_mode: force on the CoM in the balance model; optimise_gains: K, C are
    decision variables (else held at Kbar, Cbar and u comes from Eq. 14); weights: Eq. 13."""

    name: str
    fec_mode: FecMode
    optimise_gains: bool
    weights: Weights
    description: str


def _fixed(name: str, mode: FecMode, w_p: float, what: str) -> ControllerConfig:
    # w_e and w_eh do not change the optimum when K, C are fixed; they are kept at C3's values so
    # that the reported cost of every controller is Eq. 13 with the same hand weights.
    return ControllerConfig(name, mode, False, Weights(w_e=1e7, w_p=w_p, w_eh=10.0, w_ph=1.0), what)


CONTROLLERS: tuple[ControllerConfig, ...] = (
    _fixed("C1", FecMode.NONE, 1e6, "Kajita ZMP preview, Fec = 0, K, C fixed"),
    _fixed("C2", FecMode.DIRECT, 1e6, "ZMP preview with the hand force on the CoM (Fec = F), K, C fixed"),
    ControllerConfig("C3", FecMode.COUPLED, True, Weights(w_e=1e7, w_p=1e6, w_eh=10.0, w_ph=1.0),
                     "coupled preview, K, C optimised, hand task first"),
    ControllerConfig("C4", FecMode.COUPLED, True, Weights(w_e=1e6, w_p=1e7, w_eh=10.0, w_ph=1.0),
                     "coupled preview, K, C optimised, balance task first"),
    # Fairer baselines (beyond the paper): C4's w_p = 1e7 improves ZMP tracking by itself.
    _fixed("C1-wp1e7", FecMode.NONE, 1e7, "C1 with w_p = 1e7 (baseline beyond the paper)"),
    _fixed("C2-wp1e7", FecMode.DIRECT, 1e7, "C2 with w_p = 1e7 (baseline beyond the paper)"),
)

PAPER_CONTROLLERS = ("C1", "C2", "C3", "C4")
#: C1, C2 with C4's w_p = 1e7: the fair baselines of C4's "gains on both tasks" (docs/formulation.md section 6).
BASELINE_CONTROLLERS = ("C1-wp1e7", "C2-wp1e7")
#: What the four-controller studies run by default.
DEFAULT_CONTROLLERS = PAPER_CONTROLLERS + BASELINE_CONTROLLERS


def controller(name: str) -> ControllerConfig:
    """The configuration named ``name`` (C1, C2, C3, C4, C1-wp1e7, C2-wp1e7)."""
    for c in CONTROLLERS:
        if c.name == name:
            return c
    raise InvalidInputError("controller", f"unknown controller {name!r}, expected one of "
                            f"{[c.name for c in CONTROLLERS]}")
