"""Rows made by other model code: the store keeps each row's ``model_code``, a rerun runs
such tasks again (or keeps them with ``reuse_stale``) and says so once, and stores from
before the column still open (their rows are of unknown code)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

pytest.importorskip("pyarrow")

import console
import console.experiments.engine as engine_module
import console.experiments.tasks as tasks_module
from console.experiments import Engine, EngineConfig, ResultStore, TaskSpec, run_tasks
from console.experiments.sweep import parse_grid, sweep_specs
from console.experiments.tasks import MODEL_SOURCES, model_code

SHORT = {"duration": "10"}


def _specs() -> list[TaskSpec]:
    return sweep_specs("ctf", parse_grid(["select_gain=1,3"]), seeds=1, overrides=SHORT,
                       reds=["default"])


def _other_code(monkeypatch: pytest.MonkeyPatch, code: str) -> None:
    """From here on this process runs 'other model code' (the in-process worker too)."""
    monkeypatch.setattr(tasks_module, "model_code", lambda: code)
    monkeypatch.setattr(engine_module, "model_code", lambda: code)


def _strip_code_column(store: ResultStore) -> None:
    """Rewrite every part without ``model_code``, as a store from before it was."""
    import pyarrow.parquet as pq

    for part in store.parts():
        table = pq.read_table(part)
        pq.write_table(table.drop(["model_code"]), part)


def test_model_code_hashes_the_model_sources_and_nothing_else(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = Path(console.__file__).parent
    copy = tmp_path / "console"
    for name in MODEL_SOURCES:
        src = root / name
        if src.is_dir():
            shutil.copytree(src, copy / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            (copy / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(src, copy / name)
    (copy / "server").mkdir()
    (copy / "server" / "app.py").write_text("x = 1\n")
    monkeypatch.setattr(console, "__file__", str(copy / "__init__.py"))

    def code() -> str:
        model_code.cache_clear()
        return model_code()

    try:
        first = code()
        assert len(first) == 16 and int(first, 16) >= 0
        (copy / "server" / "app.py").write_text("x = 2\n")  # not the model
        (copy / "agents" / "notes.txt").write_text("not a source file")
        assert code() == first
        nod = copy / "agents" / "nod.py"
        nod.write_text(nod.read_text() + "\n# a comment\n")
        changed = code()
        assert changed != first
        runtime = copy / "runtime.py"
        text = runtime.read_text()
        assert "MODEL_VERSION = " in text
        runtime.write_text(text.replace("MODEL_VERSION = ", "MODEL_VERSION = 1 + ", 1))
        assert code() not in (first, changed)
    finally:
        monkeypatch.undo()
        model_code.cache_clear()
    assert model_code() == model_code()  # cached again for the other tests


def test_rows_record_their_code_and_other_codes_rows_run_again_once_told(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
        ) -> None:
    specs = _specs()
    store = ResultStore(tmp_path / "s")
    with Engine(EngineConfig(workers=1)) as eng:
        old = run_tasks(specs, store, eng, progress=False)
        assert {r["model_code"] for r in old} == {model_code()}
        assert capsys.readouterr().err == ""  # nothing stale: nothing said
        parts = len(store.parts())

        _other_code(monkeypatch, "0123456789abcdef")
        kept = run_tasks(specs, ResultStore(store.path), eng, progress=False,
                         reuse_stale=True)
        err = capsys.readouterr().err
        assert "2 of the 2 tasks" in err and "kept" in err
        assert len(store.parts()) == parts and kept == old  # nothing ran

        again = ResultStore(store.path)
        new = run_tasks(specs, again, eng, progress=False)
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "2 of the 2 tasks" in err
        assert "other model code" in err and "--reuse-stale" in err
        assert len(store.parts()) == parts + 2  # both ran again (one part a task here)
        assert {r["model_code"] for r in new} == {"0123456789abcdef"}
        numbers = [{k: v for k, v in r.items() if k not in ("wall_s", "model_code")}
                   for rows in (old, new) for r in rows]
        assert numbers[:2] == numbers[2:]  # (the code did not really change)

        assert run_tasks(specs, again, eng, progress=False) == new  # now done
        assert capsys.readouterr().err == "" and len(store.parts()) == parts + 2
    # readers see this code's rows; both codes' rows stay in the store
    assert [r["model_code"] for r in ResultStore(store.path).rows()] == [
        "0123456789abcdef"] * 2
    assert {tid: len(c) for tid, c in store.codes().items()} == {
        s.task_id: 2 for s in specs}
    assert store.done_ids("0123456789abcdef") == store.done_ids() == {
        s.task_id for s in specs}


def test_a_store_from_before_the_code_column_opens_and_its_rows_run_again(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    specs = _specs()
    store = ResultStore(tmp_path / "s")
    with Engine(EngineConfig(workers=1)) as eng:
        run_tasks(specs[:1], store, eng, progress=False)
        _strip_code_column(store)
        run_tasks(specs[1:], store, eng, progress=False)  # a new part, with the column
        capsys.readouterr()
        assert store.codes() == {specs[0].task_id: {None},
                                 specs[1].task_id: {model_code()}}
        assert [r.get("model_code") for r in store.rows()] == [None, model_code()]
        assert store.done_ids(model_code()) == {specs[1].task_id}
        rows = run_tasks(specs, store, eng, progress=False)
    err = capsys.readouterr().err
    assert "1 of the 2 tasks" in err and "before the store recorded the code" in err
    assert [r["model_code"] for r in rows] == [model_code()] * 2
    assert [r["task_id"] for r in store.rows()] == [s.task_id for s in specs]
    store.compact()  # keeps this code's row of each task
    assert len(store.parts()) == 1
    assert [r["model_code"] for r in store.rows()] == [model_code()] * 2


def test_cli_sweep_counts_stale_rows_as_run_now_unless_told_to_reuse_them(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
        ) -> None:
    from console.cli import main

    argv = ["sweep", "ctf", "--grid", "select_gain=1,3", "--red", "default", "--seeds", "1",
            "--set", "duration=10", "--workers", "1", "--quiet", "--out", str(tmp_path / "s")]
    assert main(argv) == 0
    assert "(2 run now, 0 already in the store)" in capsys.readouterr().out
    _other_code(monkeypatch, "fedcba9876543210")
    assert main([*argv, "--reuse-stale"]) == 0
    out, err = capsys.readouterr()
    assert "(0 run now, 2 already in the store)" in out and "kept" in err
    assert main(["results", str(tmp_path / "s")]) == 0
    assert "2 rows in" in (out := capsys.readouterr().out)
    assert "(2 made by other model code than this one)" in out
    assert main(argv) == 0
    out, err = capsys.readouterr()
    assert "(2 run now, 0 already in the store)" in out and "run again" in err
    assert main(["results", str(tmp_path / "s")]) == 0
    out = capsys.readouterr().out
    assert "2 rows in" in out and "other model code" not in out
