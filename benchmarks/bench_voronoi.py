"""Cost of the geometric behaviours per helm tick, fleet-wide.

    python benchmarks/bench_voronoi.py [--sizes 10 100 1000] [--repeats 3]

Fleets of N agents spread uniformly over a square sized for ~8 comm neighbours each
(100 m comm range), every agent holding reports of all agents in range. Measured, per
tick for the whole fleet:

* ``voronoi``: Voronoi.compute_cells (every agent's own cell from its own inbox, the
  compiled half-plane clipping of ``behaviors/_cells.py``); reference: the same
  half-plane clips done as one vectorised shapely call (``shapely.intersection(region,
  halfplanes)``, one GEOS intersection per report row, no per-agent Python loop) — the
  fastest shapely formulation, so a ratio below 1 is the kernel beating it.
* ``search``: VoronoiSearch.update + compute_targets (10 m grid);
  floor: the ``voronoi`` figure, since the search must compute the same cells.
* ``avoid``: AvoidCollision.objective (CPA grid for every contact in 200 m);
  floor: one numpy pass writing an array of the same (E, C, S) float64 shape.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import shapely
from shapely.geometry import box

from console.agents.behaviors.avoid_collision import AvoidCollision
from console.agents.behaviors.voronoi import Voronoi
from console.agents.behaviors.voronoi_search import VoronoiSearch
from console.agents.contacts import Contacts
from console.agents.ivp import HelmContext, IvPDomain

COMM_RANGE_M = 100.0
NEIGHBOURS = 8.0


def fleet(n: int, rng: np.random.Generator) -> tuple[HelmContext, float]:
    """A context with n agents in range-limited contact, and the square's side (m)."""
    side = float(np.sqrt(n * np.pi * COMM_RANGE_M**2 / NEIGHBOURS))
    pos = rng.uniform(0.0, side, (n, 2))
    heading = rng.uniform(0.0, 360.0, n)
    speed = rng.uniform(0.0, 2.0, n)
    d = np.hypot(*(pos[:, None] - pos[None]).transpose(2, 0, 1))
    owner, index = np.nonzero((d < COMM_RANGE_M) & ~np.eye(n, dtype=bool))
    contacts = Contacts(n, owner, index, pos[index], heading[index], speed[index],
                        np.zeros(len(owner), dtype=np.int64), np.zeros((len(owner), 2)),
                        np.zeros(len(owner)))
    ctx = HelmContext(t=0.0, position=pos, heading=heading, speed=speed,
                      speed_max=np.full(n, 2.0), option=np.zeros(n, dtype=np.int64),
                      contacts=contacts, domain=IvPDomain())
    return ctx, side


def best_of(fn: Callable[[], object], repeats: int) -> float:
    """Fastest wall time of ``repeats`` calls (s)."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def halfplane_floor(ctx: HelmContext, region: shapely.Polygon) -> Callable[[], object]:
    """One GEOS intersection per report row, vectorised: shapely's best at the clipping."""
    c = ctx.contacts
    p, q = ctx.position[c.owner], c.position
    d = q - p
    dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
    n = d / dist[:, None]
    t = np.stack([-n[:, 1], n[:, 0]], axis=1)
    m = p + 0.5 * d
    L = 2.0 * max(region.bounds[2], region.bounds[3])
    halfplanes = shapely.polygons(np.stack(
        [m + L * t, m + L * t - 2 * L * n, m - L * t - 2 * L * n, m - L * t], axis=1))
    return lambda: shapely.intersection(region, halfplanes)


def main(argv: list[str] | None = None) -> dict[str, dict[int, dict[str, float]]]:
    """Run the benchmark; print a table and return {case: {N: {seconds, floor, ratio}}}."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 1000])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    results: dict[str, dict[int, dict[str, float]]] = {"voronoi": {}, "search": {}, "avoid": {}}
    print(f"{'case':8} {'N':>5} {'edges':>6} {'tick ms':>9} {'ref ms':>9} {'ratio':>6}"
          "   (ref: voronoi — shapely vectorised; search — the voronoi figure; "
          "avoid — one numpy pass over (E, C, S))")
    for n in args.sizes:
        ctx, side = fleet(n, rng)
        region = box(0.0, 0.0, side, side)
        agents = np.arange(n)
        vor = Voronoi(region=region, speed=1.0)
        t_vor = best_of(lambda v=vor, c=ctx, a=agents: v.compute_cells(c, a), args.repeats)
        t_floor = best_of(halfplane_floor(ctx, region), args.repeats)

        search = VoronoiSearch(region=region, speed=1.0, grid_resolution_m=10.0)

        def search_tick(s: VoronoiSearch = search, c: HelmContext = ctx,
                        a: np.ndarray = agents) -> None:
            s.update(c)
            s.compute_targets(c, a)

        t_search = best_of(search_tick, args.repeats)

        avoid = AvoidCollision()
        t_avoid = best_of(lambda b=avoid, c=ctx, a=agents: b.objective(c, a), args.repeats)
        e = len(ctx.contacts)
        shape = (max(e, 1), *ctx.domain.shape)
        src = np.ones(shape)
        out = np.empty(shape)
        t_mem = best_of(lambda s=src, o=out: np.sqrt(s, out=o), args.repeats)

        for case, t, f in (("voronoi", t_vor, t_floor), ("search", t_search, t_vor),
                           ("avoid", t_avoid, t_mem)):
            results[case][n] = {"seconds": t, "floor": f, "ratio": t / f, "edges": float(e)}
            print(f"{case:8} {n:>5} {e:>6} {1e3 * t:>9.2f} {1e3 * f:>9.2f} {t / f:>6.1f}")
    return results


if __name__ == "__main__":
    main()
