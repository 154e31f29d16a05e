"""``cbpa evaluate hvu``: the long HVU evaluation behind the issue's acceptance figures.

Three studies, each over seeded 30-minute missions run on a local process pool:

1. allocation — ``--seeds`` runs with scripted intrusions: how often the vehicles that
   chose intercept equal the centralized optimum (linear_sum_assignment on the same costs);
2. battery balancing — ``--battery-seeds`` paired runs with battery inputs on and off:
   final battery-exhaustion variance (paper eq. var_batts) of each;
3. rotation — the same seeds with no intruders: does every vehicle both patrol and loiter.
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
    p.add_argument("scenario", choices=["hvu"], help="what to evaluate")
    p.add_argument("--seeds", type=int, default=20, help="allocation study: seeds")
    p.add_argument("--battery-seeds", type=int, default=10, help="battery study: seeds")
    p.add_argument("--duration", type=float, default=1800.0, help="mission length (s)")
    p.add_argument("--workers", type=int, default=2, help="processes")
    p.add_argument("--out", default="runs/evaluate-hvu.json", help="results JSON")
    p.set_defaults(func=evaluate)


def _one(job: tuple[str, int, float, dict[str, str]]) -> dict[str, Any]:
    from console.runtime import Simulation
    from console.scenarios import make_scenario

    study, seed, duration, overrides = job
    sim = Simulation(make_scenario("hvu", overrides=overrides), seed=seed)
    sim.run(duration)
    m = sim.scenario.metrics(sim)
    loitered = {n: bool(v) for n, v in zip(sim.names, sim.scenario.loiter_time > 0,
                                           strict=True)}
    return {"study": study, "seed": seed, "overrides": overrides,
            "intrusions": m["intrusions"], "match_rate": m["intercept_match_rate"],
            "battery_variance_final": m["battery_variance_final"],
            "patrol_share": m["patrol_share"], "loitered": loitered}


def evaluate(args: argparse.Namespace) -> int:
    """Run the three studies and print their figures."""
    if args.seeds < 1 or args.battery_seeds < 0 or args.workers < 1 or args.duration <= 0:
        raise CLIError("seeds, workers and duration must be positive")
    jobs: list[tuple[str, int, float, dict[str, str]]] = []
    jobs += [("allocation", s, args.duration, {}) for s in range(args.seeds)]
    jobs += [("battery_off", s, args.duration, {"battery_inputs": "false"})
             for s in range(args.battery_seeds)]
    jobs += [("rotation", s, args.duration, {"scripted_intruders": "false"})
             for s in range(args.battery_seeds)]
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
    summary = summarize(results)
    out.write_text(json.dumps({"summary": summary, "runs": results}, indent=1))
    print(format_summary(summary))
    print(f"wrote {out}")
    return 0


def summarize(results: list[dict[str, Any]]) -> dict[str, Any]:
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
                 "all_patrolled": all(v > 0 for v in r["patrol_share"].values()),
                 "all_loitered": all(r["loitered"].values())} for r in rot]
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
    lines.append(f"rotation (no intruders): every vehicle patrolled and loitered in {ok}/"
                 f"{len(rot)} seeds")
    return "\n".join(lines)
