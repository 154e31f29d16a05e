"""Controls of the console: NOD, comms and scenario tuning, opinion plots, helm inspection.

Builders and helpers for :class:`console.server.ui.ConsoleUI`; they create viser GUI
elements but hold no state and submit nothing themselves.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import viser
from viser import uplot

from console.commands import SEED_MAX, CommandError
from console.scenarios.config import NOD_RANGES, FieldInfo
from console.server.ui import panels
from console.server.ui.geo import nice_at_least


def _nod_control(key: str) -> tuple[str, str, float, float, float]:
    r = NOD_RANGES[key]
    if r.slider is None:
        raise ValueError(f"NOD parameter {key} has no slider span")
    lo, hi, step = r.slider
    return key, r.label, lo, hi, step


# Fleet-wide NOD controls, in the panel's order: key, label, min, max, step (label and
# span from the one table of NOD ranges).
NOD_CONTROLS: tuple[tuple[str, str, float, float, float], ...] = tuple(
    _nod_control(key)
    for key in ("d", "u", "u_min", "u_max", "u_th", "tau_u", "alpha", "beta", "gamma", "delta"))
COMMS_CONTROLS: tuple[tuple[str, str, float, float, float], ...] = (
    ("comm_range", "comm range (m)", 0.0, 1000.0, 1.0),
    ("drop_probability", "drop probability", 0.0, 1.0, 0.01),
)
# uPlot scales: x is sim seconds (not a date); soft y limits keep a flat series (an
# unavailable option's zeros) from being drawn on uPlot's default 0..100 axis.
SCALES_Z: dict[str, uplot.Scale] = {"x": {"time": False},
             "y": {"range": {"min": {"soft": -1.0, "mode": 1}, "max": {"soft": 1.0, "mode": 1}}}}
SCALES_U: dict[str, uplot.Scale] = {"x": {"time": False},
             "y": {"range": {"min": {"soft": 0.0, "mode": 1}, "max": {"soft": 1.0, "mode": 1}}}}
FLEET = "whole fleet"
NONE = "(none)"


def seed_value(v: Any) -> int:
    """The seed typed in the Seed box as an int in 0..SEED_MAX; CommandError otherwise
    (a float is accepted only when it is a whole number, e.g. 7.0)."""
    if isinstance(v, float) and math.isfinite(v) and v.is_integer():
        v = int(v)
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= SEED_MAX:
        raise CommandError(f"seed: must be an integer in 0..{SEED_MAX} (2^63 − 1), "
                           f"got {v!r:.40}")
    return v


def caster(type_name: str) -> Callable[[Any], Any]:
    """How to turn a control's value into a Config field's type."""
    if type_name == "int":
        return int
    if type_name == "float":
        return float
    return lambda v: v


def scenario_control(gui: viser.GuiApi, f: FieldInfo) -> Any:
    """A control generated from one Config field (a ``describe(Config)`` entry).

    Slider for a bounded number, number box otherwise, checkbox for a bool, dropdown for
    choices; None for fields that are not tunable or are structured (tuples: TOML or the
    API only).
    """
    if not f.tunable:
        return None
    label = f"{f.name} ({f.unit})" if f.unit else f.name
    hint = f.help or None
    if f.choices:
        return gui.add_dropdown(label, tuple(str(c) for c in f.choices),
                                initial_value=str(f.default), hint=hint)
    if f.type == "bool":
        return gui.add_checkbox(label, bool(f.default), hint=hint)
    if f.type in ("float", "int") and f.min is not None and f.max is not None:
        lo, hi = float(f.min), float(f.max)
        step = 1.0 if f.type == "int" else nice_step((hi - lo) / 200)
        return gui.add_slider(label, lo, hi, step, float(f.default), hint=hint)
    if f.type in ("float", "int"):
        return gui.add_number(label, f.default, hint=hint)
    return None


def opinion_plots(gui: viser.GuiApi, snap: dict[str, Any], selected: int | None
                  ) -> tuple[list[Any], list[int], list[int]]:
    """The z_ij(t) plots (one per option; one for two options) and the u_i(t) plot.

    Returns:
        (plot handles, the agents plotted, the options plotted); the u plot is last.
    """
    options = list(snap.get("options") or [])
    agents = panels.plotted_agents(len(snap["fleet"]), selected)
    shown = [0] if len(options) == 2 else list(range(min(len(options), 4)))
    x = np.zeros(1)
    palette = panels.agent_palette(list(snap.get("option_colors") or []))

    def agent_series() -> list[uplot.Series]:
        return [{"label": snap["fleet"][i]["name"], "stroke": palette[i % len(palette)],
                 "width": 1.5, "points": {"show": False}} for i in agents]

    plots = []
    for k, j in enumerate(shown):
        title = (f"opinion z_i,{options[j]} (z_i,{options[1]} = −z_i,{options[0]})"
                 if len(options) == 2 else f"opinion z_i,{options[j]}")
        plots.append(gui.add_uplot(
            tuple([x] + [np.zeros(1)] * len(agents)),
            tuple([{"label": "t (s)"}, *agent_series()]), title=title, scales=SCALES_Z,
            aspect=2.6, padding=(14, 16, 0, 0), order=1 + k))
    ustar: uplot.Series = {"label": "u*", "stroke": "#222222", "width": 1.0, "dash": (6, 4),
             "points": {"show": False}}
    plots.append(gui.add_uplot(
        tuple([x] + [np.zeros(1)] * (len(agents) + 1)),
        tuple([{"label": "t (s)"}, *agent_series(), ustar]),
        title="attention u_i (1/s), u* dashed", scales=SCALES_U, aspect=2.6,
        padding=(14, 16, 0, 0), order=10))
    return plots, agents, shown


def pair_couplings_html(scenario: str, nod: dict[str, Any], fields: list[str]) -> str:
    """The NOD folder's note for a scenario on option-pair matrices: α…δ are not read;
    the matrices in use (C_self, C_nb, rows and columns in option order) and the scenario
    fields (``Scenario inputs``) that set them."""
    def matrix(m: Any) -> str:
        rows = "".join("<tr>" + "".join(f"<td>{panels.fmt(float(x))}</td>" for x in r)
                       + "</tr>" for r in (m or []))
        return f'<table class="cbpa-options cbpa-num">{rows}</table>'
    where = (f"set them under <b>Scenario inputs</b>: {panels.esc(', '.join(fields))}"
             if fields else "they are the recorded run's")
    return ('<div class="cbpa cbpa-small" data-testid="pair-couplings">'
            f"<b>{panels.esc(scenario)}</b> integrates option-pair coupling matrices, so "
            f"α, β, γ, δ are not read; {where}."
            '<div class="cbpa-pair-matrices"><div>C_self (A_ii)'
            f"{matrix(nod.get('self_coupling'))}</div><div>C_nb (A_ik / a_ik)"
            f"{matrix(nod.get('neighbour_coupling'))}</div></div></div>")


def set_slider(s: Any, value: float) -> None:
    """Show ``value`` on a slider, widening its range if the value lies outside."""
    if not math.isfinite(value):
        return
    if value > s.max:
        s.max = value
    if value < s.min:
        s.min = value
    s.value = value


def nice_step(raw: float) -> float:
    """The 1-2-5 step at or above ``raw`` (0.01 for none)."""
    return nice_at_least(raw) if raw > 0 else 0.01


def inspect_agent(sim: Any, i: int) -> dict[str, Any] | None:
    """Helm inspection of agent i, on the clock thread (reads the live helm context)."""
    if sim.helm_ctx is None or not 0 <= i < sim.n_agents:
        return None
    ins = sim.helm.inspect(sim.helm_ctx, i)
    speeds = sim.domain.speed_grid(sim.speed_max[i : i + 1])[0]
    return {"combined": np.asarray(ins.combined), "weights": dict(ins.weights),
            "decision": ins.decision, "speeds": speeds}
