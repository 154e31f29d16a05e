"""The wire messages: every producer (simulation, run loop, replay) sends exactly the
declared fields of :mod:`console.messages`, with the declared types."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest
from pydantic import TypeAdapter
from typing_extensions import get_type_hints

from console import messages as m
from console.commands import AddIntruder, CutComms, SetNOD, Step
from console.runtime import Simulation
from console.scenarios import REGISTRY, make_scenario
from console.scenarios.config import FieldInfo
from console.server.recording.log import open_log
from console.server.recording.recorder import Recorder
from console.server.recording.replay import ReplaySource
from console.server.runner import Runner, make_simulation


def _keys(tp: Any) -> set[str]:
    if dataclasses.is_dataclass(tp):
        return {f.name for f in dataclasses.fields(tp)}
    return set(get_type_hints(tp))


def walk(value: Any, tp: Any, where: str) -> None:
    """Assert ``value`` (wire data) has no key that ``tp`` does not declare, recursively
    through the message, vehicle-row and render-data types."""
    assert isinstance(value, dict), f"{where}: {type(value).__name__}, not an object"
    extra = set(value) - _keys(tp)
    assert not extra, f"{where}: undeclared keys {sorted(extra)}"
    if dataclasses.is_dataclass(tp):
        assert set(value) == _keys(tp), f"{where}: missing {sorted(_keys(tp) - set(value))}"
    nested = {"fleet": m.VehicleRow, "world": m.RenderData, "clock": m.ClockState,
              "replay": m.ReplayState, "recording_status": m.RecordingStatus}
    lists = {"regions": m.Region, "objects": m.MapObject, "lines": m.Line,
             "events": m.Event, "fields": FieldInfo}
    for key, v in value.items():
        if key in nested and isinstance(v, dict):
            walk(v, nested[key], f"{where}.{key}")
        elif key in nested and isinstance(v, list):
            for i, row in enumerate(v):
                walk(row, nested[key], f"{where}.{key}[{i}]")
        elif key in lists and isinstance(v, list):
            for i, row in enumerate(v):
                walk(row, lists[key], f"{where}.{key}[{i}]")


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_each_scenario_snapshot_is_the_declared_message(name: str) -> None:
    sim = Simulation(make_scenario(name), seed=3)
    sim.run(2.0)
    msg = sim.snapshot_message()
    wire = sim.snapshot()
    walk(wire, m.Snapshot, name)
    assert wire == m.to_wire(msg)
    back = TypeAdapter(m.Snapshot).validate_python(wire)
    assert m.to_wire(back) == wire  # every value has its declared type


def test_published_snapshots_live_and_replayed_share_one_shape(tmp_path: Path) -> None:
    sim = make_simulation("hvu", seed=1)
    path = tmp_path / "hvu.mcap"
    rec = Recorder.for_simulation(sim, path)
    runner = Runner(sim, paused=True)
    for cmd in (SetNOD(values={"alpha": 0.4}), CutComms(agent=1),
                AddIntruder(x=10.0, y=20.0, name="x1")):
        runner.submit(cmd).result()
        rec.on_command(sim, cmd)
    runner.submit(Step(ticks=30)).result()
    live = runner.latest_snapshot()
    runner.stop()
    rec.close()
    walk(live, m.PublishedSnapshot, "live")
    TypeAdapter(m.PublishedSnapshot).validate_python(live)
    src = ReplaySource(open_log(path))
    src.seek(src.end)
    replayed = src.latest_snapshot()
    walk(replayed, m.PublishedSnapshot, "replay")
    TypeAdapter(m.PublishedSnapshot).validate_python(replayed)
    assert set(live) == set(replayed)
    assert live["fleet"][1]["radio_cut"] and replayed["fleet"][1]["radio_cut"]
    assert [e["command"]["kind"] for e in replayed["events"]] == \
        [e["command"]["kind"] for e in live["events"]]


def test_scenario_info_one_shape_live_and_replayed(tmp_path: Path) -> None:
    sim = make_simulation("demo", seed=2)
    path = tmp_path / "demo.mcap"
    rec = Recorder.for_simulation(sim, path)
    sim.run(1.0)
    rec.close()
    live = Runner(make_simulation("demo", seed=2), paused=True).scenario_info()
    replay = ReplaySource(open_log(path)).scenario_info()
    assert isinstance(live, m.ScenarioInfo) and isinstance(replay, m.ScenarioInfo)
    assert (live.name, live.options, live.vehicles, live.dt) == \
        (replay.name, replay.options, replay.vehicles, replay.dt)
    assert live.fields and not replay.fields and replay.replay and not live.replay
    assert live.bounds == replay.bounds == sim.snapshot()["world"]["bounds"]
    walk(m.to_wire(live), m.ScenarioInfo, "info")


def test_json_safe_cleans_what_json_cannot_hold() -> None:
    import numpy as np

    out = m.json_safe({1: (np.float64(float("nan")), np.arange(2)), "x": [float("inf")]})
    assert out == {"1": [None, [0, 1]], "x": [None]}
