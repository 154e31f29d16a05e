"""cbpa evaluate's aggregation: the figures the HVU acceptance is read from."""

from __future__ import annotations

from pathlib import Path

import pytest

from console.cli.evaluate import format_summary, summarize, team_figures


def _run(study: str, seed: int, var: float, events: list[bool], **extra: object) -> dict:
    evs = [{"match": m, "chosen": ["a"] if m else []} for m in events]
    return {"study": study, "seed": seed, "intrusions": evs, "battery_variance_final": var,
            "patrol_share": {"a": 0.5}, "patrol_s": extra.get("patrol_s", {"a": 100.0}),
            "loiter_s": extra.get("loiter_s", {"a": 100.0}), "duration": 3600.0}


def test_summary_counts_matches_pairs_and_dwell() -> None:
    results = [
        _run("allocation", 0, 0.001, [True, True, False]),
        _run("allocation", 1, 0.004, [True]),
        _run("battery_off", 0, 0.05, [True]),
        _run("battery_off", 1, 0.002, [True]),
        _run("rotation", 0, 0.0, [], loiter_s={"a": 100.0, "b": 40.0},
             patrol_s={"a": 50.0, "b": 31.0}),
        _run("rotation", 1, 0.0, [], loiter_s={"a": 100.0, "b": 0.2},
             patrol_s={"a": 50.0, "b": 3000.0}),
    ]
    s = summarize(results, min_dwell=30.0)
    assert s["allocation"]["events"] == 4 and s["allocation"]["matched"] == 3
    assert s["allocation"]["no_interceptor_events"] == 1
    assert s["battery"]["on_lower_count"] == 1  # seed 1: on 0.004 > off 0.002
    assert [r["all_loitered"] for r in s["rotation"]] == [True, False]
    text = format_summary(s)
    assert "3/4" in text and "1/2 seeds" in text and "in 1/2 seeds" in text


def test_team_figures_read_sizes_one_boat_teams_and_matches() -> None:
    events = [
        {"chosen": ["a", "b"], "match": True, "within_j_max": 4},
        {"chosen": ["a", "b", "c"], "match": False, "within_j_max": 5},
        {"chosen": ["c"], "match": True, "within_j_max": 1},
        {"chosen": ["d"], "match": True, "within_j_max": 3, "known_s": 2.5},
        {"chosen": [], "match": False, "within_j_max": 0},
    ]
    t = team_figures(events)
    assert t["events_with_team"] == 4 and t["team_size_mean"] == 7 / 4
    assert t["team_size_counts"] == {"1": 2, "2": 1, "3": 1}
    assert t["one_boat_teams"] == 2 and t["one_boat_teams_with_more_within_j_max"] == 1
    assert t["one_boat_teams_known_s"] == [2.5]
    assert t["matched_with_team"] == 3 and t["match_rate_with_team"] == 3 / 4


def test_hvu_refuses_a_set_of_a_key_its_studies_set_themselves(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--set battery_inputs=false`` would turn the battery study's on/off pair into
    off/off; it is refused before anything runs, with the key named."""
    from console.cli import main

    code = main(["evaluate", "hvu", "--seeds", "1", "--set", "battery_inputs=false",
                 "--out", str(tmp_path / "r.json")])
    assert code == 2 and "--set battery_inputs" in capsys.readouterr().err
    assert not (tmp_path / "r.json").exists()
