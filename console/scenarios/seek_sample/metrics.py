"""Mission metrics of seek and sample (issue 9) and the options figure.

:func:`track` runs every tick (after the world rules) and keeps the time series;
:func:`mission_metrics` turns them into the metrics JSON: the fraction of sample
locations never sampled, the time to first sample per bloom, option switches per
vehicle, the network degree over time and the migration times.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from console.scenarios.seek_sample.config import MIGRATE
from console.scenarios.seek_sample.world import ZONE_NAMES

if TYPE_CHECKING:
    from console.runtime import Simulation
    from console.scenarios.seek_sample.scenario import SeekSampleScenario


def track(sc: SeekSampleScenario, sim: Simulation, dt: float) -> None:
    """Option time per vehicle (s), the open migration event's connectivity and end,
    the degree every 10 s and the options every 5 s.

    A migration event ends ``"arrived"`` when every vehicle is in the destination zone,
    or ``"incomplete"`` when nobody perceives a signal, is committed or migrates any
    more while some are still elsewhere (the cascade died out); either way a later
    signal opens a new event. ``arrived`` counts the vehicles in the destination then.
    """
    sc.option_time[np.arange(sim.n_agents), sim.option] += dt
    if sc.migrations and sc.migrations[-1]["outcome"] is None:
        ev = sc.migrations[-1]
        if sim.comms_state is not None and not sim.comms_state.connected:
            ev["connected_throughout"] = False
            ev["ticks_disconnected"] += 1
        inside = sc.zone == ev["_to"]  # entered the destination zone (rules: arrival)
        everyone = bool(inside.all())
        under_way = sc.signal.any() or sc.committed.any() or bool(
            (sim.option == MIGRATE).any())
        if everyone or not under_way:
            ev["outcome"] = "arrived" if everyone else "incomplete"
            ev["t_end"] = round(sim.t, 3)
            ev["arrived"] = int(inside.sum())
            if everyone:
                ev["t_done"] = ev["t_end"]
                ev["duration_s"] = round(sim.t - ev["t_signal"], 3)
    every = max(1, round(10.0 / sim.dt))
    if sim.tick_count % every == 0:
        deg = sim.contacts.degree()
        sc.degree_history.append([round(sim.t, 3), round(float(deg.mean()), 3),
                                  int(deg.min()), int(deg.max())])
        sc.undecided_history.append([round(sim.t, 3), int(sim.undecided.sum())])
    if (sc.migrations and sc.migrations[-1]["outcome"] is None
            and sim.tick_count % max(1, round(2.0 / sim.dt)) == 0):
        ev = sc.migrations[-1]
        ev.setdefault("attention", []).append(
            [round(sim.t, 3), *np.round(sim.u, 4).tolist()])
        ev.setdefault("z_migrate", []).append(
            [round(sim.t, 3), *np.round(sim.Z[:, MIGRATE], 4).tolist()])
    if sim.tick_count % max(1, round(5.0 / sim.dt)) == 0:
        sc.history.append((sim.t, sim.option.copy(), float(sim.contacts.degree().mean())))


def mission_metrics(sc: SeekSampleScenario, sim: Simulation) -> dict[str, Any]:
    """Unsampled fraction, per-bloom times, switches, degree, migration times.

    Times are s of mission time; ``*_after_s`` are measured from the bloom's appearance.
    ``undecided_history`` is [t, vehicles undecided] every 10 s; each migration event
    keeps every vehicle's attention u (1/s) and migrate opinion every 2 s while open.
    "Unsampled" counts every location that has appeared, including those of blooms
    still alive (``unsampled_fraction_ended`` counts only blooms that have ended).
    """
    t = sim.t
    appeared = sc.slot_t0 <= t
    total = int(appeared.sum())
    sampled = int((appeared & ~np.isnan(sc.sampled_at)).sum())
    occ = appeared & sc.bloom_occupied[sc.slot_bloom]
    occ_total = int(occ.sum())
    occ_sampled = int((occ & ~np.isnan(sc.sampled_at)).sum())
    ended = sc.slot_t1 <= t
    n_ended = int(ended.sum())
    ended_sampled = int((ended & ~np.isnan(sc.sampled_at)).sum())
    blooms: list[dict[str, Any]] = []
    for k, b in enumerate(sc.blooms):
        if b.t0 > t:
            continue
        got = sc.sampled_at[list(b.slots)]
        first = np.nanmin(got) if np.isfinite(got).any() else None
        blooms.append({
            "name": b.name, "zone": ZONE_NAMES[b.zone], "t0": round(b.t0, 3),
            "t1": round(b.t1, 3),
            "occupied": bool(sc.bloom_occupied[k]),
            "detected_after_s": (None if np.isnan(sc.bloom_detected[k])
                                 else round(float(sc.bloom_detected[k] - b.t0), 3)),
            "first_sample_after_s": None if first is None else round(float(first - b.t0), 3),
            "sampled": int(np.isfinite(got).sum()), "samples": len(b.slots)})
    firsts = [b["first_sample_after_s"] for b in blooms if b["first_sample_after_s"]
              is not None]
    done = [m for m in sc.migrations if m["t_done"] is not None]
    deg = np.array([d[1] for d in sc.degree_history]) if sc.degree_history else None
    return {
        "allocation": sc.config.allocation,
        "samples_appeared": total,
        "samples_taken": sampled,
        "unsampled_fraction": round(1.0 - sampled / total, 6) if total else None,
        "samples_appeared_occupied": occ_total,
        "unsampled_fraction_occupied": (round(1.0 - occ_sampled / occ_total, 6)
                                        if occ_total else None),
        "samples_ended": n_ended,
        "unsampled_fraction_ended": (round(1.0 - ended_sampled / n_ended, 6) if n_ended
                                     else None),
        "blooms": blooms,
        "first_sample_after_s_mean": (round(float(np.mean(firsts)), 3) if firsts
                                      else None),
        "option_switches": {nm: int(v) for nm, v in
                            zip(sim.names, sim.option_switches, strict=True)},
        "option_time_s": {nm: {o: round(float(v), 2) for o, v in
                               zip(sc.options, row, strict=True)}
                          for nm, row in zip(sim.names, sc.option_time, strict=True)},
        "degree_history": [list(d) for d in sc.degree_history],
        "undecided_history": [list(d) for d in sc.undecided_history],
        "first_detection_t": (round(float(np.nanmin(sc.bloom_detected)), 3)
                              if np.isfinite(sc.bloom_detected).any() else None),
        "undecided_after_detection_mean": _undecided_after(sc),
        "mean_degree": round(float(deg.mean()), 4) if deg is not None else None,
        "migrations": [{k: v for k, v in m.items() if not k.startswith("_")}
                       for m in sc.migrations],
        "migration_time_s": done[0]["duration_s"] if done else None,
        "zone": {nm: ZONE_NAMES[int(z)] for nm, z in zip(sim.names, sc.zone, strict=True)},
    }


def _undecided_after(sc: SeekSampleScenario) -> float | None:
    """Mean number of undecided vehicles, sampled every 10 s after the first detection."""
    if not np.isfinite(sc.bloom_detected).any() or not sc.undecided_history:
        return None
    t0 = float(np.nanmin(sc.bloom_detected))
    vals = [u for t, u in sc.undecided_history if t >= t0]
    return round(float(np.mean(vals)), 4) if vals else None


def option_plots(sc: SeekSampleScenario, sim: Simulation, outdir: Path) -> list[Path]:
    """Options per vehicle over time and the mean network degree (one PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    outdir.mkdir(parents=True, exist_ok=True)
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9, 5.5), dpi=120, sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1]})
    if sc.history:
        ts = np.array([h[0] for h in sc.history]) / 60.0
        opt = np.array([h[1] for h in sc.history])
        for j, color in enumerate(sc.option_colors):
            for i in range(sim.n_agents):
                m = opt[:, i] == j
                ax.scatter(ts[m], np.full(m.sum(), i), s=6, color=color, marker="s",
                           label=sc.options[j] if i == 0 else None)
        ax2.plot(ts, [h[2] for h in sc.history], color="#333333")
    ax.set_yticks(range(sim.n_agents), sim.names)
    ax.legend(loc="upper right", ncol=3, frameon=False)
    ax.set_title("Option of each vehicle")
    ax2.set_ylabel("mean degree")
    ax2.set_xlabel("mission time (min)")
    fig.tight_layout()
    png = outdir / "seek_sample_options.png"
    fig.savefig(png)
    plt.close(fig)
    return [png]


__all__ = ["mission_metrics", "option_plots", "track"]
