"""The per-agent census's cost on each publish, for 10, 100 and 1,000 boats.

Every snapshot (``Simulation.snapshot_message``, published to the UI and the API at the
panel rate, and the recorder's ``/fleet/opinions`` at every tick) carries each vehicle's
own census (``Simulation.agent_census``: Σ_k a_ik z_kj and the reports per option over
its inbox). This times that call against two floors measured in the same run on the
same fleet state:

* ``snapshot``: the whole ``snapshot_message(metrics=False)``, census included (the
  census's share of a publish);
* ``opinion sums``: ``Contacts.opinion_sums()``, the one compiled pass over the inbox
  that the NOD step itself makes (what a census over the same reports must at least do).

Fleets are the demo scenario scaled for a mean degree of about 8 (``bench_tick._demo``),
ticked 20 s so that the inboxes are full.

    python benchmarks/bench_census.py [--repeats 7]
"""

from __future__ import annotations

import argparse

import numpy as np
from _timing import batch_times
from bench_tick import _demo


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7, help="batches per figure (median)")
    args = ap.parse_args(argv)
    print(f"{'boats':>6} {'reports':>8} {'census µs':>10} {'opinion sums µs':>16} "
          f"{'snapshot µs':>12} {'census share':>13}")
    for n in (10, 100, 1000):
        sim = _demo(n)
        sim.run(20.0)
        assert sim.contacts is not None
        census = float(np.median(batch_times(sim.agent_census, args.repeats)))
        sums = float(np.median(batch_times(sim.contacts.opinion_sums, args.repeats)))
        snap = float(np.median(batch_times(lambda s=sim: s.snapshot_message(metrics=False),
                                           args.repeats)))
        print(f"{n:>6} {len(sim.contacts):>8} {census * 1e6:>10.1f} {sums * 1e6:>16.1f} "
              f"{snap * 1e6:>12.1f} {100 * census / snap:>12.1f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
