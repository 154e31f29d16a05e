"""``cbpa export RUN.mcap --csv DIR``: a recorded run as CSV (or Parquet) tables for pandas.

One table per channel, flattened to one row per (tick, vehicle):

* ``poses.csv``: t, tick, vehicle, x, y, heading, speed, battery
* ``opinions.csv``: t, tick, vehicle, z_<option>…, u, b_<option>…, option, undecided,
  census_<option>… (the vehicle's own census, the paper's: Σ_k a_ik z_kj over the
  reports in its inbox, unitless like z), census_count_<option>… (those reports per
  option); the census cells are empty in a recording made before the census was
* ``helm.csv``: t, tick, vehicle, desired_heading, desired_speed, active_behaviors
  (``;``-separated), held, link_up, radio_cut, degree
* ``comms.csv``: t, tick, n_edges, connected; ``edges.csv``: t, tick, i, j
* ``commands.csv``: t, tick, kind, error, clock, command (JSON)
* ``metrics.json``, ``world.json``, ``meta.json``: the documents as recorded.

Units as in ``docs/recording.md`` (m, nautical degrees, m/s, 1/s, s).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from console.cli import CLIError


def register(p: argparse.ArgumentParser) -> None:
    """The ``cbpa export`` options."""
    p.add_argument("log", help="the .mcap file written by cbpa run / cbpa serve")
    p.add_argument("--csv", dest="csv_dir", default=None, metavar="DIR",
                   help="write CSV files into DIR")
    p.add_argument("--parquet", dest="parquet_dir", default=None, metavar="DIR",
                   help="write Parquet files into DIR (needs pyarrow)")
    p.set_defaults(func=run)


def _rows_poses(log: Any) -> Iterator[list[Any]]:
    names = log.names
    for k in range(len(log)):
        t, tick = float(log.t[k]), int(log.ticks[k])
        for i, name in enumerate(names):
            yield [t, tick, name, float(log.x[k, i]), float(log.y[k, i]),
                   float(log.heading[k, i]), float(log.speed[k, i]), float(log.battery[k, i])]


def _rows_opinions(log: Any) -> Iterator[list[Any]]:
    names, opts = log.names, log.options
    for k in range(len(log)):
        t, tick = float(log.t[k]), int(log.ticks[k])
        for i, name in enumerate(names):
            yield [t, tick, name, *log.z[k, i].tolist(), float(log.u[k, i]),
                   *log.b[k, i].tolist(), opts[int(log.option[k, i])],
                   int(log.undecided[k, i]), *_census_cells(log.census[k, i], float),
                   *_census_cells(log.census_count[k, i], int)]


def _census_cells(row: Any, kind: type) -> list[Any]:
    """A census row's cells: ``kind`` of each value, None (an empty cell) where the
    recording holds none (NaN: recorded before the census was)."""
    return [None if math.isnan(v) else kind(v) for v in row.tolist()]


def _rows_helm(log: Any) -> Iterator[list[Any]]:
    names = log.names
    for k in range(len(log)):
        t, tick = float(log.t[k]), int(log.ticks[k])
        for i, name in enumerate(names):
            yield [t, tick, name, float(log.desired_heading[k, i]),
                   float(log.desired_speed[k, i]), ";".join(log.active[k][i]),
                   int(log.held[k, i]), int(log.link_up[k, i]), int(log.radio_cut[k, i]),
                   int(log.degree[k, i])]


def _rows_comms(log: Any) -> Iterator[list[Any]]:
    for k in range(len(log)):
        yield [float(log.t[k]), int(log.ticks[k]), len(log.edges[k]), int(log.connected[k])]


def _rows_edges(log: Any) -> Iterator[list[Any]]:
    for k in range(len(log)):
        t, tick = float(log.t[k]), int(log.ticks[k])
        for i, j in log.edges[k]:
            yield [t, tick, int(i), int(j)]


def _rows_commands(log: Any) -> Iterator[list[Any]]:
    for c in log.commands:
        yield [float(c["t"]), int(c["tick"]), c.get("kind", ""), c.get("error") or "",
               int(bool(c.get("clock"))), json.dumps(c.get("command", {}), sort_keys=True)]


def tables(log: Any) -> dict[str, tuple[list[str], Iterator[list[Any]]]]:
    """Each table's column names and row iterator, by table name."""
    opts = log.options
    return {
        "poses": (["t", "tick", "vehicle", "x", "y", "heading", "speed", "battery"],
                  _rows_poses(log)),
        "opinions": (["t", "tick", "vehicle", *[f"z_{o}" for o in opts], "u",
                      *[f"b_{o}" for o in opts], "option", "undecided",
                      *[f"census_{o}" for o in opts], *[f"census_count_{o}" for o in opts]],
                     _rows_opinions(log)),
        "helm": (["t", "tick", "vehicle", "desired_heading", "desired_speed",
                  "active_behaviors", "held", "link_up", "radio_cut", "degree"],
                 _rows_helm(log)),
        "comms": (["t", "tick", "n_edges", "connected"], _rows_comms(log)),
        "edges": (["t", "tick", "i", "j"], _rows_edges(log)),
        "commands": (["t", "tick", "kind", "error", "clock", "command"],
                     _rows_commands(log)),
    }


def _documents(log: Any) -> dict[str, Any]:
    return {"meta": log.meta, "metrics": log.metrics,
            "world": [{"t": t, **w} for t, w in log.world]}


def export_csv(log: Any, folder: str | Path) -> list[Path]:
    """Write every table of ``log`` as CSV (and its documents as JSON) into ``folder``."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, (header, rows) in tables(log).items():
        p = out / f"{name}.csv"
        with open(p, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            # repr of a float round-trips, so the CSV holds the recorded values exactly
            w.writerows(rows)
        written.append(p)
    return written + _write_documents(log, out)


def _write_documents(log: Any, out: Path) -> list[Path]:
    """The log's JSON documents (meta, summary…) into ``out``; the files written."""
    written = []
    for name, doc in _documents(log).items():
        p = out / f"{name}.json"
        p.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
        written.append(p)
    return written


def export_parquet(log: Any, folder: str | Path) -> list[Path]:
    """Write every table of ``log`` as Parquet into ``folder`` (needs pyarrow)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise CLIError("--parquet needs pyarrow (pip install pyarrow); use --csv") from None
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, (header, rows) in tables(log).items():
        cols = list(zip(*rows, strict=True)) or [()] * len(header)
        table = pa.table({h: pa.array(list(c), type=_census_type(pa, h))
                          for h, c in zip(header, cols, strict=True)})
        p = out / f"{name}.parquet"
        pq.write_table(table, p)
        written.append(p)
    return written + _write_documents(log, out)


def _census_type(pa: Any, column: str) -> Any:
    """A census column's Parquet type, the same whether it was recorded or not (all
    nulls): int64 counts, float64 sums; None (inferred) for every other column."""
    if column.startswith("census_count_"):
        return pa.int64()
    return pa.float64() if column.startswith("census_") else None


def run(args: argparse.Namespace) -> int:
    """Carry out ``cbpa export``."""
    from console.server.recording.log import open_log
    from console.server.recording.scan import LogError

    if not args.csv_dir and not args.parquet_dir:
        raise CLIError("say where to write: --csv DIR and/or --parquet DIR")
    try:
        log = open_log(args.log)
    except LogError as exc:
        raise CLIError(str(exc)) from None
    written: list[Path] = []
    if args.csv_dir:
        written += export_csv(log, args.csv_dir)
    if args.parquet_dir:
        written += export_parquet(log, args.parquet_dir)
    if log.damaged:
        note = f" (the log is {log.report.note()}; exported what was recovered)"
    else:
        note = "" if log.complete else " (the log was cut short; exported what was readable)"
    print(f"{args.log}: {len(log)} ticks, {log.duration:.1f} s of sim time{note}")
    for p in written:
        print(f"wrote {p}")
    return 0
