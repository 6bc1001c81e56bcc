"""Parameter sweeps that never lose finished work, on one machine or on a cluster.

A sweep is a list of independent ``Case`` objects (a file-safe key and JSON parameters) and one
module-level function ``fn(params) -> dict`` (picklable, so that it runs in another process or on
another machine). ``run_sweep`` submits every case to a ``concurrent.futures.Executor`` and writes
``<out>/cases/<key>.json`` (``{"key", "params", "status", "result" | "error", "wall_time_s"}``,
temporary file + rename) as each case completes, in completion order. With ``resume=True`` a case
whose file holds ``status == "ok"`` and the same parameters is not run again; failed cases are
retried. A case that raises is recorded as ``status == "error"`` (one line) and the sweep goes
on; Ctrl-C cancels the pending cases and keeps every finished file.

Executors (the same code runs on all of them; no distribution code lives here):

- ``workers <= 1`` and no executor: cases run one after another in this process (no pool).
- ``workers > 1``: a local ``ProcessPoolExecutor`` (spawned processes, one BLAS thread each).
- A Dask cluster: ``from distributed import Client; client = Client("tcp://scheduler:8786")``
  then ``run_sweep(..., executor=client.get_executor())``. Dask's ``ClientExecutor`` is a
  ``concurrent.futures.Executor``; the workers need ``ocp-preview`` installed (``pip install -e .``
  on each, or ``client.upload_file``). ``pip install "dask[distributed]"`` (optional dependency).
- A Ray cluster: ``ray.init(address="auto")`` then ``run_sweep(..., executor=RayExecutor())``:
  the small adapter below submits ``ray.remote(fn)`` tasks and hands back their
  ``ObjectRef.future()`` (a ``concurrent.futures.Future``). ``pip install ray`` (optional).

Results travel back through the futures: only the submitting process writes files, so the
workers need no shared file system.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing
import os
import time
import traceback
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ocp_preview.errors import InvalidInputError
from ocp_preview.io import json_safe, write_json_atomic

_SAFE = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_.=+")


@dataclass(frozen=True)
class Case:
    """One independent case of a sweep: ``key`` names its result file (letters, digits, ``-_.=+``);
    ``params``: JSON-serialisable parameters passed to the case function (also its resume key)."""

    key: str
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.key or not set(self.key) <= _SAFE or self.key.startswith("."):
            raise InvalidInputError("case.key", f"must be a non-empty file-safe name, got {self.key!r}")


@dataclass(frozen=True)
class CaseOutcome:
    """What one case produced: ``status`` 'ok' (``result``), 'error' (``error``, one line) or
    'resumed' (read back from its file); ``wall_time_s``: time the case took where it ran."""

    key: str
    params: Mapping[str, Any]
    status: str
    result: dict | None
    error: str | None
    wall_time_s: float

    @property
    def ok(self) -> bool:
        return self.status in ("ok", "resumed")


def _timed_call(fn: Callable[[Mapping[str, Any]], dict], params: Mapping[str, Any]) -> tuple[dict, float]:
    """Run one case (in a worker) and time it; single-threaded BLAS inside the worker."""
    from threadpoolctl import threadpool_limits

    t0 = time.perf_counter()
    with threadpool_limits(1):
        result = fn(params)
    return result, time.perf_counter() - t0


def _normalised(params: Mapping[str, Any]) -> Any:
    return json.loads(json.dumps(params))


def case_path(out_dir: str | os.PathLike, key: str) -> Path:
    return Path(out_dir) / "cases" / f"{key}.json"


def load_finished(out_dir: str | os.PathLike, case: Case) -> CaseOutcome | None:
    """The case's finished result if its file exists, is 'ok' and has the same parameters."""
    p = case_path(out_dir, case.key)
    try:
        d = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if d.get("status") != "ok" or d.get("params") != _normalised(case.params):
        return None
    return CaseOutcome(case.key, case.params, "resumed", d.get("result"), None, float(d.get("wall_time_s") or 0.0))


def _write(out_dir: Path, outcome: CaseOutcome) -> None:
    write_json_atomic(case_path(out_dir, outcome.key), json_safe({
        "key": outcome.key, "params": _normalised(outcome.params), "status": outcome.status,
        "result": outcome.result, "error": outcome.error, "wall_time_s": outcome.wall_time_s,
    }))


def _error_line(exc: BaseException) -> str:
    last = traceback.format_exception_only(type(exc), exc)[-1].strip()
    return " ".join(last.split())


def local_executor(workers: int) -> cf.Executor:
    """A process pool of ``workers`` spawned processes (spawn: safe with CasADi / BLAS threads)."""
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))


def run_sweep(
    cases: Iterable[Case],
    fn: Callable[[Mapping[str, Any]], dict],
    out_dir: str | os.PathLike,
    *,
    executor: cf.Executor | None = None,
    workers: int = 1,
    resume: bool = False,
    on_done: Callable[[CaseOutcome], None] | None = None,
) -> dict[str, CaseOutcome]:
    """Run every case (module docstring); returns outcomes by key, in the order of ``cases``.

    ``executor``: any ``concurrent.futures.Executor`` (not shut down here); else a local pool of
    ``workers`` processes, or in-process when ``workers <= 1``. ``on_done`` is called in this
    process after each case's file is written (progress bars).
    """
    cases = list(cases)
    keys = [c.key for c in cases]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise InvalidInputError("case.key", f"duplicate case key {dup!r}")
    out = Path(out_dir)  # created with the first case file
    outcomes: dict[str, CaseOutcome] = {}
    todo: list[Case] = []
    for c in cases:
        done = load_finished(out, c) if resume else None
        if done is not None:
            outcomes[c.key] = done
            if on_done is not None:
                on_done(done)
        else:
            todo.append(c)

    def finish(c: Case, result: dict | None, wall: float, exc: BaseException | None) -> None:
        if exc is None:
            outcome = CaseOutcome(c.key, c.params, "ok", result, None, wall)
        else:
            outcome = CaseOutcome(c.key, c.params, "error", None, _error_line(exc), wall)
        _write(out, outcome)
        outcomes[c.key] = outcome
        if on_done is not None:
            on_done(outcome)

    if executor is None and workers <= 1:
        for c in todo:
            t0 = time.perf_counter()
            try:
                result, wall = _timed_call(fn, c.params)
            except Exception as exc:  # recorded, the sweep goes on; KeyboardInterrupt stops it
                finish(c, None, time.perf_counter() - t0, exc)
            else:
                finish(c, result, wall, None)
    elif todo:
        own = executor is None
        pool = local_executor(workers) if own else executor
        futures: dict[cf.Future, Case] = {}
        try:
            futures = {pool.submit(_timed_call, fn, dict(c.params)): c for c in todo}
            for fut in cf.as_completed(futures):
                c = futures[fut]
                try:
                    result, wall = fut.result()
                except Exception as exc:
                    finish(c, None, 0.0, exc)  # the worker's time is unknown
                else:
                    finish(c, result, wall, None)
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
        finally:
            if own:
                pool.shutdown(wait=True, cancel_futures=True)
    return {k: outcomes[k] for k in keys if k in outcomes}


class RayExecutor(cf.Executor):
    """``concurrent.futures`` face of Ray tasks (optional dependency ``ray``; call ``ray.init``
    first). ``submit(fn, *args)`` runs ``ray.remote(fn)`` with ``num_cpus`` per task and returns
    the task's ``ObjectRef.future()``."""

    def __init__(self, num_cpus: float = 1.0) -> None:
        import ray

        self._ray = ray
        self._num_cpus = num_cpus
        self._remote: dict[Callable, Any] = {}

    def submit(self, fn: Callable, /, *args: Any, **kwargs: Any) -> cf.Future:
        if fn not in self._remote:
            self._remote[fn] = self._ray.remote(num_cpus=self._num_cpus)(fn)
        return self._remote[fn].remote(*args, **kwargs).future()
