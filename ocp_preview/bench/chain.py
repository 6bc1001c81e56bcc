"""Solve a chain of consecutive preview instances with several solver variants, interleaved
(every variant on instance i before any on i + 1, so machine load hits them alike)."""

from __future__ import annotations

import dataclasses
import time

from ocp_preview.problem.instance import PreviewInstance
from ocp_preview.solvers.base import Solver, SolveResult, shift_solution


def run_interleaved(chain: list[PreviewInstance], variants: dict[str, tuple[Solver, bool]]
                    ) -> dict[str, list[SolveResult]]:
    """Results per variant name; a variant (solver, warm) with warm True starts each instance from
    its own previous result shifted (the first instance cold). Every result's
    ``extra["call_time_s"]`` is the wall time of the whole ``solve`` call (s)."""
    out: dict[str, list[SolveResult]] = {name: [] for name in variants}
    for inst in chain:
        for name, (solver, warm) in variants.items():
            previous = out[name][-1] if warm and out[name] else None
            start = None if previous is None else shift_solution(previous)
            t0 = time.perf_counter()
            r = solver.solve(inst, warm_start=start)
            wall = time.perf_counter() - t0
            out[name].append(dataclasses.replace(r, extra={**r.extra, "call_time_s": wall}))
    return out
