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

``neighbor_sum`` is ``Contacts.neighbor_sum(z)``, the per-owner sum
(``contacts._owner_sums``) the census's opinion sums are, on its own.

Fleets are the demo scenario scaled for a mean degree of about 8 (``bench_tick._demo``),
ticked 20 s so that the inboxes are full.

``--cpu`` reads the process's CPU clock instead of the wall clock (on a shared machine
the wall clock also counts the time this process waits for a core).

    python benchmarks/bench_census.py [--repeats 7] [--cpu]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _timing import batch_times
from bench_tick import _demo


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7, help="batches per figure (median)")
    ap.add_argument("--cpu", action="store_true",
                    help="time with the process's CPU clock instead of the wall clock")
    args = ap.parse_args(argv)
    clock = time.process_time if args.cpu else time.perf_counter
    print(f"{'boats':>6} {'reports':>8} {'census µs':>10} {'neighbor_sum µs':>16} "
          f"{'opinion sums µs':>16} {'snapshot µs':>12} {'census share':>13}")
    for n in (10, 100, 1000):
        sim = _demo(n)
        sim.run(20.0)
        assert sim.contacts is not None
        census = float(np.median(batch_times(sim.agent_census, args.repeats, clock=clock)))
        sums = float(np.median(batch_times(sim.contacts.opinion_sums, args.repeats,
                                         clock=clock)))
        c = sim.contacts
        owner_sum = float(np.median(batch_times(lambda c=c: c.neighbor_sum(c.z), args.repeats,
                                                clock=clock)))
        snap = float(np.median(batch_times(lambda s=sim: s.snapshot_message(metrics=False),
                                           args.repeats, clock=clock)))
        print(f"{n:>6} {len(sim.contacts):>8} {census * 1e6:>10.1f} {owner_sum * 1e6:>16.1f} "
              f"{sums * 1e6:>16.1f} "
              f"{snap * 1e6:>12.1f} {100 * census / snap:>12.1f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
