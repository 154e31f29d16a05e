"""Tuning gains: the paper's vanilla policy gradient (VPG) and Optuna's TPE, both through
the experiment engine and store (so an interrupted tuning run resumes from its store).

The objective of a candidate (a value for each tuned key) is one metric's mean over the
same seeds ``seed … seed + seeds − 1`` for every candidate (common random numbers; for
CTF also over every opponent). Lower is better unless ``maximize``.

**VPG** (paper §IX, after Albrecht et al.'s MARL book): the gains are drawn from a
Gaussian policy N(μ, σ²) over the *normalised* gains u = (x − lo) / (hi − lo) ∈ [0, 1]
(so η10 ≈ 10 and η11 ≈ 0.008 move on one scale). Each iteration draws ``samples``
perturbations ε (mirrored pairs ±ε), evaluates μ and every μ + σε, and takes the
REINFORCE step on the expected loss with the iteration's mean loss as baseline and the
advantages standardised: μ ← clip(μ − lr·σ·mean_k(A_k ε_k), 0, 1), A_k = (L_k − L̄)/sd(L).
The draws are seeded by (seed, chain, iteration), and the evaluations are deterministic,
so a rerun retraces the same path, from its store. The loss curve is L(μ) per iteration;
the best gains the μ with the lowest L(μ). Several ``inits`` run several chains.

**Optuna**: a seeded TPE sampler, the start point enqueued as the first trial, trials
asked ``batch`` at a time and evaluated in parallel.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from console.experiments.engine import Engine, run_tasks
from console.experiments.store import ResultStore
from console.experiments.sweep import runner_of
from console.experiments.tasks import TaskSpec, resolve_config
from console.scenarios.config import ConfigError

METHODS = ("vpg", "optuna")


@dataclass(frozen=True)
class TuneParam:
    """One tuned key.

    Attributes:
        name: the scenario key.
        integer: an integer key (candidates are rounded).
        lo, hi: the search range (the key's own units).
        x0: the start value (the configuration's, or a chain's init).
    """

    name: str
    integer: bool
    lo: float
    hi: float
    x0: float

    def to_u(self, x: float) -> float:
        """Normalised value in [0, 1]."""
        return (x - self.lo) / (self.hi - self.lo)

    def from_u(self, u: float) -> float | int:
        """The key's value of a normalised one (clipped to the range; rounded to six
        significant digits, or to an integer)."""
        x = self.lo + float(np.clip(u, 0.0, 1.0)) * (self.hi - self.lo)
        return round(x) if self.integer else float(f"{x:.6g}")


def param_space(scenario: str, names: Sequence[str], base: dict[str, Any],
                ranges: dict[str, tuple[float, float]] | None = None) -> list[TuneParam]:
    """The tuned keys with their ranges: ``ranges`` where given, else the key's declared
    min and max. Raises ``ConfigError`` for an unknown key, one that is not a number,
    no finite range, or a start outside the range."""
    from console.scenarios import scenario_class
    from console.scenarios.config import describe

    cls = scenario_class(scenario).Config
    infos = {i.name: i for i in describe(cls)}
    hints = typing.get_type_hints(cls)
    ranges = dict(ranges or {})
    unknown = sorted((set(names) | set(ranges)) - set(infos))
    if unknown:
        raise ConfigError(f"unknown key {unknown[0]!r}; known keys: {', '.join(sorted(infos))}")
    extra = sorted(set(ranges) - set(names))
    if extra:
        raise ConfigError(f"--range {extra[0]}: not among --params")
    if not names:
        raise ConfigError("--params names no key")
    if len(set(names)) != len(names):
        raise ConfigError("--params names a key twice")
    out = []
    for n in names:
        tp = hints[n]
        if tp not in (int, float):
            raise ConfigError(f"{n}: only numbers can be tuned, it is {infos[n].type}")
        lo, hi = ranges.get(n, (infos[n].min, infos[n].max))
        if lo is None or hi is None or not (math.isfinite(lo) and math.isfinite(hi)):
            raise ConfigError(f"{n}: no finite range declared; give --range {n}=LO:HI")
        if not lo < hi:
            raise ConfigError(f"{n}: the range needs LO < HI, got {lo}:{hi}")
        allowed_lo, allowed_hi = infos[n].min, infos[n].max
        if (allowed_lo is not None and lo < allowed_lo) or \
                (allowed_hi is not None and hi > allowed_hi):
            raise ConfigError(f"{n}: --range {lo}:{hi} leaves the allowed "
                              f"{allowed_lo}:{allowed_hi}")
        x0 = float(base[n])
        if not lo <= x0 <= hi:
            raise ConfigError(f"{n}: the start value {x0} is outside the range {lo}:{hi}")
        out.append(TuneParam(n, tp is int, float(lo), float(hi), x0))
    return out


def parse_ranges(items: Sequence[str]) -> dict[str, tuple[float, float]]:
    """``["eta10=1:50"]`` → ``{"eta10": (1.0, 50.0)}``."""
    out: dict[str, tuple[float, float]] = {}
    for item in items:
        key, sep, rng = item.partition("=")
        lo, sep2, hi = rng.partition(":")
        try:
            if not (sep and sep2 and key.strip()):
                raise ValueError
            out[key.strip()] = (float(lo), float(hi))
        except ValueError:
            raise ConfigError(f"--range expects KEY=LO:HI, got {item!r}") from None
    return out


@dataclass
class Objective:
    """Evaluates candidates on the engine, through the store.

    Attributes:
        scenario: the scenario.
        metric: the metric (a row's ``m.<metric>``).
        maximize: higher is better (the loss is then −metric).
        seeds: seeds per candidate; seed: the first.
        base: overrides under every candidate (``--set``), config_file: a TOML file.
        reds: CTF opponents (the objective averages over them); blue: CTF blue policy.
        store, engine: where tasks are kept and run.
        progress: draw the bars.
        reuse_stale: count the store's rows made by other model code as done
            (:func:`~console.experiments.engine.run_tasks`).
        evaluations: candidates evaluated so far (counted, for the output).
    """

    scenario: str
    metric: str
    maximize: bool
    seeds: int
    seed: int
    base: dict[str, Any]
    config_file: str | None
    store: ResultStore
    engine: Engine
    reds: Sequence[str] = ()
    blue: str = "cbpa"
    progress: bool | None = None
    reuse_stale: bool = False
    evaluations: int = 0

    def specs(self, candidate: dict[str, Any], labels: dict[str, Any]) -> list[TaskSpec]:
        """The tasks of one candidate (seeds × opponents)."""
        runner = runner_of(self.scenario)
        out = []
        reds: list[str | None] = [*self.reds] if self.reds else [None]
        for red in reds:
            values = {**self.base, **candidate, **({"red": red} if red else {})}
            config = resolve_config(self.scenario, self.config_file, values)
            extra = {"blue": self.blue} if runner == "ctf_game" else {}
            lab = {**labels, **({"red": config["red"]} if runner == "ctf_game" else {})}
            out += [TaskSpec.make(runner, self.scenario, s, config, extra=extra, labels=lab,
                                  params=candidate)
                    for s in range(self.seed, self.seed + self.seeds)]
        return out

    def __call__(self, candidates: Sequence[dict[str, Any]],
                 labels: Sequence[dict[str, Any]], label: str = "tune"
                 ) -> list[tuple[float, list[float]]]:
        """(loss, the metric of each run) of every candidate, evaluated together."""
        per = [self.specs(c, lab) for c, lab in zip(candidates, labels, strict=True)]
        rows = run_tasks([s for p in per for s in p], self.store, self.engine, label=label,
                         unit="runs", progress=self.progress, reuse_stale=self.reuse_stale)
        key = f"m.{self.metric}"
        if key not in rows[0]:
            names = sorted(k[2:] for k in rows[0] if k.startswith("m."))
            raise ConfigError(f"--objective {self.metric}: not a metric of "
                              f"{self.scenario}; known: {', '.join(names)}")
        out, k = [], 0
        for p in per:
            vals = [float(r.get(key, math.nan)) for r in rows[k:k + len(p)]]
            k += len(p)
            good = [v for v in vals if not math.isnan(v)]
            mean = float(np.mean(good)) if good else math.inf
            out.append((-mean if self.maximize else mean, vals))
        self.evaluations += len(candidates)
        return out


@dataclass
class Chain:
    """One VPG run from one start.

    Attributes:
        start: the start values.
        history: per iteration: ``iteration``, ``mean`` (the gains μ), ``loss`` L(μ),
            ``sample_losses`` (each perturbation's), ``metric_runs`` (the metric of each
            run at μ).
    """

    start: dict[str, float]
    history: list[dict[str, Any]] = field(default_factory=list)

    def best(self) -> dict[str, Any]:
        """The iteration whose μ had the lowest loss."""
        return min(self.history, key=lambda h: h["loss"])


def vpg(objective: Callable[..., list[tuple[float, list[float]]]],
        space: Sequence[TuneParam], *, iterations: int, samples: int, sigma: float, lr: float,
        seed: int, inits: Sequence[dict[str, float]] = (),
        on_iteration: Callable[[list[Chain]], None] | None = None) -> list[Chain]:
    """The paper's VPG over the gains (see the module doc); one chain per init (the
    configuration's own values when none is given). All chains step together, so an
    iteration's candidates of every chain run in parallel."""
    if iterations < 1 or samples < 2 or samples % 2:
        raise ConfigError("VPG needs --iterations ≥ 1 and an even --samples ≥ 2")
    if not (0 < sigma <= 0.5) or not (lr > 0):
        raise ConfigError("VPG needs 0 < --sigma ≤ 0.5 (a fraction of each range) and --lr > 0")
    starts = [dict(i) for i in inits] or [{p.name: p.x0 for p in space}]
    for st in starts:
        missing = [p.name for p in space if p.name not in st]
        if missing:
            raise ConfigError(f"--init needs a value for every --params key; {missing[0]} "
                              "is missing")
    chains = [Chain({p.name: p.from_u(p.to_u(float(st[p.name]))) for p in space})
              for st in starts]
    mus = [np.array([p.to_u(float(c.start[p.name])) for p in space]) for c in chains]
    P = len(space)
    for it in range(iterations):
        cands, labels, eps_all = [], [], []
        for ci, mu in enumerate(mus):
            rng = np.random.default_rng([seed, ci, it])
            half = rng.standard_normal((samples // 2, P))
            eps = np.concatenate([half, -half])
            eps_all.append(eps)
            pts = [mu] + [mu + sigma * e for e in eps]
            for k, u in enumerate(pts):
                cands.append({p.name: p.from_u(u[j]) for j, p in enumerate(space)})
                labels.append({"tune": "vpg", "chain": ci, "iteration": it, "sample": k})
        res = objective(cands, labels, label=f"vpg {it + 1}/{iterations}")
        per = samples + 1
        for ci, chain in enumerate(chains):
            block = res[ci * per:(ci + 1) * per]
            loss_mu, runs_mu = block[0]
            L = np.array([b[0] for b in block[1:]])
            chain.history.append({"iteration": it, "mean": cands[ci * per],
                                  "loss": loss_mu, "metric_runs": runs_mu,
                                  "sample_losses": L.tolist()})
            sd = float(L.std())
            if sd > 0 and np.isfinite(sd):
                A = (L - L.mean()) / sd
                step = (A[:, None] * eps_all[ci]).mean(axis=0)
                mus[ci] = np.clip(mus[ci] - lr * sigma * step, 0.0, 1.0)
        if on_iteration is not None:
            on_iteration(chains)
    return chains


def optuna_search(objective: Objective, space: Sequence[TuneParam], *, trials: int,
                  batch: int, seed: int) -> list[dict[str, Any]]:
    """Optuna's seeded TPE over the ranges, the start point first; ``batch`` trials
    evaluated together. Returns every trial: ``trial``, ``params``, ``loss``."""
    try:
        import optuna
    except ImportError as exc:
        raise ConfigError(f"Optuna is not installed ({exc}); pip install optuna") from None
    if trials < 1 or batch < 1:
        raise ConfigError("--trials and the batch must be ≥ 1")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="minimize",
                                sampler=optuna.samplers.TPESampler(seed=seed))
    study.enqueue_trial({p.name: (int(p.x0) if p.integer else p.x0) for p in space})
    log: list[dict[str, Any]] = []
    while len(log) < trials:
        n = min(batch, trials - len(log))
        asked = [study.ask() for _ in range(n)]
        cands = []
        for t in asked:
            c: dict[str, float] = {}
            for p in space:
                if p.integer:
                    c[p.name] = t.suggest_int(p.name, int(p.lo), int(p.hi))
                else:
                    c[p.name] = float(f"{t.suggest_float(p.name, p.lo, p.hi):.6g}")
            cands.append(c)
        res = objective(cands, [{"tune": "optuna", "trial": t.number} for t in asked],
                        label=f"optuna {len(log) + n}/{trials}")
        for t, c, (loss, runs) in zip(asked, cands, res, strict=True):
            study.tell(t, loss if math.isfinite(loss) else None,
                       state=None if math.isfinite(loss) else optuna.trial.TrialState.FAIL)
            log.append({"trial": t.number, "params": c, "loss": loss, "metric_runs": runs})
    return log


def plot_loss(chains: Sequence[Chain], path: Any, *, metric: str, maximize: bool,
              baseline: tuple[str, float] | None = None) -> Any:
    """The VPG loss curve: L(μ) per iteration for each chain, the perturbations' losses
    as a band (min–max), and an optional baseline (e.g. kemna) as a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    sign = -1.0 if maximize else 1.0
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for ci, ch in enumerate(chains):
        it = [h["iteration"] + 1 for h in ch.history]
        loss = [sign * h["loss"] for h in ch.history]
        lo = [sign * (min(h["sample_losses"]) if not maximize else max(h["sample_losses"]))
              for h in ch.history]
        hi = [sign * (max(h["sample_losses"]) if not maximize else min(h["sample_losses"]))
              for h in ch.history]
        start = ", ".join(f"{k}={v:g}" for k, v in ch.start.items())
        (line,) = ax.plot(it, loss, "o-", label=f"chain {ci}: start {start}")
        ax.fill_between(it, lo, hi, color=line.get_color(), alpha=0.15)
    if baseline is not None:
        ax.axhline(baseline[1], color="k", ls="--", label=baseline[0])
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # iterations are whole
    ax.set_xlabel("VPG iteration")
    ax.set_ylabel(metric)
    ax.set_title(f"VPG: {metric} at the policy mean (band: perturbations)", fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = path.with_name(f".tmp-{path.name}")
    fig.savefig(tmp, format="png")
    plt.close(fig)
    tmp.replace(path)
    return path


__all__ = ["METHODS", "Chain", "Objective", "TuneParam", "optuna_search", "param_space",
           "parse_ranges", "plot_loss", "vpg"]
