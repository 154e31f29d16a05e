"""Ray against the local process pool: the throughput of the same ``cbpa batch ctf`` run.

Each round runs the same command twice as a fresh process, once per engine, and the
order alternates between rounds (Ray first, then the pool first, …) so that a change in
the machine's load during the run falls on both. Each run is timed end to end (process
start, imports, the engine's start-up, every game, the table); the games are the same
seeds on both engines and the tables must agree, which the script checks.

Ray's overhead is ``(Ray wall − pool wall) / pool wall`` per round; the line at the end
gives the median over rounds and the totals.

    python benchmarks/bench_engine.py [--games 200] [--workers 2] [--rounds 2]
        [--red rule-based] [--set duration=600]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ENGINES = ("ray", "local")


def run_once(engine: str, args: argparse.Namespace, out: Path) -> float:
    """Run the batch on ``engine``; return its wall time (s) and leave its JSON at
    ``out``."""
    cmd = [sys.executable, "-m", "console", "batch", "ctf", "--games", str(args.games),
           "--red", args.red, "--workers", str(args.workers), "--engine", engine,
           "--quiet", "--out", str(out)]
    for override in args.overrides:
        cmd += ["--set", override]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{engine}: exit {proc.returncode}\n{proc.stderr[-2000:]}")
    return wall


def games_of(path: Path) -> object:
    """The per-game results of a ``--out`` file (every game of every opponent)."""
    return json.loads(path.read_text())["results"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--games", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--red", default="rule-based")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args()
    walls: dict[str, list[float]] = {e: [] for e in ENGINES}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            order = ENGINES if r % 2 == 0 else ENGINES[::-1]
            results = {}
            for engine in order:
                out = Path(tmp) / f"{engine}-{r}.json"
                wall = run_once(engine, args, out)
                walls[engine].append(wall)
                results[engine] = games_of(out)
                print(f"round {r + 1}: {engine:5s} {wall:8.1f} s  "
                      f"{args.games / wall:6.2f} games/s", flush=True)
            if results["ray"] != results["local"]:
                raise SystemExit(f"round {r + 1}: the engines' games differ")
    overhead = [(ray - pool) / pool for ray, pool in zip(walls["ray"], walls["local"],
                                                          strict=True)]
    print(f"{args.games} games × {args.rounds} rounds, {args.workers} workers, "
          f"red {args.red}: Ray {sum(walls['ray']):.1f} s, pool "
          f"{sum(walls['local']):.1f} s in total; Ray's overhead per round "
          + ", ".join(f"{o:+.1%}" for o in overhead)
          + f" (median {statistics.median(overhead):+.1%}); games identical")


if __name__ == "__main__":
    main()
