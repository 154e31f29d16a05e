"""BackgroundLoop: calls at its rate, survives a failing call, stops when told."""

from __future__ import annotations

import logging
import threading

import pytest

from console.server.background import BackgroundLoop


def test_calls_repeatedly_and_stops() -> None:
    calls = 0
    third = threading.Event()

    def step() -> None:
        nonlocal calls
        calls += 1
        if calls == 3:
            third.set()

    loop = BackgroundLoop("test-loop", 0.01, step, what="test step")
    loop.start()
    assert third.wait(5.0)
    loop.stop()
    assert calls >= 3
    assert not loop._thread.is_alive()  # type: ignore[union-attr]  # stop() joined it


def test_a_failing_call_is_logged_and_the_loop_goes_on(caplog: pytest.LogCaptureFixture) -> None:
    calls = 0
    second = threading.Event()

    def step() -> None:
        nonlocal calls
        calls += 1
        if calls == 1:
            raise RuntimeError("boom")
        second.set()

    loop = BackgroundLoop("test-loop", 0.01, step, what="test step")
    with caplog.at_level(logging.ERROR, logger="console.server.background"):
        loop.start()
        assert second.wait(5.0)
        loop.stop()
    assert "test step failed" in caplog.text


def test_on_error_gets_the_exception_instead_of_the_log() -> None:
    seen: list[Exception] = []
    got = threading.Event()

    def fail() -> None:
        raise ValueError("bad round")

    def keep(exc: Exception) -> None:
        seen.append(exc)
        got.set()

    loop = BackgroundLoop("test-loop", 0.01, fail, what="x", on_error=keep)
    loop.start()
    assert got.wait(5.0)
    loop.stop()
    assert isinstance(seen[0], ValueError) and str(seen[0]) == "bad round"


def test_bad_period_is_refused_and_start_is_idempotent() -> None:
    with pytest.raises(ValueError, match="period"):
        BackgroundLoop("x", 0.0, lambda: None, what="x")
    loop = BackgroundLoop("x", 10.0, lambda: None, what="x")
    loop.start()
    first = loop._thread
    loop.start()
    assert loop._thread is first
    loop.stop()
