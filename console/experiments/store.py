"""The results store: a folder of Parquet files, one row per finished game or run.

Every flush writes the rows finished since the last one as a new small file
``part-<UTC time>-<random>.parquet``: first under a hidden temporary name in the same
folder, flushed to disk, then renamed (an atomic step on POSIX), so a reader never sees
a half-written file, whatever interrupts the writer (Ctrl-C, a kill, a crash). Leftover
temporary files of an interrupted writer are ignored and removed when the store is next
opened for writing. Reading unions the parts and keeps the first row of each
``task_id``, so a task is never counted twice even if two writers raced.

Columns: see :data:`console.experiments.tasks.ROW_KEYS` and the ``m.<metric>`` floats.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import threading
import time
import uuid
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

PART_GLOB = "part-*.parquet"
TMP_PREFIX = ".tmp-"


class StoreError(ValueError):
    """The store folder cannot be used (not a folder, not writable, a damaged part)."""


@contextlib.contextmanager
def _sigint_deferred() -> Iterator[None]:
    """Hold a SIGINT that arrives inside the block until it ends (main thread only), so
    that a Ctrl-C never lands between writing a part and renaming it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[Any] = []
    previous = signal.signal(signal.SIGINT, lambda s, f: got.append((s, f)))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if got and callable(previous):
            previous(*got[0])
        elif got and previous != signal.SIG_IGN:
            raise KeyboardInterrupt


class ResultStore:
    """A results store folder (made if missing).

    Args:
        path: the folder.
        create: make it (and check it is writable); False opens it read-only and
            requires it to exist.
    """

    def __init__(self, path: str | Path, *, create: bool = True) -> None:
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise StoreError(f"{self.path} is a file, not a results folder")
        if create:
            try:
                self.path.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise StoreError(f"{self.path}: cannot make the folder "
                                 f"({exc.strerror or exc})") from None
            if not os.access(self.path, os.W_OK):
                raise StoreError(f"{self.path}: not writable")
            for tmp in self.path.glob(TMP_PREFIX + "*"):
                with contextlib.suppress(OSError):
                    tmp.unlink()
        elif not self.path.is_dir():
            raise StoreError(f"{self.path}: no such results folder")

    # -- reading -----------------------------------------------------------------------
    def parts(self) -> list[Path]:
        """The finished part files, oldest first (by name: the UTC time leads)."""
        return sorted(self.path.glob(PART_GLOB))

    def rows(self) -> list[dict[str, Any]]:
        """Every row, the first of each ``task_id``, in the order written."""
        import pyarrow.parquet as pq

        seen: set[str] = set()
        out: list[dict[str, Any]] = []
        for part in self.parts():
            try:
                rows = pq.read_table(part).to_pylist()
            except Exception as exc:  # a damaged file is named, not skipped silently
                raise StoreError(f"{part}: cannot be read ({exc})") from None
            for r in rows:
                if r["task_id"] not in seen:
                    seen.add(r["task_id"])
                    out.append({k: v for k, v in r.items() if v is not None or
                                not k.startswith("m.")})
        return out

    def done_ids(self) -> set[str]:
        """The task ids already in the store."""
        import pyarrow.parquet as pq

        ids: set[str] = set()
        for part in self.parts():
            try:
                ids.update(pq.read_table(part, columns=["task_id"]).column(0).to_pylist())
            except Exception as exc:
                raise StoreError(f"{part}: cannot be read ({exc})") from None
        return ids

    def __len__(self) -> int:
        return len(self.done_ids())

    # -- writing -----------------------------------------------------------------------
    def append(self, rows: Iterable[dict[str, Any]]) -> Path | None:
        """Write ``rows`` as one new part (atomically); None if there are none."""
        rows = [dict(r) for r in rows]
        if not rows:
            return None
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist(rows, schema=_schema(rows))
        stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime())
        name = f"part-{stamp}-{time.time_ns() % 10**9:09d}-{uuid.uuid4().hex[:8]}.parquet"
        final = self.path / name
        tmp = self.path / f"{TMP_PREFIX}{name}"
        with _sigint_deferred():
            try:
                with tmp.open("wb") as fh:
                    pq.write_table(table, fh)
                    fh.flush()
                    os.fsync(fh.fileno())
                os.replace(tmp, final)
            except BaseException:
                with contextlib.suppress(OSError):
                    tmp.unlink()
                raise
        return final

    def compact(self) -> Path | None:
        """Rewrite every part as one file (duplicates dropped). Safe to interrupt: the
        new file is renamed into place before the old parts go, and a reader keeps one
        row per task id whichever copies it sees."""
        old = self.parts()
        if len(old) < 2:
            return old[0] if old else None
        new = self.append(self.rows())
        for p in old:
            with contextlib.suppress(OSError):
                p.unlink()
        return new


def _schema(rows: list[dict[str, Any]]) -> Any:
    """Types of a part: strings for ids and JSON, int64 seed and model version, float64
    for ``wall_s`` and every metric (a metric a row lacks is null there)."""
    import pyarrow as pa

    keys: list[str] = []
    seen: set[str] = set()
    for r in rows:
        for k in r:
            if k not in seen:
                seen.add(k)
                keys.append(k)
    for r in rows:
        for k in keys:
            if k.startswith("m.") and (k not in r or (isinstance(r[k], float)
                                                      and math.isnan(r[k]))):
                r[k] = None
    types = {"seed": pa.int64(), "model_version": pa.int64(), "wall_s": pa.float64()}
    return pa.schema([(k, types.get(k, pa.float64() if k.startswith("m.") else pa.string()))
                      for k in keys])


__all__ = ["ResultStore", "StoreError"]
