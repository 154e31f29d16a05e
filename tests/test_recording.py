"""Recording runs to MCAP: round trip, schemas, flushing, crash safety, commands, resets."""

from __future__ import annotations

import errno
import io
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from console.cli import main as cli_main
from console.commands import CutComms, Hold, Pause, SetNOD
from console.runtime import Simulation
from console.scenarios import make_scenario
from console.server.recording.log import open_log
from console.server.recording.recorder import (
    SCHEMAS,
    TICK_TOPICS,
    TOPIC_COMMS,
    TOPIC_META,
    TOPIC_METRICS,
    TOPIC_RESET,
    TOPIC_SCENE,
    TOPIC_WORLD,
    Recorder,
    default_run_path,
    encode,
    heading_quaternion,
    rgba,
)
from console.server.recording.scan import iter_messages


def demo_sim(seed: int = 3, boats: int = 4) -> Simulation:
    return Simulation(make_scenario("demo", overrides={"boats": boats}), seed=seed)


class FakeClock:
    """A wall clock the test moves by hand (s)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_round_trip_matches_the_simulation(tmp_path: Path) -> None:
    sim = demo_sim()
    seen: dict[int, dict[str, Any]] = {0: sim.snapshot()}
    rec = Recorder.for_simulation(sim, tmp_path / "run.mcap")
    sim.observers.append(lambda s: seen.__setitem__(s.tick_count, s.snapshot()))
    for _ in range(25):
        sim.tick()
    sim.apply(SetNOD({"u": 2.5}))
    rec.on_command(sim, SetNOD({"u": 2.5}))
    for _ in range(10):
        sim.tick()
    rec.close()

    log = open_log(tmp_path / "run.mcap")
    assert log.complete
    assert log.meta["scenario"] == "demo" and log.meta["seed"] == 3
    assert log.meta["config"]["boats"] == 4 and log.meta["dt"] == sim.dt
    assert log.names == sim.names and log.options == list(sim.scenario.options)
    assert log.ticks.tolist() == list(range(36))
    for tick in (0, 1, 10, 25, 35):
        got, want = log.snapshot_at(tick * sim.dt), seen[tick]
        assert got["tick"] == tick
        assert got["fleet"] == want["fleet"]  # exact: JSON floats round-trip
        for key in ("edges", "census", "connected", "world", "options", "option_colors"):
            assert got[key] == want[key], key
        if tick % 10 == 0:  # metrics are written at 1 Hz sim time
            assert got["metrics"] == json.loads(json.dumps(want["metrics"]))
    np.testing.assert_array_equal(log.z[-1], sim.Z)
    np.testing.assert_array_equal(log.u[-1], sim.u)
    assert [c["kind"] for c in log.commands] == ["set_nod"]
    assert log.commands[0]["tick"] == 25 and log.commands[0]["error"] is None


def test_channels_have_json_schemas_and_sim_time_stamps(tmp_path: Path) -> None:
    sim = demo_sim()
    with Recorder.for_simulation(sim, tmp_path / "run.mcap"):
        sim.run(2.0)
    with open(tmp_path / "run.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {ch.topic: ch for ch in summary.channels.values()}
        assert set(topics) == set(SCHEMAS)
        for ch in topics.values():
            assert ch.message_encoding == "json"
            schema = summary.schemas[ch.schema_id]
            assert schema.encoding == "jsonschema"
            assert json.loads(schema.data)["type"] == "object"
        counts: dict[str, int] = {}
        for _, ch, msg in reader.iter_messages():
            doc = json.loads(msg.data)
            props = SCHEMAS[ch.topic]["properties"]
            assert set(doc) <= set(props), ch.topic
            if "vehicles" in doc and ch.topic != TOPIC_META:
                item = props["vehicles"]["items"]["properties"]
                assert all(set(v) <= set(item) for v in doc["vehicles"]), ch.topic
            if "t" in doc:  # log time and publish time are sim time in ns
                assert msg.log_time == msg.publish_time == round(doc["t"] * 1e9)
            counts[ch.topic] = counts.get(ch.topic, 0) + 1
    assert all(counts[t] == 21 for t in TICK_TOPICS)  # t = 0 and 20 ticks
    # the comm graph is written when it changes, and at least once a second
    assert 3 <= counts[TOPIC_COMMS] < 21
    assert counts[TOPIC_META] == 1
    assert counts[TOPIC_METRICS] == 3  # t = 0, 1, 2 s
    assert counts[TOPIC_WORLD] == 1  # the demo's stations never change


def test_flushes_by_wall_time_so_a_live_file_is_readable(tmp_path: Path) -> None:
    clock = FakeClock()
    sim = demo_sim()
    path = tmp_path / "live.mcap"
    rec = Recorder.for_simulation(sim, path, chunk_seconds=1.0, clock=clock)
    for _ in range(20):
        sim.tick()
    # wall clock stood still: ticks are buffered in the open chunk, only t = 0 is on disk
    assert open_log(path).ticks.tolist() == [0]
    clock.now = 1.5
    sim.tick()
    live = open_log(path)
    assert not live.complete and live.ticks.tolist() == list(range(22))
    rec.close()
    assert open_log(path).complete


def test_chunks_are_bounded_in_size(tmp_path: Path) -> None:
    sim = demo_sim()
    with Recorder.for_simulation(sim, tmp_path / "run.mcap", chunk_bytes=4096,
                                 clock=FakeClock()):
        sim.run(5.0)
    with open(tmp_path / "run.mcap", "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) > 10
    # a chunk closes as soon as it passes chunk_bytes, so it exceeds it by ≤ one message
    # (the first one also holds the schemas and channels)
    assert max(c.uncompressed_size for c in chunks[1:]) < 4096 + 4096


def test_sigkill_loses_only_the_last_seconds(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    progress = tmp_path / "progress.txt"
    # paced at 5× real time so sim time and wall time are tied; a long run that we kill
    script = textwrap.dedent(f"""
        import time
        from console.runtime import Simulation
        from console.scenarios import make_scenario
        from console.server.recording.recorder import Recorder
        sim = Simulation(make_scenario("demo", overrides={{"boats": 3}}), seed=1)
        Recorder.for_simulation(sim, {str(path)!r}, chunk_seconds=0.5)
        start = time.monotonic()
        with open({str(progress)!r}, "w", buffering=1) as out:
            while True:
                sim.tick()
                out.write(f"{{sim.t}}\\n")
                wait = start + sim.t / 5.0 - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:  # until the run has gone ~12 s of sim time
            lines = progress.read_text().split() if progress.exists() else []
            if lines and float(lines[-1]) >= 12.0:
                break
            assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
            time.sleep(0.1)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    reached = float(progress.read_text().split()[-1])
    assert reached >= 12.0
    log = open_log(path)
    assert not log.complete  # no summary: the writer never finished
    # flushed every 0.5 s of wall time = 2.5 s of sim time; allow 1 s of wall slack
    assert log.duration >= reached - 5 * 1.5
    assert log.ticks.tolist() == list(range(len(log)))  # a clean prefix of the run


def test_commands_from_events_refusals_and_no_duplicates(tmp_path: Path) -> None:
    sim = demo_sim()
    rec = Recorder.for_simulation(sim, tmp_path / "run.mcap")
    sim.tick()
    sim.apply(Hold(1, True))  # not reported by hand: picked up from sim.events
    sim.tick()
    sim.apply(CutComms(0))
    rec.on_command(sim, CutComms(0))  # reported as well: recorded once
    with pytest.raises(ValueError):
        sim.apply(CutComms(17))
    rec.on_command(sim, CutComms(17), ValueError("unknown vehicle 17"))
    sim.apply(Pause())
    rec.on_command(sim, Pause())
    sim.tick()
    sim.tick()
    rec.on_tick(sim)  # a second call for the same tick (runner hook + observer) is ignored
    sim.apply(SetNOD({"d": 1.5}))  # applied after the last tick: written at close
    rec.close()
    log = open_log(tmp_path / "run.mcap")
    got = [(c["tick"], c["kind"], c["error"], c["clock"]) for c in log.commands]
    assert got == [(1, "hold", None, False), (2, "cut_comms", None, False),
                   (2, "cut_comms", "unknown vehicle 17", False), (2, "pause", None, True),
                   (4, "set_nod", None, False)]
    assert log.ticks.tolist() == [0, 1, 2, 3, 4]
    # a command at tick k shows in the state recorded after tick k + 1
    assert not log.held[1, 1] and log.held[2, 1]
    assert not log.radio_cut[2, 0] and log.radio_cut[3, 0]


def test_reset_starts_a_new_file(tmp_path: Path) -> None:
    sim = demo_sim(seed=1)
    rec = Recorder.for_simulation(sim, tmp_path / "run.mcap")
    for _ in range(5):
        sim.tick()
    sim.reset(7)
    for _ in range(3):
        sim.tick()
    rec.close()
    assert rec.files == [tmp_path / "run.mcap", tmp_path / "run-r1.mcap"]
    first, second = open_log(rec.files[0]), open_log(rec.files[1])
    assert first.complete and first.ticks.tolist() == list(range(6))
    resets = [m.data for m in iter_messages(rec.files[0], TOPIC_RESET)]
    assert resets == [{"tick": 5, "t": 0.5, "next_file": str(rec.files[1])}]
    assert second.meta["seed"] == 7 and second.meta["run_index"] == 1
    assert second.ticks.tolist() == [1, 2, 3]
    np.testing.assert_array_equal(second.z[-1], sim.Z)


def test_refused_options_and_json_edge_cases(tmp_path: Path) -> None:
    sim = demo_sim()
    for kw in ({"chunk_seconds": 0.0}, {"chunk_seconds": math.nan}, {"chunk_bytes": 10},
               {"world_period": -1.0}, {"metrics_period": math.inf}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            Recorder.for_simulation(sim, tmp_path / "x.mcap", attach=False, **kw)
    with pytest.raises(ValueError, match="folder"):
        Recorder.for_simulation(sim, tmp_path)
    assert json.loads(encode({"a": math.nan, "b": [1.0, math.inf], "c": np.float64(2.0)})) \
        == {"a": None, "b": [1.0, None], "c": 2.0}
    assert json.loads(encode({"z": [0.1 + 0.2]}))["z"][0] == 0.1 + 0.2


def test_default_path_and_cli_run_records(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    p = default_run_path("demo", 4)
    assert p.parent == Path("runs") and p.name.startswith("demo-seed4-")
    assert p.suffix == ".mcap" and ":" not in p.name
    monkeypatch.chdir(tmp_path)
    assert cli_main(["run", "demo", "--duration", "1", "--quiet", "--set", "boats=2"]) == 0
    files = list((tmp_path / "runs").glob("demo-seed0-*.mcap"))
    assert len(files) == 1 and open_log(files[0]).duration == pytest.approx(1.0)
    out = tmp_path / "sub" / "named.mcap"
    assert cli_main(["run", "demo", "--duration", "0.5", "--quiet", "--set", "boats=2",
                     "--out", str(out)]) == 0
    assert len(open_log(out)) == 6
    assert cli_main(["run", "demo", "--duration", "0.5", "--quiet", "--no-record",
                     "--seed", "9"]) == 0
    assert not list((tmp_path / "runs").glob("demo-seed9-*"))
    assert f"recorded {out}" in capsys.readouterr().out
    assert os.path.getsize(out) > 0


def test_foxglove_scene_shows_boats_links_and_world(tmp_path: Path) -> None:
    sim = demo_sim()
    with Recorder.for_simulation(sim, tmp_path / "run.mcap"):
        sim.run(1.2)
    msgs = list(iter_messages(tmp_path / "run.mcap", TOPIC_SCENE))
    assert [m.log_time for m in msgs] == [0, 500_000_000, 1_000_000_000]  # 2 Hz sim time
    last = {e["id"]: e for e in msgs[-1].data["entities"]}
    fleet = last["fleet"]
    assert fleet["frame_id"] == "map" and fleet["timestamp"] == {"sec": 1, "nsec": 0}
    assert [t["text"] for t in fleet["texts"]] == sim.names
    log = open_log(tmp_path / "run.mcap")
    k = log.index_at(1.0)
    for i, arrow in enumerate(fleet["arrows"]):
        assert arrow["pose"]["position"]["x"] == log.x[k, i]
        q = arrow["pose"]["orientation"]  # ENU yaw = 90° − nautical heading
        yaw = math.degrees(2 * math.atan2(q["z"], q["w"]))
        diff = (90.0 - yaw - log.heading[k, i] + 180.0) % 360.0 - 180.0
        assert abs(diff) < 1e-9
    links = last["comms"]["lines"]
    assert links and len(links[0]["points"]) == 2 * len(log.edges[k])
    # the (static) world is sent once, with the first scene
    world = {e["id"]: e for e in msgs[0].data["entities"]}["world"]
    assert len(world["lines"]) == 2 and world["lines"][0]["type"] == 1
    assert all("world" not in {e["id"] for e in m.data["entities"]} for m in msgs[1:])
    assert heading_quaternion(90.0) == {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    assert rgba("#ff8000") == {"r": 1.0, "g": 128 / 255, "b": 0.0, "a": 1.0}
    assert rgba("teal")["r"] == 0.6


def test_a_command_is_on_disk_at_once_even_with_the_clock_paused(tmp_path: Path) -> None:
    clock = FakeClock()  # wall time stands still: only the command can cause the flush
    sim = demo_sim()
    path = tmp_path / "paused.mcap"
    rec = Recorder.for_simulation(sim, path, clock=clock)
    sim.tick()
    sim.apply(Pause())
    rec.on_command(sim, Pause())
    rec.on_command(sim, CutComms(9), "unknown vehicle 9")
    live = open_log(path)
    assert [c["kind"] for c in live.commands] == ["pause", "cut_comms"]
    assert live.ticks.tolist() == [0, 1]
    rec.close()


class FullDisk(io.RawIOBase):
    """A file that takes ``room`` bytes and then fails as a full disk would (ENOSPC)."""

    def __init__(self, path: Path, room: int) -> None:
        self.file = open(path, "wb")  # noqa: SIM115 - closed in close()
        self.room = room

    def writable(self) -> bool:
        return True

    def tell(self) -> int:
        return self.file.tell()

    def write(self, b: Any) -> int:
        data = bytes(b)
        if len(data) > self.room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= len(data)
        return self.file.write(data)

    def flush(self) -> None:
        self.file.flush()

    def close(self) -> None:
        self.file.close()
        super().close()


def test_a_failed_write_is_an_error_state_not_an_exception(tmp_path: Path) -> None:
    sim = demo_sim()
    path = tmp_path / "full.mcap"
    alerts: list[str] = []
    clock = FakeClock()
    rec = Recorder(FullDisk(path, 40_000), path=path, clock=clock,
                   on_error=lambda r, msg: alerts.append(msg))
    rec.start(sim)
    sim.observers.append(rec.on_tick)
    assert rec.status()["recording"] and rec.error is None
    for _ in range(400):  # before: OSError raised out of sim.tick()
        sim.tick()
        clock.now += 0.05  # a flush every 20 ticks
    assert rec.failed and rec.closed
    assert rec.error is not None and "No space left on device" in rec.error
    assert rec.error.startswith(f"recording to {path} failed at t = ")
    assert alerts == [rec.error]  # told once
    st = rec.status()
    assert st["recording"] is False and st["error"] == rec.error and st["files"] == [str(path)]
    assert 0.0 < st["error_t"] < sim.t
    written = rec.bytes_written
    sim.tick()  # the run goes on, unrecorded
    rec.on_command(sim, Pause())
    rec.close()  # neither raises
    assert rec.bytes_written == written and rec.on_tick not in sim.observers
    log = open_log(path)  # what was flushed before the failure reads back
    assert 0 < log.duration < st["error_t"] + 1e-9
    assert log.ticks.tolist() == list(range(len(log)))


def test_exclusive_recordings_never_overwrite_each_other(tmp_path: Path) -> None:
    path = tmp_path / "same-name.mcap"
    recs = []
    for seed in range(3):
        sim = demo_sim(seed=seed, boats=2)
        rec = Recorder.for_simulation(sim, path, exclusive=True)
        sim.tick()
        recs.append(rec)
    for rec in recs:
        rec.close()
    assert [r.path.name for r in recs] == ["same-name.mcap", "same-name-2.mcap",
                                           "same-name-3.mcap"]
    assert [open_log(r.path).meta["seed"] for r in recs] == [0, 1, 2]
    # a reset rotates to -r1; taken already, it becomes -r1-2
    (tmp_path / "solo-r1.mcap").write_bytes(b"keep me")
    sim = demo_sim(seed=6, boats=2)
    rec = Recorder.for_simulation(sim, tmp_path / "solo.mcap", exclusive=True)
    sim.tick()
    sim.reset(7)
    sim.tick()
    rec.close()
    assert [f.name for f in rec.files] == ["solo.mcap", "solo-r1-2.mcap"]
    assert (tmp_path / "solo-r1.mcap").read_bytes() == b"keep me"
    assert open_log(rec.files[-1]).meta["seed"] == 7


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs RLIMIT_FSIZE (POSIX)")
def test_cli_run_stops_with_an_error_when_recording_fails(tmp_path: Path) -> None:
    import resource

    def small_files() -> None:  # writes past 12 kB fail with EFBIG (Python ignores SIGXFSZ)
        resource.setrlimit(resource.RLIMIT_FSIZE, (12_000, 12_000))

    out = tmp_path / "big.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "console", "run", "demo", "--duration", "600", "--set",
         "boats=2", "--out", str(out), "--quiet"],
        preexec_fn=small_files, capture_output=True, text=True, timeout=120)
    # before: exit 0 and "recorded big.mcap", for a file that stopped at 12 kB
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1
    assert proc.stderr.startswith(f"cbpa run: error: recording to {out} failed at t = ")
    assert "File too large" in proc.stderr and "the run was stopped" in proc.stderr
    assert "recorded" not in proc.stdout
    t_failed = float(proc.stderr.split("failed at t = ")[1].split(" s")[0])
    assert t_failed < 600.0  # stopped at once, not run to the end unrecorded
    assert open_log(out).duration <= t_failed  # what was flushed before is readable


def test_a_reset_whose_next_file_cannot_be_made_names_that_file(tmp_path: Path) -> None:
    folder = tmp_path / "gone"
    sim = demo_sim(boats=2)

    def bad_callback(rec: Recorder, msg: str) -> None:
        raise RuntimeError("the alert hook itself is broken")

    rec = Recorder.for_simulation(sim, folder / "run.mcap", on_error=bad_callback)
    sim.tick()
    (folder / "run.mcap").unlink()  # the open file lives on; its folder goes
    folder.rmdir()
    sim.reset(3)
    sim.tick()  # before: FileNotFoundError out of sim.tick()
    sim.tick()
    assert rec.error is not None
    assert rec.error.startswith(f"recording to {folder / 'run-r1.mcap'} failed at t = ")
    assert "No such file or directory" in rec.error
    rec.close()


def test_cli_run_reports_a_recording_that_fails_at_the_last_write(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    from mcap.writer import Writer

    def no_room(self: Any) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(Writer, "finish", no_room)  # the summary cannot be written
    out = tmp_path / "end.mcap"
    assert cli_main(["run", "demo", "--duration", "0.5", "--set", "boats=2", "--quiet",
                     "--out", str(out)]) == 2  # before: OSError traceback out of close()
    err = capsys.readouterr().err
    assert err.startswith(f"cbpa run: error: recording to {out} failed at t = 0.5 s: "
                          "No space left on device")
    assert "the run finished, unrecorded at the end" in err and err.count("\n") == 1


def test_unchanged_metric_lists_are_named_not_rewritten_and_read_back_whole(
        tmp_path: Path) -> None:
    """HVU's growing lists (decided intrusions, battery variance) are written when they
    change only; the reader carries them forward so every second's metrics are whole."""
    hvu = make_scenario("hvu", overrides={"first_intrusion": 20.0, "intrusion_interval": 60.0})
    sim = Simulation(hvu, seed=2)
    want: dict[float, dict[str, Any]] = {}
    rec = Recorder.for_simulation(sim, tmp_path / "run.mcap")
    per_s = round(1.0 / sim.dt)
    for k in range(1, 200 * per_s + 1):
        sim.tick()
        if k % per_s == 0:
            want[round(sim.t, 6)] = json.loads(json.dumps(sim.scenario.metrics(sim)))
    rec.close()
    assert want[max(want)]["intrusions"], "the run must decide an intrusion to test this"

    raw = [json.loads(m.data) for _, ch, m in make_reader(
        (tmp_path / "run.mcap").open("rb")).iter_messages() if ch.topic == TOPIC_METRICS]
    carried = [d for d in raw if "intrusions" in d["unchanged"]]
    assert len(carried) > len(raw) // 2  # most seconds decide nothing new
    assert all("intrusions" not in d["metrics"] for d in carried)

    log = open_log(tmp_path / "run.mcap")
    for t in (60.0, 150.0, 199.0, 200.0):
        assert log.snapshot_at(t)["metrics"] == want[t], t


def test_a_metric_changed_in_place_is_written_again() -> None:
    from console.server.recording.recorder import split_unchanged
    shared = [1, 2]
    first, _ = split_unchanged({"a": shared, "b": [3], "n": 1}, {})
    assert first == {"a": [1, 2], "b": [3], "n": 1}
    shared.append(5)  # the same list object, grown: equal to itself, so must be written
    changed, unchanged = split_unchanged({"a": shared, "b": [3], "n": 1},
                                         {"a": shared, "b": [3], "n": 1})
    assert changed == {"a": [1, 2, 5], "n": 1} and unchanged == ["b"]
