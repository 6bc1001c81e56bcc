"""Command-line parsing shared by the CLI, the studies and the benchmarks (no other project import).

Exit statuses: 0 success, 2 bad input (one line naming the field), 3 a solver did not converge.
"""

from __future__ import annotations

import argparse
import math
from typing import NoReturn

EXIT_INPUT_ERROR = 2
EXIT_SOLVER_FAILED = 3


class OneLineParser(argparse.ArgumentParser):
    """argparse with one-line usage errors (``error: <prog>: <message> (see <prog> --help)``, status 2).

    Sub-parsers inherit the class; studies use it for their own options too. Abbreviated long
    options are refused (``--out`` must not silently mean ``--output``).
    """

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_INPUT_ERROR, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (the error names the option, via argparse)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {n}")
    return n


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (math.isfinite(x) and x > 0.0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return x


def non_negative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not (math.isfinite(x) and x >= 0.0):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return x


def positive_int_list(text: str) -> list[int]:
    """argparse type: comma-separated integers >= 1 (``25,50,100``)."""
    return [positive_int(part.strip()) for part in text.split(",")]
