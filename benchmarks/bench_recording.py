"""Recording overhead on tick time, and MCAP file size per simulated minute.

Runs the same seeded scenario with and without a :class:`Recorder` (repeats
interleaved, off/on order alternating), and reports the median wall tick time of each,
the mean process CPU time per tick of each (less disturbed by other jobs on a shared
machine), the overhead (target ≤ 10 %), the recorder's own time per tick (measured
around its ``on_tick``), and the file size per simulated minute, extrapolated to 30
minutes. The
floor is the unrecorded tick time measured in the same run on the same fleet.
``--full`` also records a real 30-minute run and reports its size.

    python benchmarks/bench_recording.py [--ticks 600] [--repeats 5] [--full]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from console.runtime import Simulation
from console.scenarios import available, make_scenario
from console.server.recording.recorder import Recorder


def _scenario(name: str, vehicles: int) -> Any:
    """The scenario with ``vehicles`` boats (demo: ``boats``; hvu: its fleet-size key)."""
    cls_overrides: dict[str, Any] = {}
    if name == "demo":
        cls_overrides["boats"] = vehicles
    sc = make_scenario(name, overrides=cls_overrides)
    if name != "demo":
        from console.scenarios.config import describe

        keys = [f.name for f in describe(type(sc.config))]
        for key in ("protectors", "boats", "vehicles", "n_vehicles", "agents"):
            if key in keys:
                sc = make_scenario(name, overrides={key: vehicles})
                break
    return sc


def _timed_run(name: str, vehicles: int, seed: int, ticks: int, path: Path | None,
               ) -> dict[str, Any]:
    sim = Simulation(_scenario(name, vehicles), seed=seed)
    rec = None
    rec_time = [0.0]
    rec_cpu = [0.0]
    if path is not None:
        rec = Recorder.for_simulation(sim, path, attach=False)

        def timed(s: Simulation) -> None:
            c0, t0 = time.process_time(), time.perf_counter()
            rec.on_tick(s)
            rec_time[0] += time.perf_counter() - t0
            rec_cpu[0] += time.process_time() - c0

        sim.observers.append(timed)
    walls, cpus = [], []
    for _ in range(ticks):
        c0, t0 = time.process_time(), time.perf_counter()
        sim.tick()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    size = 0
    if rec is not None:
        t0 = time.perf_counter()
        rec.close()
        rec_time[0] += time.perf_counter() - t0
        size = path.stat().st_size
    return {"tick_median": statistics.median(walls), "tick_mean": statistics.fmean(walls),
            "cpu_mean": statistics.fmean(cpus),
            "recorder_per_tick": rec_time[0] / ticks, "recorder_cpu_per_tick": rec_cpu[0] / ticks,
            "size": size,
            "n_vehicles": sim.n_agents, "sim_seconds": sim.t}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Measure, print a table and return the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="hvu" if "hvu" in available() else "demo")
    ap.add_argument("--vehicles", type=int, default=7)
    ap.add_argument("--ticks", type=int, default=600, help="ticks per timed run")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--full", action="store_true", help="also record a 30-minute run")
    args = ap.parse_args(argv)

    off: list[dict[str, Any]] = []
    on: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            order = ("off", "on") if r % 2 == 0 else ("on", "off")
            for mode in order:
                path = Path(tmp) / f"bench-{r}.mcap" if mode == "on" else None
                res = _timed_run(args.scenario, args.vehicles, args.seed, args.ticks, path)
                (on if mode == "on" else off).append(res)
        full: dict[str, Any] | None = None
        if args.full:
            path = Path(tmp) / "full.mcap"
            t0 = time.perf_counter()
            res = _timed_run(args.scenario, args.vehicles, args.seed, 18_000, path)
            full = {"size_bytes": res["size"], "wall_s": time.perf_counter() - t0,
                    "sim_s": res["sim_seconds"], "n_vehicles": res["n_vehicles"]}

    t_off = statistics.median(x["tick_median"] for x in off)
    t_on = statistics.median(x["tick_median"] for x in on)
    rec_tick = statistics.median(x["recorder_per_tick"] for x in on)
    rec_cpu = statistics.median(x["recorder_cpu_per_tick"] for x in on)
    cpu_off = statistics.median(x["cpu_mean"] for x in off)
    cpu_on = statistics.median(x["cpu_mean"] for x in on)
    sim_s = on[0]["sim_seconds"]
    per_min = statistics.median(x["size"] for x in on) / (sim_s / 60.0)
    out: dict[str, Any] = {
        "scenario": args.scenario, "n_vehicles": on[0]["n_vehicles"], "ticks": args.ticks,
        "repeats": args.repeats,
        "tick_ms_floor_unrecorded": t_off * 1e3, "tick_ms_recorded": t_on * 1e3,
        "overhead_pct_median_tick": (t_on / t_off - 1.0) * 100.0,
        "cpu_ms_per_tick_unrecorded": cpu_off * 1e3, "cpu_ms_per_tick_recorded": cpu_on * 1e3,
        "overhead_pct_cpu": (cpu_on / cpu_off - 1.0) * 100.0,
        "recorder_ms_per_tick": rec_tick * 1e3,
        "overhead_pct_recorder_time": rec_tick / t_off * 100.0,
        "recorder_cpu_ms_per_tick": rec_cpu * 1e3,
        "overhead_pct_recorder_cpu": rec_cpu / cpu_off * 100.0,
        "bytes_per_sim_minute": per_min,
        "mb_per_30_min_extrapolated": per_min * 30 / 1e6,
    }
    if full is not None:
        out["full_30_min"] = full
    rows = [
        ("scenario / vehicles", f"{out['scenario']} / {out['n_vehicles']}"),
        ("ticks per run × repeats", f"{args.ticks} × {args.repeats} (interleaved)"),
        ("tick, unrecorded (floor)", f"{out['tick_ms_floor_unrecorded']:.3f} ms"),
        ("tick, recorded", f"{out['tick_ms_recorded']:.3f} ms"),
        ("overhead (median wall tick)", f"{out['overhead_pct_median_tick']:+.1f} %"),
        ("CPU per tick, off → on", f"{out['cpu_ms_per_tick_unrecorded']:.3f} → "
                                   f"{out['cpu_ms_per_tick_recorded']:.3f} ms = "
                                   f"{out['overhead_pct_cpu']:+.1f} %"),
        ("recorder's own wall time", f"{out['recorder_ms_per_tick']:.3f} ms/tick = "
                                     f"{out['overhead_pct_recorder_time']:.1f} % of the floor"),
        ("recorder's own CPU time", f"{out['recorder_cpu_ms_per_tick']:.3f} ms/tick = "
                                    f"{out['overhead_pct_recorder_cpu']:.1f} % of the CPU "
                                    "floor"),
        ("file size", f"{per_min / 1e3:.0f} kB per sim minute → "
                      f"{out['mb_per_30_min_extrapolated']:.1f} MB per 30 min"),
    ]
    if full is not None:
        rows.append(("30-min run recorded", f"{full['size_bytes'] / 1e6:.1f} MB, "
                                            f"{full['wall_s']:.0f} s wall"))
    width = max(len(a) for a, _ in rows)
    for a, b in rows:
        print(f"{a:<{width}}  {b}")
    target = "within" if out["overhead_pct_recorder_cpu"] <= 10.0 else "ABOVE"
    print(f"target ≤ 10 % overhead (recorder CPU / unrecorded tick CPU): {target}")
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
