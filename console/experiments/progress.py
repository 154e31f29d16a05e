"""A one-line progress bar with rate and ETA, on a terminal's stderr; silent otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO


def _clock(seconds: float) -> str:
    """``h:mm:ss`` (or ``m:ss`` under an hour) of a duration in seconds."""
    s = max(0, round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class ProgressBar:
    """Counts finished tasks of a known total and shows ``label ███··· done/total
    rate/s ETA m:ss``; tasks already done before (skipped) count as done but not in the
    rate, so the ETA of a resumed run is that of the work left.

    Args:
        total: how many tasks in all.
        label: the text before the bar.
        done: tasks already finished before this run (from the store).
        enabled: draw at all (default: only when ``stream`` is a terminal).
        stream: where to draw (stderr).
        unit: what a task is called in the rate (``games``, ``runs``).
    """

    def __init__(self, total: int, label: str = "", *, done: int = 0,
                 enabled: bool | None = None, stream: TextIO | None = None,
                 unit: str = "tasks") -> None:
        self.stream = stream or sys.stderr
        self.enabled = (self.stream.isatty() if enabled is None else enabled)
        self.total, self.label, self.unit = int(total), label, unit
        self.skipped = self.done = int(done)
        self.start = time.perf_counter()
        self._last = 0.0
        self.draw(force=True)

    def update(self, n: int = 1) -> None:
        """``n`` more tasks finished."""
        self.done += n
        self.draw(force=self.done >= self.total)

    def eta_s(self) -> float | None:
        """Seconds left at the rate of this run so far (None before the first task)."""
        ran = self.done - self.skipped
        if ran <= 0:
            return None
        rate = ran / max(time.perf_counter() - self.start, 1e-9)
        return (self.total - self.done) / rate

    def text(self) -> str:
        """The bar's line."""
        frac = self.done / self.total if self.total else 1.0
        bar = "█" * int(30 * frac) + "·" * (30 - int(30 * frac))
        wall = time.perf_counter() - self.start
        ran = self.done - self.skipped
        rate = ran / wall if wall > 0 else 0.0
        eta = self.eta_s()
        tail = f"ETA {_clock(eta)}" if eta is not None else "ETA …"
        if self.done >= self.total:
            tail = f"in {_clock(wall)}"
        skipped = f" ({self.skipped} already done)" if self.skipped else ""
        return (f"{self.label} {bar} {self.done}/{self.total}  {rate:5.2f} {self.unit}/s  "
                f"{tail}{skipped}").lstrip()

    def draw(self, force: bool = False) -> None:
        """Redraw (at most 10 times a second unless ``force``)."""
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self._last < 0.1:
            return
        self._last = now
        self.stream.write("\r" + self.text() + "\033[K")
        self.stream.flush()

    def close(self) -> None:
        """End the line."""
        if self.enabled:
            if self.done < self.total:
                self.draw(force=True)
            self.stream.write("\n")
            self.stream.flush()
            self.enabled = False
