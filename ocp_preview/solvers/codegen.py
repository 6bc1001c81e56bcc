"""Generate C for CasADi functions, compile it with gcc once per code hash and cache the shared
library, for the fast solver's unconstrained oracle and its constrained engine (docs/solvers.md
section 3).

The cache is ``$OCP_PREVIEW_CACHE`` or ``~/.cache/ocp-preview``; a library's name carries the
SHA-256 of the code, the flags, the CasADi version and the CPU (what a -march=native binary
depends on), so a clean or another machine builds on first use. Files are written atomically:
concurrent builders never load a partial library.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca

CFLAGS = ("-O3", "-march=native", "-shared", "-fPIC")  # measured: -march=native 0.36 -> 0.24 ms per
CFLAGS_PORTABLE = ("-O3", "-shared", "-fPIC")  # Newton step at N = 100; used if -march=native fails
COMPILE_TIMEOUT_S = 900.0


class BuildError(RuntimeError):
    """The C code could not be compiled (message: the compiler's last error lines)."""


@dataclass(frozen=True)
class CachedBuild:
    """A compiled library: path, and whether this call built it (False: a cache hit)."""

    path: Path
    built: bool


def cache_dir() -> Path:
    """Per-user cache of compiled libraries: $OCP_PREVIEW_CACHE or ~/.cache/ocp-preview."""
    env = os.environ.get("OCP_PREVIEW_CACHE")
    if env:
        return Path(env)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "ocp-preview"


def compiler() -> str | None:
    """The C compiler: $CC, gcc or cc on PATH; None without one."""
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")


@lru_cache(maxsize=1)
def machine_key() -> str:
    """What a -march=native binary depends on: architecture and CPU model (part of the cache key)."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("model name", "flags")):
                model += line
    except OSError:
        pass
    return f"{platform.machine()}|{platform.processor()}|{model}"


def cached_library(stem: str, functions: Sequence[ca.Function], cc: str,
                   on_build: Callable[[Path], None] | None = None) -> CachedBuild:
    """The shared library of ``functions`` generated into ``stem``.c: from the cache, else compiled
    with ``cc`` (CFLAGS, then CFLAGS_PORTABLE) and cached. ``on_build(path)`` is called before a
    build (announcements). Raises BuildError (compiler errors) or OSError (cache not writable)."""
    with tempfile.TemporaryDirectory(prefix="ocp-preview-") as tmp:
        c_name = f"{stem}.c"
        gen = ca.CodeGenerator(c_name, {"with_header": False})
        for f in functions:
            gen.add(f)
        gen.generate(tmp + os.sep)
        code = Path(tmp, c_name).read_bytes()
        key = code + " ".join(CFLAGS).encode() + ca.__version__.encode() + machine_key().encode()
        target = cache_dir() / f"{stem}_{hashlib.sha256(key).hexdigest()[:16]}.so"
        if target.is_file():
            return CachedBuild(target, False)
        if on_build is not None:
            on_build(target)
        target.parent.mkdir(parents=True, exist_ok=True)
        out = Path(tmp, f"{stem}.so")
        errors = []
        for flags in (CFLAGS, CFLAGS_PORTABLE):
            try:
                proc = subprocess.run([cc, *flags, str(Path(tmp, c_name)), "-o", str(out), "-lm"],
                                      capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S)
            except subprocess.SubprocessError as exc:
                raise BuildError(str(exc)) from exc
            if proc.returncode == 0:
                break
            errors.append(proc.stderr.strip()[-300:])
        else:
            raise BuildError(f"{cc} failed: {errors[-1]}")
        part = target.with_suffix(f".{os.getpid()}.part")
        shutil.copyfile(out, part)
        os.replace(part, target)  # atomic
    return CachedBuild(target, True)
