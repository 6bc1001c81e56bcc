"""Field checks shared by instances, scenarios and options: each error names the field."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ocp_preview.errors import InvalidInputError


def _text_in(value: object) -> object | None:
    """The first string (or bytes) inside nested lists / tuples / object arrays, else None."""
    if isinstance(value, (str, bytes)):
        return value
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "biuf":
            return None
        if value.dtype.kind in "USa":
            return value.flat[0] if value.size else None
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        for v in value:
            t = _text_in(v)
            if t is not None:
                return t
    return None


def as_array(field: str, value: object, shape: Sequence[int]) -> np.ndarray:
    """Convert to a read-only float array of exactly ``shape``, all finite. Numbers only: a numeric
    string ("0.01") is refused like any text, as ``as_float`` does."""
    text = _text_in(value)
    if text is not None:
        raise InvalidInputError(field, f"expected numbers of shape {tuple(shape)}, got the text {text!r}")
    try:
        arr = np.array(value, dtype=float)
    except OverflowError:
        raise InvalidInputError(field, "a number is too large for a float (over 1.8e308)") from None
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
    """A finite float in [low, high] (or (low, high] with ``low_open``). Numbers only: text, even
    numeric ("0.01"), is refused, as ``as_int`` refuses "150"."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidInputError(field, f"expected a number, got {value!r}")
    try:
        x = float(value)
    except OverflowError:
        raise InvalidInputError(field, "too large for a float (over 1.8e308)") from None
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
        raise InvalidInputError(field, f"must be an integer >= {low}, got {n if abs(n) < 10**18 else 'a huge number'}")
    return n
