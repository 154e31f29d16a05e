"""Bounded everything on the runner side (issue 16, defects 4 and 6).

A long step is sliced so other commands interleave; a command answered 503 was never
applied and never will be; health reports a stalled clock; intruders and resets are
capped.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest
from conftest import make_action_sim
from fastapi.testclient import TestClient

from console.commands import AddIntruder, CommandError, Hold, Pause, Reset, SetNOD, Step
from console.server.api import create_app
from console.server.api import routes as api_routes
from console.server.runner import (
    MAX_INTRUDERS,
    MAX_QUEUED,
    MAX_RESETS_PER_MINUTE,
    BusyError,
    Runner,
)


def _slow(runner: Runner, s: float = 0.002) -> Runner:
    """Make each tick take at least ``s`` seconds of wall time (a heavy scenario)."""
    runner.on_tick.append(lambda sim: time.sleep(s))
    return runner


def test_a_long_step_lets_other_commands_through(runner: Runner) -> None:
    _slow(runner)
    step = runner.submit(Step(ticks=10_000))  # ≥ 20 s of ticks
    t0 = time.monotonic()
    runner.submit(Hold(agent=0)).result(timeout=10)
    assert time.monotonic() - t0 < 10
    assert bool(runner.sim.held[0]) and not step.done()
    assert runner.step_progress() is not None
    runner.wait_for(lambda s: s["tick"] > 0, timeout=10)  # the snapshot moves meanwhile
    runner.submit(Pause()).result(timeout=10)  # a clock command ends the step
    res = step.result(timeout=10)
    assert 0 < res["tick"] < 10_000 and res["kind"] == "step"
    tick = runner.sim.tick_count
    time.sleep(0.3)
    assert runner.sim.tick_count == tick and runner.step_progress() is None


def test_a_step_still_under_way_is_answered_202(runner: Runner,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(api_routes, "COMMAND_TIMEOUT_S", 3.0)  # the step takes ≥ 20 s
    _slow(runner)
    with TestClient(create_app(runner)) as c:
        r = c.post("/api/clock/step", json={"ticks": 10_000})
        assert r.status_code == 202, r.text
        body = r.json()
        assert body["done"] is False and "pause" in body["detail"]
        r = c.post("/api/hold", json={"agent": "abe"})
        assert r.status_code == 200, r.text
        assert c.post("/api/clock/pause").status_code == 200
        assert runner.sim.tick_count < 10_000 and runner.step_progress() is None


@pytest.fixture
def blocked(runner: Runner) -> Iterator[threading.Event]:
    """The clock thread held by a query until the event is set."""
    gate = threading.Event()
    held = runner.call(lambda sim: gate.wait(30))
    try:
        yield gate
    finally:
        gate.set()
        held.result(timeout=30)


def test_a_503_means_the_command_was_not_and_will_not_be_applied(
        runner: Runner, blocked: threading.Event, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(api_routes, "COMMAND_TIMEOUT_S", 0.3)
    with TestClient(create_app(runner)) as c:
        r = c.post("/api/hold", json={"agent": "abe"})
        assert r.status_code == 503, r.text
        assert "not" in r.json()["detail"]
        r = c.post("/api/vehicles/ben/comms/cut")
        assert r.status_code == 503
        blocked.set()
        runner.call(lambda sim: None).result(timeout=30)  # the queue has been drained
        time.sleep(0.2)
        assert not runner.sim.held.any() and not runner.sim.radio_cut.any()
        assert [e["command"]["kind"] for e in runner.sim.events] == []
        monkeypatch.setattr(api_routes, "COMMAND_TIMEOUT_S", 30.0)
    with TestClient(create_app(runner)) as c:
        assert c.post("/api/hold", json={"agent": "abe"}).status_code == 200  # and now it is


def test_health_reports_a_stalled_clock() -> None:
    runner = Runner(make_action_sim(), stall_after_s=1.0).start()  # running
    try:
        with TestClient(create_app(runner)) as c:
            runner.wait_for(lambda s: s["tick"] > 2, timeout=20)
            deadline = time.monotonic() + 20
            while (h := c.get("/api/health").json())["status"] != "ok":
                assert time.monotonic() < deadline, h
                time.sleep(0.1)
            gate = threading.Event()
            held = runner.call(lambda sim: gate.wait(30))
            deadline = time.monotonic() + 20
            while (h := c.get("/api/health").json())["status"] != "stalled":
                assert time.monotonic() < deadline, h
                time.sleep(0.1)
            assert h["stalled_s"] >= 1.0 and "busy" in h["error"]
            gate.set()
            held.result(timeout=30)
            deadline = time.monotonic() + 20
            while (h := c.get("/api/health").json())["status"] != "ok":
                assert time.monotonic() < deadline, h
                time.sleep(0.1)
            # A tick loop that runs but never ticks (every tick hangs) is a stall too.
            runner.on_tick.append(lambda sim: gate.clear() or gate.wait(2.0))
            deadline = time.monotonic() + 20
            while c.get("/api/health").json()["status"] != "stalled":
                assert time.monotonic() < deadline
                time.sleep(0.1)
            runner.on_tick.clear()
            gate.set()
    finally:
        runner.stop()


def test_intruders_are_capped(runner: Runner) -> None:
    with TestClient(create_app(runner)) as c:
        for i in range(MAX_INTRUDERS):
            r = c.post("/api/intruders", json={"x": float(i), "y": 0.0})
            assert r.status_code == 200, (i, r.text)
        r = c.post("/api/intruders", json={"x": 0.0, "y": 1.0})
        assert r.status_code == 422 and "at most" in r.json()["detail"]
        r = c.post("/api/commands", json={"kind": "add_intruder", "x": 0, "y": 1})
        assert r.status_code == 422
    assert len(runner.sim.scenario.intruders) == MAX_INTRUDERS
    with pytest.raises(Exception, match="at most"):
        runner.submit(AddIntruder(x=1.0, y=1.0)).result(10)  # the UI's path too
    small = Runner(make_action_sim(), paused=True, max_intruders=2).start()
    try:
        small.submit(AddIntruder()).result(10)
        small.submit(AddIntruder()).result(10)
        with pytest.raises(Exception, match="at most 2"):
            small.submit(AddIntruder()).result(10)
        small.submit(Reset(seed=1)).result(10)  # a new run starts with none out
        small.submit(AddIntruder()).result(10)
    finally:
        small.stop()


def test_resets_per_minute_are_limited(runner: Runner) -> None:
    with TestClient(create_app(runner)) as c:
        for i in range(MAX_RESETS_PER_MINUTE):
            r = c.post("/api/clock/reset", json={"seed": i})
            assert r.status_code == 200, (i, r.text)
        run = runner.run_id
        r = c.post("/api/clock/reset", json={"seed": 99})
        assert r.status_code == 429, r.text
        assert int(r.headers["retry-after"]) >= 1 and "minute" in r.json()["detail"]
        r = c.post("/api/commands", json={"kind": "reset", "seed": 99})
        assert r.status_code == 429
        assert runner.run_id == run and runner.sim.seed == MAX_RESETS_PER_MINUTE - 1


def test_a_stream_of_commands_neither_starves_the_clock_nor_grows_the_queue() -> None:
    """A script sending commands as fast as it can: the clock keeps ticking at its pace,
    the queue stays bounded, and what could not be queued is refused (not dropped)."""
    runner = Runner(make_action_sim(), warp=5.0).start()  # running, 50 ticks/s
    stop = threading.Event()
    refused: list[Exception] = []
    longest = 0

    def flood() -> None:
        nonlocal longest
        k = 0
        while not stop.is_set():
            k += 1
            fut = runner.submit(SetNOD(values={"u": 1.0 + (k % 100) / 100}))
            if fut.done() and isinstance(fut.exception(), BusyError):
                refused.append(fut.exception())
            longest = max(longest, runner._queue.qsize())

    try:
        runner.wait_for(lambda s: s["tick"] > 0, timeout=20)
        t0, tick0 = time.monotonic(), runner.sim.tick_count
        threads = [threading.Thread(target=flood, daemon=True) for _ in range(2)]
        for th in threads:
            th.start()
        time.sleep(3.0)
        stop.set()
        for th in threads:
            th.join(10)
        ticks = runner.sim.tick_count - tick0
        expected = (time.monotonic() - t0) * 5.0 / runner.sim.dt
        assert ticks > 0.3 * expected, (ticks, expected)
        assert longest <= MAX_QUEUED
        assert all(isinstance(e, CommandError) for e in refused)
    finally:
        stop.set()
        runner.stop()
