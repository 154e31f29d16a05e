"""BackgroundLoop: calls at its rate, survives a failing call, stops when told."""

from __future__ import annotations

import logging
import threading

import pytest

from console.server.background import BackgroundLoop


class Steps:
    """A step function that counts its calls, fails on those listed, and sets ``reached``
    at call ``until``."""

    def __init__(self, until: int, fail_on: tuple[int, ...] = ()) -> None:
        self.calls = 0
        self.until, self.fail_on = until, fail_on
        self.reached = threading.Event()

    def __call__(self) -> None:
        self.calls += 1
        if self.calls >= self.until:
            self.reached.set()
        if self.calls in self.fail_on:
            raise RuntimeError(f"boom {self.calls}")


def test_calls_repeatedly_and_stops() -> None:
    step = Steps(until=3)
    loop = BackgroundLoop("test-loop", 0.01, step, what="test step")
    loop.start()
    assert step.reached.wait(5.0)
    loop.stop()
    assert step.calls >= 3
    assert not loop._thread.is_alive()  # type: ignore[union-attr]  # stop() joined it


def test_a_failing_call_is_logged_and_the_loop_goes_on(caplog: pytest.LogCaptureFixture) -> None:
    step = Steps(until=2, fail_on=(1,))
    loop = BackgroundLoop("test-loop", 0.01, step, what="test step")
    with caplog.at_level(logging.ERROR, logger="console.server.background"):
        loop.start()
        assert step.reached.wait(5.0)
        loop.stop()
    assert "test step failed" in caplog.text and "boom 1" in caplog.text


def test_on_error_gets_the_exception_instead_of_the_log(caplog: pytest.LogCaptureFixture
                                                        ) -> None:
    seen: list[Exception] = []
    step = Steps(until=2, fail_on=(1, 2))
    loop = BackgroundLoop("test-loop", 0.01, step, what="test step", on_error=seen.append)
    with caplog.at_level(logging.ERROR, logger="console.server.background"):
        loop.start()
        assert step.reached.wait(5.0)
        loop.stop()
    assert [str(e) for e in seen[:2]] == ["boom 1", "boom 2"]
    assert "test step failed" not in caplog.text


def test_bad_period_is_refused_and_start_is_idempotent() -> None:
    with pytest.raises(ValueError, match="period"):
        BackgroundLoop("x", 0.0, lambda: None, what="x")
    loop = BackgroundLoop("x", 10.0, lambda: None, what="x")
    loop.start()
    first = loop._thread
    loop.start()
    assert loop._thread is first
    loop.stop()
