"""``cbpa evaluate hvu|seek_sample``: the long evaluations behind the acceptance figures.

``seek_sample`` (paper §IX): ``--seeds`` storm-free missions with each allocation
(``cbpa`` and the ``kemna`` baseline) on the same bloom schedules (all blooms in the
start zone, so every one can be found), the fraction of
sample locations never sampled (mean ± std); and ``--migration-seeds`` missions where
the operator's migration signal reaches one vehicle at ``--signal-at`` s, with dynamic
attention on and off: does every vehicle reach the other zone, how fast, and did the
comm graph stay connected.

``hvu``:

Three studies, each over seeded 30-minute missions run on a local process pool:

1. allocation — ``--seeds`` runs with scripted intrusions: how often the vehicles that
   chose intercept equal the centralized optimum (linear_sum_assignment on the same costs);
2. battery balancing — ``--battery-seeds`` paired runs with battery inputs on and off:
   final battery-exhaustion variance (paper eq. var_batts) of each;
3. rotation — ``--rotation-seeds`` runs with no intruders: does every vehicle both patrol
   and loiter.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from console.cli import CLIError


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``evaluate`` subcommand."""
    p = sub.add_parser("evaluate", help="long evaluations behind the acceptance figures",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", choices=["hvu", "seek_sample"], help="what to evaluate")
    p.add_argument("--seeds", type=int, default=20, help="allocation study: seeds")
    p.add_argument("--battery-seeds", type=int, default=10, help="battery study: seeds")
    p.add_argument("--rotation-seeds", type=int, default=5, help="rotation study: seeds")
    p.add_argument("--rotation-duration", type=float, default=3600.0,
                   help="rotation study: mission length (s)")
    p.add_argument("--min-dwell", type=float, default=30.0,
                   help="rotation study: seconds in an option that count as having held it")
    p.add_argument("--duration", type=float, default=1800.0, help="mission length (s)")
    p.add_argument("--workers", type=int, default=2, help="processes")
    p.add_argument("--migration-seeds", type=int, default=10,
                   help="seek_sample migration study: seeds (per attention mode)")
    p.add_argument("--signal-at", type=float, default=300.0,
                   help="seek_sample migration study: time of the signal (s)")
    p.add_argument("--migration-window", type=float, default=600.0,
                   help="seek_sample migration study: time allowed after the signal (s)")
    p.add_argument("--out", default=None,
                   help="results JSON (default runs/evaluate-<scenario>.json)")
    p.set_defaults(func=evaluate)


def _one(job: tuple[str, int, float, dict[str, str]]) -> dict[str, Any]:
    from console.runtime import Simulation
    from console.scenarios import make_scenario

    study, seed, duration, overrides = job
    sim = Simulation(make_scenario("hvu", overrides=overrides), seed=seed)
    sim.run(duration)
    m = sim.scenario.metrics(sim)
    loiter_s = {n: round(float(v), 1) for n, v in zip(sim.names, sim.scenario.loiter_time,
                                                      strict=True)}
    patrol_s = {n: round(float(v), 1) for n, v in zip(sim.names, sim.scenario.patrol_time,
                                                      strict=True)}
    return {"study": study, "seed": seed, "overrides": overrides,
            "intrusions": m["intrusions"], "match_rate": m["intercept_match_rate"],
            "battery_variance_final": m["battery_variance_final"],
            "patrol_share": m["patrol_share"], "loiter_s": loiter_s, "patrol_s": patrol_s,
            "duration": duration}


def evaluate(args: argparse.Namespace) -> int:
    """Run the scenario's studies and print their figures."""
    if args.out is None:
        args.out = f"runs/evaluate-{args.scenario}.json"
    if args.scenario == "seek_sample":
        return evaluate_seek_sample(args)
    if args.seeds < 0 or args.battery_seeds < 0 or args.workers < 1 or args.duration <= 0:
        raise CLIError("seeds, workers and duration must be positive")
    jobs: list[tuple[str, int, float, dict[str, str]]] = []
    # Paired on/off seeds first, so a run cut short still holds whole battery pairs.
    for s in range(max(args.seeds, args.battery_seeds)):
        if s < args.seeds:
            jobs.append(("allocation", s, args.duration, {}))
        if s < args.battery_seeds:
            jobs.append(("battery_off", s, args.duration, {"battery_inputs": "false"}))
    jobs += [("rotation", s, args.rotation_duration, {"scripted_intruders": "false"})
             for s in range(args.rotation_seeds)]
    results: list[dict[str, Any]] = []
    tty = sys.stderr.isatty()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_suffix(".partial.jsonl")
    with ProcessPoolExecutor(max_workers=args.workers) as pool, partial.open("w") as log:
        futures = [pool.submit(_one, job) for job in jobs]
        for k, fut in enumerate(as_completed(futures), 1):
            r = fut.result()
            results.append(r)
            log.write(json.dumps(r) + "\n")  # a run finished is never lost
            log.flush()
            if tty:
                sys.stderr.write(f"\r{k}/{len(jobs)} runs")
    if tty:
        sys.stderr.write("\n")
    results.sort(key=lambda r: (r["study"], r["seed"]))
    summary = summarize(results, min_dwell=args.min_dwell)
    out.write_text(json.dumps({"summary": summary, "runs": results}, indent=1))
    print(format_summary(summary))
    print(f"wrote {out}")
    return 0


def summarize(results: list[dict[str, Any]], min_dwell: float = 30.0) -> dict[str, Any]:
    """Aggregate figures of the three studies."""
    alloc = [r for r in results if r["study"] == "allocation"]
    events = [e for r in alloc for e in r["intrusions"]]
    matched = sum(e["match"] for e in events)
    per_seed = [len(r["intrusions"]) for r in alloc]
    on = {r["seed"]: r["battery_variance_final"] for r in alloc}
    off = {r["seed"]: r["battery_variance_final"] for r in results
           if r["study"] == "battery_off"}
    pairs = [(s, on[s], off[s]) for s in sorted(off) if s in on]
    rot = [r for r in results if r["study"] == "rotation"]
    rotation = [{"seed": r["seed"],
                 "duration_s": r["duration"],
                 "all_patrolled": all(v >= min_dwell for v in r["patrol_s"].values()),
                 "all_loitered": all(v >= min_dwell for v in r["loiter_s"].values()),
                 "patrol_s": r["patrol_s"], "loiter_s": r["loiter_s"]} for r in rot]
    return {
        "allocation": {"events": len(events), "matched": matched,
                       "match_rate": (matched / len(events)) if events else None,
                       "intrusions_per_seed_min": min(per_seed) if per_seed else 0,
                       "no_interceptor_events": sum(1 for e in events if not e["chosen"])},
        "battery": {"pairs": [{"seed": s, "on": a, "off": b, "on_lower": a < b}
                              for s, a, b in pairs],
                    "on_lower_count": sum(a < b for _, a, b in pairs),
                    "median_on": float(np.median([a for _, a, _ in pairs])) if pairs else None,
                    "median_off": float(np.median([b for _, _, b in pairs])) if pairs else None},
        "rotation": rotation,
    }


def format_summary(s: dict[str, Any]) -> str:
    """Human-readable figures."""
    a, b = s["allocation"], s["battery"]
    lines = [
        f"allocation: {a['matched']}/{a['events']} intrusion events chose the centralized "
        f"optimum ({(a['match_rate'] or 0):.1%}); min intrusions per seed "
        f"{a['intrusions_per_seed_min']}; events with no interceptor {a['no_interceptor_events']}",
        f"battery: variance lower with inputs on in {b['on_lower_count']}/{len(b['pairs'])} "
        f"seeds (median on {b['median_on']}, off {b['median_off']})",
    ]
    for p in b["pairs"]:
        lines.append(f"  seed {p['seed']}: on {p['on']:.5f}  off {p['off']:.5f}")
    rot = s["rotation"]
    ok = sum(r["all_patrolled"] and r["all_loitered"] for r in rot)
    dur = rot[0]["duration_s"] / 60 if rot else 0
    lines.append(f"rotation (no intruders, {dur:.0f} min): every vehicle patrolled and "
                 f"loitered for at least the minimum dwell in {ok}/{len(rot)} seeds")
    for r in rot:
        least = min(min(r["patrol_s"].values()), min(r["loiter_s"].values()))
        lines.append(f"  seed {r['seed']}: shortest dwell in an option {least:.0f} s")
    return "\n".join(lines)


# -- seek_sample ---------------------------------------------------------------------------


def _seek_one(job: tuple[str, int, float, dict[str, str], float | None]) -> dict[str, Any]:
    """One seek_sample run: allocation study (no signal) or migration study (signal)."""
    from console.commands import Signal
    from console.runtime import Simulation
    from console.scenarios import make_scenario

    study, seed, duration, overrides, signal_at = job
    sim = Simulation(make_scenario("seek_sample", overrides=overrides), seed=seed)
    if signal_at is None:
        sim.run(duration)
        m = sim.scenario.metrics(sim)
        return {"study": study, "seed": seed, "overrides": overrides,
                "unsampled_fraction": m["unsampled_fraction"],
                "unsampled_fraction_occupied": m["unsampled_fraction_occupied"],
                "samples_appeared": m["samples_appeared"], "samples_taken": m["samples_taken"],
                "first_sample_after_s_mean": m["first_sample_after_s_mean"],
                "mean_degree": m["mean_degree"],
                "switches": sum(m["option_switches"].values())}
    sim.run(signal_at)
    connected_at_signal = bool(sim.comms_state.connected) if sim.comms_state else False
    sim.apply(Signal(name="migrate", agent=0))
    end = signal_at + duration
    ev: dict[str, Any] = {}
    while sim.t < end - 1e-9:
        sim.run(min(end, sim.t + 10.0))
        ev = sim.scenario.metrics(sim)["migrations"][-1]
        if ev["t_done"] is not None:
            break
    zones = sim.scenario.metrics(sim)["zone"]
    return {"study": study, "seed": seed, "overrides": overrides,
            "connected_at_signal": connected_at_signal, "arrived": ev.get("t_done") is not None,
            "duration_s": ev.get("duration_s"),
            "connected_throughout": ev.get("connected_throughout"),
            "in_new_zone": sum(z == ev.get("to") for z in zones.values()),
            "vehicles": len(zones)}


def evaluate_seek_sample(args: argparse.Namespace) -> int:
    """Allocation study (cbpa vs kemna) and migration study (dynamic attention on/off)."""
    if args.seeds < 1 or args.migration_seeds < 0 or args.workers < 1 or args.duration <= 0:
        raise CLIError("seeds, workers and duration must be positive")
    # Migration first, then the allocation pairs seed by seed, so that the partial
    # results of an interrupted evaluation are still paired.
    jobs: list[tuple[str, int, float, dict[str, str], float | None]] = []
    for s in range(args.migration_seeds):
        jobs += [(f"migration_dynamic_{dyn}", s, args.migration_window,
                  {"storms": "false", "dynamic_attention": dyn}, args.signal_at)
                 for dyn in ("true", "false")]
    for s in range(args.seeds):
        jobs += [(f"allocation_{alloc}", s, args.duration,
                  {"allocation": alloc, "storms": "false", "bloom_zones": "xray"}, None)
                 for alloc in ("cbpa", "kemna")]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    results = _run_pool(jobs, args.workers, out.with_suffix(".partial.jsonl"))
    summary = summarize_seek_sample(results)
    out.write_text(json.dumps({"summary": summary, "runs": results,
                               "args": {"seeds": args.seeds, "duration": args.duration,
                                        "migration_seeds": args.migration_seeds,
                                        "signal_at": args.signal_at,
                                        "migration_window": args.migration_window}},
                              indent=1))
    print(format_seek_sample(summary))
    print(f"wrote {out}")
    return 0


def _run_pool(jobs: list[Any], workers: int, partial: Path) -> list[dict[str, Any]]:
    """Run the jobs; each finished run is also appended to ``partial`` (JSON lines)."""
    results: list[dict[str, Any]] = []
    tty = sys.stderr.isatty()
    partial.write_text("")
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for k, r in enumerate(pool.map(_seek_one, jobs), 1):
            results.append(r)
            with partial.open("a") as fh:
                fh.write(json.dumps(r) + "\n")
            if tty:
                sys.stderr.write(f"\r{k}/{len(jobs)} runs")
    if tty:
        sys.stderr.write("\n")
    return results


def _stats(values: list[float]) -> dict[str, Any]:
    v = np.array([x for x in values if x is not None], dtype=float)
    if not v.size:
        return {"n": 0, "mean": None, "std": None, "min": None, "max": None}
    return {"n": int(v.size), "mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1
            else 0.0, "min": float(v.min()), "max": float(v.max())}


def summarize_seek_sample(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Unsampled fraction per allocation (paired by seed) and migration outcomes."""
    by = {a: {r["seed"]: r for r in results if r["study"] == f"allocation_{a}"}
          for a in ("cbpa", "kemna")}
    seeds = sorted(set(by["cbpa"]) & set(by["kemna"]))
    alloc = {a: {key: _stats([by[a][s][key] for s in seeds]) for key in
                 ("unsampled_fraction", "unsampled_fraction_occupied",
                  "first_sample_after_s_mean", "mean_degree")} for a in by}
    pairs = [(s, by["cbpa"][s]["unsampled_fraction"], by["kemna"][s]["unsampled_fraction"])
             for s in seeds]
    mig = {}
    for dyn in ("true", "false"):
        rs = [r for r in results if r["study"] == f"migration_dynamic_{dyn}"]
        mig[f"dynamic_attention_{dyn}"] = {
            "runs": len(rs), "all_arrived": sum(r["arrived"] for r in rs),
            "connected_throughout": sum(bool(r["connected_throughout"]) for r in rs),
            "connected_at_signal": sum(r["connected_at_signal"] for r in rs),
            "duration_s": _stats([r["duration_s"] for r in rs]),
            "in_new_zone": [r["in_new_zone"] for r in rs]}
    return {"allocation": alloc,
            "paired": {"seeds": len(pairs),
                       "cbpa_lower": sum(c < k for _, c, k in pairs),
                       "ties": sum(c == k for _, c, k in pairs)},
            "migration": mig}


def format_seek_sample(s: dict[str, Any]) -> str:
    """Human-readable figures."""
    lines = []
    for a, st in s["allocation"].items():
        u, o = st["unsampled_fraction"], st["unsampled_fraction_occupied"]
        f = st["first_sample_after_s_mean"]
        lines.append(
            f"{a:6s}: unsampled fraction {u['mean']:.3f} ± {u['std']:.3f} "
            f"(min {u['min']:.3f}, max {u['max']:.3f}, n={u['n']}); in occupied zone "
            f"{o['mean']:.3f} ± {o['std']:.3f}; first sample after "
            f"{(f['mean'] or 0):.0f} s (bloom appearance)")
    p = s["paired"]
    lines.append(f"cbpa left fewer samples unsampled than kemna in {p['cbpa_lower']}/"
                 f"{p['seeds']} seeds (ties {p['ties']})")
    for k, m in s["migration"].items():
        d = m["duration_s"]
        took = (f"{d['mean']:.0f} ± {d['std']:.0f} s" if d["n"] else "n/a")
        lines.append(f"migration, {k}: all vehicles arrived in {m['all_arrived']}/{m['runs']}"
                     f" runs (time {took}); connected throughout in "
                     f"{m['connected_throughout']}/{m['runs']}; vehicles in the new zone per "
                     f"run {m['in_new_zone']}")
    return "\n".join(lines)
