"""A background loop: one daemon thread calling a function at a steady rate until stopped.

The console's render thread, the replay's timeline follower and a MAVLink vehicle's
target sender are all this: call ``step`` every ``period`` seconds, survive an exception
in it, stop when told.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

log = logging.getLogger(__name__)


class BackgroundLoop:
    """Calls ``step()`` every ``period`` seconds on a daemon thread named ``name``.

    The rate is steady (a slow call shortens the next wait; a call later than a whole
    period starts the schedule afresh instead of catching up in a burst). An exception
    in ``step`` is logged with ``what`` (or handed to ``on_error``) and the loop goes on.

    Example::

        loop = BackgroundLoop("cbpa-ui", 1.0 / 10.0, render, what="console render")
        loop.start()
        ...
        loop.stop()

    Args:
        name: the thread's name.
        period: time between the starts of two calls (s, > 0).
        step: what to call.
        what: how the log names a failed call ("console render" → "console render failed").
        on_error: called with the exception instead of logging it.
    """

    def __init__(self, name: str, period: float, step: Callable[[], None], *,
                 what: str, on_error: Callable[[Exception], None] | None = None) -> None:
        if not period > 0:
            raise ValueError(f"period must be > 0 s, got {period!r}")
        self.name = name
        self.period = float(period)
        self.step = step
        self.what = what
        self.on_error = on_error
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Start the thread (idempotent; the first call comes one period from now)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
            self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the loop and wait up to ``timeout`` seconds for the thread to end."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout)

    def _run(self) -> None:
        next_call = time.monotonic() + self.period
        while not self._stop.wait(max(0.0, next_call - time.monotonic())):
            try:
                self.step()
            except Exception as exc:
                if self.on_error is None:
                    log.exception("%s failed", self.what)
                else:
                    self.on_error(exc)
            next_call += self.period
            now = time.monotonic()
            if next_call < now:
                next_call = now
