"""viser's message buffer woken from another thread: ``asyncio.Event.set`` off the loop
walks a deque of waiters the loop thread changes ("deque mutated during iteration" in
the thread that assigned a GUI property); :mod:`console.server.viser_events` hands the
wake-up to the loop instead.

The race is made deterministic: a waiter whose ``done()`` adds another waiter stands for
the loop thread starting to wait at the instant ``set`` walks the deque."""

from __future__ import annotations

import asyncio
import collections
import threading
from collections.abc import Iterator
from typing import Any

import pytest
from viser import _messages
from viser.infra._async_message_buffer import AsyncMessageBuffer

from console.server import viser_events


class _JoinsWhileWalked:
    """A waiter in an event's deque: when ``set`` on the test's thread asks whether it is
    done, another waiter joins the deque (once), as the loop thread's ``Event.wait``
    does; asked on the loop's own thread (where nothing else runs), it just answers."""

    def __init__(self, waiters: collections.deque[Any]) -> None:
        self.waiters = waiters
        self.asked_here = self.asked_on_loop = 0
        self.here = threading.current_thread()

    def done(self) -> bool:
        if threading.current_thread() is self.here:
            self.asked_here += 1
            if self.asked_here == 1:
                self.waiters.append(_Done())
        else:
            self.asked_on_loop += 1
        return True  # nothing to resolve


class _Done:
    def done(self) -> bool:
        return True


@pytest.fixture
def loop() -> Iterator[asyncio.AbstractEventLoop]:
    """An event loop running on its own thread (as viser's is), stopped afterwards."""
    lp = asyncio.new_event_loop()
    t = threading.Thread(target=lp.run_forever, daemon=True)
    t.start()
    try:
        yield lp
    finally:
        lp.call_soon_threadsafe(lp.stop)
        t.join(10)
        lp.close()


def _buffer(loop: asyncio.AbstractEventLoop) -> AsyncMessageBuffer:
    """A message buffer made on the loop's thread, as viser makes them."""
    async def make() -> AsyncMessageBuffer:
        return AsyncMessageBuffer(loop, persistent_messages=True)
    return asyncio.run_coroutine_threadsafe(make(), loop).result(10)


def _message() -> Any:
    return _messages.RunJavascriptMessage(source="1")


def test_the_plain_event_raises_when_the_loop_changes_its_waiters_meanwhile() -> None:
    """The mechanism, without the fix: this is the error the capture script printed."""
    event = asyncio.Event()
    waiters: Any = event._waiters
    waiters.append(_JoinsWhileWalked(waiters))
    with pytest.raises(RuntimeError, match="deque mutated during iteration"):
        event.set()


def test_a_push_from_another_thread_leaves_the_waiters_to_the_loop(
        loop: asyncio.AbstractEventLoop) -> None:
    viser_events.install()
    viser_events.install()  # idempotent: wrapped once
    buf = _buffer(loop)
    waiters: Any = buf.message_event._waiters
    racer = _JoinsWhileWalked(waiters)
    waiters.append(racer)
    buf.push(_message())  # unfixed, this raises "deque mutated during iteration"
    woken = asyncio.run_coroutine_threadsafe(buf.message_event.wait(), loop)
    assert woken.result(10) is True  # the set reached the loop
    assert racer.asked_here == 0 and racer.asked_on_loop >= 1  # walked there, not here
    assert buf.message_counter == 1
    assert isinstance(buf.message_event, viser_events.LoopSafeEvent)
    assert buf.message_event.home is loop
    waiters.clear()


def test_a_waiting_sender_is_woken_by_a_push_from_another_thread(
        loop: asyncio.AbstractEventLoop) -> None:
    viser_events.install()
    buf = _buffer(loop)
    started = threading.Event()

    async def sender() -> bool:
        started.set()
        return await buf.message_event.wait()

    woken = asyncio.run_coroutine_threadsafe(sender(), loop)
    assert started.wait(10)
    buf.push(_message())
    assert woken.result(10) is True
    # on the loop's own thread the event is set at once, as asyncio's is
    async def set_here() -> bool:
        buf.message_event.clear()
        buf.message_event.set()
        return buf.message_event.is_set()
    assert asyncio.run_coroutine_threadsafe(set_here(), loop).result(10)


def test_a_set_after_the_loop_closed_is_dropped_not_raised() -> None:
    lp = asyncio.new_event_loop()
    event = viser_events.LoopSafeEvent(lp)
    lp.close()
    event.set()  # nobody can wait on a closed loop: nothing to wake, nothing raised
    assert not event.is_set()


def test_a_viser_without_the_private_buffer_is_left_alone_with_a_warning(
        monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture) -> None:
    import viser.infra._async_message_buffer as amb

    monkeypatch.delattr(amb, "AsyncMessageBuffer")
    with caplog.at_level("WARNING", logger="console.server.viser_events"):
        assert viser_events.install() is False
    assert "left as viser ships it" in caplog.text
