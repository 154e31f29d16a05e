"""``cbpa tune SCENARIO``: tune gains with the paper's VPG or Optuna; the best as TOML.

    cbpa tune seek_sample --params eta10,eta11,eta12 --objective unsampled_fraction \\
        --method vpg --iterations 10 --samples 6 --seeds 4 --out runs/tune-seek \\
        --baseline allocation=kemna
    cbpa tune ctf --params select_gain,carrier_input --objective win --maximize \\
        --method optuna --trials 30 --red default,rule-based --seeds 20 --out runs/tune-ctf
    cbpa run seek_sample --config runs/tune-seek/best.toml      # use what it found

Every run is kept in the store under ``--out`` (rerunning resumes); ``--out`` also gets
``tune.json`` (every iteration or trial), ``best.toml`` (the whole scenario configuration
with the best gains: what ``--config`` reads) and, for VPG, ``tune-loss.png``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from console.cli import CLIError, config_file, output_path


def register(p: argparse.ArgumentParser) -> None:
    """The ``cbpa tune`` options."""
    from console.experiments.options import add_engine_options, add_scenario_options

    p.add_argument("scenario", help="scenario name (ctf, hvu, seek_sample, demo)")
    p.add_argument("--params", required=True, help="the keys to tune, comma-separated")
    p.add_argument("--objective", required=True, help="the metric (see cbpa results "
                                                      "--list-metrics)")
    p.add_argument("--maximize", action="store_true", help="higher is better (win)")
    p.add_argument("--method", choices=("vpg", "optuna"), default="vpg",
                   help="vpg (the paper's policy gradient) or optuna (TPE)")
    p.add_argument("--range", dest="ranges", action="append", default=[],
                   metavar="KEY=LO:HI", help="search range of a key (default: its "
                                             "declared min:max)")
    p.add_argument("--seeds", type=int, default=4, help="seeds per candidate")
    p.add_argument("--seed", type=int, default=0,
                   help="first seed of the runs, and the seed of the search's draws")
    p.add_argument("--iterations", type=int, default=10, help="vpg: iterations")
    p.add_argument("--samples", type=int, default=6,
                   help="vpg: perturbations per iteration (even: mirrored pairs)")
    p.add_argument("--sigma", type=float, default=0.05,
                   help="vpg: policy std as a fraction of each key's range")
    p.add_argument("--lr", type=float, default=1.0, help="vpg: step, in sigmas")
    p.add_argument("--init", action="append", default=[], metavar="KEY=V,KEY=V",
                   help="vpg: a start (repeatable: one chain each; default the config's)")
    p.add_argument("--trials", type=int, default=20, help="optuna: trials")
    p.add_argument("--baseline", action="append", default=[], metavar="KEY=VALUE",
                   help="also evaluate the start with these overrides on the same seeds "
                        "(e.g. allocation=kemna) and draw it on the loss plot")
    add_scenario_options(p, red_help="ctf: opponents to average over",
                         set_help="override one key for every run",
                         config_help="scenario TOML file under --set")
    p.add_argument("--out", required=True, help="the results store (a folder)")
    p.add_argument("--best", default=None, help="the TOML to write (default OUT/best.toml)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    add_engine_options(p)
    p.set_defaults(func=run)


def _parse_init(text: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in text.split(","):
        k, sep, v = item.partition("=")
        try:
            if not sep or not k.strip():
                raise ValueError
            out[k.strip()] = float(v)
        except ValueError:
            raise CLIError(f"--init expects KEY=V,KEY=V with numbers, got {text!r}") from None
    return out


def run(args: argparse.Namespace) -> int:
    """Carry out ``cbpa tune``."""
    from console.experiments import Engine, ResultStore
    from console.experiments.options import engine_config, one_line_errors
    from console.experiments.tasks import resolve_config
    from console.experiments.tune import (
        Objective,
        optuna_search,
        param_space,
        parse_ranges,
        plot_loss,
        vpg,
    )
    from console.scenarios import available, make_config
    from console.scenarios.config import ConfigError, build, parse_overrides, to_toml

    if args.scenario not in available():
        raise CLIError(f"unknown scenario {args.scenario!r}; available: "
                       f"{', '.join(available())}")
    if args.seeds < 1 or args.seed < 0:
        raise CLIError("--seeds must be ≥ 1 and --seed ≥ 0")
    names = [n.strip() for n in args.params.split(",") if n.strip()]
    cfg_file = config_file(args.config)
    overrides = parse_overrides(args.overrides)
    both = sorted(set(names) & set(overrides))
    if both:
        raise CLIError(f"{both[0]} is both tuned (--params) and set (--set)")
    reds = [r.strip() for r in args.red.split(",") if r.strip()] if args.red else []
    if reds and args.scenario != "ctf":
        raise CLIError("--red is for the ctf scenario only")
    if reds:
        from console.scenarios.ctf.game import POLICIES

        for name in [args.blue, *reds]:
            if name not in POLICIES:
                raise CLIError(f"unknown team policy {name!r}; known: {', '.join(POLICIES)}")
    base = resolve_config(args.scenario, cfg_file, overrides)
    space = param_space(args.scenario, names, base, parse_ranges(args.ranges))
    inits = [_parse_init(t) for t in args.init]
    for st in inits:
        stray = sorted(set(st) - set(names))
        if stray:
            raise CLIError(f"--init {stray[0]}: not among --params")
        for p in space:
            if p.name in st and not p.lo <= st[p.name] <= p.hi:
                raise CLIError(f"--init {p.name}={st[p.name]:g} is outside its range "
                               f"{p.lo:g}:{p.hi:g}")
    baseline = parse_overrides(args.baseline)
    tuned_too = sorted(set(baseline) & set(names))
    if tuned_too:
        raise CLIError(f"--baseline {tuned_too[0]}: a tuned key (the baseline runs at the "
                       "start values)")
    if baseline:
        resolve_config(args.scenario, cfg_file, {**overrides, **baseline})  # check it
    best_path = output_path(args.best or Path(args.out) / "best.toml", "--best")
    store = ResultStore(args.out)
    out_dir = store.path
    t0 = time.perf_counter()
    with one_line_errors(), Engine(engine_config(args)) as eng:
        objective = Objective(args.scenario, args.objective, args.maximize, args.seeds,
                              args.seed, overrides, cfg_file, store, eng, reds=reds,
                              blue=args.blue, progress=False if args.quiet else None,
                              reuse_stale=args.reuse_stale)
        base_line = None
        if baseline:
            saved = objective.base
            objective.base = {**overrides, **baseline}
            (loss, _), = objective([{p.name: p.x0 for p in space}], [{"tune": "baseline"}],
                                   label="baseline")
            objective.base = saved
            shown = ",".join(f"{k}={v}" for k, v in baseline.items())
            base_line = (shown, -loss if args.maximize else loss)
        doc: dict = {"scenario": args.scenario, "method": args.method,
                     "objective": args.objective, "maximize": args.maximize,
                     "seeds": args.seeds, "seed": args.seed, "overrides": overrides,
                     "space": [vars(p) for p in space],
                     "baseline": None if base_line is None else
                     {"overrides": baseline, args.objective: base_line[1]}}
        if args.method == "vpg":
            loss_png = out_dir / "tune-loss.png"

            def save(chains: list) -> None:
                doc["chains"] = [{"start": c.start, "history": c.history} for c in chains]
                _write_json(out_dir / "tune.json", doc)
                plot_loss(chains, loss_png, metric=args.objective, maximize=args.maximize,
                          baseline=base_line)

            chains = vpg(objective, space, iterations=args.iterations, samples=args.samples,
                         sigma=args.sigma, lr=args.lr, seed=args.seed, inits=inits,
                         on_iteration=save)
            best = min((c.best() for c in chains), key=lambda h: h["loss"])
            best_params, best_loss = best["mean"], best["loss"]
            for ci, c in enumerate(chains):
                curve = " → ".join(f"{(-h['loss'] if args.maximize else h['loss']):.4g}"
                                   for h in c.history)
                print(f"chain {ci} (start {c.start}): {args.objective} at the mean {curve}")
            print(f"wrote {loss_png}")
        else:
            trials = optuna_search(objective, space, trials=args.trials,
                                   batch=max(1, eng.cpus), seed=args.seed)
            doc["trials"] = trials
            _write_json(out_dir / "tune.json", doc)
            top = min(trials, key=lambda t: t["loss"])
            best_params, best_loss = top["params"], top["loss"]
            first = trials[0]["loss"]
            print(f"optuna: {len(trials)} trials; start {args.objective} "
                  f"{(-first if args.maximize else first):.4g}")
    wall = time.perf_counter() - t0
    value = -best_loss if args.maximize else best_loss
    from console.scenarios import scenario_class

    try:
        config = build(scenario_class(args.scenario).Config, best_params,
                       base=make_config(args.scenario, cfg_file, overrides))
    except ConfigError as exc:  # pragma: no cover - candidates are in range by design
        raise CLIError(str(exc)) from None
    text = (f"# cbpa tune {args.scenario} --method {args.method}: {args.objective} "
            f"{value:.6g} over seeds {args.seed}–{args.seed + args.seeds - 1}"
            f"{' vs ' + ','.join(reds) if reds else ''}\n"
            f"# best {', '.join(f'{k}={v}' for k, v in best_params.items())}\n"
            + to_toml(config, args.scenario))
    tmp = best_path.with_name(f".tmp-{best_path.name}")
    tmp.write_text(text)
    tmp.replace(best_path)
    if base_line is not None:
        print(f"baseline ({base_line[0]}): {args.objective} {base_line[1]:.4g}")
    print(f"best {args.objective} {value:.4g} at "
          f"{', '.join(f'{k}={v}' for k, v in best_params.items())}; "
          f"{objective.evaluations} candidates × {args.seeds} seeds in {wall:.1f} s")
    print(f"wrote {best_path} (cbpa run {args.scenario} --config {best_path})")
    return 0


def _write_json(path: Path, doc: dict) -> None:
    tmp = path.with_name(f".tmp-{path.name}")
    tmp.write_text(json.dumps(doc, indent=1, allow_nan=True) + "\n")
    tmp.replace(path)
