"""Catalog of bad inputs and the CLI's answer to each.

Every case writes a bad instance or scenario file (or passes a bad name) into a scratch folder,
runs ``ocp_preview.cli.main`` on it and records the exit status, the stderr lines and the files
the command left behind. ``tests/test_bad_input_e2e.py`` checks every case (non-zero exit, one
line naming the field, no output file); this script prints the table as markdown.

    python -m ocp_preview.cli_catalog --out out/bad_input_catalog.md
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from unittest import mock

import numpy as np

from ocp_preview.io import write_text_atomic
from ocp_preview.problem.examples import random_instance
from ocp_preview.scenario.scenario import Scenario

#: Horizon of the good instance the instance cases corrupt.
N_GOOD = 5


@dataclass(frozen=True)
class BadInput:
    """One bad input: ``make(folder)`` writes what it needs and returns the CLI arguments; the
    answer must name ``field`` (a substring of the one error line). ``outputs``: the paths (relative
    to the folder) that must not exist afterwards; ``simulate_permission``: make reading the file
    fail with EACCES (root reads any file, so chmod alone cannot test it)."""

    name: str
    kind: str
    description: str
    field: str
    make: Callable[[Path], list[str]]
    outputs: tuple[str, ...] = ("out.json",)
    simulate_permission: bool = False


@dataclass(frozen=True)
class Answer:
    """What the CLI did: exit status, stderr lines (non-empty), files left in the folder."""

    status: int
    lines: tuple[str, ...]
    left_behind: tuple[str, ...]


def good_instance_dict() -> dict:
    return random_instance(np.random.default_rng(6), N_GOOD).to_dict()


def _instance_case(name: str, description: str, field: str, edit: Callable[[dict], None]) -> BadInput:
    def make(folder: Path) -> list[str]:
        d = good_instance_dict()
        edit(d)
        (folder / "inst.json").write_text(json.dumps(d))  # json writes NaN / Infinity literals
        return ["solve", str(folder / "inst.json"), "--solver", "closed-form", "-o", str(folder / "out.json")]

    return BadInput(name, "instance", description, field, make)


def _raw_instance_case(name: str, description: str, field: str, write: Callable[[Path], Path],
                       simulate_permission: bool = False) -> BadInput:
    def make(folder: Path) -> list[str]:
        return ["solve", str(write(folder)), "-o", str(folder / "out.json")]

    return BadInput(name, "file", description, field, make, simulate_permission=simulate_permission)


def _set(key: str, value: object) -> Callable[[dict], None]:
    def edit(d: dict) -> None:
        target = d
        parts = key.split(".")
        for p in parts[:-1]:
            target = target[p]
        target[parts[-1]] = value

    return edit


def _set_item(key: str, index: tuple[int, ...], value: float) -> Callable[[dict], None]:
    def edit(d: dict) -> None:
        target = d[key]
        for i in index[:-1]:
            target = target[i]
        target[index[-1]] = value

    return edit


def _pop(key: str) -> Callable[[dict], None]:
    return lambda d: d.pop(key)


def _scenario_case(name: str, description: str, field: str, edit: Callable[[dict], None] | None,
                   raw: str | None = None) -> BadInput:
    def make(folder: Path) -> list[str]:
        path = folder / "scenario.json"
        if raw is not None:
            path.write_text(raw)
        else:
            from ocp_preview.robots import load_robot

            d = Scenario.quick(load_robot().geometry).to_dict()
            assert edit is not None
            edit(d)
            path.write_text(json.dumps(d))
        return ["study", "reduced", "--quick", "--horizon", "20", "--no-progress", "--scenario", str(path),
                "--out", str(folder / "study")]

    return BadInput(name, "scenario", description, field, make, outputs=("study/results.json", "study/runs"))


def _write(name: str, content: bytes | str) -> Callable[[Path], Path]:
    def write(folder: Path) -> Path:
        p = folder / name
        p.write_bytes(content.encode() if isinstance(content, str) else content)
        return p

    return write


def _directory(folder: Path) -> Path:
    p = folder / "a_folder.json"
    p.mkdir()
    return p


def _not_spd(d: dict) -> None:
    d["Me"] = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]


def _fz_over_weight(d: dict) -> None:
    d["F"][3][2] = d["M"] * d["g"] + 1.0


def _fz0_over_weight(d: dict) -> None:
    d["F0"][2] = d["M"] * d["g"]


def _c_max_dt(d: dict) -> None:
    d["dt"] = 0.02  # C_max = 100 1/s: C_max dt = 2 > 1


def _event_peak(index: int, value: object) -> Callable[[dict], None]:
    return lambda d: d["force_events"][index].__setitem__("peak_n", value)


def _event_key_missing(d: dict) -> None:
    d["force_events"][0].pop("duration_s")


def _event_duration(d: dict) -> None:
    d["force_events"][0]["duration_s"] = 0.0


def _names_case(name: str, description: str, field: str, argv: Callable[[Path], list[str]],
                outputs: tuple[str, ...] = ("out.json",)) -> BadInput:
    return BadInput(name, "names", description, field, argv, outputs)


def _good_file(folder: Path) -> Path:
    p = folder / "good.json"
    p.write_text(json.dumps(good_instance_dict()))
    return p


def _raw_edit(name: str, transform: Callable[[str], str]) -> Callable[[Path], Path]:
    """An instance file whose JSON text is the good instance's, edited as text."""
    def write(folder: Path) -> Path:
        p = folder / name
        p.write_text(transform(json.dumps(good_instance_dict())))
        return p

    return write


def _recording(folder: Path) -> Path:
    """A small valid recording (a two-joint stand-in robot is not needed: only the file matters)."""
    p = folder / "run.npz"
    n = 3
    np.savez(p, t_s=np.arange(n) * 0.01, q=np.zeros((n, 39)), hand_force_n=np.zeros((n, 3)),
             com_m=np.zeros((n, 3)), zmp_m=np.zeros((n, 2)))
    return p


def _truncated_npz(folder: Path) -> Path:
    p = _recording(folder)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    return p


def _a_file(folder: Path) -> Path:
    p = folder / "a_file"
    p.write_text("not a folder\n")
    return p


def cases() -> list[BadInput]:
    """Every bad input the end-to-end test and the catalog exercise."""
    return [
        _instance_case("nan", "NaN in the previewed force", "F[2, 1]", _set_item("F", (2, 1), math.nan)),
        _instance_case("inf", "+inf in Me", "Me[0, 0]", _set_item("Me", (0, 0), math.inf)),
        _instance_case("-inf", "-inf in the CoM state", "chat0[1, 0]", _set_item("chat0", (1, 0), -math.inf)),
        _instance_case("shape-F", "F with 3 rows for N = 5", "F", _set("F", [[0.0, 0.0, 0.0]] * 3)),
        _instance_case("shape-Me", "Me 2 x 2", "Me", _set("Me", [[1.0, 0.0], [0.0, 1.0]])),
        _instance_case("ragged", "ragged nested list for pref", "pref", _set("pref", [[0.0, 0.0], [0.0]])),
        _instance_case("Me-not-spd", "Me with a negative eigenvalue", "Me", _not_spd),
        _instance_case("dt-zero", "dt = 0", "dt", _set("dt", 0.0)),
        _instance_case("dt-negative", "dt = -0.01", "dt", _set("dt", -0.01)),
        _instance_case("N-zero", "N = 0", "N", _set("N", 0)),
        _instance_case("N-negative", "N = -3", "N", _set("N", -3)),
        _instance_case("N-fraction", "N = 2.5", "N", _set("N", 2.5)),
        _instance_case("N-bool", "N = true", "N", _set("N", True)),
        _instance_case("M-zero", "mass M = 0", "M", _set("M", 0.0)),
        _instance_case("M-negative", "mass M = -3", "M", _set("M", -3.0)),
        _instance_case("z-zero", "CoM height z = 0", "z", _set("z", 0.0)),
        _instance_case("dt-text", "dt = \"fast\"", "dt", _set("dt", "fast")),
        _instance_case("Fz-horizon", "M g - F_z <= 0 at step 4 of the horizon", "F[3, 2]", _fz_over_weight),
        _instance_case("Fz-now", "M g - F0_z = 0 (current force)", "F0[2]", _fz0_over_weight),
        _instance_case("w_p-zero", "weights.w_p = 0 (Eq. 14 divides by it)", "weights.w_p", _set("weights.w_p", 0.0)),
        _instance_case("w_e-negative", "weights.w_e = -1", "weights.w_e", _set("weights.w_e", -1.0)),
        _instance_case("bounds-order", "K_min > K_max", "bounds.K_min", _set("bounds.K_min", 600.0)),
        _instance_case("bounds-Cdt", "C_max dt > 1 (dt = 0.02)", "bounds.C_max", _c_max_dt),
        _instance_case("fec-mode", "unknown fec_mode", "fec_mode", _set("fec_mode", "telepathic")),
        _instance_case("missing", "missing field pref", "pref", _pop("pref")),
        _instance_case("unknown-field", "unknown field", "colour", _set("colour", "red")),
        _instance_case("weights-type", "weights is a number", "weights", _set("weights", 3.0)),
        _raw_instance_case("not-json", "not JSON", "inst.json", _write("inst.json", "{dt: 0.01")),
        _raw_instance_case("empty", "empty file", "inst.json", _write("inst.json", "")),
        _raw_instance_case("binary", "not UTF-8", "inst.json", _write("inst.json", b"\xff\xfe\x00\x81")),
        _raw_instance_case("not-object", "JSON list, not an object", "inst.json", _write("inst.json", "[1, 2]")),
        _raw_instance_case("directory", "a directory instead of a file", "a_folder.json", _directory),
        _instance_case("huge-integer", "M = an integer literal of 400 digits", "M", _set("M", 10**400)),
        _instance_case("huge-integer-array", "F[1][0] = an integer of 400 digits", "F",
                       _set_item("F", (1, 0), -10**400)),
        _raw_instance_case("huge-integer-text", "an integer literal of 5000 digits", "inst.json",
                           _write("inst.json", "{\"N\": " + "9" * 5000 + "}")),
        _raw_instance_case("deep-json", "JSON nested 100000 deep", "inst.json",
                           _write("inst.json", "[" * 100000 + "]" * 100000)),
        _raw_instance_case("duplicate-key", "the key dt twice", "dt",
                           _raw_edit("inst.json", lambda t: t.replace('{', '{"dt": 0.02, ', 1))),
        _raw_instance_case("numeric-string", "dt = \"0.01\" (text, not a number)", "dt",
                           _raw_edit("inst.json", lambda t: t.replace('"dt": 0.01', '"dt": "0.01"', 1))),
        _instance_case("numeric-string-array", "Me[0][0] = \"1.0\" (text)", "Me", _set_item("Me", (0, 0), "1.0")),
        _names_case("solver", "unknown solver name", "--solver",
                    lambda f: ["solve", str(_good_file(f)), "--solver", "gurobi", "-o", str(f / "out.json")]),
        _names_case("solvers", "unknown solver in compare", "--solvers",
                    lambda f: ["compare", str(_good_file(f)), "--solvers", "ipopt", "cplex",
                               "-o", str(f / "out.json")]),
        _names_case("controller", "unknown controller name", "controller",
                    lambda f: ["export-instance", "--controller", "C9", "--time", "0.3", "-o", str(f / "out.json")]),
        _names_case("study", "unknown study name", "name",
                    lambda f: ["study", "nope", "--out", str(f / "study")], outputs=("study",)),
        _names_case("output-dir", "output path is a directory", "a_folder.json",
                    lambda f: ["solve", str(_good_file(f)), "--solver", "closed-form", "-o", str(_directory(f))],
                    outputs=()),
        _names_case("nm-budget", "Nelder-Mead budget 0", "--nm-budget",
                    lambda f: ["solve", str(_good_file(f)), "--solver", "nelder-mead", "--nm-budget", "0",
                               "-o", str(f / "out.json")]),
        _names_case("bench-chain", "bench --chain 0", "--chain",
                    lambda f: ["bench", "--chain", "0", "-o", str(f / "out.json")]),
        _names_case("bench-nm-budget", "bench --nm-budget 0", "--nm-budget",
                    lambda f: ["bench", "--nm-budget", "0", "-o", str(f / "out.json")]),
        _names_case("bench-fast-horizons", "bench-fast --horizons abc", "--horizons",
                    lambda f: ["bench-fast", "--horizons", "abc", "-o", str(f / "out.json")]),
        _names_case("bench-wbc-duration", "bench-wbc --duration -1", "--duration",
                    lambda f: ["bench-wbc", "--duration", "-1", "--out", str(f / "out.json")]),
        _names_case("bench-wbc-walk-duration", "bench-wbc --walk-duration -1", "--walk-duration",
                    lambda f: ["bench-wbc", "--walk-duration", "-1", "--out", str(f / "out.json")]),
        _names_case("consistency-k", "study consistency --k-values -5", "--k-values",
                    lambda f: ["study", "consistency", "--k-values", "-5", "--out", str(f / "out")]),
        _names_case("consistency-damping", "study consistency --damping nan", "--damping",
                    lambda f: ["study", "consistency", "--damping", "nan", "--out", str(f / "out")]),
        _names_case("walk-mode", "study icub --mode bogus", "--mode",
                    lambda f: ["study", "icub", "--mode", "bogus", "--out", str(f / "out")]),
        _names_case("walk-balance-model", "study icub --balance-model bogus", "--balance-model",
                    lambda f: ["study", "icub", "--balance-model", "bogus", "--out", str(f / "out")]),
        _names_case("walk-balance-model-paper", "study icub --balance-model body-reaction (paper mode)",
                    "--balance-model",
                    lambda f: ["study", "icub", "--balance-model", "body-reaction", "--out", str(f / "out")]),
        _names_case("bench-wbc-newton-budget-solver", "bench-wbc --walk-newton-budget 4 --walk-solver ipopt",
                    "--walk-newton-budget",
                    lambda f: ["bench-wbc", "--walk-newton-budget", "4", "--walk-solver", "ipopt", "--out",
                               str(f / "out.json")]),
        _names_case("walk-body-reaction-filter", "study icub --body-reaction-filter missing.json",
                    "--body-reaction-filter",
                    lambda f: ["study", "icub", "--mode", "consistent", "--balance-model", "body-reaction-walking",
                               "--body-reaction-filter", str(f / "missing.json"), "--out", str(f / "out")],
                    ("out",)),
        _names_case("walk-newton-budget", "study icub --newton-budget 0", "--newton-budget",
                    lambda f: ["study", "icub", "--newton-budget", "0", "--out", str(f / "out")]),
        _names_case("walk-newton-budget-constraints", "study icub --newton-budget 5 --constraints",
                    "--newton-budget",
                    lambda f: ["study", "icub", "--newton-budget", "5", "--constraints", "--out", str(f / "out")]),
        _names_case("replay-max-frames", "replay --max-frames 0", "--max-frames",
                    lambda f: ["replay", str(_recording(f)), "--html", str(f / "out.json"), "--stick",
                               "--max-frames", "0"]),
        _names_case("replay-truncated", "replay of a truncated npz", "run.npz",
                    lambda f: ["replay", str(_truncated_npz(f)), "--html", str(f / "out.json"), "--stick"]),
        _names_case("replay-corrupt", "replay of a file that is not an npz", "run.npz",
                    lambda f: ["replay", str(_write("run.npz", b"PK\x03\x04 garbage")(f)), "--html",
                               str(f / "out.json"), "--stick"]),
        _names_case("replay-html-is-input", "replay X.npz --html X.npz", "run.npz",
                    lambda f: ["replay", str(_recording(f)), "--html", str(f / "run.npz"), "--stick"], outputs=()),
        _names_case("solve-output-is-input", "solve same.json -o same.json", "good.json",
                    lambda f: ["solve", str(_good_file(f)), "--solver", "closed-form", "-o", str(f / "good.json")],
                    outputs=()),
        _names_case("output-device", "-o onto a device node (/dev/null)", "/dev/null",
                    lambda f: ["solve", str(_good_file(f)), "--solver", "closed-form", "-o", "/dev/null"], outputs=()),
        _names_case("study-out-file", "study --out an existing file", "a_file",
                    lambda f: ["study", "reduced", "--quick", "--horizon", "20", "--no-progress",
                               "--out", str(_a_file(f))], outputs=()),
        _names_case("study-abbreviation", "study option abbreviated (--ou)", "--ou",
                    lambda f: ["study", "reduced", "--ou", str(f / "study")], outputs=("study",)),
        _names_case("export-time", "export time NaN", "time",
                    lambda f: ["export-instance", "--controller", "C1", "--time", "nan", "--quick",
                               "--horizon", "10", "-o", str(f / "out.json")]),
        _scenario_case("sc-nan", "scenario dt_s = NaN", "dt_s", _set("dt_s", math.nan)),
        _scenario_case("sc-negative", "scenario dt_s < 0", "dt_s", _set("dt_s", -0.01)),
        _scenario_case("sc-steps", "n_walk_steps = -1", "n_walk_steps", _set("n_walk_steps", -1)),
        _scenario_case("sc-unknown", "unknown scenario field", "colour", _set("colour", "red")),
        _scenario_case("sc-shape", "force event peak of 2 numbers", "force_events[1].peak_n", _event_peak(1, [1, 2])),
        _scenario_case("sc-inf", "force event peak +inf", "force_events[1].peak_n[2]",
                       _event_peak(1, [1.0, 2.0, math.inf])),
        _scenario_case("sc-duration", "force event duration 0", "force_events[0].duration_s", _event_duration),
        _scenario_case("sc-event-key", "force event without duration_s", "force_events[0]", _event_key_missing),
        _scenario_case("sc-Fz", "event F_z above M g (reached on the horizon)", "F_z",
                       _event_peak(1, [0.0, 0.0, 400.0])),
        _scenario_case("sc-not-object", "scenario is a JSON list", "scenario", None, raw="[1, 2]"),
        _scenario_case("sc-not-json", "scenario is not JSON", "scenario.json", None, raw="dt_s = 0.01"),
    ]


def run_case(case: BadInput, folder: Path) -> Answer:
    """Run the CLI in-process on one case; capture stderr and list what it left behind."""
    from ocp_preview.cli import main as cli_main

    argv = case.make(folder)
    before = {p for p in folder.rglob("*")}
    err = io.StringIO()
    with contextlib.ExitStack() as stack:
        stack.enter_context(contextlib.redirect_stderr(err))
        stack.enter_context(contextlib.redirect_stdout(io.StringIO()))
        if case.simulate_permission:
            real = Path.read_text

            def denied(self: Path, *a: object, **k: object) -> str:
                if self.name == "inst.json":
                    raise PermissionError(13, "Permission denied", str(self))
                return real(self, *a, **k)

            stack.enter_context(mock.patch.object(Path, "read_text", denied))
        try:
            status = cli_main(argv)
        except SystemExit as exc:  # argparse
            status = exc.code if isinstance(exc.code, int) else 1
    lines = tuple(line for line in err.getvalue().splitlines() if line.strip())
    left = tuple(sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p not in before))
    return Answer(status, lines, left)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m ocp_preview.cli_catalog", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("out/bad_input_catalog.md"), help="markdown table")
    args = p.parse_args(argv)
    rows = ["| case | input | exit | message (one line) |", "|---|---|---|---|"]
    for case in cases():
        with tempfile.TemporaryDirectory() as tmp:
            ans = run_case(case, Path(tmp))
            msg = " / ".join(ans.lines).replace(tmp + os.sep, "").replace("|", "\\|")
        rows.append(f"| {case.name} | {case.kind}: {case.description} | {ans.status} | `{msg}` |")
    text = "\n".join(rows) + "\n"
    write_text_atomic(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
