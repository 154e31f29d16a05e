"""``cbpa serve``'s recording: ``--out`` checked at start, one file per run, failures
surfaced. The servers are not started: ``console.server.app.serve`` is replaced by a
stand-in that drives the runner it is given."""

from __future__ import annotations

from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest

import console.server.app as app
import console.server.runner as runner_mod
from console.cli import main
from console.commands import Reset
from console.server.recording.log import open_log


def fake_serve(monkeypatch: pytest.MonkeyPatch,
               body: Callable[[Any], None] | None = None) -> list[Any]:
    """Replace the servers by ``body(runner)``; the runners served are returned."""
    served: list[Any] = []

    def serve(runner: Any, **kw: Any) -> None:
        served.append(runner)
        try:
            if body is not None:
                body(runner)
        finally:
            runner.stop()

    monkeypatch.setattr(app, "serve", serve)
    return served


def test_out_that_is_a_file_is_refused_before_serving(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    served = fake_serve(monkeypatch)
    a_file = tmp_path / "run.mcap"
    a_file.write_bytes(b"")
    # before: a traceback in the log, and the console served unrecorded
    assert main(["serve", "--scenario", "demo", "--out", str(a_file)]) == 2
    err = capsys.readouterr().err
    assert err == (f"cbpa serve: error: --out {a_file} is a file; cbpa serve records each "
                   "run to a file of its own, so give a folder\n")
    assert main(["serve", "--scenario", "demo", "--out", str(tmp_path / "new.mcap")]) == 2
    assert "looks like a file name" in capsys.readouterr().err
    assert not (tmp_path / "new.mcap").exists()
    blocked = tmp_path / "blocked"
    blocked.write_text("")
    assert main(["serve", "--scenario", "demo", "--out", str(blocked / "runs")]) == 2
    assert "cannot write there" in capsys.readouterr().err
    assert served == []


def test_every_run_gets_its_own_file_even_within_one_millisecond(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    frozen = datetime(2026, 1, 2, 3, 4, 5, 678000, tzinfo=UTC)

    class Frozen(datetime):
        @classmethod
        def now(cls, tz: Any = None) -> datetime:  # type: ignore[override]
            return frozen

    monkeypatch.setattr(runner_mod, "datetime", Frozen)  # every reset in the same ms

    def body(runner: Any) -> None:
        for k in range(1, 21):  # the same seed each time: the same file name
            for _ in range(k):
                runner.sim.tick()
            runner.submit(Reset(seed=0)).result(timeout=10)
        runner.sim.tick()

    served = fake_serve(monkeypatch, body)
    out = tmp_path / "runs"
    assert main(["serve", "--scenario", "demo", "--set", "boats=2", "--out", str(out)]) == 0
    assert len(served) == 1
    files = sorted(out.glob("*.mcap"))
    assert len(files) == 21  # before: 1, each reset overwrote the last run's file
    lengths = []
    for f in files:
        log = open_log(f)
        assert log.complete and log.ticks[0] == 0
        lengths.append(len(log))
    # run k ticked k times (t = 0 is recorded too), the last run once: nothing lost
    assert sorted(lengths) == sorted([k + 1 for k in range(1, 21)] + [2])


def test_a_recording_that_cannot_start_is_an_error_state(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "runs"
    seen: dict[str, Any] = {}

    def body(runner: Any) -> None:
        assert runner.recorder.error is None and runner.recorder.status()["recording"]
        for f in out.iterdir():  # the folder goes away under the running console
            f.unlink()
        out.rmdir()
        out.write_text("now a file")
        runner.submit(Reset(seed=4)).result(timeout=10)
        seen["status"] = runner.recorder.status()
        seen["failed"] = runner.recorder.failed
        runner.sim.tick()  # the run goes on, unrecorded, without raising

    fake_serve(monkeypatch, body)
    assert main(["serve", "--scenario", "demo", "--set", "boats=2", "--out", str(out)]) == 0
    st = seen["status"]
    # before: the factory's exception was only logged, and runner.recorder was None
    assert seen["failed"] and st["recording"] is False
    assert st["error"].startswith("recording to ") and "could not start" in st["error"]
    err = capsys.readouterr().err
    assert f"cbpa serve: error: {st['error']}" in err


@pytest.mark.slow
def test_serve_stops_on_sigint_even_when_started_with_sigint_ignored(tmp_path: Path) -> None:
    """A shell's background job inherits SIGINT ignored; ``cbpa serve`` must still stop
    on it, close its recording and exit 0 (a soak's server ran on and was killed)."""
    import os
    import signal
    import socket
    import subprocess
    import sys
    import time

    def free_port() -> int:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return int(s.getsockname()[1])

    out = tmp_path / "runs"
    banner = tmp_path / "serve.log"
    with banner.open("w") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "console", "serve", "--scenario", "demo", "--port",
             str(free_port()), "--api-port", str(free_port()), "--out", str(out)],
            stdout=fh, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"},
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        deadline = time.monotonic() + 120.0
        while "Ctrl-C to stop." not in banner.read_text():
            assert proc.poll() is None, banner.read_text()
            assert time.monotonic() < deadline, "cbpa serve did not start in 120 s"
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60.0) == 0, banner.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "stopping…" in banner.read_text()
    (log_file,) = out.glob("*.mcap")
    assert open_log(log_file).complete


def test_alert_thresholds_from_the_command_line(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    served = fake_serve(monkeypatch)
    assert main(["serve", "--scenario", "demo", "--no-record", "--alert-battery", "35",
                 "--alert-undecided", "12"]) == 0
    config = served[0].alerts.config
    assert (config.battery_low_pct, config.battery_clear_pct, config.undecided_after_s) == (
        35.0, 37.0, 12.0)
    assert main(["serve", "--scenario", "demo", "--no-record", "--alert-battery",
                 "150"]) == 2
    assert "battery_low_pct must be within 0..100 %" in capsys.readouterr().err
