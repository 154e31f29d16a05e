"""``cbpa evaluate hvu|seek_sample``: the long evaluations behind the acceptance figures.

``seek_sample`` (paper §IX), two studies:

1. allocation — ``--seeds`` missions of ``--duration`` s with each allocation (``cbpa``
   and the ``kemna`` baseline) on the same seeded bloom and storm schedule: the
   fraction of sample locations never sampled (mean ± std, min–max, paired by seed),
   time to first sample per bloom, option switches per vehicle, network degree, and
   the storm-triggered migrations. By default this is the shipped mission (storms on,
   blooms in both zones); ``--storms off --bloom-zones start`` gives the calm variant
   in which every bloom is in the zone the fleet searches;
2. migration — ``--migration-seeds`` storm-free missions per attention mode (dynamic
   on / off) where the operator's migration signal reaches one vehicle (seed mod N) at
   ``--signal-at`` s: does every vehicle reach the other zone within
   ``--migration-window`` s, how fast, and did the comm graph stay connected.

``hvu``:

Three studies, each over seeded 30-minute missions:

1. allocation — ``--seeds`` runs with scripted intrusions: the size of each intercept
   team (how many vehicles chose intercept), how many vehicles were within J_max at
   notification, and how often the team is the centralized optimum of the paper's cost
   for its size (linear_sum_assignment on the same costs);
2. battery balancing — ``--battery-seeds`` paired runs with battery inputs on and off:
   final battery-exhaustion variance (paper eq. var_batts) of each;
3. rotation — ``--rotation-seeds`` runs with no intruders: does every vehicle both patrol
   and loiter.

``--set KEY=VALUE`` (hvu, repeatable) changes the mission for every run, e.g.
``--set couplings=tuned`` for the hand-tuned couplings instead of the Hessian's.

Every run goes to the results store (``--store``, default ``<out>.store/`` beside the
JSON) as it finishes, on an embedded local Ray (``--engine local``: a process pool;
``--address``: a Ray cluster); the same command after an interruption runs only the
runs the store does not hold, and ``cbpa results STORE`` tables them.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from console.cli import CLIError, output_path


def register(p: argparse.ArgumentParser) -> None:
    """The ``cbpa evaluate`` options."""
    p.add_argument("scenario", choices=["hvu", "seek_sample"], help="what to evaluate")
    p.add_argument("--seeds", type=int, default=20, help="allocation study: seeds")
    p.add_argument("--battery-seeds", type=int, default=10, help="battery study: seeds")
    p.add_argument("--rotation-seeds", type=int, default=5, help="rotation study: seeds")
    p.add_argument("--rotation-duration", type=float, default=3600.0,
                   help="rotation study: mission length (s)")
    p.add_argument("--min-dwell", type=float, default=30.0,
                   help="rotation study: seconds in an option that count as having held it")
    p.add_argument("--duration", type=float, default=1800.0, help="mission length (s)")
    p.add_argument("--migration-seeds", type=int, default=20,
                   help="seek_sample migration study: seeds (per attention mode)")
    p.add_argument("--signal-at", type=float, default=300.0,
                   help="seek_sample migration study: time of the signal (s)")
    p.add_argument("--migration-window", type=float, default=600.0,
                   help="seek_sample migration study: time allowed after the signal (s)")
    p.add_argument("--storms", choices=("on", "off"), default="on",
                   help="seek_sample allocation study: storms as shipped (on) or none (off)")
    p.add_argument("--bloom-zones", choices=("both", "start"), default="both",
                   help="seek_sample allocation study: blooms in both zones (shipped) or only "
                        "in the start zone")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE",
                   help="override a mission parameter in every run (hvu, seek_sample); a "
                        "key a study sets itself is refused")
    p.add_argument("--out", default=None,
                   help="results JSON (default runs/evaluate-<scenario>.json)")
    p.add_argument("--store", default=None,
                   help="the results store that makes the evaluation resumable (default: "
                        "the --out path without .json, plus .store)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    from console.experiments.options import add_engine_options

    add_engine_options(p, workers_default=2)
    p.set_defaults(func=evaluate)


def evaluate(args: argparse.Namespace) -> int:
    """Run the scenario's studies and print their figures."""
    if args.out is None:
        args.out = f"runs/evaluate-{args.scenario}.json"
    if args.scenario == "seek_sample":
        return evaluate_seek_sample(args)
    if (args.seeds < 0 or args.battery_seeds < 0 or (args.workers is not None
                                                      and args.workers < 1)
            or args.duration <= 0):
        raise CLIError("seeds, workers and duration must be positive")
    common = _common_overrides(args, ("battery_inputs", "scripted_intruders"))
    jobs: list[tuple[str, int, float, dict[str, str]]] = []
    # Paired on/off seeds first, so a run cut short still holds whole battery pairs.
    for s in range(max(args.seeds, args.battery_seeds)):
        if s < args.seeds:
            jobs.append(("allocation", s, args.duration, dict(common)))
        if s < args.battery_seeds:
            jobs.append(("battery_off", s, args.duration,
                         {**common, "battery_inputs": "false"}))
    jobs += [("rotation", s, args.rotation_duration, {**common, "scripted_intruders": "false"})
             for s in range(args.rotation_seeds)]
    out = output_path(args.out)
    specs = [_spec("hvu", "hvu_study", study, seed, duration, overrides)
             for study, seed, duration, overrides in jobs]
    results = _run_specs(specs, args, out)
    results.sort(key=lambda r: (r["study"], r["seed"]))
    summary = summarize(results, min_dwell=args.min_dwell)
    out.write_text(json.dumps({
        "summary": summary,
        "args": {"seeds": args.seeds, "battery_seeds": args.battery_seeds,
                 "rotation_seeds": args.rotation_seeds, "duration": args.duration,
                 "overrides": common, "workers": args.workers},
        "runs": results}, indent=1))
    print(format_summary(summary))
    print(f"wrote {out}")
    return 0


def _common_overrides(args: argparse.Namespace, own: Sequence[str]) -> dict[str, str]:
    """``--set`` for every run of an evaluation; a key in ``own`` (one the studies set
    themselves, e.g. the allocation a study compares) is refused: it would be silently
    overwritten in some runs and not in others."""
    common = _overrides(getattr(args, "overrides", None) or [])
    clash = sorted(set(common) & set(own))
    if clash:
        raise CLIError(f"--set {', '.join(clash)}: the evaluation's studies set "
                       f"{'it' if len(clash) == 1 else 'them'} themselves "
                       f"({', '.join(own)} are the studies' own)")
    return common


def _overrides(pairs: list[str]) -> dict[str, str]:
    """``KEY=VALUE`` strings as a dict (the config checks the keys and values)."""
    out = {}
    for item in pairs:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise CLIError(f"--set expects KEY=VALUE, got {item!r}")
        out[key.strip()] = value.strip()
    return out


def team_figures(events: list[dict[str, Any]]) -> dict[str, Any]:
    """Intercept-team figures over intrusion events: sizes, one-boat teams (and whether
    only one boat was within J_max), and the match with the centralized optimum for the
    size that formed, over the events with an interceptor."""
    teams = [e for e in events if e["chosen"]]
    sizes = [len(e["chosen"]) for e in teams]
    one = [e for e in teams if len(e["chosen"]) == 1]
    window = [e for e in one if e.get("known_s") is not None]
    matched = sum(bool(e["match"]) for e in teams)
    return {"events_with_team": len(teams),
            "team_size_mean": float(np.mean(sizes)) if sizes else None,
            "team_size_counts": {str(k): sizes.count(k) for k in sorted(set(sizes))},
            "one_boat_teams": len(one),
            "one_boat_teams_with_more_within_j_max": sum((e.get("within_j_max") or 0) > 1
                                                         for e in one),
            "one_boat_teams_known_s": sorted(e["known_s"] for e in window),
            "matched_with_team": matched,
            "match_rate_with_team": matched / len(teams) if teams else None}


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
                       "no_interceptor_events": sum(1 for e in events if not e["chosen"]),
                       **team_figures(events)},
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
        f"intercept teams: mean size {a['team_size_mean']} over {a['events_with_team']} events "
        f"(sizes {a['team_size_counts']}); one-boat teams {a['one_boat_teams']}, of which "
        f"{a['one_boat_teams_with_more_within_j_max']} had more than one boat within J_max "
        f"(target known for {a['one_boat_teams_known_s']} s after notification); "
        f"the optimum for the size formed in {a['matched_with_team']}/{a['events_with_team']}"
        f" ({(a['match_rate_with_team'] or 0):.1%})",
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

SeekJob = tuple[str, int, float, dict[str, str], float | None]
"""(study, seed, duration s, scenario overrides, signal time s or None)."""


def seek_sample_jobs(args: argparse.Namespace) -> list[SeekJob]:
    """The runs of both studies: allocation pairs seed by seed (so that an interrupted
    evaluation still holds whole pairs), then the migration pairs."""
    common = _common_overrides(args, ("allocation", "storms", "bloom_zones",
                                      "dynamic_attention"))
    world = dict(common)
    if args.storms == "off":
        world["storms"] = "false"
    if args.bloom_zones == "start":
        world["bloom_zones"] = "xray"  # the shipped start zone
    jobs: list[SeekJob] = []
    for s in range(args.seeds):
        jobs += [(f"allocation_{alloc}", s, args.duration, {"allocation": alloc, **world}, None)
                 for alloc in ("cbpa", "kemna")]
    for s in range(args.migration_seeds):
        jobs += [(f"migration_dynamic_{dyn}", s, args.migration_window,
                  {**common, "storms": "false", "dynamic_attention": dyn}, args.signal_at)
                 for dyn in ("true", "false")]
    return jobs


def evaluate_seek_sample(args: argparse.Namespace) -> int:
    """Allocation study (cbpa vs kemna) and migration study (dynamic attention on/off)."""
    if (args.seeds < 0 or args.migration_seeds < 0 or args.seeds + args.migration_seeds < 1
            or (args.workers is not None and args.workers < 1) or args.duration <= 0
            or args.migration_window <= 0):
        raise CLIError("seeds ≥ 0 (one study at least), workers ≥ 1, durations > 0")
    jobs = seek_sample_jobs(args)
    out = output_path(args.out)
    specs = [_spec("seek_sample", "seek_sample_study", study, seed, duration, overrides,
                   signal_at=signal_at)
             for study, seed, duration, overrides, signal_at in jobs]
    results = _run_specs(specs, args, out)
    summary = summarize_seek_sample(results)
    out.write_text(json.dumps({
        "summary": summary,
        "args": {"seeds": args.seeds, "duration": args.duration, "storms": args.storms,
                 "bloom_zones": args.bloom_zones, "migration_seeds": args.migration_seeds,
                 "signal_at": args.signal_at, "migration_window": args.migration_window,
                 "workers": args.workers, "engine": args.engine, "address": args.address,
                 "overrides": _overrides(args.overrides)},
        "runs": results}, indent=1))
    print(format_seek_sample(summary))
    print(f"wrote {out}")
    return 0


def _spec(scenario: str, runner: str, study: str, seed: int, duration: float,
          overrides: dict[str, str], **extra: Any) -> Any:
    """One run of a study as a task (the scenario's shipped config plus ``overrides``)."""
    from console.experiments.tasks import TaskSpec, resolve_config

    return TaskSpec.make(runner, scenario, seed, resolve_config(scenario, None, overrides),
                         extra={"study": study, "duration": duration,
                                "overrides": overrides, **extra},
                         labels={"study": study})


def _run_specs(specs: list[Any], args: argparse.Namespace, out: Path) -> list[dict[str, Any]]:
    """Run the study's tasks on the engine through the store; the runs' records (with
    each run's ``wall_s``), in the order of the specs."""
    from console.experiments import Engine, ResultStore, run_tasks
    from console.experiments.options import engine_config, one_line_errors

    engine = engine_config(args)
    store = ResultStore(args.store or out.with_name(out.name.removesuffix(".json") + ".store"))
    with one_line_errors(), Engine(engine) as eng:
        rows = run_tasks(specs, store, eng, label=f"evaluate {args.scenario}", unit="runs",
                         progress=False if args.quiet else None,
                         reuse_stale=args.reuse_stale)
        where = eng.describe()
    print(f"{len(rows)} runs on {where}; store {store.path}")
    return [{**json.loads(r["record"]), "wall_s": r["wall_s"]} for r in rows]


def _stats(values: Sequence[float | None]) -> dict[str, Any]:
    """n, mean, sample std (ddof 1), min, max of the values that are not None."""
    v = np.array([x for x in values if x is not None], dtype=float)
    if not v.size:
        return {"n": 0, "mean": None, "std": None, "min": None, "max": None}
    return {"n": int(v.size), "mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1
            else 0.0, "min": float(v.min()), "max": float(v.max())}


def _paired(pairs: list[tuple[int, float, float]]) -> dict[str, Any]:
    """cbpa − kemna per seed: stats of the difference, its standard error, how often
    cbpa is lower, and the two-sided Wilcoxon signed-rank p (ties dropped)."""
    from scipy.stats import wilcoxon

    diff = [c - k for _, c, k in pairs]
    st = _stats(diff)
    nz = [d for d in diff if d != 0.0]
    p = float(wilcoxon(nz).pvalue) if len(nz) >= 2 else None
    return {"seeds": len(pairs), "diff": st,
            "diff_se": (st["std"] / np.sqrt(st["n"])) if st["n"] > 1 else None,
            "cbpa_lower": sum(c < k for _, c, k in pairs),
            "ties": sum(c == k for _, c, k in pairs),
            "cbpa_higher": sum(c > k for _, c, k in pairs),
            "wilcoxon_p": p,
            "per_seed": [{"seed": s, "cbpa": c, "kemna": k} for s, c, k in pairs]}


def _storm_migrations(rs: list[dict[str, Any]]) -> dict[str, Any]:
    """The first storm-triggered migration of each run: did all vehicles arrive."""
    firsts = [(r["seed"], next((m for m in r["migrations"] if m["trigger"] == "storm"), None))
              for r in rs]
    had = [(s, m) for s, m in firsts if m is not None]
    return {"runs": len(rs), "with_storm_signal": len(had),
            "all_arrived": sum(m["t_done"] is not None for _, m in had),
            "failed_seeds": [s for s, m in had if m["t_done"] is None],
            "connected_throughout": sum(bool(m["connected_throughout"]) for _, m in had),
            "duration_s": _stats([m["duration_s"] for _, m in had]),
            "t_signal_s": _stats([m["t_signal"] for _, m in had])}


ALLOCATION_KEYS = ("unsampled_fraction", "unsampled_fraction_ended",
                   "unsampled_fraction_occupied", "first_sample_after_s_mean", "mean_degree",
                   "switches_per_vehicle", "samples_taken", "samples_appeared")


def summarize_seek_sample(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Figures per allocation (paired by seed), storm migrations and the migration study."""
    by = {a: {r["seed"]: r for r in results if r["study"] == f"allocation_{a}"}
          for a in ("cbpa", "kemna")}
    seeds = sorted(set(by["cbpa"]) & set(by["kemna"]))
    alloc: dict[str, Any] = {}
    for a, runs in by.items():
        rs = [runs[s] for s in seeds]
        blooms = [b for r in rs for b in r.get("blooms", [])]
        ended = [b for r in rs for b in r.get("blooms", []) if b["t1"] <= r["duration"]]
        alloc[a] = {key: _stats([r.get(key) for r in rs]) for key in ALLOCATION_KEYS}
        alloc[a]["first_sample_after_s_per_bloom"] = _stats(
            [b["first_sample_after_s"] for b in blooms])
        alloc[a]["blooms"] = len(blooms)
        alloc[a]["blooms_ended_never_sampled"] = sum(b["sampled"] == 0 for b in ended)
        alloc[a]["blooms_ended"] = len(ended)
        alloc[a]["storm_migration"] = _storm_migrations(rs) if rs and "migrations" in rs[0] \
            else None
    paired = {key: _paired([(s, by["cbpa"][s][key], by["kemna"][s][key]) for s in seeds
                            if by["cbpa"][s].get(key) is not None
                            and by["kemna"][s].get(key) is not None])
              for key in ("unsampled_fraction", "unsampled_fraction_ended")}
    mig = {}
    for dyn in ("true", "false"):
        rs = [r for r in results if r["study"] == f"migration_dynamic_{dyn}"]
        mig[f"dynamic_attention_{dyn}"] = {
            "runs": len(rs), "all_arrived": sum(r["arrived"] for r in rs),
            "failed_seeds": [r["seed"] for r in rs if not r["arrived"]],
            "connected_throughout": sum(bool(r["connected_throughout"]) for r in rs),
            "disconnected_seeds": [r["seed"] for r in rs if not r["connected_throughout"]],
            "connected_at_signal": sum(r["connected_at_signal"] for r in rs),
            "duration_s": _stats([r["duration_s"] for r in rs]),
            "in_new_zone": [r["in_new_zone"] for r in rs]}
    return {"allocation": alloc, "paired": paired, "migration": mig}


def _pm(st: dict[str, Any], fmt: str = ".3f") -> str:
    if not st["n"]:
        return "n/a"
    return (f"{st['mean']:{fmt}} ± {st['std']:{fmt}} ({st['min']:{fmt}}–{st['max']:{fmt}}, "
            f"n={st['n']})")


def format_seek_sample(s: dict[str, Any]) -> str:
    """Human-readable figures."""
    lines = []
    for a, st in s["allocation"].items():
        lines.append(
            f"{a:6s}: unsampled fraction {_pm(st['unsampled_fraction'])}; of ended blooms "
            f"{_pm(st['unsampled_fraction_ended'])}; first sample after "
            f"{_pm(st['first_sample_after_s_per_bloom'], '.0f')} s per bloom; switches per "
            f"vehicle {_pm(st['switches_per_vehicle'], '.1f')}; mean degree "
            f"{_pm(st['mean_degree'], '.2f')}; ended blooms never sampled "
            f"{st['blooms_ended_never_sampled']}/{st['blooms_ended']}")
        sm = st.get("storm_migration")
        if sm and sm["with_storm_signal"]:
            lines.append(f"        storm migration: all vehicles arrived in {sm['all_arrived']}/"
                         f"{sm['with_storm_signal']} runs with a storm signal (failed seeds "
                         f"{sm['failed_seeds']}); time {_pm(sm['duration_s'], '.0f')} s")
    for key, p in s["paired"].items():
        if not p["seeds"]:
            continue
        lines.append(f"paired {key} (cbpa − kemna): {_pm(p['diff'])}; cbpa lower in "
                     f"{p['cbpa_lower']}/{p['seeds']} seeds, ties {p['ties']}, higher "
                     f"{p['cbpa_higher']}; Wilcoxon p = {p['wilcoxon_p']}")
    for k, m in s["migration"].items():
        if not m["runs"]:
            continue
        lines.append(f"migration, {k}: all vehicles arrived in {m['all_arrived']}/{m['runs']}"
                     f" runs (failed seeds {m['failed_seeds']}; time "
                     f"{_pm(m['duration_s'], '.0f')} s); connected throughout in "
                     f"{m['connected_throughout']}/{m['runs']}; vehicles in the new zone per "
                     f"run {m['in_new_zone']}")
    return "\n".join(lines)
