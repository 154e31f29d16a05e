"""Shared timing for the benchmarks: per-call times over batches of repeated calls."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def batch_times(fn: Callable[[], object], repeats: int, min_time: float = 0.02,
                clock: Callable[[], float] = time.perf_counter) -> np.ndarray:
    """Per-call time (s) of ``fn`` in each of ``repeats`` batches, read from ``clock``
    (wall time by default; ``time.process_time`` for the process's CPU time).

    After one warm-up call, the batch size doubles until a batch lasts ``min_time`` seconds
    (or 65,536 calls), so that timer resolution and loop overhead stay negligible.
    """
    fn()
    calls = 1
    while True:
        t0 = clock()
        for _ in range(calls):
            fn()
        if clock() - t0 >= min_time or calls >= 1 << 16:
            break
        calls *= 2
    out = np.empty(repeats)
    for k in range(repeats):
        t0 = clock()
        for _ in range(calls):
            fn()
        out[k] = (clock() - t0) / calls
    return out


class KernelTimes:
    """Time spent inside the package's compiled kernels, kernel by kernel.

    ``with KernelTimes(clock) as k: …`` replaces every numba dispatcher that a
    ``console.*`` module holds as a global by a timed wrapper (Python callers look their
    kernels up there), and puts them back on exit. ``k.seconds`` maps ``module.kernel``
    to the seconds spent in its calls from Python; a kernel called from another kernel is
    counted in its caller. What a stage costs beyond these is the Python around them.
    """

    def __init__(self, clock: Callable[[], float]) -> None:
        self.clock = clock
        self.seconds: dict[str, float] = {}
        self._undo: list[tuple[object, str, object]] = []

    def __enter__(self) -> KernelTimes:
        import sys

        from numba.core.registry import CPUDispatcher

        for mod_name, mod in list(sys.modules.items()):
            if not mod_name.startswith("console.") or mod is None:
                continue
            for name, obj in list(vars(mod).items()):
                if isinstance(obj, CPUDispatcher) and obj.__module__ == mod_name:
                    self._undo.append((mod, name, obj))
                    setattr(mod, name, self._timed(f"{mod_name.removeprefix('console.')}."
                                                   f"{name}", obj))
        # A kernel imported by name into another module is timed there too.
        for mod_name, mod in list(sys.modules.items()):
            if not mod_name.startswith("console.") or mod is None:
                continue
            for name, obj in list(vars(mod).items()):
                if isinstance(obj, CPUDispatcher) and obj.__module__ != mod_name:
                    self._undo.append((mod, name, obj))
                    setattr(mod, name, self._timed(
                        f"{obj.__module__.removeprefix('console.')}.{name}", obj))
        return self

    def _timed(self, key: str, fn: Callable[..., object]) -> Callable[..., object]:
        seconds, clock = self.seconds, self.clock
        seconds.setdefault(key, 0.0)

        def run(*args: object) -> object:
            t0 = clock()
            try:
                return fn(*args)
            finally:
                seconds[key] += clock() - t0
        return run

    def __exit__(self, *exc: object) -> None:
        for mod, name, obj in reversed(self._undo):
            setattr(mod, name, obj)
        self._undo.clear()

    def total(self) -> float:
        """Seconds in all kernels."""
        return sum(self.seconds.values())
