"""The package layers: every import between the project's units goes down the layer order.

Data flows one way (scenario -> models -> problem -> solver -> controller -> whole-body QP ->
simulator -> loops -> metrics); robots/ uses the library, never the reverse; studies and
benchmarks sit on top of robots; the CLI on top of everything. A unit may import only units of a
strictly lower rank (or itself). The installed import names all start with ``ocp_preview``.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: unit -> rank; units of equal rank must not import each other.
RANKS = {
    "errors": 0, "argparsing": 0,
    "io": 1, "geometry": 1, "validation": 1,
    "models": 2, "wbc": 2, "sweeps": 2, "plots": 2,
    "problem": 3, "robot": 3,
    "solvers": 4, "scenario": 4, "replay": 4,
    "control": 5, "sim": 5,
    "runs": 6, "claims": 6,
    "metrics": 7,
    "robots": 8,
    "studies": 9, "bench": 9,
    "cli": 10,
    "cli_catalog": 11,
}


def _package_dirs() -> dict[str, Path]:
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    return {name: REPO / folder for name, folder in cfg["package-dir"].items()}


def _modules() -> list[tuple[str, Path]]:
    """(dotted module name, file) of every project module, with the install mapping."""
    out = []
    for pkg, folder in _package_dirs().items():
        for f in folder.rglob("*.py"):
            parts = [p for p in f.relative_to(folder).with_suffix("").parts if p != "__init__"]
            name = ".".join([pkg, *parts])
            if pkg == "ocp_preview" and parts and parts[0] in ("robots", "studies"):
                continue
            out.append((name, f))
    return out


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module == "ocp_preview" and node.level == 0:
            found.update(f"ocp_preview.{a.name}" for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    return {m for m in found if m == "ocp_preview" or m.startswith("ocp_preview.")}


def test_every_unit_has_a_rank() -> None:
    units = {_unit(m) for m, _ in _modules()} - {"__init__"}
    assert units <= set(RANKS), units - set(RANKS)


def test_imports_go_down_the_layers() -> None:
    back_edges = []
    for module, path in _modules():
        src = _unit(module)
        if src == "__init__":
            continue
        for target in _imports(path):
            dst = _unit(target)
            if dst != src and (dst == "__init__" or RANKS[dst] >= RANKS[src]):
                back_edges.append(f"{module} -> {target}")
    assert not back_edges, back_edges


def test_installed_packages_are_all_under_ocp_preview() -> None:
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    assert all(p == "ocp_preview" or p.startswith("ocp_preview.") for p in listed), listed
    on_disk = set()
    for pkg, folder in _package_dirs().items():
        for init in folder.rglob("__init__.py"):
            parts = init.parent.relative_to(folder).parts
            if pkg == "ocp_preview" and parts and parts[0] in ("robots", "studies"):
                continue
            on_disk.add(".".join([pkg, *parts]))
    assert on_disk == listed, (on_disk - listed, listed - on_disk)
