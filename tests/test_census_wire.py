"""The two censuses on the wire: each vehicle's own census (the paper's) in the snapshot,
the REST vehicle answer, the recording and its replay; the operator's fleet count apart."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from console.agents.census import agent_census
from console.runtime import Simulation
from console.scenarios import make_scenario
from console.server.api import create_app
from console.server.recording.log import open_log
from console.server.recording.recorder import TOPIC_OPINIONS, Recorder
from console.server.runner import Runner
from console.server.ui import panels
from tests.test_replay import rewrite


def _sim(seed: int = 4) -> Simulation:
    return Simulation(make_scenario("demo", overrides={"boats": 5}), seed=seed)


def test_each_row_carries_the_census_of_its_own_inbox() -> None:
    sim = _sim()
    before = sim.snapshot()
    assert all(v["census"] == [0.0, 0.0] and v["census_count"] == [0.0, 0.0]
               for v in before["fleet"])  # nobody has heard anybody yet
    sim.run(8.0)
    s = sim.snapshot()
    c = agent_census(sim.contacts, sim.n_options)
    for i, v in enumerate(s["fleet"]):
        rows = sim.contacts.rows_of(i)
        np.testing.assert_allclose(v["census"], sim.contacts.z[rows].sum(axis=0))
        assert v["census"] == c.opinion_sum[i].tolist()
        assert sum(v["census_count"]) == v["degree"]
    assert any(v["degree"] > 0 for v in s["fleet"])
    # the operator's fleet count is another thing: the whole fleet's true options
    assert sum(s["census"].values()) == sim.n_agents == sum(sim.fleet_count().values())


def test_a_boats_census_is_what_its_neighbours_reported_not_their_state_now() -> None:
    """The census is read from the inbox: a neighbour's opinion changed after its last
    report does not show in it (locality: what i heard, not what is true)."""
    sim = _sim(seed=7)
    sim.run(6.0)
    i = int(np.argmax(sim.contacts.degree()))
    heard = sim.snapshot()["fleet"][i]["census"]
    sim.Z[sim.contacts.neighbors_of(i)] += 5.0  # true opinions move, reports do not
    assert sim.snapshot()["fleet"][i]["census"] == heard


def test_rest_vehicle_answer_has_its_census(runner: Runner) -> None:
    with TestClient(create_app(runner)) as client:
        assert client.post("/api/clock/step", json={"ticks": 60}).json()["tick"] == 60
        v = client.get("/api/vehicles/ben").json()
        snap = runner.latest_snapshot()
        row = next(r for r in snap["fleet"] if r["name"] == "ben")
        # the API rounds floats to 12 significant digits
        assert v["census"] == pytest.approx(row["census"], rel=1e-9)
        assert v["census_count"] == row["census_count"]
        assert len(v["census"]) == len(snap["options"])
        assert sum(v["census_count"]) == v["degree"] == len(v["neighbors"])
        schema = client.get("/openapi.json").json()["components"]["schemas"]
        assert "census" in schema["VehicleRow"]["properties"]


def test_the_census_is_recorded_and_replayed(tmp_path: Path) -> None:
    sim = _sim()
    rec = Recorder.for_simulation(sim, tmp_path / "run.mcap")
    seen: dict[int, Any] = {}
    sim.observers.append(lambda s: seen.__setitem__(s.tick_count, s.snapshot()["fleet"]))
    sim.run(6.0)
    rec.close()
    log = open_log(tmp_path / "run.mcap")
    last = int(log.ticks[-1])
    got = log.snapshot_at(float(log.t[-1]))["fleet"]
    assert [v["census"] for v in got] == [v["census"] for v in seen[last]]
    assert [v["census_count"] for v in got] == [v["census_count"] for v in seen[last]]
    assert any(any(x != 0.0 for x in v["census"]) for v in got)


def _without_census(topic: str, doc: dict[str, Any]) -> dict[str, Any]:
    """A recorded message as a recording made before the census has it."""
    if topic == TOPIC_OPINIONS:
        doc["vehicles"] = [{k: v for k, v in row.items()
                            if k not in ("census", "census_count")}
                           for row in doc["vehicles"]]
    return doc


def test_a_recording_made_before_the_census_still_replays(tmp_path: Path) -> None:
    sim = _sim()
    rec = Recorder.for_simulation(sim, tmp_path / "new.mcap")
    sim.run(3.0)
    rec.close()

    old = open_log(rewrite(tmp_path / "new.mcap", tmp_path / "old.mcap", _without_census))
    new = open_log(tmp_path / "new.mcap")
    assert len(old) == len(new) > 0
    s_old, s_new = old.snapshot_at(2.0), new.snapshot_at(2.0)
    assert all(v["census"] is None and v["census_count"] is None for v in s_old["fleet"])
    strip = ("census", "census_count")
    assert ([{k: x for k, x in v.items() if k not in strip} for v in s_old["fleet"]]
            == [{k: x for k, x in v.items() if k not in strip} for v in s_new["fleet"]])
    assert s_old["census"] == s_new["census"]  # the fleet count is rebuilt either way
    text = panels.vehicle_html(s_old["fleet"][0], s_old["options"], s_old["option_colors"],
                               [], None)
    assert "not recorded" in text


def test_export_has_the_census_columns_and_empty_cells_for_old_recordings(
        tmp_path: Path) -> None:
    import csv

    from console.cli import main

    sim = _sim()
    rec = Recorder.for_simulation(sim, tmp_path / "new.mcap")
    sim.run(2.0)
    rec.close()

    rewrite(tmp_path / "new.mcap", tmp_path / "old.mcap", _without_census)
    log = open_log(tmp_path / "new.mcap")
    opts = log.options
    census = [f"census_{o}" for o in opts] + [f"census_count_{o}" for o in opts]
    for name in ("new", "old"):
        assert main(["export", str(tmp_path / f"{name}.mcap"), "--csv",
                     str(tmp_path / name), "--parquet", str(tmp_path / f"{name}-pq")]) == 0
    with open(tmp_path / "new" / "opinions.csv", newline="") as f:
        new = list(csv.DictReader(f))
    with open(tmp_path / "old" / "opinions.csv", newline="") as f:
        old = list(csv.DictReader(f))
    assert list(new[0])[-2 * len(opts):] == census and list(old[0]) == list(new[0])
    assert len(new) == len(old) == len(log) * len(log.names)
    n = len(log.names)
    for k in (0, len(log) - 1):
        for i in range(n):
            row = new[k * n + i]
            assert [float(row[c]) for c in census[:len(opts)]] == log.census[k, i].tolist()
            assert [int(row[c]) for c in census[len(opts):]] == log.census_count[k, i].tolist()
            assert sum(int(row[c]) for c in census[len(opts):]) == log.degree[k, i]
    assert any(float(r[census[0]]) != 0.0 for r in new)  # a census that was heard
    assert all(r[c] == "" for r in old for c in census)  # not recorded: empty, not 0/nan
    strip = set(census)
    assert ([{k: v for k, v in r.items() if k not in strip} for r in old]
            == [{k: v for k, v in r.items() if k not in strip} for r in new])
    pq = pytest.importorskip("pyarrow.parquet")
    t_old = pq.read_table(tmp_path / "old-pq" / "opinions.parquet")
    t_new = pq.read_table(tmp_path / "new-pq" / "opinions.parquet")
    assert t_old.schema == t_new.schema  # typed alike, recorded or not
    assert all(t_old.column(c).null_count == len(t_old) for c in census)
    assert t_new.column(census[-1]).to_pylist() == [
        int(x) for x in log.census_count[:, :, -1].ravel()]
