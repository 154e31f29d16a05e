"""Batch experiments: run independent jobs (seeds, parameter sets) on a local process pool.

The model packages stay free of threads and processes: a batch function there takes a
``mapper`` and this module provides the parallel one. A Ray or cluster mapper can be
added beside :func:`process_mapper` with the same signature.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

J = TypeVar("J")
R = TypeVar("R")

Progress = Callable[[int, int], None]
Mapper = Callable[[Callable[[Any], Any], Sequence[Any], "Progress | None"], list[Any]]
"""``mapper(fn, jobs, progress) -> [fn(job) for job in jobs]``, results in job order."""


def sequential_map(fn: Callable[[J], R], jobs: Sequence[J],
                   progress: Progress | None = None) -> list[R]:
    """Run the jobs one after another in this process."""
    out = []
    for k, job in enumerate(jobs, start=1):
        out.append(fn(job))
        if progress is not None:
            progress(k, len(jobs))
    return out


def process_mapper(workers: int) -> Mapper:
    """A mapper that runs jobs on ``workers`` processes (sequentially when 1)."""
    if isinstance(workers, bool) or int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if workers == 1:
        return sequential_map

    def run(fn: Callable[[J], R], jobs: Sequence[J],
            progress: Progress | None = None) -> list[R]:
        out: dict[int, R] = {}
        with ProcessPoolExecutor(max_workers=int(workers)) as pool:
            futures = {pool.submit(fn, job): k for k, job in enumerate(jobs)}
            for done, fut in enumerate(as_completed(futures), start=1):
                out[futures[fut]] = fut.result()
                if progress is not None:
                    progress(done, len(jobs))
        return [out[k] for k in range(len(jobs))]

    return run
