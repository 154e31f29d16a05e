"""Record seeded games and runs, and compare two records: does a refactor change them?

    python scripts/same_runs.py record OUT.json [--sizes 3 6 10] [--seeds 3]
    python scripts/same_runs.py compare A.json B.json

``record`` plays CTF games (blue CBPA against rule-based, default and cbpa; seeds
0 … ``--seeds`` − 1 for the first size, seed 0 for the others, no cbpa mirror match at
10v10) and keeps every result field (score, grabs, captures, tags, out-of-bounds,
winner, every event with its time), then runs the HVU (120 s), seek-and-sample (60 s)
and demo (60 s) scenarios with seed 1 and keeps their final poses, opinions and
desired headings as exact float hex strings. Run it in two checkouts (``PYTHONPATH``
set to each) and ``compare`` the files: a pure refactor gives ``identical`` for all.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from typing import Any

import numpy as np

from console.runtime import Simulation
from console.scenarios import make_scenario
from console.scenarios.ctf.game import play_game
from console.scenarios.ctf.rules import CTFRules

REDS = ("rule-based", "default", "cbpa")
FLEETS = (("hvu", 120.0), ("seek_sample", 60.0), ("demo", 60.0))


def _exact(a: np.ndarray) -> list[str]:
    """Every value of ``a`` as a float hex string (bit-exact in JSON)."""
    return [float(v).hex() for v in np.asarray(a, dtype=float).ravel()]


def record(sizes: list[int], seeds: int) -> dict[str, Any]:
    """The games and fleet states described in the module docstring."""
    games: dict[str, Any] = {}
    for k, n in enumerate(sizes):
        for red in REDS:
            if n == 10 and red == "cbpa":
                continue
            for seed in range(seeds if k == 0 else 1):
                result = play_game("cbpa", red, CTFRules(team_size=n), seed=seed)
                games[f"ctf {n}v{n} {red} seed {seed}"] = json.loads(
                    json.dumps(asdict(result), default=str))
    for name, duration in FLEETS:
        sim = Simulation(make_scenario(name), seed=1)
        sim.run(duration)
        games[f"{name} {duration:.0f} s"] = {"rows": _exact(sim.state.rows),
                                             "Z": _exact(sim.Z),
                                             "desired_heading": _exact(sim.desired_heading)}
    return games


def compare(a: dict[str, Any], b: dict[str, Any]) -> int:
    """Print identical / differs per entry; returns how many differ (or are missing)."""
    bad = 0
    for key in sorted(set(a) | set(b)):
        same = key in a and key in b and a[key] == b[key]
        bad += not same
        print(f"{key}: {'identical' if same else 'DIFFERS'}")
    print(f"{len(set(a) | set(b)) - bad} identical, {bad} differ")
    return bad


def main(argv: list[str] | None = None) -> int:
    """Parse the command line and record or compare."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    rec = sub.add_parser("record", help="play and keep the games and runs")
    rec.add_argument("out")
    rec.add_argument("--sizes", type=int, nargs="+", default=[3, 6, 10])
    rec.add_argument("--seeds", type=int, default=3, help="seeds of the first size")
    cmp_ = sub.add_parser("compare", help="compare two records")
    cmp_.add_argument("a")
    cmp_.add_argument("b")
    args = ap.parse_args(argv)
    if args.cmd == "record":
        with open(args.out, "w") as f:
            json.dump(record(args.sizes, args.seeds), f, indent=1)
        return 0
    with open(args.a) as fa, open(args.b) as fb:
        return 1 if compare(json.load(fa), json.load(fb)) else 0


if __name__ == "__main__":
    raise SystemExit(main())
