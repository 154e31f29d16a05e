"""The acceptance figures of seek-and-sample from a ``cbpa evaluate seek_sample`` JSON.

* :func:`paired_tests` — unsampled fraction, cbpa against kemna paired by seed: the
  paired t-test and the Wilcoxon signed-rank test (scipy.stats);
* :func:`undecided_profile` — the mean number of undecided vehicles over the seeds at
  each time after the first detection (every 10 s);
* :func:`storm_cascades` — per seed, the first storm migration: all arrived, connected;
* :func:`cascade_figure` — the attention u_i and migrate opinion z_i,migrate of every
  vehicle through one storm migration (the attention cascade).

Run: ``python -m console.scenarios.seek_sample.figures RESULTS.json|STORE [--png OUT.png]
[--seed S]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np


def _runs(results: dict[str, Any], allocation: str) -> dict[int, dict[str, Any]]:
    return {r["seed"]: r for r in results["runs"] if r["study"] == f"allocation_{allocation}"}


def paired_tests(results: dict[str, Any], key: str = "unsampled_fraction") -> dict[str, Any]:
    """cbpa − kemna of ``key`` per seed: mean, the paired t-test and Wilcoxon p (two-sided)
    and the one-sided paired t-test p of "cbpa lower"."""
    from scipy.stats import ttest_rel, wilcoxon

    c, k = _runs(results, "cbpa"), _runs(results, "kemna")
    seeds = sorted(s for s in set(c) & set(k)
                   if c[s].get(key) is not None and k[s].get(key) is not None)
    a = np.array([c[s][key] for s in seeds], dtype=float)
    b = np.array([k[s][key] for s in seeds], dtype=float)
    d = a - b
    out: dict[str, Any] = {"seeds": len(seeds), "cbpa_mean": float(a.mean()),
                           "kemna_mean": float(b.mean()), "diff_mean": float(d.mean()),
                           "cbpa_lower": int((d < 0).sum()), "ties": int((d == 0).sum())}
    if len(seeds) >= 2 and np.any(d != 0):
        out["t_p_two_sided"] = float(ttest_rel(a, b).pvalue)
        out["t_p_cbpa_lower"] = float(ttest_rel(a, b, alternative="less").pvalue)
        out["wilcoxon_p"] = float(wilcoxon(d[d != 0]).pvalue)
    return out


def undecided_profile(results: dict[str, Any], allocation: str = "cbpa"
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Times (s) after the first detection of each run, and the mean number of
    undecided vehicles over the runs that reached that time (every 10 s)."""
    acc: dict[float, list[int]] = {}
    for r in _runs(results, allocation).values():
        t0 = r.get("first_detection_t")
        if t0 is None or not r.get("undecided_history"):
            continue
        for t, u in r["undecided_history"]:
            if t >= t0:
                acc.setdefault(round(t - t0, -1), []).append(u)
    ts = np.array(sorted(acc))
    return ts, np.array([np.mean(acc[t]) for t in ts])


def undecided_acceptance(results: dict[str, Any], allocation: str = "cbpa"
                         ) -> dict[str, Any]:
    """Issue 19's undecided point on an evaluation: "at every time after the first
    detection fewer than 1 in 8 boats undecided on average", i.e. the mean over the runs
    of the number undecided, at every 10 s point of :func:`undecided_profile`, below an
    eighth of the fleet (below 1 boat for 8).

    Returns:
        ``fleet`` (boats a run, from each run's per-vehicle switch counts), ``worst``
        (mean boats undecided at the worst point), ``worst_t`` (s after the first
        detection), ``worst_share`` (of the fleet), ``time_mean`` (boats), ``points``
        and ``points_at_or_above`` (of the profile, at or above an eighth of the fleet),
        ``holds``.

    Raises:
        ValueError: no run to read, or runs of different fleet sizes.
    """
    sizes = {len(r["switches"]) for r in _runs(results, allocation).values()
             if r.get("switches")}
    if len(sizes) != 1:
        raise ValueError(f"the {allocation} runs' fleet size is not one number: {sorted(sizes)}")
    fleet = sizes.pop()
    ts, mean = undecided_profile(results, allocation)
    if not ts.size:
        raise ValueError(f"no {allocation} run has a first detection")
    k = int(np.argmax(mean))
    return {"fleet": fleet, "worst": float(mean[k]), "worst_t": float(ts[k]),
            "worst_share": float(mean[k]) / fleet, "time_mean": float(mean.mean()),
            "points": int(ts.size), "points_at_or_above": int((mean >= fleet / 8).sum()),
            "holds": bool((mean < fleet / 8).all())}


def storm_cascades(results: dict[str, Any], allocation: str = "cbpa") -> list[dict[str, Any]]:
    """Per seed, the first storm-triggered migration: seed, t_signal, outcome, arrived,
    connected_throughout and duration_s."""
    out = []
    for s, r in sorted(_runs(results, allocation).items()):
        ev = next((m for m in r.get("migrations", []) if m["trigger"] == "storm"), None)
        if ev is not None:
            out.append({"seed": s, **{k: ev.get(k) for k in (
                "t_signal", "outcome", "arrived", "connected_throughout", "duration_s")}})
    return out


def cascade_figure(results: dict[str, Any], path: Path, seed: int | None = None) -> int:
    """Attention and migrate opinion of every vehicle through the first storm migration
    of a cbpa run (``seed``, default the first with one), as a PNG; returns the seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = _runs(results, "cbpa")
    cand = [seed] if seed is not None else sorted(runs)
    for s in cand:
        ev = next((m for m in runs[s].get("migrations", []) if m["trigger"] == "storm"
                   and m.get("attention")), None)
        if ev is not None:
            break
    else:
        raise ValueError("no storm migration with an attention record in these results")
    att, zm = np.array(ev["attention"]), np.array(ev["z_migrate"])
    t = att[:, 0] - ev["t_signal"]
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8, 5.5), dpi=120, sharex=True)
    cmap = plt.get_cmap("viridis")
    n = att.shape[1] - 1
    order = np.argsort([np.argmax(att[:, 1 + i] > 0.5 * (att[:, 1:].min() + att[:, 1:].max()))
                        for i in range(n)])
    for rank, i in enumerate(order):
        color = cmap(rank / max(1, n - 1))
        ax.plot(t, att[:, 1 + i], color=color, lw=1.4)
        ax2.plot(t, zm[:, 1 + i], color=color, lw=1.4)
    ax.set_ylabel("attention u_i (1/s)")
    ax.set_title(f"Storm migration, cbpa seed {s}: attention rises through the fleet "
                 f"(signal to {ev['agent']} at {ev['t_signal']:.0f} s)", fontsize=9)
    ax2.set_ylabel("migrate opinion z_i,m")
    ax2.set_xlabel("time since the storm signal (s)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return int(s)


def load_results(path: Path) -> dict[str, Any]:
    """An evaluation's ``{"runs": [...]}``: its JSON, or its results store (a folder;
    the runs finished so far, e.g. of an evaluation still running)."""
    if path.is_dir():
        from console.experiments.store import ResultStore

        rows = ResultStore(path, create=False).rows()
        return {"runs": [json.loads(r["record"]) for r in rows]}
    return json.loads(path.read_text())


def main(argv: list[str] | None = None) -> int:
    """Print the acceptance figures of a results JSON or store (and draw the cascade)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", type=Path, help="cbpa evaluate's JSON or its store folder")
    ap.add_argument("--png", type=Path, help="write the cascade figure here")
    ap.add_argument("--seed", type=int, help="the cbpa run of the cascade figure")
    args = ap.parse_args(argv)
    res = load_results(args.results)
    print("paired unsampled_fraction:", json.dumps(paired_tests(res)))
    ts, _ = undecided_profile(res)
    if ts.size:
        u = undecided_acceptance(res)
        print(f"undecided after the first detection (cbpa): max over time of the mean over "
              f"seeds {u['worst']:.3f} of {u['fleet']} vehicles ({u['worst_share']:.3f} of "
              f"the fleet) at +{u['worst_t']:.0f} s; time-mean {u['time_mean']:.3f}; "
              f"{u['points_at_or_above']} of {u['points']} points at 1/8 of the fleet or "
              f"more: {'holds' if u['holds'] else 'does not hold'}")
    cas = storm_cascades(res)
    ok = sum(c["outcome"] == "arrived" for c in cas)
    print(f"storm migrations (cbpa): all arrived in {ok}/{len(cas)}; connected throughout in "
          f"{sum(bool(c['connected_throughout']) for c in cas)}/{len(cas)}; "
          f"not arrived: {[c['seed'] for c in cas if c['outcome'] != 'arrived']}")
    if args.png:
        s = cascade_figure(res, args.png, args.seed)
        print(f"wrote {args.png} (seed {s})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["cascade_figure", "load_results", "main", "paired_tests", "storm_cascades",
           "undecided_acceptance", "undecided_profile"]
