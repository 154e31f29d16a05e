"""The full tick (world + comms + NOD + helm + dynamics) as a real-time factor at dt = 0.1 s.

Fleets of 10, 100 and 1,000 boats on the demo scenario (two options, waypoint behaviours,
range-limited comms scaled for a mean degree of about 8), and the HVU mission with 7 and
50 protectors (five behaviours: Voronoi, Voronoi-cell search, loiter Voronoi, intercept,
collision avoidance). Each figure is sim seconds per wall second (> 1: faster than real
time), with the time per tick split by stage: ``world`` (scenario rules), ``comms`` (the
exchange), ``inputs`` (available options and f_opt), ``nod`` (the agents stage: the NOD step
and the choice of option), ``helm``
(configure_helm + Helm.decide, on its 4 Hz schedule, shown per tick), ``dyn``
(the vehicles), ``rest`` (the runtime's own bookkeeping).

The floors, measured in the same run on the same fleet state, are what each kernel must
at least do, per tick:

* ``dyn``: the fleet's dynamics step (one compiled kernel);
* ``comms``: the range query that finds who hears whom (``cKDTree.query_pairs``);
* ``nod``: the neighbour sums as a sparse mat-vec ``A @ Z`` and the 8 ``tanh`` of an RK4
  step on the N × N_o opinions;
* ``helm``: one float32 multiply-add per active behaviour over the (N, C, S) grid plus
  the argmax, divided by the ticks per decision (helm period / dt);
* ``cpa``: the collision-avoidance behaviours' closest point of approach over the helm's
  candidates, for as many contact reports as those behaviours folded a tick in the timed
  ticks (0 when the fleet has no such behaviour): per report and (course, speed), in
  float32 numpy over (reports, C, S), −p·w = p·v − s (p·u), |w|² = s (s − 2 u·v) + |v|²,
  t* = clip(−p·w / |w|², 0, horizon), d² = |p|² + t* (t* |w|² − 2 (−p·w)), and the
  minimum over the reports. Avoidance evaluates every candidate against every report,
  so this is work the tick must do: without it the tick could not come within a few
  times the other floors by construction (docs/architecture.md).

``× floors`` is the tick over the sum of the five floors. With ``--kernels``, a line
per avoiding fleet also gives the compiled CPA fold against its floor and the tick
against the floors with the ``cpa`` floor capped at the fold's own time (the fold beats
its numpy floor here, so that is the stricter figure). The tick (``ms/tick``) is
timed without the stage timers (the best of three batches); ``rest`` is what the
stages, timed in other batches, leave of it.

    python benchmarks/bench_tick.py [--quick] [--cpu] [--split] [--kernels]

``--split`` adds a line per case with the helm's parts per tick: the scenario's
``configure_helm``, each behaviour (``active`` + ``objective``, or its ``aim``) and the solve (their
own timers: they also count inside the ``helm`` stage).

``--kernels`` adds a line per case with the time per tick spent inside the compiled
kernels (as called from Python, the largest first) and what is left: the Python
around them (``_timing.KernelTimes``).

``--cpu`` measures the process's CPU time instead of wall time: on a machine shared with
other work the wall clock counts the time this process waits for a core, the CPU clock
only the time it runs (everything here runs on one thread).
"""

from __future__ import annotations

import argparse
import math
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import numpy as np
from _timing import KernelTimes
from scipy.spatial import cKDTree

import console.agents.behaviors.avoid_collision as avoid_module
import console.agents.ivp.helm as helm_module
from console.agents.behaviors import AvoidCollision
from console.agents.behaviors._geometry import heading_unit
from console.runtime import Simulation
from console.scenarios.demo import DemoConfig, DemoScenario
from console.scenarios.hvu import HVUConfig, HVUScenario

STAGES = ("world", "comms", "inputs", "nod", "helm", "dyn", "rest")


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


clock: Callable[[], float] = time.perf_counter
"""The clock every figure is read from (``--cpu``: ``time.process_time``)."""


def _timed(acc: dict[str, float], stage: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` with its time added to ``acc[stage]``."""
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = clock()
        try:
            return fn(*args, **kwargs)
        finally:
            acc[stage] += clock() - t0
    return wrapper


def _stage_times(sim: Simulation, ticks: int, split: dict[str, float] | None = None
                 ) -> tuple[float, dict[str, float]]:
    """Seconds per tick over ``ticks`` ticks, and per stage (s per tick).

    ``split``: also add to it the helm's parts, s per tick: the scenario's
    ``configure_helm``, each behaviour (``active`` + ``objective``, or ``aim`` for a
    steering behaviour) and the solve.
    """
    acc: dict[str, float] = defaultdict(float)
    sc = sim.scenario
    wrapped = [(sc, "world_update", "world"), (sim.comms, "exchange", "comms"),
               (sc, "available_options", "inputs"), (sc, "inputs", "inputs"),
               (sim, "_agents_update", "nod"), (sc, "configure_helm", "helm"),
               (sim.helm, "decide", "helm"), (sim.backend, "step", "dyn")]
    parts: dict[str, float] = defaultdict(float)
    # A steering behaviour hands the helm its aim instead of an objective (a tree from
    # before the aims has no ``steers``).
    inner = [(b, name, b.name) for b in sim.helm.behaviors
             for name in ("active", "aim" if getattr(b, "steers", False) else "objective")]
    inner += [(sc, "configure_helm", "configure"), (helm_module, "solve_terms", "solve")]
    undo: list[tuple[object, str, dict[str, Any]]] = []

    def wrap(obj: object, name: str, into: dict[str, float], key: str) -> None:
        mine = vars(obj)  # instance (or module) attributes, to put back as they were
        undo.append((obj, name, {name: mine[name]} if name in mine else {}))
        setattr(obj, name, _timed(into, key, getattr(obj, name)))

    if split is not None:  # innermost first: the stage wrappers then time these too
        for obj, name, part in inner:
            wrap(obj, name, parts, part)
    for obj, name, stage in wrapped:
        wrap(obj, name, acc, stage)
    try:
        t0 = clock()
        for _ in range(ticks):
            sim.tick()
        total = (clock() - t0) / ticks
    finally:
        for obj, name, was in reversed(undo):
            if was:
                setattr(obj, name, was[name])
            else:
                delattr(obj, name)  # back to the class's method
    stages = {s: acc[s] / ticks for s in STAGES if s != "rest"}
    stages["rest"] = total - sum(stages.values())
    if split is not None:
        split.update({k: v / ticks for k, v in parts.items()})
    return total, stages


def _best(fn: Callable[[], object], calls: int) -> float:
    """Best of three batches of ``calls`` calls, s per call."""
    fn()
    times = []
    for _ in range(3):
        t0 = clock()
        for _ in range(calls):
            fn()
        times.append((clock() - t0) / calls)
    return min(times)


class _ReportCount:
    """Counts the contact reports the avoidance behaviours fold while in use:
    ``with _ReportCount() as r: …``, then ``r.rows``.

    They are ``_avoid_grid``'s first result (the rows it folded), or, in a tree from
    before it (to measure main's with this file), ``_fold_worst``'s rows argument.
    """

    def __init__(self) -> None:
        self.rows = 0
        self._name = "_avoid_grid" if hasattr(avoid_module, "_avoid_grid") else "_fold_worst"
        self._kernel = getattr(avoid_module, self._name)

    def __enter__(self) -> _ReportCount:
        kernel = self._kernel

        def counted(*args: Any) -> Any:
            out = kernel(*args)
            self.rows += out[0] if self._name == "_avoid_grid" else args[5].shape[0]
            return out

        setattr(avoid_module, self._name, counted)
        return self

    def __exit__(self, *exc: object) -> None:
        setattr(avoid_module, self._name, self._kernel)


def _cpa_floor(sim: Simulation, reports: int, horizon: float, calls: int) -> float:
    """The ``cpa`` floor of the module docstring for ``reports`` reports (horizon in s),
    s per call."""
    C, S = sim.domain.shape
    rng = np.random.default_rng(0)
    f = np.float32
    units = heading_unit(sim.domain.courses).reshape(-1, 2)
    p = rng.uniform(-40.0, 40.0, (reports, 2))  # own position less the contact's (m)
    v = rng.uniform(-2.0, 2.0, (reports, 2))  # the contact's velocity (m/s)
    pu = (p @ units.T).astype(f)[:, :, None]  # (E, C, 1)
    m2vu = (-2.0 * (v @ units.T)).astype(f)[:, :, None]
    pv = np.einsum("ij,ij->i", p, v).astype(f)[:, None, None]
    vv = np.einsum("ij,ij->i", v, v).astype(f)[:, None, None]
    pp = np.einsum("ij,ij->i", p, p).astype(f)[:, None, None]
    s = (float(sim.speed_max.max()) * sim.domain.speed_fractions).astype(f)[None, None, :]
    npw, ww, t = (np.empty((reports, C, S), dtype=f) for _ in range(3))
    best = np.empty((C, S), dtype=f)
    eps, zero, h = f(1e-12), f(0.0), f(horizon)

    def cpa() -> None:
        np.multiply(pu, s, out=npw)
        np.subtract(pv, npw, out=npw)  # −p·w
        np.add(m2vu, s, out=ww)
        np.multiply(ww, s, out=ww)
        np.add(ww, vv, out=ww)
        np.maximum(ww, eps, out=ww)  # |w|²
        np.divide(npw, ww, out=t)
        np.clip(t, zero, h, out=t)  # t*
        np.multiply(ww, t, out=ww)
        np.subtract(ww, npw, out=ww)
        np.subtract(ww, npw, out=ww)
        np.multiply(ww, t, out=ww)
        np.add(ww, pp, out=ww)  # d²
        np.minimum.reduce(ww, axis=0, out=best)

    return _best(cpa, calls)


def _floors(sim: Simulation, calls: int, reports_per_tick: float = 0.0
            ) -> dict[str, float]:
    """Each kernel's floor on this fleet, s per tick (see the module docstring).

    ``reports_per_tick``: contact reports the avoidance behaviours folded, per tick.
    """
    heading, speed = sim.desired_heading.copy(), sim.desired_speed.copy()
    state = sim.state.copy()
    pos = np.array(sim.position)
    reach = max(sim.comms.config.comm_range, sim.comms.config.critical_range)
    A = sim.comms_state.adjacency()
    Z = np.array(sim.Z)
    zbuf = np.empty_like(Z)

    def nod() -> None:
        m = A @ Z
        for _ in range(8):
            np.tanh(m, out=zbuf)

    n = sim.n_agents
    C, S = sim.domain.shape
    q = max(1, int(sim.helm_result.active.sum(axis=1).max()))  # behaviours per agent
    grids = [np.random.default_rng(k).random((n, C, S), dtype=np.float32) for k in range(q)]
    total, tmp = np.empty_like(grids[0]), np.empty_like(grids[0])

    def helm() -> None:
        np.multiply(grids[0], np.float32(2.0), out=total)
        for g in grids[1:]:
            np.multiply(g, np.float32(2.0), out=tmp)
            np.add(total, tmp, out=total)
        total.reshape(n, -1).argmax(axis=1)

    every = max(1.0, sim.helm_period / sim.dt)  # ticks per helm decision, on average
    out = {
        "dyn": _best(lambda: sim.dynamics.step(state, heading, speed, sim.dt), calls),
        "comms": _best(lambda: cKDTree(pos).query_pairs(reach, output_type="ndarray"), calls),
        "nod": _best(nod, calls),
        "helm": _best(helm, max(1, int(calls / every))) / every,
        "cpa": 0.0,
    }
    if reports_per_tick > 0:  # the floor of one decision's reports, per tick
        per_decision = max(1, round(reports_per_tick * every))
        horizon = next(b.cpa_horizon_s for b in sim.helm.behaviors
                       if isinstance(b, AvoidCollision))
        out["cpa"] = (_cpa_floor(sim, per_decision, horizon, max(1, int(calls / every)))
                      * reports_per_tick / per_decision)
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the cases and print a table; returns the figures."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer ticks")
    ap.add_argument("--cpu", action="store_true",
                    help="time with the process's CPU clock instead of the wall clock")
    ap.add_argument("--kernels", action="store_true",
                    help="also time the compiled kernels, and the Python around them")
    ap.add_argument("--split", action="store_true",
                    help="also time the helm's parts (configure, each behaviour, the solve)")
    args = ap.parse_args(argv)
    global clock
    clock = time.process_time if args.cpu else time.perf_counter
    cases = [("demo", 10, _demo), ("demo", 100, _demo), ("demo", 1000, _demo),
             ("hvu", 7, _hvu), ("hvu", 50, _hvu)]
    out: dict[str, Any] = {}
    print(f"{'case':<6}{'agents':>7}{'ms/tick':>9}{'RTF':>8}{'floors':>8}{'×':>6}   "
          + " ".join(f"{s:>6}" for s in STAGES) + "   (ms per tick)")
    for name, n, make in cases:
        sim = make(n)
        for _ in range(20):
            sim.tick()
        # At least 30 ticks (10 a batch, 4 helm decisions): fewer left the 1,000-boat
        # demo at batches of 3 ticks, one or two decisions, too few to compare trees.
        ticks = max(30, (60 if args.quick else 300) // max(1, n // 50))
        avoids = any(isinstance(b, AvoidCollision) for b in sim.helm.behaviors)
        with _ReportCount() as reports:
            runs = [_stage_times(sim, max(1, ticks // 3)) for _ in range(3)]
        reports_per_tick = reports.rows / (3 * max(1, ticks // 3)) if avoids else 0.0
        _, stages = min(runs, key=lambda r: r[0])
        # The tick itself is timed without the stage timers, which cost two clock reads
        # a stage (a CPU-clock read is a system call, a few µs on this machine); their
        # cost stays inside the stages, so ``rest`` is what the stages leave of it.
        per_tick = _best(sim.tick, max(1, ticks // 3))
        stages["rest"] = per_tick - sum(v for k, v in stages.items() if k != "rest")
        split: dict[str, float] = {}
        if args.split:
            _stage_times(sim, ticks, split)
        if args.kernels:
            with KernelTimes(clock) as kt:
                t0 = clock()
                for _ in range(ticks):
                    sim.tick()
                whole = (clock() - t0) / ticks
            per = {k: v / ticks for k, v in kt.seconds.items() if v > 0}
            out[f"{name}-{n}"] = {"kernels_ms": {k: v * 1e3 for k, v in per.items()},
                                  "kernels_whole_ms": whole * 1e3}
        floors = _floors(sim, max(3, ticks // 3), reports_per_tick)
        floor = sum(floors.values())
        rtf = sim.dt / per_tick
        out.setdefault(f"{name}-{n}", {}).update({
            "agents": n, "ms_per_tick": per_tick * 1e3, "real_time_factor": rtf,
            "stages_ms": {s: v * 1e3 for s, v in stages.items()},
            "floors_ms": {s: v * 1e3 for s, v in floors.items()},
            "floor_ms": floor * 1e3, "ratio_to_floor": per_tick / floor,
            "avoid_reports_per_tick": reports_per_tick})
        print(f"{name:<6}{n:>7}{per_tick * 1e3:>9.3f}{rtf:>8.1f}{floor * 1e3:>8.3f}"
              f"{per_tick / floor:>6.1f}   "
              + " ".join(f"{stages[s] * 1e3:>6.3f}" for s in STAGES))
        print(f"{'':<6}{'':>7}{'floors:':>9} " + ", ".join(
            f"{s} {v * 1e3:.3f}" for s, v in floors.items()))
        if args.kernels:
            top = sorted(per.items(), key=lambda kv: -kv[1])
            print(f"{'':<6}{'':>7}{'kernels:':>9} {kt.total() / ticks * 1e3:.3f} of "
                  f"{whole * 1e3:.3f} ms (Python around them "
                  f"{(whole - kt.total() / ticks) * 1e3:.3f}): " + ", ".join(
                      f"{k.rsplit('.', 1)[-1]} {v * 1e3:.3f}" for k, v in top[:8]))
            # The fold: _avoid_grid (its row selection and grid fill included), or
            # _fold_worst in a tree from before it.
            fold = per.get("agents.behaviors.avoid_collision._avoid_grid",
                           per.get("agents.behaviors.avoid_collision._fold_worst", 0.0))
            if floors["cpa"] > 0:
                # The compiled fold can beat its numpy floor: then the fold's own time is
                # the stricter bound, and the tick is also shown against that sum.
                strict = floor - floors["cpa"] + min(floors["cpa"], fold)
                out[f"{name}-{n}"]["ratio_to_strict_floor"] = per_tick / strict
                print(f"{'':<6}{'':>7}{'cpa:':>9} the fold {fold * 1e3:.3f} ms = "
                      f"{fold / floors['cpa']:.2f}× its floor; the tick is "
                      f"{per_tick / strict:.1f}× the floors with the cpa floor capped at it")
        if split:
            out[f"{name}-{n}"]["helm_split_ms"] = {k: v * 1e3 for k, v in split.items()}
            print(f"{'':<6}{'':>7}{'helm:':>9} " + ", ".join(
                f"{k} {v * 1e3:.3f}" for k, v in sorted(split.items(), key=lambda kv: -kv[1])))
    return out


if __name__ == "__main__":
    main()
