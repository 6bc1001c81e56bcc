"""Files: JSON read with errors naming the file, atomic JSON and npz writes (no partial file)."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ocp_preview.errors import InvalidInputError


def read_json(path: str | os.PathLike, what: str) -> Any:
    """Read a JSON file with errors that name the file."""
    p = Path(path)
    if p.is_dir():
        raise InvalidInputError(str(p), f"is a directory, expected the {what} file")
    if not p.is_file():
        raise InvalidInputError(str(p), f"{what} file not found")
    try:
        return json.loads(p.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidInputError(str(p), f"cannot read {what} file: {exc}") from None
    except json.JSONDecodeError as exc:
        raise InvalidInputError(str(p), f"not valid JSON ({exc})") from None


def read_json_object(path: str | os.PathLike, what: str) -> dict:
    """Read a JSON file that must hold one object (the fields of an instance, a scenario, ...)."""
    data = read_json(path, what)
    if not isinstance(data, dict):
        raise InvalidInputError(str(path), f"expected a JSON object with the {what} fields, got "
                                f"{type(data).__name__}")
    return data


def write_json_atomic(path: str | os.PathLike, data: Any) -> None:
    """Write JSON to a temporary file in the same folder, then rename (no partial file)."""
    p = Path(path)
    if p.is_dir():
        raise InvalidInputError(str(p), "output path is a directory, expected a file name")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    except OSError as exc:
        raise InvalidInputError(str(p), f"cannot write output file: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh, indent=1, allow_nan=False)
        os.replace(tmp, p)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise InvalidInputError(str(p), f"cannot write output file: {exc.strerror or exc}") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_npz_atomic(path: str | os.PathLike, arrays: Mapping[str, Any]) -> None:
    """Write arrays as a compressed .npz to a temporary name in the same folder, then rename."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.tmp.npz")
    try:
        np.savez_compressed(tmp, **{k: np.asarray(v) for k, v in arrays.items()})
        os.replace(tmp, p)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def json_safe(obj: Any) -> Any:
    """A copy of a results tree where non-finite floats become None (strict JSON)."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj
