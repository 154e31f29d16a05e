"""The one-line headline ``cbpa run`` prints after the fleet count, per scenario."""

from __future__ import annotations

import json

from console.cli import main
from console.scenarios import make_scenario


def test_ctf_run_prints_the_score_it_measured(tmp_path, capsys) -> None:
    out = tmp_path / "m.json"
    assert main(["run", "ctf", "--duration", "60", "--seed", "3", "--quiet", "--no-record",
                 "--metrics", str(out)]) == 0
    doc = json.loads(out.read_text())
    capsys.readouterr()
    assert main(["run", "ctf", "--duration", "60", "--seed", "3", "--quiet",
                 "--no-record"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("ctf: seed 3, 60.0 s simulated; fleet count: ")
    s, t = doc["score"], doc["tags"]
    assert lines[1] == (
        f"ctf: blue {s['blue']} – {s['red']} red (game clock 60 s"
        + ("" if doc["winner"] == "tie" else f", {doc['winner']} ahead")
        + f") against rule-based; blue/red grabs {doc['grabs']['blue']}/{doc['grabs']['red']}"
        f", captures {doc['captures']['blue']}/{doc['captures']['red']}, tags "
        f"{t['blue']}/{t['red']}, out of bounds {doc['oob']['blue']}/{doc['oob']['red']}")


def test_ctf_summary_of_a_finished_game() -> None:
    sc = make_scenario("ctf")
    team = {"blue": 0, "red": 0}
    doc = {"score": {"blue": 3, "red": 1}, "grabs": {"blue": 1, "red": 1},
           "captures": {"blue": 1, "red": 0}, "tags": {"blue": 4, "red": 2}, "oob": team,
           "winner": "blue", "done": True, "game_time_s": 600.0, "red_policy": "default"}
    assert sc.summary(doc) == ("blue 3 – 1 red (blue wins) against default; blue/red grabs "
                               "1/1, captures 1/0, tags 4/2, out of bounds 0/0")
    doc |= {"score": {"blue": 1, "red": 1}, "winner": "tie"}
    assert "(tie)" in sc.summary(doc)
    doc |= {"score": {"blue": 0, "red": 2}, "winner": "red", "done": False,
            "game_time_s": 120.4}
    assert sc.summary(doc).startswith("blue 0 – 2 red (game clock 120 s, red ahead) ")


def test_hvu_summary_counts_matched_intrusions() -> None:
    sc = make_scenario("hvu")
    doc = {"intrusions": [{"match": True}, {"match": False}, {"match": True}],
           "intruders_active": 1, "battery_variance_final": 0.01234}
    assert sc.summary(doc) == ("intrusions decided 3, by the optimal team 2; intruders still "
                               "out 1; battery variance 0.0123")


def test_seek_sample_summary_counts_arrived_migrations() -> None:
    sc = make_scenario("seek_sample")
    doc = {"samples_taken": 12, "samples_appeared": 40, "unsampled_fraction": 0.7,
           "allocation": "cbpa", "migrations": [{"outcome": "arrived"},
                                                {"outcome": "incomplete"}, {"outcome": None}]}
    assert sc.summary(doc) == ("12 samples taken of 40 that appeared (unsampled fraction "
                               "0.700, cbpa); migrations 3, every vehicle arrived in 1")
    doc |= {"migrations": [], "unsampled_fraction": None, "samples_appeared": 0,
            "samples_taken": 0}
    assert sc.summary(doc) == ("0 samples taken of 0 that appeared (unsampled fraction n/a, "
                               "cbpa); no migration")


def test_demo_has_no_headline(capsys) -> None:
    assert main(["run", "demo", "--duration", "2", "--quiet", "--no-record"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 1


def test_replay_info_ends_with_the_recorded_headline(tmp_path, capsys) -> None:
    log = tmp_path / "ctf.mcap"
    assert main(["run", "ctf", "--duration", "20", "--seed", "2", "--quiet",
                 "--out", str(log)]) == 0
    ran = capsys.readouterr().out.splitlines()[1].removeprefix("ctf: ")
    assert main(["replay", str(log), "--info"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == f"  at t = 20.0 s: {ran}"
    demo = tmp_path / "demo.mcap"
    assert main(["run", "demo", "--duration", "2", "--quiet", "--out", str(demo)]) == 0
    capsys.readouterr()
    assert main(["replay", str(demo), "--info"]) == 0
    assert "at t =" not in capsys.readouterr().out
