"""00 · A headless run: a registered scenario, seeded, no server, no browser.

Run it:  python examples/00_headless_run.py --scenario hvu --seconds 60

The same tick the console runs (``console.runtime.Simulation``); the fleet count and the
scenario's metrics at the end, as ``cbpa run`` prints them.
"""

from __future__ import annotations

import argparse
import json

from console.runtime import Simulation
from console.scenarios import available, make_scenario


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="demo", choices=available())
    p.add_argument("--seconds", type=float, default=30.0, help="sim time to run (s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a scenario parameter (repeatable), e.g. --set boats=8")
    args = p.parse_args()
    overrides = dict(item.split("=", 1) for item in args.set)
    sim = Simulation(make_scenario(args.scenario, overrides=overrides), seed=args.seed)
    sim.run(args.seconds)
    print(f"{args.scenario}: {sim.t:.1f} s simulated, fleet count {sim.fleet_count()}")
    print(json.dumps(sim.scenario.metrics(sim), indent=1, default=str)[:2000])


if __name__ == "__main__":
    main()
