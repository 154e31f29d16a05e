"""A fix for viser 1.1's message wake-up from other threads ("deque mutated during
iteration").

viser's :class:`~viser.infra._async_message_buffer.AsyncMessageBuffer` wakes the
websocket senders with an :class:`asyncio.Event`. Its ``push`` sets that event directly
on the calling thread — the console's render thread, the capture script, any thread
that assigns a GUI or scene property — as well as through the event loop. But
``asyncio.Event.set`` is not thread-safe: it walks the event's deque of waiters, which
the loop thread changes whenever a sender starts or stops waiting. When the two meet,
``set`` raises ``RuntimeError: deque mutated during iteration`` into the thread that
assigned the property, in the middle of its work (a render frame cut short, a
``view.select`` in a script that fails).

:func:`install` makes every message buffer made after it use :class:`LoopSafeEvent`,
whose ``set`` from another thread hands the wake-up to the event's loop
(``call_soon_threadsafe``) instead of touching the waiters. viser already schedules the
same wake-up on the loop after every push (or at the end of an ``atomic()`` block), so
no message waits longer; nothing in viser reads the event synchronously. Call it before
a ``viser.ViserServer`` is made (the server makes its buffers on its loop thread as it
starts, and one per browser as it connects); it is idempotent.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
from typing import Any

_INSTALLED = "_cbpa_loop_safe_events"
_log = logging.getLogger(__name__)


class LoopSafeEvent(asyncio.Event):
    """An :class:`asyncio.Event` of ``loop`` that any thread may ``set``: on the loop's own
    thread it is set at once, from another thread the set is scheduled on the loop.

    Args:
        loop: the event loop whose coroutines wait on the event.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        super().__init__()
        self.home = loop

    def set(self) -> None:
        """Set the event (now on its loop's thread; soon, on that loop, from any other)."""
        try:
            here: asyncio.AbstractEventLoop | None = asyncio.get_running_loop()
        except RuntimeError:  # no loop runs on this thread
            here = None
        if here is self.home:
            super().set()
            return
        with contextlib.suppress(RuntimeError):  # the loop is closed: nobody waits
            self.home.call_soon_threadsafe(super().set)


def install() -> bool:
    """Give every viser message buffer made from now on a :class:`LoopSafeEvent` to wake
    its senders (idempotent).

    The buffer is viser's private class, so a viser that has moved or renamed it is left
    as it is, with a warning in the log, rather than stopping the console.

    Returns:
        True when the buffers get the loop-safe event.
    """
    try:
        from viser.infra import _async_message_buffer as amb

        cls: Any = amb.AsyncMessageBuffer
    except (ImportError, AttributeError):
        _log.warning("viser %s has no infra._async_message_buffer.AsyncMessageBuffer: its "
                     "cross-thread wake-up is left as viser ships it", _viser_version())
        return False
    if getattr(cls, _INSTALLED, False):
        return True
    original = cls.__init__

    @functools.wraps(original)
    def init(self: Any, *args: Any, **kwargs: Any) -> None:
        original(self, *args, **kwargs)
        event, loop = getattr(self, "message_event", None), getattr(self, "event_loop", None)
        if type(event) is asyncio.Event and loop is not None:
            self.message_event = LoopSafeEvent(loop)

    cls.__init__ = init
    setattr(cls, _INSTALLED, True)
    return True


def _viser_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("viser")
    except PackageNotFoundError:
        return "(unknown version)"


__all__ = ["LoopSafeEvent", "install"]
