"""Side-panel content of the console, rendered from snapshot dicts.

Pure functions from plain data to HTML strings or RGB images, plus :class:`History`,
the rolling window the opinion plots draw from. Nothing here touches viser, so all of
it is testable without a browser.
"""

from __future__ import annotations

import html
import math
from collections import deque
from typing import Any

import numpy as np

AGENT_PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
                 "#e377c2", "#7f7f7f", "#bcbd22", "#17becf", "#393b79", "#637939",
                 "#8c6d31", "#843c39", "#7b4173", "#3182bd", "#e6550d", "#31a354",
                 "#756bb1", "#636363", "#9c9ede", "#cedb9c", "#e7cb94", "#ad494a")
"""Candidate line colours of the per-agent plot series (agents are not option-coloured
there: their option changes, their identity does not); :func:`agent_palette` keeps the
ones whose hue is clear of the scenario's option colours."""
HUE_GAP_DEG = 20.0
"""Least hue difference (degrees) between an option colour and a plot line's colour."""


def _hue_sat(color: str) -> tuple[float, float, int]:
    """(hue in degrees, HLS saturation, max − min channel) of a CSS hex colour."""
    import colorsys

    c = color.lstrip("#")
    rgb = tuple(int(c[k:k + 2], 16) for k in (0, 2, 4))
    h, _, s = colorsys.rgb_to_hls(*(v / 255.0 for v in rgb))
    return h * 360.0, s, max(rgb) - min(rgb)


def agent_palette(option_colors: list[str]) -> list[str]:
    """The plot-line colours for a scenario: :data:`AGENT_PALETTE` without any colour
    whose hue is within :data:`HUE_GAP_DEG` of an option colour's (greys stay)."""
    def chromatic(c: str) -> bool:
        _, s, spread = _hue_sat(c)
        return s > 0.25 and spread > 40

    option_hues = [_hue_sat(c)[0] for c in option_colors if chromatic(c)]
    out = []
    for c in AGENT_PALETTE:
        h = _hue_sat(c)[0]
        if not chromatic(c) or all(min(abs(h - o) % 360, 360 - abs(h - o) % 360) >= HUE_GAP_DEG
                                   for o in option_hues):
            out.append(c)
    return out


def esc(v: Any) -> str:
    """HTML-escaped text of a value."""
    return html.escape(str(v))


def fmt(v: Any) -> str:
    """A number as a short readable string; other values as text."""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "—"
        a = abs(v)
        if a < 5e-7:
            return "0"
        if a >= 1e5 or a < 1e-3:
            return f"{v:.3g}"
        return f"{v:.3f}".rstrip("0").rstrip(".") if a < 100 else f"{v:.1f}"
    if v is None:
        return "—"
    if isinstance(v, list | tuple):
        return ", ".join(fmt(x) for x in v)
    return str(v)


def swatch(color: str, *, shape: str = "square") -> str:
    """A small inline colour chip."""
    shape_class = " round" if shape == "round" else ""
    return f'<span class="cbpa-swatch{shape_class}" style="background:{esc(color)}"></span>'


def legend_html(options: list[str], colors: list[str], *,
                markers: list[list[str]] | tuple[tuple[str, str], ...] = ()) -> str:
    """The map legend: option colours, the scenario's map objects (``markers``:
    (label, colour) pairs, e.g. detected and undetected intruders) and the ring marks.
    The ring colours are :mod:`console.server.ui.map`'s."""
    from console.server.ui.fleet_table import STALE_GREY
    from console.server.ui.map import MARK_HELD, MARK_ISOLATED, MARK_LOST, RING_COLOR

    def css(rgb: tuple[int, int, int]) -> str:
        return "#{:02x}{:02x}{:02x}".format(*rgb)

    items = [f"{swatch(c)}{esc(o)}" for o, c in zip(options, colors, strict=False)]
    items.append(f"{swatch('#dcdcdc')}undecided (pale)")
    objects = [f"{swatch(c)}{esc(label)}" for label, c in markers]
    marks = [f"{swatch(STALE_GREY)}stale (link lost)",
             f"{swatch(css(MARK_LOST), shape='round')}no link",
             f"{swatch(css(MARK_HELD), shape='round')}hold",
             f"{swatch(css(MARK_ISOLATED), shape='round')}isolated",
             f"{swatch(css(RING_COLOR), shape='round')}comm range"]
    rows = [items, objects, marks] if objects else [items, marks]
    # Each item (chip and label) is one unbreakable unit: a narrow panel wraps a row
    # between items, never inside a label or between a chip and its label.
    return ('<div class="cbpa" data-testid="legend">' + "".join(
        f'<div{" class=cbpa-soft" if k else ""}>'
        + " &nbsp; ".join(f'<span class="cbpa-nowrap">{item}</span>' for item in r)
        + "</div>" for k, r in enumerate(rows)) + "</div>")


def status_html(snap: dict[str, Any]) -> str:
    """One status line: scenario, seed, sim time, clock state, connectivity."""
    clock = snap.get("clock") or {}
    state = ("finished" if clock.get("finished") else
             "paused" if clock.get("paused") else f"running {fmt(clock.get('warp', 1.0))}×")
    rtf = clock.get("real_time_factor")
    if state.startswith("running") and rtf is not None and rtf < 0.9 * clock.get("warp", 1.0):
        state += f" (achieving {fmt(rtf)}×)"
    err = snap.get("error")
    t = float(snap.get("t", 0.0))
    mins, secs = divmod(t, 60.0)
    line = (f"<b>{esc(snap.get('scenario', ''))}</b> · seed {esc(snap.get('seed', 0))} · "
            f"t = {int(mins):d}:{secs:04.1f} · tick {esc(snap.get('tick', 0))} · "
            f"<b>{esc(state)}</b> · {'connected' if snap.get('connected') else 'graph split'}")
    if err:
        line += f'<div class="cbpa-alert">⚠ {esc(err)}</div>'
    rec_err = snap.get("recording_error")
    if rec_err:
        line += (f'<div class="cbpa-alert" data-testid="recording-error">⚠ recording '
                 f'failed — {esc(rec_err)}</div>')
    return f'<div class="cbpa" data-testid="status">{line}</div>'


def hud_html(hud: dict[str, Any] | None) -> str:
    """The scenario's heads-up values (score, game clock, zone…) as one compact block.

    Scalars show as they are; a dict of scalars (``{"blue": 2, "red": 1}``) shows as
    ``blue 2 · red 1``; lists are joined; nested dicts of opinions are left to the plots.
    """
    if not hud:
        return ""
    items = []
    for key, value in hud.items():
        if isinstance(value, dict):
            if not all(isinstance(v, int | float | str | bool) for v in value.values()):
                continue
            if any(isinstance(v, float) for v in value.values()) and len(value) > 3:
                continue  # per-vehicle numbers are in the plots and the inspector
            text = " · ".join(f"{esc(k)} <b>{esc(fmt(v))}</b>" for k, v in value.items())
        elif isinstance(value, list | tuple):
            text = esc(", ".join(str(v) for v in value)) if value else "–"
        else:
            text = f"<b>{esc(fmt(value))}</b>"
        items.append(f'<span class="cbpa-nowrap">{esc(key.replace("_", " "))}: '
                     f"{text}</span>")
    return ('<div class="cbpa cbpa-hud" data-testid="hud">'
            + " &nbsp; ".join(items) + "</div>")


def fleet_count_html(census: dict[str, int], options: list[str], colors: list[str]) -> str:
    """The operator's fleet count (a snapshot's ``census``): agents per option (and
    undecided, stale) as a stacked bar with numbers. Not the paper's per-agent census,
    which the inspector shows for the selected boat."""
    total = max(1, sum(int(v) for v in census.values()))
    parts, labels = [], []
    for o, c in [*zip(options, colors, strict=False), ("undecided", "#c8c8c8")]:
        k = int(census.get(o, 0))
        if k:
            parts.append(f'<div style="flex:{k};background:{esc(c)}"></div>')
        labels.append(f"{swatch(c)}{esc(o)} <b>{k}</b>")
    stale = int(census.get("stale", 0))
    if stale:  # link lost: their opinions are unknown, so they count for nothing
        labels.append(f'{swatch("#9e9e9e")}<span data-testid="stale">stale (link lost) '
                      f"<b>{stale}</b></span>")
    bar = '<div class="cbpa-bar">' + "".join(parts) + "</div>"
    counted = f", {total - stale} counted" if stale else ""
    return (f'<div class="cbpa" data-testid="census"><b>Fleet count</b> ({total} agents'
            f"{counted})" + bar + " &nbsp; ".join(labels) + "</div>")


def _table(headers: list[str], rows: list[list[Any]], *, max_rows: int = 30) -> str:
    th = "".join(f'<th>{esc(h)}</th>'
                 for h in headers)
    body = []
    for r in rows[-max_rows:]:
        tds = "".join(f'<td>{esc(fmt(v))}</td>' for v in r)
        body.append(f"<tr>{tds}</tr>")
    more = (f'<div class="cbpa-dim">… {len(rows) - max_rows} earlier rows</div>'
            if len(rows) > max_rows else "")
    return ('<table class="cbpa-table">'
            f"<thead><tr>{th}</tr></thead><tbody>{''.join(body)}</tbody></table>{more}")


def metrics_html(metrics: dict[str, Any]) -> str:
    """Any scenario's metrics: scalars as numbers, dict-of-dicts and lists as tables.

    A dict of scalars keyed by vehicle is a two-column table; a dict of dicts is a table
    with the inner keys as columns; a list of dicts (e.g. HVU ``intrusions``) is a table
    with one row per entry, nested dicts flattened as ``key: value`` text.
    """
    if not metrics:
        return '<div class="cbpa cbpa-dim">No metrics for this scenario yet.</div>'
    scalars, blocks = [], []
    metrics = _merge_per_vehicle(metrics)
    for key, val in metrics.items():
        title = esc(key.replace("_", " "))
        if isinstance(val, dict) and val and all(isinstance(v, dict) for v in val.values()):
            cols = sorted({c for v in val.values() for c in v})
            rows = [[k, *[v.get(c) for c in cols]] for k, v in val.items()]
            blocks.append(f"<div><b>{title}</b>{_table(['', *cols], rows)}</div>")
        elif isinstance(val, dict) and val:
            rows = [[k, _cell(v)] for k, v in val.items()]
            blocks.append(f"<div><b>{title}</b>{_table(['', 'value'], rows)}</div>")
        elif isinstance(val, list) and val and all(isinstance(v, dict) for v in val):
            cols = list(dict.fromkeys(c for v in val for c in v))
            rows = [[_cell(v.get(c)) for c in cols] for v in val]
            blocks.append(f"<div><b>{title}</b> ({len(val)}){_table(cols, rows)}</div>")
        elif isinstance(val, list) and not val:
            scalars.append((title, "none"))
        elif isinstance(val, list):
            # A time series (e.g. HVU battery variance samples): its latest value only.
            last = val[-1]
            scalars.append((title, f"{fmt(last)}  (latest of {len(val)})"))
        else:
            scalars.append((title, fmt(val)))
    head = ""
    if scalars:
        head = "".join(f'<div><span class="cbpa-dim">{t}</span> <b>{esc(v)}</b></div>'
                       for t, v in scalars)
    return ('<div class="cbpa cbpa-stack" '
            f'data-testid="metrics">{head}{"".join(blocks)}</div>')


def _merge_per_vehicle(metrics: dict[str, Any]) -> dict[str, Any]:
    """Dicts of scalars over the same keys (per-vehicle metrics) become one table."""
    groups: dict[tuple[str, ...], list[str]] = {}
    for key, val in metrics.items():
        if (isinstance(val, dict) and len(val) > 1 and
                all(isinstance(v, int | float | None) for v in val.values())):
            groups.setdefault(tuple(val), []).append(key)
    out: dict[str, Any] = {}
    for key, val in metrics.items():
        group = groups.get(tuple(val)) if isinstance(val, dict) else None
        if group and len(group) > 1:
            if key == group[0]:
                out["per vehicle"] = {row: {g.replace("_", " "): metrics[g][row] for g in group}
                                      for row in val}
            continue
        out[key] = val
    return out


def _cell(v: Any) -> Any:
    if isinstance(v, dict):
        return ", ".join(f"{k}: {fmt(x)}" for k, x in v.items())
    return v


def events_html(events: list[dict[str, Any]], *, limit: int = 18) -> str:
    """The operator event feed, newest first."""
    if not events:
        return '<div class="cbpa cbpa-dim">No operator actions yet.</div>'
    rows = []
    for e in reversed(events[-limit:]):
        cmd = dict(e.get("command") or {})
        kind = cmd.pop("kind", "?")
        args = ", ".join(f"{k}={fmt(v)}" for k, v in cmd.items() if v is not None)
        rows.append(f'<div><span class="cbpa-dim cbpa-num">'
                    f't={float(e.get("t", 0.0)):7.1f} s</span> <b>{esc(kind)}</b> '
                    f'<span class="cbpa-soft">{esc(args)}</span></div>')
    return '<div class="cbpa" data-testid="events">' + "".join(rows) + "</div>"


def vehicle_html(v: dict[str, Any], options: list[str], colors: list[str],
                 neighbors: list[str], weights: dict[str, float] | None) -> str:
    """The inspector's text: opinions, inputs and the boat's own census per option,
    attention, behaviors, helm, battery.

    The census columns are the paper's (§IV), from this boat's inbox: Σz, the weighted
    count Σ_k a_ik z_kj of the opinions it heard, and "heard", how many of its reports
    hold each option. A recording made before they were recorded shows "not recorded".
    """
    opt = int(v.get("option_index", 0))
    color = colors[opt % len(colors)] if colors else "#888"
    zs = v.get("z") or []
    bs = v.get("b") or []
    cs, ks = v.get("census"), v.get("census_count")

    def cell(xs: list[Any] | None, j: int, css: str = "") -> str:
        cls = f' class="{css}"' if css else ""
        return f'<td{cls}>{fmt(xs[j] if xs is not None and j < len(xs) else None)}</td>'

    rows = "".join(
        f'<tr data-testid="inspector-option"><td>{swatch(colors[j % len(colors)])}'
        f'{esc(o)}</td>{cell(zs, j)}{cell(bs, j)}'
        f'{cell(cs, j, "cbpa-census")}{cell(ks, j)}</tr>'
        for j, o in enumerate(options))
    census_note = (
        '<div class="cbpa-dim" data-testid="inspector-census">census: what '
        f"{esc(v.get('name', ''))} counts of the {fmt(v.get('degree', 0))} reports in its "
        "inbox — Σz, their opinions summed; boats, how many hold each option</div>"
        if cs is not None else
        '<div class="cbpa-dim" data-testid="inspector-census">census: not recorded in '
        "this file</div>")
    beh = weights if weights is not None else {b: None for b in v.get("active_behaviors", [])}
    beh_txt = ", ".join(f"{esc(k)} (w {fmt(w)})" if w is not None else esc(k)
                        for k, w in beh.items() if w is None or w > 0) or "none"
    link = ("radio cut" if v.get("radio_cut") else "link up" if v.get("link_up", True)
            else "link lost")
    return (
        '<div class="cbpa" data-testid="inspector">'
        f'<div class="cbpa-title">{swatch(color)}<b>{esc(v["name"])}</b> · '
        f'{esc(v.get("option", ""))}{" (undecided)" if v.get("undecided") else ""}</div>'
        '<table class="cbpa-options cbpa-num"><thead>'
        '<tr><th></th><th colspan="2">own</th><th colspan="2" class="cbpa-census">'
        "census (heard)</th></tr>"
        '<tr><th>option</th><th>z</th><th>b</th><th class="cbpa-census" title="Σ_k a_ik '
        'z_kj over the reports this boat holds">Σz</th><th title="reports held that '
        'hold this option">boats</th></tr>'
        f"</thead><tbody>{rows}</tbody></table>{census_note}"
        f'<div>attention u = <b>{fmt(v.get("u"))}</b></div>'
        f"<div>behaviors: {beh_txt}</div>"
        f'<div>heading {fmt(v.get("heading"))}° → desired {fmt(v.get("desired_heading"))}°; '
        f'speed {fmt(v.get("speed"))} → {fmt(v.get("desired_speed"))} m/s</div>'
        f'<div>battery {fmt(100 * float(v.get("battery", 0.0)))} % · {esc(link)}'
        f'{" · HOLD" if v.get("held") else ""}</div>'
        f'<div>neighbours ({len(neighbors)}): {esc(", ".join(neighbors) or "none")}</div>'
        "</div>")


class History:
    """A rolling window of opinions and attention for the live plots.

    Samples are taken every ``period`` sim seconds, so ``points × period`` seconds of
    history are kept (120 s at the defaults: 60 samples 2 s apart; the attention's time
    constant is 10 s) with at most ``points`` values per series, which keeps each plot
    update small on the wire (uPlot in viser takes whole series, never increments).
    :attr:`version` changes whenever the window does (a browser's plots are resent only
    then).
    """

    def __init__(self, *, period: float = 2.0, points: int = 60) -> None:
        self.period = float(period)
        self.points = int(points)
        self.t: deque[float] = deque(maxlen=points)
        self.z: deque[np.ndarray] = deque(maxlen=points)
        self.u: deque[np.ndarray] = deque(maxlen=points)
        self.version = 0
        self._last = -math.inf

    def clear(self) -> None:
        self.t.clear()
        self.z.clear()
        self.u.clear()
        self._last = -math.inf
        self.version += 1

    def add(self, snap: dict[str, Any]) -> bool:
        """Sample the snapshot if ``period`` has passed; True if a sample was added."""
        t = float(snap["t"])
        if t < self._last:
            self.clear()
        if t - self._last < self.period and self.t:
            return False
        fleet = snap["fleet"]
        z = np.array([v["z"] for v in fleet], dtype=float)
        u = np.array([v["u"] for v in fleet], dtype=float)
        if self.z and self.z[-1].shape != z.shape:
            self.clear()
        self._append(t, z, u)
        return True

    def seed(self, t: np.ndarray, z: np.ndarray, u: np.ndarray) -> None:
        """Replace the window with recorded samples: t (K,), z (K, N, N_o), u (K, N)."""
        self.clear()
        for k in range(len(t)):
            self._append(float(t[k]), np.asarray(z[k], dtype=float),
                         np.asarray(u[k], dtype=float))

    def _append(self, t: float, z: np.ndarray, u: np.ndarray) -> None:
        self._last = t
        self.t.append(t)
        self.z.append(z)
        self.u.append(u)
        self.version += 1

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t (K,), Z (K, N, N_o), u (K, N))."""
        if not self.t:
            return np.zeros(0), np.zeros((0, 0, 0)), np.zeros((0, 0))
        return np.array(self.t), np.stack(self.z), np.stack(self.u)


def plotted_agents(n: int, selected: int | None, limit: int = 12) -> list[int]:
    """Which agents get a plot series: all up to ``limit``, always the selected one."""
    if n <= limit:
        return list(range(n))
    chosen = list(range(limit - (1 if selected is not None else 0)))
    if selected is not None and selected not in chosen:
        chosen.append(selected)
    return chosen


def _colormap(values: np.ndarray) -> np.ndarray:
    """Viridis for values in [0, 1] → uint8 RGB."""
    from matplotlib import colormaps

    return (colormaps["viridis"](np.clip(values, 0.0, 1.0))[..., :3] * 255).astype(np.uint8)


def utility_image(combined: np.ndarray, speeds: np.ndarray, *, decision: tuple[float, float],
                  actual: tuple[float, float], size: int = 220) -> np.ndarray:
    """The combined IvP utility over course × speed as a polar heat map (RGB uint8).

    Angle is the course (north up, clockwise, as on the map), radius the speed (centre
    0, rim the domain's top speed). A white dot marks the helm's decision, a black ring
    the vehicle's actual heading and speed.

    Args:
        combined: (C, S) utility over courses 0..360 (C points) and ``speeds``.
        speeds: (S,) speed values of the domain (m/s), ascending.
        decision: (course deg, speed m/s) chosen.
        actual: (heading deg, speed m/s) now.
    """
    C, S = combined.shape
    vmax = float(speeds[-1]) if len(speeds) and speeds[-1] > 0 else 1.0
    lo, hi = float(np.min(combined)), float(np.max(combined))
    norm = (combined - lo) / (hi - lo) if hi > lo else np.zeros_like(combined)
    c = (size - 1) / 2
    yy, xx = np.mgrid[0:size, 0:size]
    dx, dy = xx - c, c - yy
    r = np.hypot(dx, dy) / c
    course = np.degrees(np.arctan2(dx, dy)) % 360.0
    ci = np.clip(np.round(course / 360.0 * C).astype(int) % C, 0, C - 1)
    si = np.clip(np.round(r * (S - 1)).astype(int), 0, S - 1)
    img = _colormap(norm[ci, si])
    img[r > 1.0] = (245, 245, 245)
    # Rings every 1 m/s and the north tick, faint, for reading speeds off the plot.
    for k in range(1, int(vmax) + 1):
        ring = np.abs(r * vmax - k) < 0.012 * vmax
        img[ring & (r <= 1.0)] = (img[ring & (r <= 1.0)] * 0.6 + 255 * 0.4).astype(np.uint8)

    def dot(course_deg: float, speed: float, color: tuple[int, int, int], rad: float,
            ring: bool) -> None:
        rr = min(max(speed / vmax, 0.0), 1.0) * c
        px = c + rr * math.sin(math.radians(course_deg))
        py = c - rr * math.cos(math.radians(course_deg))
        d = np.hypot(xx - px, yy - py)
        mask = (np.abs(d - rad) < 1.2) if ring else (d <= rad)
        img[mask] = color

    dot(*actual, (0, 0, 0), 6.0, True)
    dot(*decision, (255, 255, 255), 4.0, False)
    dot(*decision, (0, 0, 0), 4.5, True)
    return img


BIFURCATION_PAD_PX = 6
"""Inset (px) of the data area of :func:`bifurcation_image` on every side."""


def bifurcation_ranges(result: dict[str, Any], point: tuple[float, float] | None
                       ) -> tuple[float, float, float, float]:
    """(u_lo, u_hi, a_lo, a_hi): the axes of :func:`bifurcation_image`."""
    us = [x for br in result.get("branches", []) for x in br["u"]]
    amps = [abs(a) for br in result.get("branches", []) for a in br["amplitude"]]
    u_hi = max([*us, (result.get("u_star") or 1.0) * 2.0, point[0] if point else 0.0])
    a_hi = max([*amps, abs(point[1]) if point else 0.0, 1e-6]) * 1.1
    return 0.0, float(u_hi) * 1.02, -float(a_hi), float(a_hi)


def bifurcation_image(result: dict[str, Any], point: tuple[float, float] | None, *,
                      width: int = 360, height: int = 220) -> np.ndarray:
    """The z-vs-u diagram as an RGB image: stable solid, unstable dashed, u*, the fleet.

    Drawn with numpy (a few ms; a matplotlib figure costs ~200 ms each time, too much
    for a live panel); the axis ranges go in the caption
    (:func:`bifurcation_ranges`). Axes: attention u (x, from 0) and the amplitude
    ⟨z, φ⟩ along the critical direction (y, symmetric about 0).
    """
    img = np.full((height, width, 3), 255, dtype=np.uint8)
    u_lo, u_hi, a_lo, a_hi = bifurcation_ranges(result, point)
    pad = BIFURCATION_PAD_PX

    def to_px(u: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = pad + (np.asarray(u) - u_lo) / (u_hi - u_lo) * (width - 2 * pad)
        y = pad + (a_hi - np.asarray(a)) / (a_hi - a_lo) * (height - 2 * pad)
        return x, y

    def plot(x: np.ndarray, y: np.ndarray, color: tuple[int, int, int], *, dashed: bool,
             thick: int) -> None:
        ok = np.isfinite(x[:-1]) & np.isfinite(x[1:]) & np.isfinite(y[:-1]) & np.isfinite(y[1:])
        if not ok.any():
            return
        x0, x1, y0, y1 = x[:-1][ok], x[1:][ok], y[:-1][ok], y[1:][ok]
        n = int(np.max(np.maximum(np.abs(x1 - x0), np.abs(y1 - y0)))) + 2
        t = np.linspace(0.0, 1.0, n)[None, :]
        xs = (x0[:, None] + t * (x1 - x0)[:, None]).ravel()
        ys = (y0[:, None] + t * (y1 - y0)[:, None]).ravel()
        if dashed:  # a screen-space dash pattern, 5 px on, 5 px off
            keep = (np.floor((xs + ys) / 5.0) % 2) == 0
            xs, ys = xs[keep], ys[keep]
        xi0, yi0 = np.round(xs).astype(int), np.round(ys).astype(int)
        for dx in range(-(thick // 2), thick - thick // 2):
            for dy in range(-(thick // 2), thick - thick // 2):
                img[np.clip(yi0 + dy, 0, height - 1), np.clip(xi0 + dx, 0, width - 1)] = color

    # Grid: the zero line and quarter lines, faint.
    for f in (0.25, 0.5, 0.75):
        img[pad + int(f * (height - 2 * pad)), pad:width - pad] = (225, 225, 225)
        img[pad:height - pad, pad + int(f * (width - 2 * pad))] = (235, 235, 235)
    img[pad:height - pad, pad] = (120, 120, 120)
    img[height - pad, pad:width - pad] = (120, 120, 120)
    us = result.get("u_star")
    if us is not None:
        x, _ = to_px(np.array([us]), np.array([0.0]))
        xi = int(np.clip(round(float(x[0])), 0, width - 1))
        img[pad:height - pad:3, xi] = (60, 60, 60)  # u*, dotted (no option's hue)
    for br in result.get("branches", []):
        u = np.asarray(br["u"], dtype=float)
        a = np.asarray(br["amplitude"], dtype=float)
        st = np.asarray(br["stable"], dtype=bool)
        if u.size < 2:
            continue
        color = (90, 90, 90) if br["label"] == "neutral" else (31, 95, 168)
        x, y = to_px(u, a)
        plot(np.where(st, x, np.nan), np.where(st, y, np.nan), color, dashed=False, thick=3)
        plot(np.where(~st, x, np.nan), np.where(~st, y, np.nan), color, dashed=True, thick=1)
    if point is not None:
        x, y = to_px(np.array([point[0]]), np.array([point[1]]))
        cx, cy = round(float(x[0])), round(float(y[0]))
        yy, xx = np.mgrid[-7:8, -7:8]
        d = np.hypot(xx, yy)
        for r, color in ((6.5, (0, 0, 0)), (5.0, (255, 127, 14))):
            m = (d <= r) & (cy + yy >= 0) & (cy + yy < height) & (cx + xx >= 0) & (
                cx + xx < width)
            img[(cy + yy)[m], (cx + xx)[m]] = color
    return img

