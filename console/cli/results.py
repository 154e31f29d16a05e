"""``cbpa results DIR``: the tables (95 % intervals) and plots of an experiment store.

    cbpa results runs/sweep-select-gain --plots runs/sweep-select-gain/plots
    cbpa results runs/hvu-eta1 --metric patrol_share.protector1 --x eta1

Tables: one line per configuration (scenario, opponent or study, swept values) with its
run count; rates (win, tie, loss, arrived) in % with Wilson intervals, other metrics as
means with seeded bootstrap intervals. Plots (PNG): CTF win rate, HVU allocation and
battery variance, seek-and-sample unsampled fraction, each against the swept parameter
with its interval as a band, one line per opponent or study.

Where a task has rows from several model codes, the one this code made is shown; the
last line counts the rows shown that other model code made (a store resumed across a
model change with ``--reuse-stale``, or read by newer code).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from console.cli import CLIError


def register(p: argparse.ArgumentParser) -> None:
    """The ``cbpa results`` options."""
    p.add_argument("store", help="the results folder (--out of sweep, batch --store, …)")
    p.add_argument("--plots", default=None, help="write the PNG plots to this folder")
    p.add_argument("--metric", action="append", default=[],
                   help="a metric to show (repeatable; default: the scenario's headline)")
    p.add_argument("--x", default=None, help="the swept parameter on the plots' x axis")
    p.add_argument("--list-metrics", action="store_true",
                   help="print the metric names the store holds and stop")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Carry out ``cbpa results``."""
    from console.experiments import ResultStore
    from console.experiments.analysis import format_tables, metric_names, write_plots

    if not Path(args.store).is_dir():
        raise CLIError(f"{args.store}: no such results folder")
    rows = ResultStore(args.store, create=False).rows()
    if not rows:
        raise CLIError(f"{args.store}: no results in it (no part-*.parquet files)")
    names = metric_names(rows)
    if args.list_metrics:
        print("\n".join(names))
        return 0
    unknown = [m for m in args.metric if m not in names]
    if unknown:
        raise CLIError(f"--metric {unknown[0]}: not in this store; known: {', '.join(names)}")
    print(format_tables(rows, args.metric or None))
    from console.experiments.tasks import model_code

    other = sum(r.get("model_code") != model_code() for r in rows)
    note = f" ({other} made by other model code than this one)" if other else ""
    print(f"{len(rows)} rows in {args.store}{note}")
    if args.plots:
        for path in write_plots(rows, Path(args.plots), x=args.x, metrics=args.metric):
            print(f"wrote {path}")
    return 0
