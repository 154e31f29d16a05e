"""Replaying recorded runs: verify, truncation, the viewer's timeline source, export."""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import Writer

from console.cli import main as cli_main
from console.commands import (
    AddIntruder,
    Command,
    CutComms,
    Hold,
    Pause,
    Reset,
    RestoreComms,
    Resume,
    SetComms,
    SetNOD,
    SetScenario,
    Step,
    Warp,
)
from console.runtime import Simulation
from console.scenarios import make_scenario
from console.server.recording.log import open_log
from console.server.recording.recorder import TOPIC_COMMANDS, TOPIC_OPINIONS, Recorder
from console.server.recording.replay import ReplaySource
from console.server.recording.scan import LogError
from console.server.recording.verify import verify_log

SCRIPT: dict[int, list[Command]] = {
    8: [SetNOD({"u": 3.0, "gamma": -0.9}, agents=(0, 2))],
    15: [CutComms(1), SetScenario({"input_gain": 0.6})],
    22: [Hold(3, True), SetComms({"comm_range": 60.0})],
    30: [RestoreComms(1), Hold(3, False)],
}


def record(path: Path, *, ticks: int = 45, script: dict[int, list[Command]] | None = None,
           seed: int = 5) -> Path:
    """A recorded demo run with operator commands applied at set ticks."""
    sim = Simulation(make_scenario("demo", overrides={"boats": 4}), seed=seed)
    rec = Recorder.for_simulation(sim, path)
    script = script or {}
    while sim.tick_count < ticks:
        for cmd in script.get(sim.tick_count, []):
            sim.apply(cmd)
            rec.on_command(sim, cmd)
        sim.tick()
    rec.close()
    return path


def rewrite(src: Path, dst: Path, change: Callable[[str, dict[str, Any]], dict | None]) -> Path:
    """A copy of an MCAP log with each message passed through ``change`` (None drops it)."""
    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        summary = reader.get_summary()
        w = Writer(out)
        w.start(profile="cbpa")
        ids: dict[int, int] = {}
        for ch in summary.channels.values():
            sc = summary.schemas[ch.schema_id]
            sid = w.register_schema(sc.name, sc.encoding, sc.data)
            ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid)
        for _, ch, msg in reader.iter_messages(log_time_order=False):
            doc = change(ch.topic, json.loads(msg.data))
            if doc is not None:
                w.add_message(ids[ch.id], msg.log_time, json.dumps(doc).encode(),
                              msg.publish_time)
        w.finish()
    return dst


@pytest.fixture(scope="module")
def scripted_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record(tmp_path_factory.mktemp("replay") / "scripted.mcap", script=SCRIPT)


def test_verify_passes_on_an_untouched_log(tmp_path: Path) -> None:
    path = record(tmp_path / "plain.mcap", ticks=30)
    result = verify_log(open_log(path))
    assert result.ok, result
    assert result.ticks_compared == 31 and result.max_dz == 0.0 and result.max_du == 0.0
    assert cli_main(["replay", str(path), "--verify", "--quiet"]) == 0


def test_verify_fails_on_tampered_opinions(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    path = record(tmp_path / "plain.mcap", ticks=30)

    def nudge(topic: str, doc: dict[str, Any]) -> dict[str, Any]:
        if topic == TOPIC_OPINIONS and doc["tick"] == 17:
            doc["vehicles"][2]["z"][0] += 1e-7
        return doc

    bad = rewrite(path, tmp_path / "tampered.mcap", nudge)
    result = verify_log(open_log(bad))
    assert not result.ok and result.first_bad_tick == 17
    assert result.max_dz == pytest.approx(1e-7, rel=1e-3)
    capsys.readouterr()
    assert cli_main(["replay", str(bad), "--verify", "--quiet"]) == 1
    out = capsys.readouterr().out
    assert out.startswith("MISMATCH") and "tick 17" in out
    # the same nudge passes a looser tolerance: the comparison is numeric, not textual
    assert verify_log(open_log(bad), tolerance=1e-6).ok


def test_recorded_commands_are_replayed(scripted_log: Path, tmp_path: Path) -> None:
    log = open_log(scripted_log)
    assert [(c["tick"], c["kind"]) for c in log.commands] == [
        (8, "set_nod"), (15, "cut_comms"), (15, "set_scenario"), (22, "hold"),
        (22, "set_comms"), (30, "restore_comms"), (30, "hold")]
    result = verify_log(log)
    assert result.ok, result
    assert result.commands_applied == 7
    # without its commands the re-run diverges: so they were needed and were applied
    stripped = rewrite(scripted_log, tmp_path / "nocmd.mcap",
                       lambda topic, doc: None if topic == TOPIC_COMMANDS else doc)
    plain = verify_log(open_log(stripped))
    assert not plain.ok and plain.first_bad_tick == 9


def test_refused_and_clock_commands_are_not_replayed(tmp_path: Path) -> None:
    sim = Simulation(make_scenario("demo", overrides={"boats": 3}), seed=2)
    rec = Recorder.for_simulation(sim, tmp_path / "r.mcap")
    sim.run(1.0)
    for cmd in (Pause(), Warp(5.0), Resume()):
        sim.apply(cmd)
        rec.on_command(sim, cmd)
    rec.on_command(sim, SetNOD({"d": 99.0}), "refused for the test")  # never applied
    sim.run(2.0)
    rec.close()
    result = verify_log(open_log(tmp_path / "r.mcap"))
    assert result.ok and result.commands_applied == 0


def test_verify_refuses_logs_it_cannot_rerun(tmp_path: Path) -> None:
    path = record(tmp_path / "plain.mcap", ticks=5)

    def mavlink(topic: str, doc: dict[str, Any]) -> dict[str, Any]:
        return {**doc, "backend": "MavlinkBackend"} if topic == "/run/meta" else doc

    r = verify_log(open_log(rewrite(path, tmp_path / "real.mcap", mavlink)))
    assert not r.ok and "simulated" in r.reason

    def before_kernels(topic: str, doc: dict[str, Any]) -> dict[str, Any]:
        if topic != "/run/meta":
            return doc
        return {k: v for k, v in doc.items() if k != "model_version"}

    old = open_log(rewrite(path, tmp_path / "old.mcap", before_kernels))
    r = verify_log(old)
    assert not r.ok and "model version 1" in r.reason and "replays" in r.reason
    assert len(old) == 6  # still readable: the ticks are all there
    with pytest.raises(ValueError, match="tolerance"):
        verify_log(open_log(path), tolerance=-1.0)
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(LogError, match="not an MCAP"):
        open_log(tmp_path / "junk.mcap")
    with pytest.raises(LogError, match="no such"):
        open_log(tmp_path / "missing.mcap")
    assert cli_main(["replay", str(tmp_path / "missing.mcap"), "--verify"]) == 2


@pytest.fixture(scope="module")
def full_bytes(scripted_log: Path) -> bytes:
    return scripted_log.read_bytes()


@settings(max_examples=15, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(frac=st.floats(0.0, 1.0))
def test_any_truncation_reads_a_clean_prefix(full_bytes: bytes, scripted_log: Path,
                                             tmp_path_factory: pytest.TempPathFactory,
                                             frac: float) -> None:
    full = open_log(scripted_log)
    cut = tmp_path_factory.mktemp("cut") / "cut.mcap"
    cut.write_bytes(full_bytes[: max(8, int(frac * len(full_bytes)))])
    try:
        log = open_log(cut)
    except LogError:
        return  # cut before the header's /run/meta: refused clearly
    n = len(log)
    assert log.ticks.tolist() == full.ticks[:n].tolist()
    np.testing.assert_array_equal(log.z, full.z[:n])
    assert log.commands == full.commands[: len(log.commands)]
    if n:
        assert verify_log(log).ok


def test_replay_source_timeline(scripted_log: Path) -> None:
    log = open_log(scripted_log)
    now = [100.0]
    src = ReplaySource(log, speed=2.0, clock=lambda: now[0])
    assert src.position() == 0.0 and not src.playing
    src.play()
    now[0] += 1.0  # 1 s of wall at 2× = 2 s of sim
    snap = src.latest_snapshot()
    assert snap["t"] == pytest.approx(2.0) and snap["tick"] == 20
    assert snap["replay"]["playing"] and snap["replay"]["end"] == pytest.approx(4.5)
    base = log.snapshot_at(2.0)
    assert {k: v for k, v in snap.items() if k in base} == base
    src.pause()
    now[0] += 5.0
    assert src.position() == pytest.approx(2.0)
    src.seek(3.14)
    assert src.latest_snapshot()["tick"] == 31  # the last tick at or before 3.14 s
    src.seek(-5.0)
    assert src.position() == 0.0
    src.set_speed(20.0)
    src.play()
    now[0] += 10.0
    assert src.position() == pytest.approx(4.5) and not src.playing  # stops at the end
    src.play()  # at the end: starts again from the beginning
    assert src.position() == 0.0
    for bad in (0.1, 21.0, float("nan"), True):
        with pytest.raises(ValueError, match="speed"):
            src.set_speed(bad)


def test_replay_source_takes_clock_commands_only(scripted_log: Path) -> None:
    now = [0.0]
    src = ReplaySource(open_log(scripted_log), clock=lambda: now[0])
    assert src.submit(Resume()).result()["kind"] == "resume"
    assert src.playing
    src.submit(Step(3))
    snap = src.latest_snapshot()
    assert not src.playing and snap["tick"] == 3 and snap["clock"]["paused"]
    src.submit(Warp(8.0))
    assert src.speed == 8.0 and src.latest_snapshot()["clock"]["warp"] == 8.0
    src.submit(Warp(50.0))
    assert src.speed == 20.0
    src.submit(Pause())
    with pytest.raises(ValueError, match="read-only"):
        src.submit(SetNOD({"u": 1.0})).result()
    src.seek(2.0)  # the events feed shows the commands recorded so far
    assert [e["command"]["kind"] for e in src.latest_snapshot()["events"]] == [
        "set_nod", "cut_comms", "set_scenario"]
    src.submit(Reset(seed=0))
    assert src.position() == 0.0 and src.latest_snapshot()["events"] == []
    info = src.scenario_info()
    assert info.name == "demo" and info.replay and info.vehicles == \
        ["abe", "ben", "cal", "deb"]
    assert info.options == ["station_a", "station_b"]
    assert info.actions == [] and info.fields == []


def test_snapshot_shows_the_commands_effects(scripted_log: Path) -> None:
    log = open_log(scripted_log)
    before, after = log.snapshot_at(1.5), log.snapshot_at(1.6)  # CutComms(1) after tick 15
    assert not before["fleet"][1]["radio_cut"] and after["fleet"][1]["radio_cut"]
    assert log.snapshot_at(2.3)["fleet"][3]["held"]
    assert log.snapshot_at(3.1)["fleet"][3]["held"] is False


def test_export_csv(scripted_log: Path, tmp_path: Path,
                    capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "csv"
    assert cli_main(["export", str(scripted_log), "--csv", str(out)]) == 0
    log = open_log(scripted_log)
    with open(out / "poses.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(log) * 4
    assert list(rows[0]) == ["t", "tick", "vehicle", "x", "y", "heading", "speed", "battery"]
    r = rows[4 * 20 + 2]  # tick 20, vehicle cal
    assert (r["tick"], r["vehicle"]) == ("20", "cal")
    assert float(r["x"]) == log.x[20, 2] and float(r["battery"]) == log.battery[20, 2]
    with open(out / "opinions.csv", newline="") as f:
        op = list(csv.DictReader(f))
    assert list(op[0])[3:5] == ["z_station_a", "z_station_b"]
    assert float(op[-1]["z_station_b"]) == log.z[-1, 3, 1]
    with open(out / "commands.csv", newline="") as f:
        cmds = list(csv.DictReader(f))
    assert [c["kind"] for c in cmds][:3] == ["set_nod", "cut_comms", "set_scenario"]
    assert json.loads(cmds[0]["command"])["values"] == {"u": 3.0, "gamma": -0.9}
    metrics = json.loads((out / "metrics.json").read_text())
    assert [m["t"] for m in metrics] == [0.0, 1.0, 2.0, 3.0, 4.0]
    meta = json.loads((out / "meta.json").read_text())
    assert meta["seed"] == 5
    for name in ("helm", "comms", "edges"):
        with open(out / f"{name}.csv", newline="") as f:
            assert len(list(csv.reader(f))) > 1
    assert cli_main(["export", str(scripted_log)]) == 2
    assert cli_main(["replay", str(scripted_log), "--info"]) == 0
    assert "operator commands: set_nod ×1" in capsys.readouterr().out


def test_hvu_dropped_intruder_replays_and_moves_smoothly(tmp_path: Path) -> None:
    sim = Simulation(make_scenario("hvu", overrides={"protectors": 3}), seed=4)
    rec = Recorder.for_simulation(sim, tmp_path / "hvu.mcap")
    drop = AddIntruder(x=250.0, y=150.0, heading=225.0, speed=2.0, name="red")
    while sim.tick_count < 25:
        if sim.tick_count == 4:
            sim.apply(drop)
            rec.on_command(sim, drop)
        sim.tick()
    rec.close()
    log = open_log(tmp_path / "hvu.mcap")
    assert [c["kind"] for c in log.commands] == ["add_intruder"]
    result = verify_log(log)
    assert result.ok and result.commands_applied == 1
    # the world is recorded at 1 Hz; in between, objects move linearly by name
    (t0, w0), (t1, w1) = log.world[1], log.world[2]
    a = {o["name"]: o for o in w0["objects"]}["red"]
    b = {o["name"]: o for o in w1["objects"]}["red"]
    assert (t0, t1) == (1.0, 2.0) and a["x"] != b["x"]
    mid = {o["name"]: o for o in log.snapshot_at(1.5)["world"]["objects"]}["red"]
    assert mid["x"] == pytest.approx((a["x"] + b["x"]) / 2)
    assert mid["y"] == pytest.approx((a["y"] + b["y"]) / 2)
    assert log.snapshot_at(1.0)["world"] == w0


def test_replay_parameters_follow_the_recorded_tuning(scripted_log: Path) -> None:
    """The Tune tab of a replay shows the parameters in force at the timeline position:
    the recorded config with the accepted tuning commands up to there applied."""
    src = ReplaySource(open_log(scripted_log))
    dt = src.log.meta["dt"]
    start = src.parameters()
    assert start is not None
    assert start["nod"]["agents"]["abe"]["u"] != 3.0 and start["comms"]["comm_range"] != 60.0
    src.seek(10 * dt)  # after tick 8's SetNOD on agents 0 and 2
    mid = src.parameters()
    assert [mid["nod"]["agents"][n]["u"] for n in src.log.names] == [
        3.0, start["nod"]["fleet"]["u"], 3.0, start["nod"]["fleet"]["u"]]
    assert mid["nod"]["heterogeneous"] == ["gamma", "u"]
    assert src.latest_snapshot()["params_version"] == 1
    src.seek(src.end)  # SetScenario at 15 and SetComms at 22 too
    end = src.parameters()
    assert end["scenario"]["input_gain"] == 0.6 and end["comms"]["comm_range"] == 60.0
    assert src.latest_snapshot()["params_version"] == 3
    src.seek(0.0)  # and back: rebuilt from the config
    assert src.parameters() == start and src.latest_snapshot()["params_version"] == 0


def test_replay_console_timeline_controls(scripted_log: Path) -> None:
    import socket

    import viser

    from console.server.ui.replay import ReplayConsole

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    try:
        src = ReplaySource(open_log(scripted_log))
        console = ReplayConsole(server, src)
        # Read-only: no control that sends a model command is shown, and the Tune tab
        # shows the recorded values greyed out.
        ui = console.ui
        assert not ui.seed.visible and not ui.scenario_dd.visible and ui._model_controls
        assert not any(h.visible for h in ui._model_controls)
        assert ui.target.visible and not ui.scenario_folder.visible
        assert all(s.disabled for s in ui._nod_sliders.values()) and ui.dynamic.disabled
        console.on_scrub(3.0)
        assert src.position() == pytest.approx(3.0) and console.scrub.value == 3.0
        assert "0:03.0" in console.position_html.content
        console.on_step("◀ 1 tick")
        assert src.position() == pytest.approx(2.9)
        console.on_speed("20")
        assert src.speed == 20.0
        console.on_transport("Start")
        assert src.position() == 0.0 and not src.playing
        console.start()
        try:
            console.on_transport("Play")
            deadline = time.monotonic() + 20.0
            while console.scrub.value < 1.0 and time.monotonic() < deadline:
                time.sleep(0.05)  # the follower thread moves the slider as it plays
            assert console.scrub.value >= 1.0
            assert console.ui.frames > 0  # the live console drew the replayed fleet
        finally:
            console.stop()
    finally:
        server.stop()


def test_runner_recordings_verify_across_a_reset(tmp_path: Path) -> None:
    from console.server.runner import Runner, make_simulation, mcap_recorder_factory

    sim = make_simulation("demo", 3, overrides={"boats": 3})
    runner = Runner(sim, paused=True, recorder_factory=mcap_recorder_factory(tmp_path))
    runner.start()
    try:
        runner.submit(Step(12)).result(30)
        runner.submit(SetNOD({"u": 3.0})).result(30)
        with pytest.raises(ValueError):
            runner.submit(CutComms(44)).result(30)
        runner.submit(Step(10)).result(30)
        runner.submit(Reset(seed=8)).result(30)
        runner.submit(CutComms(2)).result(30)
        runner.submit(Step(9)).result(30)
    finally:
        runner.stop()
    logs = sorted((open_log(p) for p in tmp_path.glob("*.mcap")),
                  key=lambda lg: lg.meta["start_utc"])
    assert [lg.meta["seed"] for lg in logs] == [3, 8]
    first, second = logs
    assert first.ticks[-1] == 22 and second.ticks[-1] == 9
    assert [(c["tick"], c["kind"], c["error"] is None) for c in first.commands] == [
        (0, "step", True), (12, "set_nod", True), (12, "cut_comms", False),
        (12, "step", True)]
    assert [(c["tick"], c["kind"]) for c in second.commands] == [
        (0, "reset"), (0, "cut_comms"), (0, "step")]
    for lg in logs:
        result = verify_log(lg)
        assert result.ok, result
    assert verify_log(first).commands_applied == 1
    assert verify_log(second).commands_applied == 1


def test_reading_in_small_blocks_gives_the_same_arrays(scripted_log: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    import console.server.recording.log as replay

    whole = open_log(scripted_log)
    monkeypatch.setattr(replay, "_ROWS_BLOCK", 7)  # 46 ticks → 7 blocks
    blocks = open_log(scripted_log)
    for name in ("ticks", "t", "x", "heading", "battery", "z", "u", "b", "option",
                 "undecided", "held", "radio_cut", "desired_speed", "degree", "connected"):
        np.testing.assert_array_equal(getattr(blocks, name), getattr(whole, name), name)
    assert [e.tolist() for e in blocks.edges] == [e.tolist() for e in whole.edges]
    assert blocks.active == whole.active and blocks.snapshot_at(3.3) == whole.snapshot_at(3.3)


def test_export_parquet_or_a_clear_error(scripted_log: Path, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    code = cli_main(["export", str(scripted_log), "--parquet", str(tmp_path / "pq")])
    try:
        import pyarrow.parquet as pq
    except ImportError:
        assert code == 2 and "needs pyarrow" in capsys.readouterr().err
        return
    assert code == 0
    table = pq.read_table(tmp_path / "pq" / "poses.parquet")
    assert table.num_rows == len(open_log(scripted_log)) * 4
