"""Every document a docstring or the README cites exists in the repository (no notes outside it)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CITED = re.compile(r"\b(docs/[\w.-]+\.md)")
OUTSIDE = re.compile(r"\b(FORMULATION|SIM_NOTES|SOLVER_NOTES|ARCHITECTURE)(\.md)?\b")


def _tracked(*patterns: str) -> list[Path]:
    out = subprocess.run(["git", "ls-files", *patterns], cwd=REPO, capture_output=True, text=True, check=True)
    return [REPO / p for p in out.stdout.split()]


def test_cited_documents_exist_and_none_is_outside_the_repo() -> None:
    missing, outside = set(), []
    for f in (p for p in _tracked("*.py", "README.md") if p != Path(__file__).resolve()):
        text = f.read_text()
        missing |= {m for m in CITED.findall(text) if not (REPO / m).is_file()}
        outside += [f"{f.relative_to(REPO)}: {m.group(0)}" for m in OUTSIDE.finditer(text)]
    assert not missing, sorted(missing)
    assert not outside, outside
