"""``cbpa batch ctf``: many seeded capture-the-flag games in parallel, the paper's table.

    cbpa batch ctf --games 200 --blue cbpa --red rule-based --seed 0 --workers 2 \\
        --out results.json
    cbpa batch ctf --games 200 --red default,rule-based,no-nod   # the paper's evaluation
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from console.cli import CLIError, command_help, output_path
from console.scenarios.config import ConfigError, parse_overrides


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``batch`` subcommand."""
    p = sub.add_parser(
        "batch", help=command_help("batch"),
        description="Play seeded games on a local process pool and print the paper's "
                    "table (games, win %, tie %, grabs, grabs allowed, captures, captures "
                    "allowed, with 95 %% confidence intervals).")
    p.add_argument("scenario", choices=["ctf"], help="the scenario (ctf)")
    p.add_argument("--games", type=int, default=200, help="games per opponent")
    p.add_argument("--blue", default="cbpa", help="blue team policy")
    p.add_argument("--red", default="rule-based",
                   help="red team policy, or a comma-separated list (one row each)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first game")
    p.add_argument("--workers", type=int, default=None,
                   help="processes (default: every core)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override a rule parameter (repeatable)")
    p.add_argument("--out", default=None, help="write every game and the table as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


class _Bar:
    """A one-line game counter on a terminal; silent otherwise."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.start = time.perf_counter()

    def __call__(self, label: str, done: int, total: int) -> None:
        if not self.enabled:
            return
        frac = done / total
        bar = "█" * int(30 * frac) + "·" * (30 - int(30 * frac))
        rate = done / max(time.perf_counter() - self.start, 1e-9)
        sys.stderr.write(f"\r{label:<11} {bar} {done}/{total}  {rate:5.2f} games/s")
        if done == total:
            sys.stderr.write("\n")
            self.start = time.perf_counter()
        sys.stderr.flush()


def run(args: argparse.Namespace) -> int:
    """Carry out ``cbpa batch``."""
    from console.scenarios.config import build
    from console.scenarios.ctf.batch import PAPER_WIN_RATES, evaluate, format_table
    from console.scenarios.ctf.game import POLICIES
    from console.scenarios.ctf.rules import CTFRules

    reds = [r.strip() for r in args.red.split(",") if r.strip()]
    for name in [args.blue, *reds]:
        if name not in POLICIES:
            raise CLIError(f"unknown team policy {name!r}; known: {', '.join(POLICIES)}")
    if args.games < 1:
        raise CLIError(f"--games must be ≥ 1, got {args.games}")
    if args.seed < 0:
        raise CLIError(f"--seed must be ≥ 0, got {args.seed}")
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise CLIError(f"--workers must be ≥ 1, got {workers}")
    out = output_path(args.out) if args.out else None
    try:
        rules = build(CTFRules, parse_overrides(args.overrides))
    except ConfigError as exc:
        raise CLIError(str(exc)) from None
    bar = _Bar(sys.stderr.isatty() and not args.quiet)
    t0 = time.perf_counter()
    from console.batch import process_mapper

    results = evaluate(reds, blue=args.blue, games=args.games, seed=args.seed,
                       workers=workers, rules=rules, progress=bar,
                       mapper=process_mapper(workers))
    wall = time.perf_counter() - t0
    rows = [s for s, _ in results.values()]
    print(format_table(rows))
    notes = [f"{r}: paper {100 * PAPER_WIN_RATES[r]:.1f} %" for r in reds
             if r in PAPER_WIN_RATES and args.blue == "cbpa"]
    if notes:
        print("paper's CBPA win rates — " + "; ".join(notes))
    print(f"{sum(s.games for s in rows)} games in {wall:.1f} s on {workers} worker(s)")
    if out is not None:
        doc = {"blue": args.blue, "seed": args.seed, "games": args.games,
               "workers": workers, "wall_s": round(wall, 3),
               "rows": [s.to_dict() for s in rows],
               "results": {red: [g.to_dict() for g in games]
                           for red, (_, games) in results.items()}}
        out.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
        print(f"wrote {out}")
    return 0
