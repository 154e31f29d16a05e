"""Shared timing for the benchmarks: per-call times over batches of repeated calls."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def batch_times(fn: Callable[[], object], repeats: int, min_time: float = 0.02) -> np.ndarray:
    """Per-call wall time (s) of ``fn`` in each of ``repeats`` batches.

    After one warm-up call, the batch size doubles until a batch lasts ``min_time`` seconds
    (or 65,536 calls), so that timer resolution and loop overhead stay negligible.
    """
    fn()
    calls = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        if time.perf_counter() - t0 >= min_time or calls >= 1 << 16:
            break
        calls *= 2
    out = np.empty(repeats)
    for k in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        out[k] = (time.perf_counter() - t0) / calls
    return out
