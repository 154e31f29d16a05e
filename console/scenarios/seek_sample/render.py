"""What the console draws for seek and sample: zones, blooms, sample points, the storm,
each sampler's line to its location, the HUD and, on the toggle, belief grids."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from console.scenarios.base import disc
from console.scenarios.seek_sample.config import SAMPLE, SEARCH

if TYPE_CHECKING:
    from console.messages import Line, MapObject, Region, RenderData
    from console.runtime import Simulation
    from console.scenarios.seek_sample.scenario import SeekSampleScenario


def render_scene(sc: SeekSampleScenario, sim: Simulation) -> RenderData:
    """Zones, blooms, sample points, the storm, sampler lines, HUD (+ beliefs).

    Coordinates in m (local frame), headings in degrees nautical; with the ``belief``
    layer shown (``show_layer``), ``belief`` holds every vehicle's E[φ] over the zone most
    of the fleet is in (row-major, ``shape`` = rows × cols, ``resolution`` m).
    """
    t = sim.t
    regions: list[Region] = [
        {"name": f"zone {zn.name}", "points": zn.corners(), "color": "#4d4d4d",
         "fill": False} for zn in sc.zones]
    objects: list[MapObject] = []
    for b in sc.blooms:
        if not b.alive(t):
            continue
        regions.append({"name": b.name, "points": disc(b.x, b.y, b.radius_at(t)),
                        "color": "#ffd92f", "fill": True})
        for k in b.slots:
            taken = bool(np.isfinite(sc.sampled_at[k]))
            objects.append({"name": f"{b.name}/s{k - b.slots[0] + 1}", "kind": "sample",
                            "x": round(float(sc.sample_xy[k, 0]), 2),
                            "y": round(float(sc.sample_xy[k, 1]), 2), "heading": 0.0,
                            "sampled": taken, "known": bool(sc.known[:, k].any()),
                            "color": sc.SAMPLED_COLOR if taken else sc.SAMPLE_POINT_COLOR,
                            "label": ""})  # the bloom's own label names them all
    storm = sc.active_storm(t)
    if storm is not None:
        cx, cy = storm.centre_at(t)
        regions.append({"name": "storm", "points": disc(float(cx), float(cy), storm.radius),
                        "color": "#3f007d", "fill": True})
        objects.append({"name": "storm", "kind": "storm", "x": round(float(cx), 2),
                        "y": round(float(cy), 2), "radius": storm.radius,
                        "heading": round(math.degrees(math.atan2(*storm.velocity)) % 360, 2),
                        "color": "#3f007d"})
    lines: list[Line] = []
    for i, name in enumerate(sim.names):
        k = int(sc.target[i])
        wanted = SEARCH if sc.config.allocation == "kemna" else SAMPLE
        if k >= 0 and sim.option[i] == wanted:
            lines.append({"name": f"{name} sample", "color": "#d62728",
                          "points": [[float(sim.state.x[i]), float(sim.state.y[i])],
                                     sc.sample_xy[k].round(2).tolist()]})
    mig = sc.migrations[-1] if sc.migrations else None
    if mig is None:
        state = "none"
    else:
        route = f"{mig['from']}→{mig['to']}"
        if mig["outcome"] == "arrived":
            state = f"{route} done in {mig['duration_s']:.0f} s"
        elif mig["outcome"] == "incomplete":
            state = f"{route} incomplete ({mig['arrived']}/{sim.n_agents} arrived)"
        else:
            state = f"{route} under way"
    counts = {zn.name: int((sc.zone == z).sum()) for z, zn in enumerate(sc.zones)}
    xmin = min(z.xmin for z in sc.zones) - 30
    xmax = max(z.xmax for z in sc.zones) + 30
    ymin = min(z.ymin for z in sc.zones) - 30
    ymax = max(z.ymax for z in sc.zones) + 30
    out: RenderData = {
        "regions": regions, "objects": objects, "lines": lines,
        "bounds": [xmin, ymin, xmax, ymax],
        "hud": {"zone": counts, "migration": state, "storm": storm is not None,
                "signals": [n for n, s in zip(sim.names, sc.signal, strict=True) if s],
                "allocation": sc.config.allocation},
    }
    if "belief" in sc.layers_shown:
        z = int(np.bincount(sc.zone, minlength=2).argmax())
        zn = sc.zones[z]
        out["belief"] = {
            "zone": zn.name, "origin": [zn.xmin, zn.ymin],
            "resolution": sc.config.grid_resolution, "shape": list(sc.grid_shape),
            "mean": {nm: np.round(sc.belief.mean[i, z], 3).ravel().tolist()
                     for i, nm in enumerate(sim.names)}}
    return out


__all__ = ["render_scene"]
