"""Field checks shared by instances, scenarios and options: each error names the field."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ocp_preview.errors import InvalidInputError


def as_array(field: str, value: object, shape: Sequence[int]) -> np.ndarray:
    """Convert to a read-only float array of exactly ``shape``, all finite."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(field, f"expected numbers of shape {tuple(shape)}: {exc}") from None
    if arr.shape != tuple(shape):
        raise InvalidInputError(field, f"expected shape {tuple(shape)}, got {arr.shape}")
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        idx = ", ".join(str(int(i)) for i in bad[0])
        where = f"{field}[{idx}]" if arr.ndim else field
        raise InvalidInputError(where, f"must be finite, got {arr[tuple(bad[0])]}")
    arr.setflags(write=False)
    return arr


def as_float(field: str, value: object, *, low: float | None = None, high: float | None = None,
             low_open: bool = False) -> float:
    """A finite float in [low, high] (or (low, high] with ``low_open``)."""
    if isinstance(value, bool):
        raise InvalidInputError(field, f"expected a number, got {value!r}")
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InvalidInputError(field, f"expected a number, got {value!r}") from None
    if not np.isfinite(x):
        raise InvalidInputError(field, f"must be finite, got {x}")
    if low is not None and (x <= low if low_open else x < low):
        rng = f"> {low}" if low_open else f">= {low}"
        raise InvalidInputError(field, f"must be {rng}, got {x}")
    if high is not None and x > high:
        raise InvalidInputError(field, f"must be <= {high}, got {x}")
    return x


def as_int(field: str, value: object, *, low: int) -> int:
    """An integer >= low (floats with an integral value are accepted)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer)):
        raise InvalidInputError(field, f"expected an integer >= {low}, got {value!r}")
    if isinstance(value, float) and not value.is_integer():
        raise InvalidInputError(field, f"expected an integer >= {low}, got {value!r}")
    n = int(value)
    if n < low:
        raise InvalidInputError(field, f"must be an integer >= {low}, got {n}")
    return n
