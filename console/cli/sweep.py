"""``cbpa sweep SCENARIO``: a parameter grid × seeds on Ray, kept in a resumable store.

    cbpa sweep ctf --grid select_gain=1,2,3 --red default,rule-based,no-nod --seeds 100 \\
        --out runs/sweep-select-gain
    cbpa sweep hvu --grid eta1=0.5,1,2 --seeds 10 --set duration=600 --out runs/hvu-eta1

Every game or run is one row of the Parquet store under ``--out``, written as it
finishes; running the same command again runs only what is missing. ``cbpa results
DIR`` prints the tables and draws the plots.
"""

from __future__ import annotations

import argparse
import sys
import time

from console.cli import CLIError, config_file


def register(p: argparse.ArgumentParser) -> None:
    """The ``cbpa sweep`` options."""
    from console.experiments.options import add_engine_options, add_scenario_options

    p.add_argument("scenario", help="scenario name (ctf, hvu, seek_sample, demo)")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,…",
                   help="a scenario key and its values (repeatable: the grid is the product)")
    p.add_argument("--seeds", type=int, default=10, help="seeds per grid point")
    p.add_argument("--seed", type=int, default=0, help="the first seed")
    add_scenario_options(p, red_help="ctf: the opponents, comma-separated (a grid dimension)",
                         set_help="override one key at every grid point",
                         config_help="scenario TOML file under the overrides")
    p.add_argument("--out", required=True, help="the results store (a folder)")
    p.add_argument("--plots", default=None, help="also write the plots to this folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_engine_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Carry out ``cbpa sweep``."""
    from console.experiments import Engine, ResultStore, run_tasks
    from console.experiments.analysis import format_tables, write_plots
    from console.experiments.options import engine_config, one_line_errors
    from console.experiments.sweep import parse_grid, sweep_specs
    from console.experiments.tasks import model_code
    from console.scenarios import available
    from console.scenarios.config import parse_overrides

    if args.scenario not in available():
        raise CLIError(f"unknown scenario {args.scenario!r}; available: "
                       f"{', '.join(available())}")
    if not args.grid:
        raise CLIError("give at least one --grid KEY=V1,V2,…")
    reds = [r.strip() for r in args.red.split(",") if r.strip()] if args.red else None
    specs = sweep_specs(args.scenario, parse_grid(args.grid), seeds=args.seeds,
                        seed=args.seed, overrides=parse_overrides(args.overrides),
                        config_file=config_file(args.config), reds=reds, blue=args.blue)
    engine = engine_config(args)
    store = ResultStore(args.out)
    unit = "games" if args.scenario == "ctf" else "runs"
    t0 = time.perf_counter()
    before = len(store.done_ids(None if args.reuse_stale else model_code())
                 & {s.task_id for s in specs})
    with one_line_errors(), Engine(engine) as eng:
        rows = run_tasks(specs, store, eng, label=f"sweep {args.scenario}", unit=unit,
                         progress=None if not args.quiet else False,
                         reuse_stale=args.reuse_stale)
        where = eng.describe()
    wall = time.perf_counter() - t0
    print(format_tables(rows))
    print(f"{len(rows)} {unit} ({len(rows) - before} run now, {before} already in the store) "
          f"in {wall:.1f} s on {where}; store {store.path}")
    if args.plots:
        from pathlib import Path

        for path in write_plots(rows, Path(args.plots)):
            print(f"wrote {path}")
    sys.stdout.flush()
    return 0
