"""The results store: a folder of Parquet files, one row per finished game or run.

Every flush writes the rows finished since the last one as a new small file
``part-<UTC time>-<random>.parquet``: first under a hidden temporary name in the same
folder, flushed to disk, then renamed (an atomic step on POSIX), so a reader never sees
a half-written file, whatever interrupts the writer (Ctrl-C, a kill, a crash). Leftover
temporary files of an interrupted writer are ignored and removed when the store is next
opened for writing. Reading unions the parts and keeps one row of each ``task_id``, so a
task is never counted twice even if two writers raced: a row made by the model code this
process runs (its ``model_code`` column, :func:`console.experiments.tasks.model_code`)
before one made by other code, and otherwise the first written. Parts written before
the ``model_code`` column existed read as rows of unknown code.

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

    Attributes:
        told_stale: :func:`~console.experiments.engine.run_tasks` has said that this
            store holds rows made by other model code (it says it once).
    """

    def __init__(self, path: str | Path, *, create: bool = True) -> None:
        self.path = Path(path)
        self.told_stale = False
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

    def _read(self, part: Path, columns: list[str] | None = None) -> Any:
        import pyarrow.parquet as pq

        try:
            if columns is not None:  # an old part may lack some of them
                names = set(pq.read_schema(part).names)
                columns = [c for c in columns if c in names]
            return pq.read_table(part, columns=columns)
        except Exception as exc:  # a damaged file is named, not skipped silently
            raise StoreError(f"{part}: cannot be read ({exc})") from None

    def rows(self) -> list[dict[str, Any]]:
        """Every task's row, one per ``task_id``, in the order first written: the first
        row made by this process's model code if there is one, else the first row."""
        from console.experiments.tasks import model_code

        code = model_code()
        out: dict[str, dict[str, Any]] = {}
        for part in self.parts():
            for r in self._read(part).to_pylist():
                held = out.get(r["task_id"])
                if held is None or (held.get("model_code") != code
                                    and r.get("model_code") == code):
                    out[r["task_id"]] = {k: v for k, v in r.items()
                                         if v is not None or not k.startswith("m.")}
        return list(out.values())

    def codes(self) -> dict[str, set[str | None]]:
        """The model codes each task id has rows from (None: a row from before the
        ``model_code`` column, code unknown)."""
        out: dict[str, set[str | None]] = {}
        for part in self.parts():
            table = self._read(part, ["task_id", "model_code"])
            ids = table.column("task_id").to_pylist()
            codes = (table.column("model_code").to_pylist()
                     if "model_code" in table.column_names else [None] * len(ids))
            for tid, c in zip(ids, codes, strict=True):
                out.setdefault(tid, set()).add(c)
        return out

    def done_ids(self, code: str | None = None) -> set[str]:
        """The task ids the store holds a row of (``code``: a row of that model code)."""
        if code is None:
            ids: set[str] = set()
            for part in self.parts():
                ids.update(self._read(part, ["task_id"]).column("task_id").to_pylist())
            return ids
        return {tid for tid, codes in self.codes().items() if code in codes}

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
