"""The experiment layer without Ray: task identity, the adapter, the store's atomic parts
and de-duplication, resumption, grids, summaries with intervals, plots and the CLI's
checks of bad input."""

from __future__ import annotations

import json
import math
import signal
from pathlib import Path

import pytest

pytest.importorskip("pyarrow")

from console.experiments import Engine, EngineConfig, ResultStore, TaskSpec, run_tasks
from console.experiments.analysis import format_tables, groups, stat, wilson, write_plots
from console.experiments.store import StoreError
from console.experiments.sweep import parse_grid, sweep_specs
from console.experiments.tasks import ctf_game_result, resolve_config, run_task
from console.scenarios.config import ConfigError

SHORT = {"duration": "15"}


def _specs(seeds: int = 2, **kw: object) -> list[TaskSpec]:
    return sweep_specs("ctf", parse_grid(["select_gain=1,3"]), seeds=seeds,
                       overrides=SHORT, reds=["default"], **kw)


def test_task_identity_is_the_resolved_config_and_seed_not_the_labels() -> None:
    a = TaskSpec.make("ctf_game", "ctf", 3, resolve_config("ctf", None, {"u": "0.7"}),
                      extra={"blue": "cbpa"})
    b = TaskSpec.make("ctf_game", "ctf", 3, resolve_config("ctf", None, {"u": "0.70"}),
                      extra={"blue": "cbpa"}, labels={"note": "x"})
    assert a.task_id == b.task_id and a.config_hash == b.config_hash
    c = TaskSpec.make("ctf_game", "ctf", 4, json.loads(a.config), extra={"blue": "cbpa"})
    d = TaskSpec.make("ctf_game", "ctf", 3, resolve_config("ctf", None, {"u": "0.8"}),
                      extra={"blue": "cbpa"})
    assert len({a.task_id, c.task_id, d.task_id}) == 3 and c.config_hash == a.config_hash
    with pytest.raises(ValueError, match="seed"):
        TaskSpec.make("ctf_game", "ctf", -1, {})
    with pytest.raises(ValueError, match="runner"):
        TaskSpec.make("nope", "ctf", 0, {})


def test_the_ctf_adapter_plays_the_games_cbpa_batch_always_played() -> None:
    from console.scenarios.ctf.batch import run_batch
    from console.scenarios.ctf.rules import CTFRules

    old = run_batch("cbpa", "rule-based", games=2, seed=7, rules=CTFRules(duration=15.0))
    specs = sweep_specs("ctf", {}, seeds=2, seed=7, overrides=SHORT, reds=["rule-based"])
    new = [ctf_game_result(run_task(s)["record"]) for s in specs]
    assert [g.to_dict() for g in new] == [g.to_dict() for g in old]
    row = run_task(specs[0])
    assert row["m.win"] + row["m.tie"] + row["m.loss"] == 1.0
    assert row["m.grabs"] == old[0].grabs[0] and row["m.tags_allowed"] == old[0].tags[1]


def test_the_ctf_adapter_plays_our_team_as_the_runtimes_agents() -> None:
    """A batch game is the console's game: blue is the runtime's CBPA agents, not the
    ``CBPATeam`` policy wrapper (whose NOD steps at its decisions: other event times)."""
    from console.scenarios.ctf.game import make_policy, play_game
    from console.scenarios.ctf.rules import CTFRules

    rules = CTFRules(duration=60.0)
    spec = sweep_specs("ctf", {}, seeds=1, seed=2, overrides={"duration": "60"},
                       reds=["rule-based"])[0]
    batch = ctf_game_result(run_task(spec)["record"])
    console = play_game("cbpa", "rule-based", rules, seed=2)
    wrapper = play_game(make_policy("cbpa"), "rule-based", rules, seed=2)
    # the two differ on this seed (on seed 0 rule-based's waiting attackers leave one
    # event in 60 s, the same both ways)
    assert console.events != wrapper.events
    assert batch.events == console.events and batch.score == console.score


def test_set_overrides_reach_the_no_nod_ablation_not_the_fixed_opponents(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """``--set`` gains play on both CBPA sides: the no-NOD ablation is our team with zero
    couplings, so it takes our gains; ``default`` keeps its own rules."""
    from console.scenarios.ctf import scenario as ctf_scenario
    from console.scenarios.ctf.cbpa_team import CBPAParams, CBPATeam
    from console.scenarios.ctf.opponents import POLICIES

    made: dict[str, object] = {}
    real = ctf_scenario.make_policy

    def spy(name: str, params: CBPAParams | None = None) -> object:
        made[name] = policy = real(name, params)
        return policy

    monkeypatch.setattr(ctf_scenario, "make_policy", spy)
    overrides = {**SHORT, "select_gain": "0.5", "max_defenders": "0"}
    for red in ("no-nod", "default"):
        run_task(sweep_specs("ctf", {}, seeds=1, overrides=overrides, reds=[red])[0])
    ablation = made["no-nod"]
    assert isinstance(ablation, CBPATeam) and not ablation.influence
    assert ablation.params.select_gain == 0.5 and ablation.params.max_defenders == 0
    assert ablation.logic.params == ablation.params
    nod = ablation.nod
    assert not (nod.alpha.any() or nod.beta.any() or nod.gamma.any() or nod.delta.any())
    assert type(made["default"]) is type(POLICIES["default"]())


def test_store_parts_are_atomic_deduplicated_and_tmp_leftovers_ignored(tmp_path: Path) -> None:
    store = ResultStore(tmp_path / "s")
    row = {"task_id": "a", "config_hash": "h", "scenario": "ctf", "runner": "ctf_game",
           "seed": 0, "labels": "{}", "params": "{}", "record": "{}", "wall_s": 0.1,
           "model_version": 2, "m.win": 1.0}
    store.append([row])
    store.append([{**row, "m.win": 0.0}, {**row, "task_id": "b", "m.x": math.nan}])
    (store.path / ".tmp-part-half.parquet").write_bytes(b"PAR1 half a file")
    rows = store.rows()
    assert [r["task_id"] for r in rows] == ["a", "b"] and rows[0]["m.win"] == 1.0
    assert "m.x" not in rows[1]  # a missing value is no value, not NaN
    assert ResultStore(store.path).done_ids() == {"a", "b"}  # reopened: leftover removed
    assert not list(store.path.glob(".tmp-*"))
    store.compact()
    assert len(store.parts()) == 1 and [r["task_id"] for r in store.rows()] == ["a", "b"]
    (store.path / "part-zz-broken.parquet").write_bytes(b"not parquet")
    with pytest.raises(StoreError, match="part-zz-broken"):
        store.rows()
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(StoreError, match="is a file"):
        ResultStore(f)


def test_a_sigint_during_a_write_waits_for_the_rename(tmp_path: Path) -> None:
    """The Ctrl-C is raised after the part is in place, never between write and rename."""
    import os

    store = ResultStore(tmp_path)
    rows = [{"task_id": f"t{k}", "config_hash": "h", "scenario": "ctf", "runner": "ctf_game",
             "seed": k, "labels": "{}", "params": "{}", "record": "{}", "wall_s": 0.0,
             "model_version": 2, "m.win": 0.0} for k in range(3)]
    real_replace = os.replace

    def replace_after_a_sigint(a: str, b: str) -> None:
        signal.raise_signal(signal.SIGINT)
        real_replace(a, b)

    os.replace = replace_after_a_sigint  # type: ignore[assignment]
    try:
        with pytest.raises(KeyboardInterrupt):
            store.append(rows)
    finally:
        os.replace = real_replace  # type: ignore[assignment]
    assert len(store.parts()) == 1 and len(store.rows()) == 3
    assert not list(tmp_path.glob(".tmp-*"))


def test_run_tasks_resumes_and_the_pool_gives_the_same_rows(tmp_path: Path) -> None:
    specs = _specs(seeds=2)
    store = ResultStore(tmp_path / "s")
    with Engine(EngineConfig(workers=1)) as eng:
        first = run_tasks(specs[:3], store, eng, progress=False)
        assert len(store) == 3
        full = run_tasks(specs + specs[:1], store, eng, progress=False)  # repeats once
    assert len(full) == 5 and len(store) == 4 and len(store.rows()) == 4
    assert [r["task_id"] for r in full[:3]] == [r["task_id"] for r in first]
    other = ResultStore(tmp_path / "pool")
    with Engine(EngineConfig(engine="local", workers=2)) as eng:
        pooled = run_tasks(specs, other, eng, progress=False)

    def numbers(rows: list[dict]) -> list[dict]:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]

    assert numbers(pooled) == numbers(full[:4])


def test_grids_and_sweeps_refuse_bad_input_with_the_key_named() -> None:
    assert parse_grid(["u=0.5,0.7", "d=1"]) == {"u": ["0.5", "0.7"], "d": ["1"]}
    for items, msg in ((["u"], "key=v1"), (["u=1,,2"], "key=v1"), (["u=1", "u=2"], "twice"),
                       (["u=1,1"], "repeated")):
        with pytest.raises(ConfigError, match=msg):
            parse_grid(items)
    with pytest.raises(ConfigError, match="nonsense"):
        sweep_specs("ctf", {"nonsense": ["1"]}, seeds=1)
    with pytest.raises(ConfigError, match="select_gain"):
        sweep_specs("ctf", {"select_gain": ["99"]}, seeds=1)
    with pytest.raises(ConfigError, match="both swept"):
        sweep_specs("ctf", {"u": ["1"]}, seeds=1, overrides={"u": "2"})
    with pytest.raises(ConfigError, match="ctf scenario only"):
        sweep_specs("hvu", {"eta1": ["1"]}, seeds=1, reds=["default"])
    with pytest.raises(ConfigError, match="--seeds"):
        sweep_specs("ctf", {"u": ["1"]}, seeds=0)
    specs = sweep_specs("ctf", {"u": ["0.5", "0.7"]}, seeds=3, seed=5,
                        reds=["default", "no-nod"])
    assert len(specs) == 12 and sorted({s.seed for s in specs}) == [5, 6, 7]
    assert {json.loads(s.labels)["red"] for s in specs} == {"default", "no-nod"}


def test_summaries_use_wilson_for_rates_and_a_seeded_bootstrap_for_means(tmp_path: Path
                                                                          ) -> None:
    s = stat([1, 1, 0, 1], "win")
    assert s.rate and s.mean == 0.75 and (s.lo, s.hi) == wilson(3, 4)
    m = stat([1.0, 2.0, 3.0, 4.0], "grabs")
    assert not m.rate and m.lo < 2.5 < m.hi and m == stat([1.0, 2.0, 3.0, 4.0], "grabs")
    assert stat([math.nan], "grabs").n == 0
    store = ResultStore(tmp_path / "s")
    with Engine(EngineConfig(workers=1)) as eng:
        rows = run_tasks(_specs(seeds=2), store, eng, progress=False)
    gs = groups(rows)
    assert [len(g.rows) for g in gs] == [2, 2]
    assert [g.params for g in gs] == [{"select_gain": 1.0}, {"select_gain": 3.0}]
    text = format_tables(rows)
    assert "select_gain" in text and "win %" in text and text.count("\n") == 4
    paths = write_plots(rows, tmp_path / "plots")
    assert [p.name for p in paths] == ["ctf_win_rate.png"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_refuses_bad_input_in_one_line_and_writes_nothing(tmp_path: Path, capsys) -> None:
    from console.cli import main

    out = tmp_path / "never"
    for argv, msg in (
            (["sweep", "ctf", "--grid", "nope=1", "--out", str(out)], "unknown key 'nope'"),
            (["sweep", "ctf", "--out", str(out)], "--grid"),
            (["sweep", "nowhere", "--grid", "u=1", "--out", str(out)], "unknown scenario"),
            (["sweep", "ctf", "--grid", "u=1", "--red", "nobody", "--out", str(out)],
             "unknown team policy"),
            (["sweep", "ctf", "--grid", "u=1", "--workers", "0", "--out", str(out)],
             "--workers must be ≥ 1"),
            (["sweep", "ctf", "--grid", "u=1", "--engine", "local", "--address", "auto",
              "--out", str(out)], "--address needs --engine ray"),
            (["results", str(out)], "no such results folder"),
            (["batch", "ctf", "--games", "1", "--set", "red=default"], "--red, not --set"),
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert msg in err and len(err.splitlines()) == 1, err
    assert not out.exists()


def test_cli_sweep_then_results_with_plots(tmp_path: Path, capsys) -> None:
    from console.cli import main

    store = tmp_path / "s"
    argv = ["sweep", "ctf", "--grid", "select_gain=1,3", "--red", "default", "--seeds", "2",
            "--set", "duration=15", "--workers", "1", "--quiet", "--out", str(store)]
    assert main(argv) == 0
    first = capsys.readouterr().out
    assert "4 run now, 0 already" in first and "this process (1 worker)" in first
    assert main(argv) == 0
    assert "0 run now, 4 already" in capsys.readouterr().out
    assert main(["results", str(store), "--plots", str(tmp_path / "p"), "--metric", "tags",
                 "--metric", "win"]) == 0
    text = capsys.readouterr().out
    assert "tags" in text and "4 rows" in text and "ctf_tags.png" in text
    assert main(["results", str(store), "--metric", "nothing"]) == 2
    assert "not in this store" in capsys.readouterr().err


def test_vpg_descends_a_noisy_quadratic_and_retraces_its_path() -> None:
    from console.experiments.tune import TuneParam, vpg

    space = [TuneParam("a", False, 0.0, 10.0, 8.0), TuneParam("b", False, -1.0, 1.0, 0.5)]
    calls: list[int] = []

    def objective(cands, labels, label=""):
        calls.append(len(cands))
        out = []
        for c in cands:  # minimum at a = 3, b = −0.2; a deterministic "noise" by value
            loss = ((c["a"] - 3.0) / 10) ** 2 + ((c["b"] + 0.2) / 2) ** 2
            out.append((loss + 1e-4 * math.sin(1e3 * c["a"]), [loss]))
        return out

    chains = vpg(objective, space, iterations=25, samples=6, sigma=0.05, lr=1.0, seed=1,
                 inits=[{"a": 8.0, "b": 0.5}, {"a": 1.0, "b": -1.0}])
    assert calls == [2 * 7] * 25  # μ and 6 perturbations per chain, chains together
    for ch in chains:
        losses = [h["loss"] for h in ch.history]
        assert losses[-1] < 0.3 * losses[0], losses
        assert ch.best()["loss"] == min(losses)
    again = vpg(objective, space, iterations=25, samples=6, sigma=0.05, lr=1.0, seed=1,
                inits=[{"a": 8.0, "b": 0.5}, {"a": 1.0, "b": -1.0}])
    assert [c.history for c in again] == [c.history for c in chains]
    with pytest.raises(ConfigError, match="even"):
        vpg(objective, space, iterations=1, samples=3, sigma=0.05, lr=1.0, seed=0)


def test_cli_tune_writes_a_toml_that_config_reads_and_resumes(tmp_path: Path, capsys
                                                               ) -> None:
    from console.cli import main
    from console.scenarios import make_config

    out = tmp_path / "t"
    argv = ["tune", "ctf", "--params", "select_gain,lead_first", "--objective", "tags",
            "--maximize", "--iterations", "2", "--samples", "2", "--seeds", "2",
            "--set", "duration=15", "--red", "rule-based", "--workers", "1", "--quiet",
            "--out", str(out), "--baseline", "influence_gain=0"]
    assert main(argv) == 2  # a key the scenario does not have: refused before any run
    assert "influence_gain" in capsys.readouterr().err and not out.exists()
    argv[-1] = "u=0.5"
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "baseline (u=0.5)" in text and "best tags" in text
    cfg = make_config("ctf", str(out / "best.toml"))
    doc = json.loads((out / "tune.json").read_text())
    best = min((h for c in doc["chains"] for h in c["history"]), key=lambda h: h["loss"])
    assert (cfg.select_gain, cfg.lead_first) == (best["mean"]["select_gain"],
                                                 best["mean"]["lead_first"])
    assert cfg.duration == 15.0 and (out / "tune-loss.png").exists()
    parts = sorted(p.name for p in out.glob("part-*.parquet"))
    assert main(argv) == 0  # the same command again: every run is in the store
    capsys.readouterr()
    assert sorted(p.name for p in out.glob("part-*.parquet")) == parts
    assert json.loads((out / "tune.json").read_text())["chains"] == doc["chains"]
    opt = ["tune", "ctf", "--params", "select_gain", "--objective", "tags", "--maximize",
           "--method", "optuna", "--trials", "3", "--seeds", "1", "--set", "duration=15",
           "--workers", "1", "--quiet", "--out", str(tmp_path / "o"), "--best",
           str(tmp_path / "best-optuna.toml")]
    assert main(opt) == 0
    assert "optuna: 3 trials" in capsys.readouterr().out
    trials = json.loads((tmp_path / "o" / "tune.json").read_text())["trials"]
    # the start (the shipped default) is the first trial
    assert trials[0]["params"] == {"select_gain": make_config("ctf").select_gain}
    assert make_config("ctf", str(tmp_path / "best-optuna.toml")).select_gain == min(
        trials, key=lambda t: t["loss"])["params"]["select_gain"]
    for bad, msg in ((["--params", "red"], "only numbers"),
                     (["--params", "u", "--range", "u=2:1"], "LO < HI"),
                     (["--params", "u", "--init", "u=999"], "outside")):
        assert main(["tune", "ctf", "--objective", "win", "--out", str(tmp_path / "x"),
                     *bad]) == 2
        assert msg in capsys.readouterr().err


def test_evaluate_runs_through_the_store_and_its_runs_are_the_models(tmp_path: Path,
                                                                     capsys) -> None:
    from console.cli import main
    from console.runtime import Simulation
    from console.scenarios import make_scenario

    out = tmp_path / "hvu.json"
    argv = ["evaluate", "hvu", "--seeds", "1", "--battery-seeds", "1", "--rotation-seeds",
            "0", "--duration", "20", "--workers", "1", "--quiet", "--out", str(out)]
    assert main(argv) == 0
    assert "2 runs on this process" in capsys.readouterr().out
    runs = json.loads(out.read_text())["runs"]
    assert [(r["study"], r["seed"]) for r in runs] == [("allocation", 0), ("battery_off", 0)]
    sim = Simulation(make_scenario("hvu", overrides={"battery_inputs": "false"}), seed=0)
    sim.run(20.0)
    assert runs[1]["battery_variance_final"] == sim.scenario.metrics(sim)[
        "battery_variance_final"]
    store = tmp_path / "hvu.store"
    parts = sorted(p.name for p in store.glob("part-*.parquet"))
    assert len(parts) == 2 and main(argv) == 0  # resumed: nothing to run again
    assert sorted(p.name for p in store.glob("part-*.parquet")) == parts
    assert json.loads(out.read_text())["runs"] == runs


def test_progress_bar_counts_resumed_work_apart_and_gives_an_eta() -> None:
    import io

    from console.experiments.progress import ProgressBar

    stream = io.StringIO()
    bar = ProgressBar(10, "sweep", done=4, enabled=True, stream=stream, unit="games")
    assert bar.eta_s() is None and "ETA …" in bar.text()
    bar.start -= 2.0  # two seconds in, two games done: 1 game/s, 4 left
    bar.update(2)
    assert "6/10" in bar.text() and "(4 already done)" in bar.text()
    assert bar.eta_s() == pytest.approx(4.0, rel=0.05) and "ETA 0:04" in bar.text()
    bar.update(4)
    bar.close()
    assert stream.getvalue().endswith("\n") and "10/10" in stream.getvalue()
    quiet = io.StringIO()
    ProgressBar(3, "x", enabled=False, stream=quiet).close()
    assert quiet.getvalue() == ""


def test_cli_batch_with_a_store_resumes_and_prints_the_same_table(tmp_path: Path,
                                                                  capsys) -> None:
    from console.cli import main

    argv = ["batch", "ctf", "--games", "3", "--blue", "cbpa", "--red", "default",
            "--set", "duration=15", "--workers", "1", "--quiet", "--store",
            str(tmp_path / "s")]
    assert main([*argv[:3], "2", *argv[4:]]) == 0  # 2 of the 3 games first
    capsys.readouterr()
    assert main(argv) == 0
    first = capsys.readouterr().out
    assert "3 games in" in first and len(ResultStore(tmp_path / "s")) == 3
    parts = len(ResultStore(tmp_path / "s").parts())
    assert main(argv) == 0
    again = capsys.readouterr().out
    assert again.split("\n")[:3] == first.split("\n")[:3]  # the table, unchanged
    assert len(ResultStore(tmp_path / "s").parts()) == parts


def test_tables_tell_apart_configurations_that_differ_only_unswept(tmp_path: Path) -> None:
    store = ResultStore(tmp_path / "s")
    with Engine(EngineConfig(workers=1)) as eng:
        for duration in ("10", "15"):
            run_tasks(sweep_specs("ctf", {"u": ["0.7"]}, seeds=1, reds=["default"],
                                  overrides={"duration": duration}), store, eng,
                      progress=False)
    text = format_tables(store.rows())
    assert text.splitlines()[1].startswith("config") and text.count("\n") == 4
    assert "config" not in format_tables(store.rows()[:1])
