"""``cbpa batch ctf``: many seeded capture-the-flag games in parallel, the paper's table.

    cbpa batch ctf --games 200 --blue cbpa --red rule-based --seed 0 --workers 2 \\
        --out results.json
    cbpa batch ctf --games 200 --red default,rule-based,no-nod   # the paper's evaluation
    cbpa batch ctf --games 200 --red default --store runs/b      # resumable; Ctrl-C is safe
    cbpa batch ctf --games 200 --address 127.0.0.1:6379          # on a Ray cluster
    cbpa batch ctf --games 20 --red my_lab.team:make_team        # an outside team

The table: games, win %, tie %, grabs, grabs allowed, captures, captures allowed, with
95 % confidence intervals. The games run on an embedded local Ray by default (a cluster
with ``--address``; ``--engine local``: a process pool; ``--workers 1``: one after
another in this process); each game is seeded by its own seed only, so the table is the
same whatever runs it. With ``--store`` every game is kept as it finishes and the same
command resumes an interrupted batch.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time

from console.cli import CLIError, config_file, output_path
from console.scenarios.config import ConfigError, parse_overrides


def register(p: argparse.ArgumentParser) -> None:
    """The ``cbpa batch`` options."""
    from console.experiments.options import add_engine_options

    p.add_argument("scenario", choices=["ctf"], help="the scenario (ctf)")
    p.add_argument("--games", type=int, default=200, help="games per opponent")
    p.add_argument("--blue", default="cbpa",
                   help="blue team policy: cbpa, no-nod, default, rule-based, or "
                        "module:factory (an outside TeamPolicy factory, importable here "
                        "and in the workers)")
    p.add_argument("--red", default="rule-based",
                   help="red team policy (as --blue), or a comma-separated list (one row "
                        "each)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first game")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE",
                   help="override a rule or CBPA-team parameter (repeatable)")
    p.add_argument("--config", default=None, help="ctf scenario TOML file under --set")
    p.add_argument("--out", default=None, help="write every game and the table as JSON")
    p.add_argument("--store", default=None,
                   help="keep every game in this results folder (Parquet) and skip the "
                        "games it already holds")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_engine_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Carry out ``cbpa batch``."""
    import tempfile

    from console.experiments import Engine, ResultStore, run_tasks
    from console.experiments.options import engine_config, one_line_errors
    from console.experiments.sweep import sweep_specs
    from console.experiments.tasks import ctf_game_result
    from console.scenarios.ctf.batch import PAPER_WIN_RATES, format_table, summarise
    from console.scenarios.ctf.opponents import check_policy

    reds = [r.strip() for r in args.red.split(",") if r.strip()]
    for name in [args.blue, *reds]:
        try:
            check_policy(name)
        except ValueError as exc:
            raise CLIError(str(exc)) from None
    if not reds:
        raise CLIError("--red names no policy")
    if args.games < 1:
        raise CLIError(f"--games must be ≥ 1, got {args.games}")
    if args.seed < 0:
        raise CLIError(f"--seed must be ≥ 0, got {args.seed}")
    engine = engine_config(args)
    out = output_path(args.out) if args.out else None
    try:
        overrides = parse_overrides(args.overrides)
        if "red" in overrides:
            raise CLIError("give the opponents with --red, not --set red=…")
        specs = sweep_specs("ctf", {}, seeds=args.games, seed=args.seed,
                            overrides=overrides, config_file=config_file(args.config),
                            reds=reds, blue=args.blue)
    except ConfigError as exc:
        raise CLIError(str(exc)) from None
    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        if args.store:
            store = ResultStore(args.store)
        else:  # no store asked for: one that lives as long as this command
            store = ResultStore(stack.enter_context(tempfile.TemporaryDirectory(
                prefix="cbpa-batch-")))
        eng = stack.enter_context(Engine(engine))
        with one_line_errors():
            rows = run_tasks(specs, store, eng, label="batch ctf", unit="games",
                             progress=False if args.quiet else None,
                             reuse_stale=args.reuse_stale)
        where = eng.describe()
    wall = time.perf_counter() - t0
    results = {red: [ctf_game_result(r["record"]) for r in rows
                     if json.loads(r["labels"])["red"] == red] for red in reds}
    table = [summarise(results[red]) for red in reds]
    print(format_table(table))
    notes = [f"{r}: paper {100 * PAPER_WIN_RATES[r]:.1f} %" for r in reds
             if r in PAPER_WIN_RATES and args.blue == "cbpa"]
    if notes:
        print("paper's CBPA win rates — " + "; ".join(notes))
    print(f"{sum(s.games for s in table)} games in {wall:.1f} s on {where}"
          + (f"; store {args.store}" if args.store else ""))
    if out is not None:
        doc = {"blue": args.blue, "seed": args.seed, "games": args.games,
               "workers": engine.n_workers, "engine": where, "wall_s": round(wall, 3),
               "rows": [s.to_dict() for s in table],
               "results": {red: [g.to_dict() for g in games]
                           for red, games in results.items()}}
        out.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
        print(f"wrote {out}")
    return 0
