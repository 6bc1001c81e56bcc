"""Trust: files, error paths, interfaces: what the CLI writes, refuses and reports.

The bad inputs that need no set-up are cases of ``ocp_preview.cli_catalog`` (checked by
``test_bad_input_e2e``); these tests cover what needs more: a finished study to resume, a full
disk, Ctrl-C, a broken matplotlib, file modes, help texts.
"""

from __future__ import annotations

import errno
import importlib
import json
import os
import shutil
import stat
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ocp_preview.cli import STUDIES
from ocp_preview.cli import main as cli_main
from ocp_preview.cli_catalog import good_instance_dict
from ocp_preview.errors import InvalidInputError

REPO = Path(__file__).resolve().parents[1]
QUICK = ["--quick", "--horizon", "20", "--no-progress"]


def _status(argv: list[str]) -> int:
    """The CLI's exit status, whether it returns it or argparse exits."""
    try:
        return cli_main(argv)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 1


def _err_lines(capsys) -> list[str]:
    return [x for x in capsys.readouterr().err.splitlines() if x.strip()]


def _instance(folder: Path) -> Path:
    p = folder / "inst.json"
    p.write_text(json.dumps(good_instance_dict()))
    return p


# ------------------------------------------------------------------ files
def test_output_onto_a_symlink_a_fifo_or_a_hard_link_of_the_input_is_refused(tmp_path: Path, capsys) -> None:
    inst = _instance(tmp_path)
    before = inst.read_bytes()
    target = tmp_path / "target.json"
    target.write_text("keep me\n")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    hard = tmp_path / "hard.json"
    os.link(inst, hard)
    for out in (link, fifo, hard, tmp_path / "." / "inst.json"):
        assert cli_main(["solve", str(inst), "--solver", "closed-form", "-o", str(out)]) == 2
        (line,) = _err_lines(capsys)
        assert line.startswith("error: ") and "refusing" in line, line
    assert link.is_symlink() and target.read_text() == "keep me\n"
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert inst.read_bytes() == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


def test_every_writer_refuses_non_regular_files_and_inputs(tmp_path: Path) -> None:
    """The rule lives in ocp_preview.io: JSON, npz, text and figures all go through it."""
    from ocp_preview import io
    from ocp_preview.plots import line_plot

    src = tmp_path / "in.json"
    src.write_text("{}")
    link = tmp_path / "link.png"
    link.symlink_to(src)
    writers = [
        lambda p: io.write_json_atomic(p, {"a": 1}),
        lambda p: io.save_npz_atomic(p, {"a": np.zeros(2)}),
        lambda p: io.write_text_atomic(p, "x"),
        lambda p: line_plot(np.arange(2), {"a": np.arange(2)}, "x", "y", "t", p),
    ]
    for write in writers:
        for bad in ("/dev/null", link, tmp_path, ""):
            with pytest.raises(InvalidInputError):
                write(bad)
        with io.input_scope():
            io.read_json(src, "test")
            with pytest.raises(InvalidInputError, match="input"):
                write(src)
    assert src.read_text() == "{}" and link.is_symlink()


def test_json_outputs_have_the_usual_permissions(tmp_path: Path) -> None:
    inst = _instance(tmp_path)
    old = os.umask(0o022)
    try:
        assert cli_main(["solve", str(inst), "--solver", "closed-form", "-o", str(tmp_path / "sol.json")]) == 0
        from ocp_preview.io import save_npz_atomic

        save_npz_atomic(tmp_path / "a.npz", {"a": np.zeros(1)})
    finally:
        os.umask(old)
    for name in ("sol.json", "a.npz"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o644, name


# ------------------------------------------------------------------ a finished quick study, resumed
@pytest.fixture(scope="module")
def finished_study(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("study") / "reduced"
    assert cli_main(["study", "reduced", *QUICK, "--out", str(out)]) == 0
    return out


def _copy(finished: Path, tmp_path: Path) -> Path:
    out = tmp_path / "reduced"
    shutil.copytree(finished, out)
    return out


def test_resume_refuses_a_corrupt_run_file(finished_study: Path, tmp_path: Path, capsys) -> None:
    out = _copy(finished_study, tmp_path)
    npz = out / "runs" / "C2.npz"
    npz.write_bytes(npz.read_bytes()[:100])
    assert cli_main(["study", "reduced", *QUICK, "--out", str(out), "--resume"]) == 2
    (line,) = _err_lines(capsys)
    assert line.startswith("error: ") and "C2.npz" in line, line


def test_resume_refuses_another_controllers_run(finished_study: Path, tmp_path: Path, capsys) -> None:
    out = _copy(finished_study, tmp_path)
    shutil.copy(out / "runs" / "C3.npz", out / "runs" / "C1.npz")  # the config file still says C1
    assert json.loads((out / "runs" / "C1.config.json").read_text())["controller"] == "C1"
    assert cli_main(["study", "reduced", *QUICK, "--out", str(out), "--resume"]) == 2
    (line,) = _err_lines(capsys)
    assert "C1.npz" in line and "'C3'" in line, line


def test_ctrl_c_is_one_line_status_130_and_keeps_finished_runs(finished_study: Path, tmp_path: Path, monkeypatch,
                                                              capsys) -> None:
    out = _copy(finished_study, tmp_path)
    for name in ("C3", "C4"):
        (out / "runs" / f"{name}.npz").unlink()
    study = importlib.import_module(STUDIES["reduced"])

    def interrupted(*_a, **_k):
        raise KeyboardInterrupt

    monkeypatch.setattr(study, "run_reduced", interrupted)
    assert cli_main(["study", "reduced", *QUICK, "--out", str(out), "--resume"]) == 130
    (line,) = _err_lines(capsys)
    assert "interrupted" in line
    assert (out / "runs" / "C1.npz").is_file() and (out / "runs" / "C2.npz").is_file()


def test_a_full_disk_is_one_line(finished_study: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    out = _copy(finished_study, tmp_path)
    (out / "results.json").unlink()
    from ocp_preview import io

    def no_space(*_a, **_k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(io.os, "replace", no_space)
    assert cli_main(["study", "reduced", *QUICK, "--out", str(out), "--resume"]) == 2
    (line,) = _err_lines(capsys)
    assert line.startswith("error: ") and "No space left on device" in line, line
    assert not (out / "results.json").exists()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # the temporary file is gone


def test_a_broken_matplotlib_keeps_the_results(finished_study: Path, tmp_path: Path) -> None:
    out = _copy(finished_study, tmp_path)
    for f in out.glob("*.png"):
        f.unlink()
    (out / "results.json").unlink()
    env = {**os.environ, "MPLBACKEND": "nonsense", "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-m", "ocp_preview.cli", "study", "reduced", *QUICK, "--out", str(out),
                           "--resume"], capture_output=True, text=True, cwd=REPO, env=env, timeout=300)
    lines = [x for x in proc.stderr.splitlines() if x.strip()]
    assert proc.returncode == 2 and len(lines) == 1 and "matplotlib" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert json.loads((out / "results.json").read_text())["rows"]["C4"]


def test_undefined_zmp_samples_are_counted_not_zero(finished_study: Path) -> None:
    from ocp_preview.metrics import cumulated_error, summarise
    from ocp_preview.runs.reduced_loop import RunLog
    from ocp_preview.scenario.scenario import Scenario

    assert np.isnan(cumulated_error(np.array([1.0, np.nan, 1.0]), 0.1)[1:]).all()
    logs = {k: RunLog.load(finished_study / "runs" / f"{k}.npz") for k in ("C1", "C2", "C3", "C4")}
    zmp = logs["C3"].zmp_m.copy()
    zmp[5:8] = np.nan  # three samples without a measured ZMP
    logs["C3"] = replace(logs["C3"], zmp_m=zmp)
    from ocp_preview.robots import load_robot

    rows = summarise(logs, Scenario.quick(load_robot("icub").geometry), 50.0)["rows"]
    assert rows["C3"]["balance_undefined_samples"] == 3
    assert np.isnan(rows["C3"]["balance_cumulated_m_s"])
    assert rows["C2"]["balance_undefined_samples"] == 0 and np.isfinite(rows["C2"]["balance_cumulated_m_s"])


# ------------------------------------------------------------------ compare
class _Fake:
    def __init__(self, name: str, cost: float, success: bool) -> None:
        self.name, self.cost, self.success = name, cost, success

    def solve(self, inst):
        from ocp_preview.solvers.base import SolveResult

        n = inst.n_steps
        return SolveResult(solver=self.name, status="converged" if self.success else "max_iterations",
                           success=self.success, cost=self.cost, k_s2=np.full(n, 50.0), c_s1=np.full(n, 14.0),
                           u_m_s3=np.zeros((n, 2)), iterations=3, evaluations=3, solve_time_s=1e-3)


@pytest.mark.parametrize(("costs", "ok", "status"), [((0.0, 0.0), (True, True), 0), ((0.0, 1.0), (True, True), 0),
                                                      ((1.0, 2.0), (True, False), 3)])
def test_compare_with_a_zero_cost_and_with_a_failed_solver(costs, ok, status, tmp_path: Path, monkeypatch,
                                                            capsys) -> None:
    import ocp_preview.cli as cli

    fakes = iter([_Fake("ipopt", costs[0], ok[0]), _Fake("fast", costs[1], ok[1])])
    monkeypatch.setattr(cli, "_solver", lambda name, budget: next(fakes))
    assert cli_main(["compare", str(_instance(tmp_path)), "--solvers", "ipopt", "fast"]) == status
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    if status:
        assert "fast" in captured.err and "did not converge" in captured.err


# ------------------------------------------------------------------ interfaces
@pytest.mark.parametrize("name", sorted(STUDIES))
def test_study_help_shows_the_studys_own_options(name: str, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        cli_main(["study", name, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    from ocp_preview.cli import STUDY_ALIASES

    assert out.startswith(f"usage: ocp-preview study {STUDY_ALIASES.get(name, name)}"), out[:200]
    assert "--out" in out


def _parsers():
    import ocp_preview.cli as cli

    yield "ocp-preview", cli.build_parser()
    for name, module in STUDIES.items():
        yield f"study {name}", importlib.import_module(module).build_parser()
    from ocp_preview.bench import fast_solver, wbc

    yield "bench-fast", fast_solver.build_parser()
    yield "bench-wbc", wbc.build_parser()


def test_every_parser_is_one_line_named_ocp_preview_and_without_issue_numbers() -> None:
    import argparse
    import re

    from ocp_preview.argparsing import OneLineParser

    for label, parser in _parsers():
        subs = [parser]
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                subs += list(action.choices.values())
        for p in subs:
            assert isinstance(p, OneLineParser) and not p.allow_abbrev, (label, p.prog)
            assert p.prog.startswith("ocp-preview"), (label, p.prog)
            text = p.format_help()
            assert not re.search(r"\bissue \d", text), (label, text)
            assert "python -m" not in text, (label, p.prog)


def test_a_refused_study_leaves_no_output_folder(tmp_path: Path, capsys) -> None:
    out = tmp_path / "study"
    assert cli_main(["study", "icub", "--controllers", "C9", "--out", str(out)]) == 2
    assert len(_err_lines(capsys)) == 1
    assert not out.exists()
    assert _status(["study", "horizon", "--quick", "--out", str(out), "--solver", "ipopt", "--horizon", "0"]) == 2
    assert not out.exists()


def test_study_out_empty_is_refused(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    for name in ("reduced", "horizon", "icub-standing"):
        assert _status(["study", name, "--quick", "--out", ""]) == 2
        (line,) = _err_lines(capsys)
        assert "empty" in line, line
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------------ the claim checks' Kbar
def test_icub_study_checks_the_claims_against_the_settings_kbar(tmp_path: Path, monkeypatch) -> None:
    """Kbar comes from the preview settings (here 61 s^-2), not a literal 50."""
    study = importlib.import_module(STUDIES["icub"])
    monkeypatch.setattr(study, "PreviewSettings", _Settings61)
    out = tmp_path / "icub"
    assert cli_main(["study", "icub", "--quick", "--duration", "0.05", "--horizon", "150", "--no-progress",
                     "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["kbar_s2"] == 61.0
    assert any("Kbar 61" in c["evidence"] for c in res["claims"])


class _Settings61:
    """A stand-in for PreviewSettings whose Kbar is 61 s^-2."""

    def __new__(cls, **kw):
        from ocp_preview.control.preview import PreviewSettings

        return PreviewSettings(kbar_s2=61.0, **kw)

    @staticmethod
    def for_robot(geometry, **kw):
        from ocp_preview.control.preview import PreviewSettings

        return PreviewSettings.for_robot(geometry, kbar_s2=61.0, **kw)
