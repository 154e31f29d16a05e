"""Helm solve cost per agent on the 360 × 21 domain, against a numpy floor.

Four behaviours in a realistic mix — two separable course+speed (sum), one
max-coupled, one full grid — for 1, 100 and 1,000 agents. The floor, measured in the
same run on the same objectives, is what any grid-based solve must at least do: the
same number of float32 multiply-adds (one per behaviour) over pre-rendered
(n, 360, 21) grids plus one argmax.

Run: ``python benchmarks/bench_helm.py [--agents 1 100 1000] [--repeats 7]``
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np
from _timing import batch_times

from console.agents.contacts import Contacts
from console.agents.ivp import (
    Behavior,
    Helm,
    HelmContext,
    IvPDomain,
    Objective,
    course_peak,
    solve,
    speed_peak,
)


class _Fixed(Behavior):
    """A behaviour whose objective is precomputed (so the helm itself is timed)."""

    def __init__(self, name: str, priority: float, full: Objective) -> None:
        super().__init__(name, priority)
        self.full = full

    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        return self.full if len(agents) == self.full.n_agents else self.full.take(agents)


def _objectives(rng: np.random.Generator, domain: IvPDomain, n: int) -> list[Objective]:
    vmax = np.full(n, 2.0)
    speeds = domain.speed_grid(vmax)

    def peaks() -> tuple[np.ndarray, np.ndarray]:
        c = course_peak(domain, rng.uniform(0, 360, n), peakwidth=0, basewidth=180, maxutil=50)
        s = speed_peak(speeds, rng.uniform(0, 2, n), peakwidth=0, basewidth=2.0, maxutil=50)
        return c, s

    c1, s1 = peaks()
    c2, s2 = peaks()
    c3, s3 = peaks()
    grid = rng.uniform(0, 100, (n, *domain.shape)).astype(np.float32)
    return [Objective.couple(c1, s1), Objective.couple(c2, s2),
            Objective.couple(c3, s3, coupling="max"), Objective.of_grid(grid)]


def _best_time(fn: Callable[[], object], repeats: int, min_time: float = 0.02) -> float:
    """Best per-call time (s) over ``repeats`` batches."""
    return float(batch_times(fn, repeats, min_time).min())


def _floor_fn(grids: list[np.ndarray], w: np.ndarray) -> Callable[[], np.ndarray]:
    """One float32 multiply-add per behaviour over pre-rendered grids, then one argmax."""
    acc = np.empty_like(grids[0])
    tmp = np.empty_like(grids[0])
    w32 = w.astype(np.float32)
    n = grids[0].shape[0]

    def floor() -> np.ndarray:
        np.multiply(grids[0], w32[0], out=acc)
        for g, wq in zip(grids[1:], w32[1:], strict=True):
            np.multiply(g, wq, out=tmp)
            np.add(acc, tmp, out=acc)
        return acc.reshape(n, -1).argmax(axis=1)

    return floor


def _measure(rng: np.random.Generator, domain: IvPDomain, n: int, repeats: int) -> dict:
    """µs per agent of solve, Helm.decide and the floor for n agents."""
    objs = _objectives(rng, domain, n)
    w = np.array([100.0, 80.0, 60.0, 40.0])
    weights = np.tile(w, (n, 1))
    vmax = np.full(n, 2.0)
    behaviors = [_Fixed(f"b{q}", w[q], o) for q, o in enumerate(objs)]
    helm = Helm(domain, behaviors, np.ones((1, 4)))
    ctx = HelmContext(0.0, rng.uniform(0, 100, (n, 2)), np.zeros(n), np.zeros(n), vmax,
                      np.zeros(n, dtype=int), Contacts.empty(n), domain)
    floor = _floor_fn([o.render(domain) for o in objs], w)
    # The same answer as the floor, up to float32 summation order on near-ties.
    dec = solve(domain, objs, weights, vmax)
    agree = float(np.mean(dec.course_index * domain.speed_points + dec.speed_index == floor()))
    t_solve = _best_time(lambda: solve(domain, objs, weights, vmax), repeats) / n * 1e6
    t_helm = _best_time(lambda: helm.decide(ctx), repeats) / n * 1e6
    t_floor = _best_time(floor, repeats) / n * 1e6
    return {"solve_us": t_solve, "helm_us": t_helm, "floor_us": t_floor,
            "solve_over_floor": t_solve / t_floor, "helm_over_floor": t_helm / t_floor,
            "agree_with_floor": agree}


def main(argv: list[str] | None = None) -> dict:
    """Print a table and return {n: {"solve_us", "helm_us", "floor_us", ...}} (µs per agent)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, nargs="+", default=[1, 100, 1000])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    domain = IvPDomain()
    results: dict[int, dict[str, float]] = {}
    print(f"helm solve, 4 behaviours on {domain.course_points} × {domain.speed_points}, "
          f"µs per agent (best of {args.repeats})")
    print(f"{'agents':>7} {'solve':>9} {'helm':>9} {'floor':>9} {'solve/floor':>12} "
          f"{'helm/floor':>11}")
    for n in args.agents:
        results[n] = _measure(rng, domain, n, args.repeats)
        r = results[n]
        print(f"{n:>7} {r['solve_us']:>9.1f} {r['helm_us']:>9.1f} {r['floor_us']:>9.1f} "
              f"{r['solve_over_floor']:>12.2f} {r['helm_over_floor']:>11.2f}   "
              f"(argmax agrees with floor for {r['agree_with_floor']:.1%})")
    return results


if __name__ == "__main__":
    main()
