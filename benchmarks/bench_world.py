"""World physics speed: one USV dynamics step and one comms exchange for N agents.

Run ``python benchmarks/bench_world.py [--sizes 10 100 1000] [--batches 5]``.

Each figure is compared with a floor measured in the same run on the same arrays:

* dynamics: ``FLOOR_OPS`` allocating elementwise numpy ops on (N,) float arrays, about
  the number of ufunc calls one ``FleetDynamics.step`` makes (counted by hand);
* comms: ``cKDTree(positions).query_pairs(range)`` alone on the same positions, the one
  spatial query an exchange cannot do without.

Agents are spread uniformly over a square sized so that each has about ten others in
comm range, as in a dense field deployment; the figures are µs per agent-step.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree

from console.agents.comms import CommsConfig, CommsModel
from console.agents.dynamics import HERON, FleetDynamics, FleetState

FLOOR_OPS = 100
"""Elementwise ops in the dynamics floor, about the ufunc calls of one step."""
MEAN_NEIGHBOURS = 10.0
"""Mean number of agents inside comm range of each agent."""
DT = 0.1


def _best_mean(fn: Callable[[], object], batches: int, min_batch_s: float = 0.05) -> float:
    """Best over ``batches`` of the mean time of one call (s), after a warm-up."""
    fn()
    reps = 1
    while True:  # size a batch to last at least min_batch_s
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        if time.perf_counter() - t0 >= min_batch_s:
            break
        reps *= 2
    best = math.inf
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        best = min(best, (time.perf_counter() - t0) / reps)
    return best


def _positions(n: int, comm_range: float, rng: np.random.Generator) -> np.ndarray:
    side = comm_range * math.sqrt(n * math.pi / MEAN_NEIGHBOURS)
    return rng.uniform(0.0, side, (n, 2))


def bench_dynamics(n: int, batches: int, rng: np.random.Generator) -> dict[str, float]:
    dyn = FleetDynamics([HERON] * n)
    state = FleetState.at(rng.uniform(0, 500, (n, 2)), rng.uniform(0, 360, n))
    want_h = rng.uniform(0, 360, n)
    want_v = rng.uniform(0, 2, n)
    step = _best_mean(lambda: dyn.step(state, want_h, want_v, DT), batches)

    a, b = rng.uniform(0, 1, n), rng.uniform(1, 2, n)

    def floor() -> None:
        c = a
        for _ in range(FLOOR_OPS):
            c = c * b
    fl = _best_mean(floor, batches)
    return {"step_us": step * 1e6, "us_per_agent": step * 1e6 / n,
            "floor_us_per_agent": fl * 1e6 / n, "ratio": step / fl}


def bench_comms(n: int, batches: int, rng: np.random.Generator,
                config: CommsConfig) -> dict[str, float]:
    pos = _positions(n, config.comm_range, rng)
    model = CommsModel(n, config, DT)
    messages = {"position": pos, "heading": rng.uniform(0, 360, n), "speed": np.ones(n),
                "option": np.zeros(n, dtype=int), "z": rng.normal(size=(n, 3)),
                "battery": np.ones(n)}
    gen = np.random.default_rng(0)
    tick = [0]

    def exchange() -> None:
        model.exchange(tick[0], messages, gen)
        tick[0] += 1
    for _ in range(model.staleness_ticks() + 1):  # fill the inboxes first
        exchange()
    ex = _best_mean(exchange, batches)
    state = model.exchange(tick[0], messages, gen)
    tick[0] += 1
    fl = _best_mean(lambda: cKDTree(pos).query_pairs(config.comm_range, output_type="ndarray"),
                    batches)
    return {"exchange_us": ex * 1e6, "us_per_agent": ex * 1e6 / n,
            "floor_us_per_agent": fl * 1e6 / n, "ratio": ex / fl,
            "mean_degree": float(np.mean(state.degree))}


def main(argv: list[str] | None = None) -> dict[str, dict[int, dict[str, float]]]:
    """Run the benchmark, print a table, and return the figures by kind and N."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 1000])
    parser.add_argument("--batches", type=int, default=5)
    parser.add_argument("--drop", type=float, default=0.0,
                        help="comms drop probability (0 skips the random draws)")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(1)
    config = CommsConfig(drop_probability=args.drop)
    out: dict[str, dict[int, dict[str, float]]] = {"dynamics": {}, "comms": {}}
    for n in args.sizes:
        out["dynamics"][n] = bench_dynamics(n, args.batches, rng)
        out["comms"][n] = bench_comms(n, args.batches, rng, config)

    print(f"dynamics: FleetDynamics.step (Heron fleet) vs {FLOOR_OPS} numpy elementwise ops")
    print(f"{'N':>6} {'µs/step':>10} {'µs/agent':>10} {'floor µs/agent':>15} {'× floor':>8}")
    for n, r in out["dynamics"].items():
        print(f"{n:>6} {r['step_us']:>10.1f} {r['us_per_agent']:>10.3f} "
              f"{r['floor_us_per_agent']:>15.3f} {r['ratio']:>8.2f}")
    print(f"\ncomms: CommsModel.exchange (drop p = {args.drop}) vs cKDTree query_pairs alone")
    print(f"{'N':>6} {'µs/tick':>10} {'µs/agent':>10} {'floor µs/agent':>15} {'× floor':>8} "
          f"{'degree':>7}")
    for n, r in out["comms"].items():
        print(f"{n:>6} {r['exchange_us']:>10.1f} {r['us_per_agent']:>10.3f} "
              f"{r['floor_us_per_agent']:>15.3f} {r['ratio']:>8.2f} {r['mean_degree']:>7.1f}")
    return out


if __name__ == "__main__":
    main()
