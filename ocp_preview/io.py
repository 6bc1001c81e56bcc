"""Files: reads whose errors name the file, and the one checked, atomic way to write an output.

Every writer of the package (JSON, npz, HTML, figures) goes through ``atomic_write``, which first
checks the output path with ``checked_output``: nothing is ever written over an input of the
command, through a symbolic link, onto a directory or onto a non-regular file (a device node, a
FIFO, a socket), and an empty path is refused. The content goes to a temporary file in the same
folder, then is renamed over the target (no partial file); new files get the usual permissions
(0666 minus the umask, i.e. 0644 by default), whatever the writer.

Inputs: the readers here (``read_json``, ``load_npz``) note the file they read in the command's
input scope (``input_scope``, opened by the CLI around a command), and ``checked_output`` refuses
any noted input as an output; callers can also name inputs explicitly (``inputs=``).
"""

from __future__ import annotations

import contextlib
import contextvars
import json
import os
import stat
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

from ocp_preview.errors import InvalidInputError

_INPUTS: contextvars.ContextVar[list[Path] | None] = contextvars.ContextVar("ocp_preview_inputs", default=None)


@contextlib.contextmanager
def input_scope() -> Iterator[list[Path]]:
    """Within this scope every file read by ``read_json`` / ``load_npz`` (or passed to
    ``note_input``) is an input of the command: ``checked_output`` refuses to write over it."""
    token = _INPUTS.set([])
    try:
        yield _INPUTS.get()  # type: ignore[misc]
    finally:
        _INPUTS.reset(token)


def note_input(path: str | os.PathLike) -> None:
    """Record ``path`` as an input of the current command (no-op outside ``input_scope``)."""
    inputs = _INPUTS.get()
    if inputs is not None:
        inputs.append(Path(path))


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.abspath(a) == os.path.abspath(b) or a.resolve() == b.resolve()


def checked_output(path: str | os.PathLike, inputs: Iterable[str | os.PathLike] = ()) -> Path:
    """The output path, or ``InvalidInputError`` naming it if writing there is refused: an empty
    path, a directory, a symbolic link, an existing non-regular file (device node, FIFO, socket),
    or the same file as an input (``inputs`` and the inputs noted in the current scope)."""
    text = os.fspath(path)
    if not str(text).strip():
        raise InvalidInputError("output path", "is empty, expected a file name")
    p = Path(path)
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise InvalidInputError(str(p), f"cannot use as output: {exc.strerror or exc}") from None
    if st is not None:
        if stat.S_ISLNK(st.st_mode):
            raise InvalidInputError(str(p), "output path is a symbolic link; refusing to write through it")
        if stat.S_ISDIR(st.st_mode):
            raise InvalidInputError(str(p), "output path is a directory, expected a file name")
        if not stat.S_ISREG(st.st_mode):
            raise InvalidInputError(str(p), "output path is not a regular file (device, FIFO or socket); "
                                    "refusing to replace it")
    for src in [*inputs, *(_INPUTS.get() or ())]:
        if _same_file(p, Path(src)):
            raise InvalidInputError(str(p), f"output path is the input {src}; refusing to overwrite an input")
    return p


def checked_output_dir(path: str | os.PathLike, inputs: Iterable[str | os.PathLike] = ()) -> Path:
    """An output folder: refused if empty, an existing non-directory, or an input; not created."""
    text = os.fspath(path)
    if not str(text).strip():
        raise InvalidInputError("--out", "is empty, expected a folder")
    p = Path(path)
    if p.is_symlink() and not p.is_dir():
        raise InvalidInputError(str(p), "output folder is a dangling symbolic link")
    if p.exists() and not p.is_dir():
        raise InvalidInputError(str(p), "output folder exists and is not a folder")
    for src in [*inputs, *(_INPUTS.get() or ())]:
        if _same_file(p, Path(src)):
            raise InvalidInputError(str(p), f"output folder is the input {src}")
    return p


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike, fill: Callable[[IO[bytes]], None],
                 inputs: Iterable[str | os.PathLike] = ()) -> Path:
    """Write through ``fill(binary file)`` to a temporary file beside ``path``, then rename it over
    ``path`` (checked by ``checked_output``; mode 0666 minus the umask). On any error the temporary
    file is removed and the target is left as it was; an ``OSError`` (full disk, permission)
    becomes ``InvalidInputError`` naming the file."""
    p = checked_output(path, inputs)
    tmp: str | None = None
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            fill(fh)
        checked_output(p, inputs)  # the target may have changed while we wrote
        os.replace(tmp, p)
        tmp = None
    except OSError as exc:
        raise InvalidInputError(str(p), f"cannot write output file: {exc.strerror or exc}") from None
    finally:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
    return p


def write_json_atomic(path: str | os.PathLike, data: Any, inputs: Iterable[str | os.PathLike] = ()) -> Path:
    """Strict JSON (no NaN), atomically (``atomic_write``)."""
    text = json.dumps(data, indent=1, allow_nan=False)  # fails before any file is touched
    return atomic_write(path, lambda fh: fh.write(text.encode()), inputs)


def write_text_atomic(path: str | os.PathLike, text: str, inputs: Iterable[str | os.PathLike] = ()) -> Path:
    """A text file (UTF-8), atomically (``atomic_write``)."""
    return atomic_write(path, lambda fh: fh.write(text.encode()), inputs)


def save_npz_atomic(path: str | os.PathLike, arrays: Mapping[str, Any],
                    inputs: Iterable[str | os.PathLike] = ()) -> Path:
    """Arrays as a compressed .npz, atomically (``atomic_write``)."""
    return atomic_write(path, lambda fh: np.savez_compressed(fh, **{k: np.asarray(v) for k, v in arrays.items()}),
                        inputs)


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKey(k)
        out[k] = v
    return out


class _DuplicateKey(ValueError):
    def __init__(self, key: str) -> None:
        self.key = key
        super().__init__(key)


def parse_json(text: str, name: str) -> Any:
    """Parse JSON text with errors naming ``name``: invalid JSON, duplicate keys (named), nesting
    beyond the parser's recursion limit, integer literals beyond Python's digit limit."""
    try:
        return json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except _DuplicateKey as exc:
        raise InvalidInputError(f"{name}: {exc.key}", "duplicate key in a JSON object") from None
    except json.JSONDecodeError as exc:
        raise InvalidInputError(name, f"not valid JSON ({exc})") from None
    except RecursionError:
        raise InvalidInputError(name, "JSON nested too deeply") from None
    except ValueError as exc:  # e.g. an integer literal over Python's digit limit
        raise InvalidInputError(name, f"not valid JSON ({' '.join(str(exc).split())})") from None


def read_json(path: str | os.PathLike, what: str) -> Any:
    """Read a JSON file with errors that name the file (``parse_json``); notes it as an input."""
    p = Path(path)
    if p.is_dir():
        raise InvalidInputError(str(p), f"is a directory, expected the {what} file")
    if not p.is_file():
        raise InvalidInputError(str(p), f"{what} file not found")
    note_input(p)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidInputError(str(p), f"cannot read {what} file: {exc}") from None
    return parse_json(text, str(p))


def read_json_object(path: str | os.PathLike, what: str) -> dict:
    """Read a JSON file that must hold one object (the fields of an instance, a scenario, ...)."""
    data = read_json(path, what)
    if not isinstance(data, dict):
        raise InvalidInputError(str(path), f"expected a JSON object with the {what} fields, got "
                                f"{type(data).__name__}")
    return data


def load_npz(path: str | os.PathLike, what: str, required: Iterable[str] = ()) -> dict[str, np.ndarray]:
    """Every array of an .npz file (no pickles), with errors that name the file: missing, a
    folder, truncated or corrupt, or without one of the ``required`` keys. Notes it as an input."""
    p = Path(path)
    if p.is_dir():
        raise InvalidInputError(str(p), f"is a directory, expected a {what} (.npz)")
    if not p.is_file():
        raise InvalidInputError(str(p), f"{what} not found")
    note_input(p)
    try:
        with np.load(p, allow_pickle=False) as d:
            data = {k: d[k] for k in d.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zipfile.LargeZipFile) as exc:
        raise InvalidInputError(str(p), f"not a readable {what} .npz ({' '.join(str(exc).split())})") from None
    except AttributeError:  # np.load of a non-zip file that looks like a pickle or a .npy
        raise InvalidInputError(str(p), f"not a readable {what} .npz") from None
    missing = [k for k in required if k not in data]
    if missing:
        raise InvalidInputError(f"{p}: {missing[0]}", f"missing from the {what}")
    return data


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
