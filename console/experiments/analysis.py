"""Tables with 95 % confidence intervals and plots of a results store's rows.

Rows are grouped by what distinguishes their configuration — scenario, runner, labels
(CTF opponent, study) and swept parameters — and each group's metrics are summarised
over its seeds: rates (win, tie, loss, arrived …, values 0/1) with Wilson score
intervals, other metrics as means with seeded percentile-bootstrap intervals (so that
the same rows always give the same table).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from console.stats import bootstrap_mean, wilson

"""The two-sided 95 % normal quantile."""

RATE_METRICS = frozenset({"win", "tie", "loss", "arrived", "connected_throughout",
                          "connected_at_signal"})
"""Metrics that are 0/1 per run: summarised as proportions with Wilson intervals."""

HEADLINE: dict[tuple[str, str], tuple[str, ...]] = {
    ("ctf", "ctf_game"): ("win", "tie", "loss", "grabs", "grabs_allowed", "captures",
                          "captures_allowed"),
    ("hvu", "simulation"): ("intercept_match_rate", "battery_variance_final"),
    ("hvu", "hvu_study"): ("intercept_match_rate", "battery_variance_final"),
    ("seek_sample", "simulation"): ("unsampled_fraction", "samples_taken", "mean_degree"),
    ("seek_sample", "seek_sample_study"): ("unsampled_fraction", "arrived", "duration_s"),
}
"""The metrics a table shows by default, per (scenario, runner)."""

PLOTS: dict[str, tuple[tuple[str, str, str], ...]] = {
    "ctf": (("win", "win_rate", "win rate"),),
    "hvu": (("intercept_match_rate", "allocation",
             "HVU allocation: interceptors = optimum (fraction)"),
            ("battery_variance_final", "battery_variance",
             "final battery-exhaustion variance")),
    "seek_sample": (("unsampled_fraction", "unsampled_fraction", "unsampled fraction"),),
}
"""Per scenario: (metric, file stem, y-axis label) of the plots ``cbpa results`` draws."""


@dataclass(frozen=True)
class Stat:
    """A metric over a group's runs: ``mean`` and its 95 % interval ``lo``–``hi``,
    ``n`` runs that have it; ``rate`` if it is a proportion (Wilson interval)."""

    mean: float
    lo: float
    hi: float
    n: int
    rate: bool = False

    def text(self) -> str:
        """``mean [lo, hi]``, in % for rates."""
        if self.n == 0:
            return "n/a"
        if self.rate:
            return f"{100 * self.mean:5.1f} [{100 * self.lo:4.1f},{100 * self.hi:5.1f}]"
        return f"{_num(self.mean)} [{_num(self.lo)},{_num(self.hi)}]"


def _num(v: float) -> str:
    if not math.isfinite(v):
        return "nan"
    a = abs(v)
    if a != 0 and (a < 0.01 or a >= 1e5):
        return f"{v:.3g}"
    return f"{v:.3f}" if a < 10 else f"{v:.2f}" if a < 100 else f"{v:.1f}"


def stat(values: Sequence[float], name: str, *, salt: int = 0) -> Stat:
    """The summary of one metric's values (NaN values are left out)."""
    v = [float(x) for x in values if x is not None and not math.isnan(float(x))]
    if not v:
        return Stat(math.nan, math.nan, math.nan, 0)
    if name in RATE_METRICS and all(x in (0.0, 1.0) for x in v):
        lo, hi = wilson(sum(v), len(v))
        return Stat(sum(v) / len(v), lo, hi, len(v), rate=True)
    lo, hi = bootstrap_mean(v, seed=salt)
    return Stat(float(np.mean(v)), lo, hi, len(v))


@dataclass
class Group:
    """The runs of one configuration.

    Attributes:
        scenario, runner: what ran.
        labels: descriptive tags (``red``, ``study``).
        params: the swept or tuned values.
        rows: the store rows.
    """

    scenario: str
    runner: str
    labels: dict[str, Any]
    params: dict[str, Any]
    rows: list[dict[str, Any]] = field(default_factory=list)

    def values(self, metric: str) -> list[float]:
        """The metric's values over the runs (NaN where a run lacks it)."""
        return [float(r.get(f"m.{metric}", math.nan)) for r in self.rows]

    def stat(self, metric: str) -> Stat:
        """:func:`stat` of a metric over the group's runs."""
        return stat(self.values(metric), metric, salt=len(self.rows))


def groups(rows: Sequence[dict[str, Any]]) -> list[Group]:
    """Rows grouped by configuration (scenario, runner, labels, params, config hash), in
    the order each group first appears."""
    out: dict[tuple[str, ...], Group] = {}
    for r in rows:
        key = (r["scenario"], r["runner"], r["labels"], r["params"], r["config_hash"])
        if key not in out:
            out[key] = Group(r["scenario"], r["runner"], json.loads(r["labels"]),
                             json.loads(r["params"]))
        out[key].rows.append(r)
    for g in out.values():
        g.rows.sort(key=lambda r: r["seed"])
    return list(out.values())


def metric_names(rows: Sequence[dict[str, Any]]) -> list[str]:
    """Every metric name in the rows, in first-seen order."""
    seen: dict[str, None] = {}
    for r in rows:
        for k in r:
            if k.startswith("m."):
                seen.setdefault(k[2:], None)
    return list(seen)


def _columns(gs: Sequence[Group]) -> tuple[list[str], list[str]]:
    """The label and parameter keys worth a column: those that appear in the groups."""
    labels: dict[str, None] = {}
    params: dict[str, None] = {}
    for g in gs:
        for k in g.labels:
            labels.setdefault(k, None)
        for k in g.params:
            params.setdefault(k, None)
    return list(labels), list(params)


def format_tables(rows: Sequence[dict[str, Any]], metrics: Sequence[str] | None = None
                  ) -> str:
    """One table per (scenario, runner): a line per configuration with its run count and
    each metric's mean and 95 % interval (rates in %)."""
    gs = groups(rows)
    if not gs:
        return "no results yet"
    blocks = []
    kinds = list(dict.fromkeys((g.scenario, g.runner) for g in gs))
    for scenario, runner in kinds:
        sub = [g for g in gs if (g.scenario, g.runner) == (scenario, runner)]
        names = list(metrics) if metrics else list(HEADLINE.get((scenario, runner), ()))
        if not names:
            names = metric_names([r for g in sub for r in g.rows])[:6]
        label_keys, param_keys = _columns(sub)
        # configurations that differ only in keys neither labelled nor swept (another
        # --set or --config into the same store) are told apart by their hash
        seen = [(json.dumps(g.labels, sort_keys=True), json.dumps(g.params, sort_keys=True))
                for g in sub]
        show_hash = len(set(seen)) < len(seen)
        head = [*(["config"] if show_hash else []), *label_keys, *param_keys, "runs",
                *[f"{m} %" if m in RATE_METRICS else m for m in names]]
        body = []
        for g in sub:
            body.append([*([g.rows[0]["config_hash"][:8]] if show_hash else []),
                         *(str(g.labels.get(k, "")) for k in label_keys),
                         *(_value_text(g.params.get(k, "")) for k in param_keys),
                         str(len(g.rows)), *(g.stat(m).text() for m in names)])
        widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
        lines = [f"{scenario} ({runner}), 95 % intervals",
                 "  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True))]
        lines.append("-" * len(lines[1]))
        lines += ["  ".join(c.ljust(w) for c, w in zip(b, widths, strict=True)) for b in body]
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def _value_text(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _as_number(v: Any) -> float | None:
    if isinstance(v, bool):
        return None
    if isinstance(v, int | float):
        return float(v)
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def plot_metric(gs: Sequence[Group], metric: str, path: Path, *, ylabel: str,
                x: str | None = None) -> Path | None:
    """A metric against a parameter, one line per remaining configuration (CTF
    opponent, study, other swept keys), with its 95 % interval as a band. Returns the
    PNG written, or None when no group has the metric.

    Args:
        gs: the groups (of one scenario).
        metric: the metric.
        path: the PNG to write.
        ylabel: the y-axis label.
        x: the parameter on the x axis (default: the first swept one that takes more
            than one value; with none, the configurations side by side).
    """
    gs = [g for g in gs if g.stat(metric).n]
    if not gs:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    label_keys, param_keys = _columns(gs)
    varying = [k for k in param_keys if len({_value_text(g.params.get(k)) for g in gs}) > 1]
    if x is None:
        x = varying[0] if varying else None
    elif x not in param_keys:
        raise ValueError(f"--x {x}: not a swept parameter here; swept: "
                         f"{', '.join(param_keys) or 'none'}")
    series_keys = [k for k in label_keys if len({str(g.labels.get(k)) for g in gs}) > 1]
    series_keys += [k for k in varying if k != x]
    series: dict[str, list[Group]] = {}
    for g in gs:
        name = ", ".join(f"{k}={g.labels.get(k, g.params.get(k))}" for k in series_keys)
        series.setdefault(name or metric, []).append(g)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    xs_all = [g.params.get(x) for g in gs] if x else []
    numeric = bool(x) and all(_as_number(v) is not None for v in xs_all)
    cats = list(dict.fromkeys(_value_text(v) for v in xs_all)) if x and not numeric else []
    if x is None:
        cats = list(series)
    for i, (name, members) in enumerate(series.items()):
        pts = []
        for g in members:
            s = g.stat(metric)
            if x is None:
                pos = float(i)
            elif numeric:
                pos = float(_as_number(g.params.get(x)) or 0.0)
            else:
                pos = float(cats.index(_value_text(g.params.get(x))))
            pts.append((pos, s))
        pts.sort(key=lambda p: p[0])
        px = np.array([p for p, _ in pts])
        mean = np.array([s.mean for _, s in pts])
        lo = np.array([s.lo for _, s in pts])
        hi = np.array([s.hi for _, s in pts])
        scale = 100.0 if pts[0][1].rate else 1.0
        if x is None:
            ax.errorbar(px, scale * mean, yerr=[scale * (mean - lo), scale * (hi - mean)],
                        fmt="o", capsize=4, label=name)
        else:
            (line,) = ax.plot(px, scale * mean, "o-", label=name)
            ax.fill_between(px, scale * lo, scale * hi, color=line.get_color(), alpha=0.2)
    rate = gs[0].stat(metric).rate
    ax.set_ylabel(f"{ylabel} (%)" if rate else ylabel)
    if x is None:
        ax.set_xticks(range(len(cats)), cats)
    elif not numeric:
        ax.set_xticks(range(len(cats)), cats)
        ax.set_xlabel(x)
    else:
        ax.set_xlabel(x)
    runs = sum(len(g.rows) for g in gs)
    ax.set_title(f"{gs[0].scenario}: {ylabel} (95 % interval; {runs} runs)", fontsize=10)
    if len(series) > 1 or series_keys:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".tmp-{path.name}")
    fig.savefig(tmp, format="png")
    plt.close(fig)
    tmp.replace(path)
    return path


def write_plots(rows: Sequence[dict[str, Any]], out: Path, *, x: str | None = None,
                metrics: Sequence[str] = ()) -> list[Path]:
    """The standard plots of every scenario in the rows (win rate; HVU allocation and
    battery variance; unsampled fraction), plus one per extra metric asked for."""
    gs = groups(rows)
    written: list[Path] = []
    for scenario in dict.fromkeys(g.scenario for g in gs):
        sub = [g for g in gs if g.scenario == scenario]
        todo = list(PLOTS.get(scenario, ()))
        todo += [(m, m, m) for m in metrics if m not in {t[0] for t in todo}]
        for metric, stem, ylabel in todo:
            p = plot_metric(sub, metric, out / f"{scenario}_{stem}.png", ylabel=ylabel, x=x)
            if p is not None:
                written.append(p)
    return written


__all__ = ["Group", "Stat", "bootstrap_mean", "format_tables", "groups", "metric_names",
           "plot_metric", "stat", "wilson", "write_plots"]
