"""Command-line parsing shared by the CLI, the studies and the benchmarks (no other project import).

Exit statuses: 0 success, 2 bad input (one line naming the field), 3 a solver did not converge.
"""

from __future__ import annotations

import argparse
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
