"""Named exceptions of ocp-preview.

Every error about user input names the offending field and the expected range or shape.
"""

from __future__ import annotations


class OcpPreviewError(Exception):
    """Base class of all ocp-preview errors."""


class InvalidInputError(OcpPreviewError, ValueError):
    """A field of an instance, scenario or option is invalid.

    Attributes:
        field: dotted name of the offending field (e.g. ``"F[12, 2]"`` or ``"weights.w_p"``).
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        super().__init__(f"{field}: {message}")


class InfeasibleModelError(InvalidInputError):
    """The balance model is undefined: M g - Fec_z <= 0 somewhere on the horizon (Eq. 1)."""


class SolverError(OcpPreviewError, RuntimeError):
    """A solver failed and no fallback was allowed."""
