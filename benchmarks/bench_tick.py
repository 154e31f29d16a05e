"""The full tick (world + comms + NOD + helm + dynamics) as a real-time factor at dt = 0.1 s.

Fleets of 10, 100 and 1,000 boats on the demo scenario (two options, waypoint behaviours,
range-limited comms scaled for a mean degree of about 8), and the HVU mission with 7 and
50 protectors (five behaviours: Voronoi, Voronoi-cell search, loiter Voronoi, intercept,
collision avoidance). Each figure is sim seconds per wall second (> 1: faster than real
time), with the time per tick split by stage. The floor, measured in the same run, is the
cost of the tick's fixed numpy plumbing alone: the same fleet's dynamics step.

    python benchmarks/bench_tick.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

import numpy as np

from console.runtime import Simulation
from console.scenarios.demo import DemoConfig, DemoScenario
from console.scenarios.hvu import HVUConfig, HVUScenario


def _demo(n: int) -> Simulation:
    # Keep the mean degree near 8: boats uniform in a square of side L, range r with
    # n π r² / L² ≈ 8.
    side = 40.0 * math.sqrt(n)
    r = side * math.sqrt(8.0 / (math.pi * n))
    cfg = DemoConfig(boats=n, start_spread=side / 2, comm_range=r,
                     station_a=(-side, side), station_b=(side, side))
    return Simulation(DemoScenario(cfg), seed=0)


def _hvu(n: int) -> Simulation:
    return Simulation(HVUScenario(HVUConfig(protectors=n)), seed=0)


def _time_ticks(sim: Simulation, ticks: int) -> float:
    t0 = time.perf_counter()
    for _ in range(ticks):
        sim.tick()
    return (time.perf_counter() - t0) / ticks


def _floor(sim: Simulation, ticks: int) -> float:
    heading, speed = sim.desired_heading.copy(), sim.desired_speed.copy()
    state = sim.state.copy()
    t0 = time.perf_counter()
    for _ in range(ticks):
        sim.dynamics.step(state, heading, speed, sim.dt)
    return (time.perf_counter() - t0) / ticks


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the cases and print a table; returns the figures."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer ticks")
    args = ap.parse_args(argv)
    cases = [("demo", 10, _demo), ("demo", 100, _demo), ("demo", 1000, _demo),
             ("hvu", 7, _hvu), ("hvu", 50, _hvu)]
    out: dict[str, Any] = {}
    print(f"{'case':<12}{'agents':>7}{'ms/tick':>10}{'RTF':>9}{'floor ms':>10}{'× floor':>9}")
    for name, n, make in cases:
        sim = make(n)
        warm = 20
        ticks = max(10, (60 if args.quick else 300) // max(1, n // 50))
        for _ in range(warm):
            sim.tick()
        per_tick = float(np.median([_time_ticks(sim, max(1, ticks // 3)) for _ in range(3)]))
        floor = _floor(sim, ticks)
        rtf = sim.dt / per_tick
        key = f"{name}-{n}"
        out[key] = {"agents": n, "ms_per_tick": per_tick * 1e3, "real_time_factor": rtf,
                    "floor_ms": floor * 1e3, "ratio_to_floor": per_tick / floor}
        print(f"{name:<12}{n:>7}{per_tick * 1e3:>10.2f}{rtf:>9.1f}{floor * 1e3:>10.3f}"
              f"{per_tick / floor:>9.1f}")
    return out


if __name__ == "__main__":
    main()
