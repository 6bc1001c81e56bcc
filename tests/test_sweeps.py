"""Long runs never lose work: per-case files, failures isolated, Ctrl-C, --resume, process pools.

Case functions are ``operator.itemgetter`` objects (picklable, so they run in spawned workers):
``itemgetter("payload")`` returns the case's payload dict, and raises KeyError for a case without one.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import operator
from pathlib import Path

import pytest

from ocp_preview.errors import InvalidInputError
from ocp_preview.sweeps import Case, load_finished, run_sweep

PAYLOAD = operator.itemgetter("payload")


def _cases(bad: str | None = None) -> list[Case]:
    return [Case(f"c{i}", {"i": i} if f"c{i}" == bad else {"i": i, "payload": {"square": i * i}}) for i in range(5)]


def test_every_case_written_failure_isolated_and_resumed(tmp_path: Path) -> None:
    seen = []
    out = run_sweep(_cases(bad="c2"), PAYLOAD, tmp_path, on_done=lambda o: seen.append(o.key))
    assert seen == ["c0", "c1", "c2", "c3", "c4"]
    assert [o.status for o in out.values()] == ["ok", "ok", "error", "ok", "ok"]
    assert "KeyError" in out["c2"].error and "\n" not in out["c2"].error
    d = json.loads((tmp_path / "cases" / "c3.json").read_text())
    assert d["status"] == "ok" and d["result"] == {"square": 9} and d["params"]["i"] == 3
    # resume: only the failed case runs again (now fixed); the others are read back
    seen.clear()
    out = run_sweep(_cases(), PAYLOAD, tmp_path, resume=True, on_done=lambda o: seen.append((o.key, o.status)))
    assert dict(seen) == {"c0": "resumed", "c1": "resumed", "c2": "ok", "c3": "resumed", "c4": "resumed"}
    assert out["c2"].result == {"square": 4}
    # changed parameters invalidate a finished case
    changed = [Case("c0", {"i": 0, "payload": {"square": -1}})]
    assert run_sweep(changed, PAYLOAD, tmp_path, resume=True)["c0"].result == {"square": -1}
    assert load_finished(tmp_path, changed[0]) is not None


class _Interrupting:
    """Case function that raises KeyboardInterrupt (Ctrl-C) at the case with i == 3."""

    def __call__(self, params: dict) -> dict:
        if params["i"] == 3:
            raise KeyboardInterrupt
        return {"i": params["i"]}


def test_ctrl_c_keeps_finished_cases(tmp_path: Path) -> None:
    with pytest.raises(KeyboardInterrupt):
        run_sweep(_cases(), _Interrupting(), tmp_path)
    assert sorted(p.stem for p in (tmp_path / "cases").glob("*.json")) == ["c0", "c1", "c2"]
    assert not [p for p in (tmp_path / "cases").iterdir() if p.name.startswith(".")]
    ran = []
    run_sweep(_cases(), PAYLOAD, tmp_path, resume=True, on_done=lambda o: ran.append((o.key, o.status)))
    assert [k for k, s in ran if s == "ok"] == ["c3", "c4"]


def test_local_process_pool_and_any_executor(tmp_path: Path) -> None:
    serial = run_sweep(_cases(bad="c1"), PAYLOAD, tmp_path / "serial")
    pooled = run_sweep(_cases(bad="c1"), PAYLOAD, tmp_path / "pool", workers=2)
    assert list(pooled) == list(serial)  # in the order of the cases, whatever the completion order
    assert {k: (o.status, o.result) for k, o in pooled.items()} == {k: (o.status, o.result) for k, o in serial.items()}
    with cf.ThreadPoolExecutor(2) as ex:  # the executor argument: a Dask / Ray executor goes here
        threaded = run_sweep(_cases(), PAYLOAD, tmp_path / "thread", executor=ex)
    assert all(o.ok for o in threaded.values())


def test_case_keys_are_checked(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError, match="case.key"):
        Case("../escape")
    with pytest.raises(InvalidInputError, match="duplicate"):
        run_sweep([Case("a"), Case("a")], PAYLOAD, tmp_path)


def test_dask_executor_if_installed(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.Client(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=None) as client:
        out = run_sweep(_cases(bad="c4"), PAYLOAD, tmp_path, executor=client.get_executor())
    assert [o.status for o in out.values()] == ["ok", "ok", "ok", "ok", "error"]


def test_ray_executor_on_a_local_cluster(tmp_path: Path) -> None:
    """The Ray adapter on a local two-CPU cluster: results come back through the futures, a
    failing case is recorded, and --resume-style reruns keep finished cases."""
    ray = pytest.importorskip("ray")
    from ocp_preview.sweeps import RayExecutor

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
    try:
        out = run_sweep(_cases(bad="c4"), PAYLOAD, tmp_path, executor=RayExecutor())
        assert [o.status for o in out.values()] == ["ok", "ok", "ok", "ok", "error"]
        again = run_sweep(_cases(bad="c4"), PAYLOAD, tmp_path, executor=RayExecutor(), resume=True)
        assert [o.status for o in again.values()] == ["resumed"] * 4 + ["error"]
    finally:
        ray.shutdown()


class _FailingForC4:
    """Solver double: delegates to a real solver, raises ``error`` for C4's instances (w_p = 1e7)."""

    name = "failing-for-C4"

    def __init__(self, inner, calls: list, error: type[BaseException] = RuntimeError) -> None:
        self.inner = inner
        self.calls = calls
        self.error = error

    def solve(self, instance, warm_start=None):
        self.calls.append(instance.weights.w_p)
        if instance.weights.w_p == 1e7:
            raise self.error("simulated crash in C4's solver")
        return self.inner.solve(instance, warm_start)


class _Counting(_FailingForC4):
    def solve(self, instance, warm_start=None):
        self.calls.append(instance.weights.w_p)
        return self.inner.solve(instance, warm_start)


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt], ids=["crash", "ctrl-c"])
def test_reduced_study_crash_in_one_controller_then_resume(error, tmp_path: Path, monkeypatch, capsys) -> None:
    """Item 3: a crash (or Ctrl-C) in C4 keeps C1-C3; --resume recomputes only C4."""
    import ocp_preview.studies.reduced_four_controllers as study

    real = study.solver_for
    calls: list = []
    monkeypatch.setattr(study, "solver_for", lambda name, budget: _FailingForC4(real(name, budget), calls, error))
    argv = ["--quick", "--out", str(tmp_path), "--no-progress", "--solver", "fast"]
    with pytest.raises(error):
        study.main(argv)
    runs = tmp_path / "runs"
    assert sorted(p.name for p in runs.glob("*.npz")) == ["C1.npz", "C2.npz", "C3.npz"]
    assert not (tmp_path / "results.json").exists()
    calls.clear()
    monkeypatch.setattr(study, "solver_for", lambda name, budget: _Counting(real(name, budget), calls))
    assert study.main([*argv, "--resume"]) == 0
    assert capsys.readouterr().out.count("resumed from") == 3
    assert calls and set(calls) == {1e7}  # only C4's instances were solved again
    assert (runs / "C4.npz").is_file() and (tmp_path / "results.json").is_file()
