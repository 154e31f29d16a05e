"""World rules applied each tick: blooms detected, samples taken, storms, arrivals.

One step of :func:`apply_world_rules` (after the vehicles have moved), in this order:

1. **detect** — a vehicle inside a live bloom learns all its sample locations (``known``
   and ``own``) and broadcasts the detection (x, y, flag);
2. **sample** — a live, unsampled location with a vehicle that knows it within
   ``sample_radius`` accumulates dwell; at ``sample_time`` s it is sampled (by the
   nearest such vehicle); a vehicle at an already sampled location learns it is ``done``;
3. **storm** — a vehicle in its zone inside the storm's footprint, not just arrived
   (``migrate_cooldown``), perceives a migration signal;
4. **commit** — an agent whose migrate opinion has latched (≥ ``commit_opinion``, or
   ``kemna_commit_opinion`` for the baseline, while migrating) keeps the migrate input
   on until it arrives;
5. **arrive** — a migrating vehicle inside the other zone now belongs to it;
6. **track** — metrics (:func:`.metrics.track`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from console.scenarios.seek_sample.config import MIGRATE
from console.scenarios.seek_sample.metrics import track
from console.scenarios.seek_sample.world import ZONE_NAMES, Bloom

if TYPE_CHECKING:
    from console.runtime import Simulation
    from console.scenarios.seek_sample.scenario import SeekSampleScenario


def bloom_field(blooms: list[Bloom], xy: np.ndarray, t: float, falloff: float) -> np.ndarray:
    """The true field φ at points (M, 2) m: 1 inside a bloom, 0.8 exp(−d / falloff) at
    distance d (m) outside its edge, the largest over the blooms alive at t (s)."""
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    out = np.zeros(len(p))
    for b in blooms:
        r = b.radius_at(t)
        if r <= 0:
            continue
        d = np.hypot(p[:, 0] - b.x, p[:, 1] - b.y)
        out = np.maximum(out, np.where(d <= r, 1.0, 0.8 * np.exp(-(d - r) / falloff)))
    return out


def apply_world_rules(sc: SeekSampleScenario, sim: Simulation, dt: float) -> None:
    """One tick of the world rules (see the module docstring); dt in s."""
    c = sc.config
    t = sim.t
    pos = sim.position
    n = sim.n_agents
    sc.detect_msg[:, 2] = 0.0
    for k, b in enumerate(sc.blooms):
        if not b.alive(t):
            continue
        if not sc.bloom_seen[k]:
            sc.bloom_seen[k] = True
            sc.bloom_occupied[k] = bool(sc.zones[b.zone].contains(pos).any())
        r = b.radius_at(t)
        inside = np.hypot(pos[:, 0] - b.x, pos[:, 1] - b.y) <= r
        if inside.any():
            slots = list(b.slots)
            for i in np.flatnonzero(inside).tolist():
                sc.known[i, slots] = True
                sc.own[i, slots] = True
            sc.detect_msg[inside, :2] = pos[inside]
            sc.detect_msg[inside, 2] = 1.0
            if np.isnan(sc.bloom_detected[k]):
                sc.bloom_detected[k] = t
    take_samples(sc, pos, t, dt)
    storm = sc.active_storm(t)
    if storm is not None:
        cx, cy = storm.centre_at(t)
        hit = np.hypot(pos[:, 0] - cx, pos[:, 1] - cy) <= storm.radius
        for i in np.flatnonzero(hit & ~sc.signal & (sc.zone == storm.zone)).tolist():
            if t - sc.arrived_t[i] >= c.migrate_cooldown:
                raise_signal(sc, sim, int(i), "storm")
    # An agent whose migrate opinion has become decisive treats its own decision as
    # the signal it perceives: it keeps the migrate input until it arrives.
    latch = c.kemna_commit_opinion if c.allocation == "kemna" else c.commit_opinion
    sc.committed |= (sim.option == MIGRATE) & (sim.Z[:, MIGRATE] >= latch)
    for i in range(n):
        dest = 1 - sc.zone[i]
        if sim.option[i] == MIGRATE and sc.zones[dest].contains(pos[i])[0]:
            sc.zone[i] = dest
            sc.signal[i] = False
            sc.committed[i] = False
            sc.arrived_t[i] = t
    track(sc, sim, dt)


def take_samples(sc: SeekSampleScenario, pos: np.ndarray, t: float, dt: float) -> None:
    """Dwell at known live locations, sample them, and see which are already done."""
    c = sc.config
    live = np.flatnonzero(sc.pending(t))
    if live.size:
        sp = sc.sample_xy[live]
        d = np.hypot(pos[:, None, 0] - sp[None, :, 0], pos[:, None, 1] - sp[None, :, 1])
        near = (d <= c.sample_radius) & sc.known[:, live]
        busy = near.any(axis=0)
        sc.dwell[live[busy]] += dt
        finished = busy & (sc.dwell[live] >= c.sample_time)
        for j in np.flatnonzero(finished):
            k = live[j]
            sc.sampled_at[k] = t
            sc.sampled_by[k] = int(np.argmin(np.where(near[:, j], d[:, j], np.inf)))
    # Anyone at a location that is already sampled sees it is done.
    done_slots = np.flatnonzero(~np.isnan(sc.sampled_at) & (sc.slot_t1 >= t))
    if done_slots.size:
        sp = sc.sample_xy[done_slots]
        d = np.hypot(pos[:, None, 0] - sp[None, :, 0], pos[:, None, 1] - sp[None, :, 1])
        at = d <= c.sample_radius
        sc.done[:, done_slots] |= at


def raise_signal(sc: SeekSampleScenario, sim: Simulation, i: int, trigger: str) -> None:
    """Agent i perceives a migration signal (``trigger``: storm or operator); a new
    migration event is opened unless one is under way (see :func:`.metrics.track` for
    how an event ends)."""
    sc.signal[i] = True
    if not sc.migrations or sc.migrations[-1]["outcome"] is not None:
        sc.migrations.append({
            "t_signal": round(sim.t, 3), "trigger": trigger, "agent": sim.names[i],
            "from": ZONE_NAMES[int(sc.zone[i])], "to": ZONE_NAMES[int(1 - sc.zone[i])],
            "_to": int(1 - sc.zone[i]), "t_done": None, "duration_s": None,
            "outcome": None, "t_end": None, "arrived": None,
            "connected_throughout": True, "ticks_disconnected": 0})


__all__ = ["apply_world_rules", "bloom_field", "raise_signal", "take_samples"]
