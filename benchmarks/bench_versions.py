"""Side by side across commits: the HVU tick and a whole CTF game through the public API only.

``bench_tick`` and ``bench_ctf`` read the runtime's internals (stages, floors), which
change from commit to commit; this one calls only what every commit since the CTF
engine has had — ``Simulation(HVUScenario(HVUConfig(protectors=n)), seed).tick()`` and
``play_game("cbpa", red, CTFRules(team_size=n), seed=s)`` — so that one copy of it times
an older checkout in the same session:

    python benchmarks/bench_versions.py [--hvu 7] [--ctf 3] [--cpu]
    git worktree add /tmp/old c189ca0
    (cd /tmp/old && PYTHONPATH=/tmp/old python /path/to/benchmarks/bench_versions.py --cpu)

The HVU figure is the best of ``--repeats`` batches of ``--ticks`` ticks after 50 ticks of
warm-up (seed 0), in ms per tick and as a real-time factor at dt = 0.1 s; the CTF figure
is one 600 s game (blue CBPA against ``--red``, seed 1) in seconds. ``--cpu`` reads the
process's CPU clock instead of the wall clock (on a shared machine the wall clock also
counts the waits for a core; everything here runs on one thread).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

from console.runtime import Simulation
from console.scenarios.ctf.game import play_game
from console.scenarios.ctf.rules import CTFRules
from console.scenarios.hvu import HVUConfig, HVUScenario


def hvu_tick(protectors: int, ticks: int, repeats: int, clock: Callable[[], float]) -> float:
    """Seconds per tick of the HVU mission with ``protectors`` boats (best batch)."""
    sim = Simulation(HVUScenario(HVUConfig(protectors=protectors)), seed=0)
    for _ in range(50):
        sim.tick()
    best = float("inf")
    for _ in range(repeats):
        t0 = clock()
        for _ in range(ticks):
            sim.tick()
        best = min(best, (clock() - t0) / ticks)
    return best


def ctf_game(team_size: int, red: str, clock: Callable[[], float]) -> tuple[float, object]:
    """Seconds for one 600 s game, and its score."""
    t0 = clock()
    result = play_game("cbpa", red, CTFRules(team_size=team_size, duration=600.0), seed=1)
    return clock() - t0, result.score


def main(argv: list[str] | None = None) -> dict[str, float]:
    """Print the figures and return them."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hvu", type=int, nargs="*", default=[7], help="protector counts")
    ap.add_argument("--ctf", type=int, nargs="*", default=[3], help="team sizes")
    ap.add_argument("--red", default="rule-based", help="red team policy")
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--cpu", action="store_true",
                    help="time with the process's CPU clock instead of the wall clock")
    args = ap.parse_args(argv)
    clock = time.process_time if args.cpu else time.perf_counter
    kind = "CPU" if args.cpu else "wall"
    out: dict[str, float] = {}
    for n in args.hvu:
        s = hvu_tick(n, args.ticks, args.repeats, clock)
        out[f"hvu-{n}_ms_per_tick"] = s * 1e3
        print(f"hvu {n} boats: {s * 1e3:.3f} ms per tick ({kind}), {0.1 / s:.0f}× real time")
    for n in args.ctf:
        s, score = ctf_game(n, args.red, clock)
        out[f"ctf-{n}v{n}_s"] = s
        print(f"ctf {n}v{n} 600 s game vs {args.red}: {s:.2f} s ({kind}), score {score}")
    return out


if __name__ == "__main__":
    main()
