"""The Fleet panel: every vehicle in one table, the ones that need attention first.

viser 1.1 has no clickable HTML, so the panel is two parts: an HTML table (name, option
and strength, battery, speed, link state and age, mode) and, under it, one button group
per table row on the page — the vehicle's name with **Select** and **HOLD** (or
**Release** when held). Rows are sorted by :func:`attention` (link lost, autopilot
override, battery low, HOLD or radio cut, undecided, then by name), so for a fleet of
100 the first page is what needs the operator; a page slider appears when the fleet is
larger than a page.

:func:`fleet_rows` and :func:`fleet_html` are pure functions of a snapshot dict.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import viser

from console.commands import Command, Hold
from console.server.alerts import is_stale, link_text, mode_text
from console.server.ui.panels import esc, swatch

PAGE_SIZE = 10
"""Vehicles per page of the table (7 boats fit on one; 100 make ten pages)."""
REFRESH_S = 2.0
"""The table's numbers (battery, speed, strength) are resent at most this often (s); a
change of order, link, mode or HOLD goes out at once. Each resend is ~1.5 KB per client."""
STALE_GREY = "#9e9e9e"
"""A stale vehicle's colour (as the map draws it)."""

Select = Callable[[int | None, Any], None]
Submit = Callable[[Command, Any], Any]


def attention(row: dict[str, Any], battery_low: float = 0.2) -> tuple[int, str]:
    """Sort key: 0 link lost, 1 autopilot override, 2 battery below ``battery_low``
    (fraction), 3 HOLD or radio cut, 4 undecided, 5 the rest; then the name."""
    if is_stale(row):
        rank = 0
    elif row.get("override"):
        rank = 1
    elif float(row.get("battery", 1.0)) < battery_low:
        rank = 2
    elif row.get("held") or row.get("autopilot_mode") == "HOLD" or row.get("radio_cut"):
        rank = 3
    elif row.get("undecided"):
        rank = 4
    else:
        rank = 5
    return rank, str(row.get("name", ""))


def fleet_rows(snap: dict[str, Any], *, battery_low: float = 0.2) -> list[dict[str, Any]]:
    """The fleet's rows, most attention-worthy first."""
    return sorted(snap.get("fleet") or [], key=lambda r: attention(r, battery_low))


def fleet_html(rows: list[dict[str, Any]], options: list[str], colors: list[str], *,
               first: int, total: int, selected: int | None,
               battery_low: float = 0.2) -> str:
    """The table of ``rows`` (one page), rows ``first``+1… of ``total``."""
    head = ("<tr><th>vehicle</th><th>option (z)</th><th>batt</th><th>m/s</th>"
            "<th>link</th><th>mode</th></tr>")
    body = []
    for r in rows:
        j = int(r.get("option_index", 0))
        stale = is_stale(r)
        color = STALE_GREY if stale else (colors[j % len(colors)] if colors else "#888888")
        z = r.get("z") or [0.0]
        strength = max(float(v) for v in z) if z else 0.0
        opt = esc(r.get("option", options[j] if j < len(options) else "?"))
        if r.get("undecided"):
            opt = f"<i>{opt}?</i>"
        batt = 100.0 * float(r.get("battery", 0.0))
        batt_s = f"{batt:.0f}%" if math.isfinite(batt) else "—"
        if batt < 100.0 * battery_low:
            batt_s = f'<b class="cbpa-alert">{batt_s}</b>'
        link = esc(link_text(r))
        if stale or r.get("radio_cut"):
            link = f'<b class="cbpa-alert">{link}</b>'
        mode = esc(mode_text(r))
        if r.get("held") or r.get("override") or r.get("autopilot_mode") == "HOLD":
            mode = f"<b>{mode}</b>"
        cls = ' class="cbpa-stale"' if stale else (
            ' class="cbpa-selected"' if r.get("index") == selected else "")
        body.append(
            f'<tr{cls} data-vehicle="{esc(r.get("name"))}">'
            f'<td>{swatch(color)}{esc(r.get("name"))}</td>'
            f"<td>{opt} {strength:.2f}</td><td>{batt_s}</td>"
            f'<td>{float(r.get("speed", 0.0)):.1f}</td><td>{link}</td><td>{mode}</td></tr>')
    span = (f"{first + 1}–{first + len(rows)} of {total}, attention first"
            if total > len(rows) else f"{total} vehicles, attention first")
    return (f'<div class="cbpa" data-testid="fleet"><div class="cbpa-dim">{span}</div>'
            f'<table class="cbpa-table cbpa-fleet"><thead>{head}</thead>'
            f"<tbody>{''.join(body)}</tbody></table></div>")


class FleetTable:
    """The Fleet tab's content: the table, a page slider and per-row Select / HOLD.

    Build it inside the tab.

    Args:
        server: the viser server.
        select: selects a vehicle by fleet index for the browser that clicked
            (``(index, client)``, as a map click does: each browser has its own).
        submit: sends a command for a browser (``(command, client)``).
        page_size: rows per page.
        battery_low: battery fraction below which a row is flagged.
        refresh_s: least wall time between resends of unchanged rows' numbers (s).
        clock: monotonic time source (s).
    """

    def __init__(self, server: viser.ViserServer, select: Select, submit: Submit, *,
                 page_size: int = PAGE_SIZE, battery_low: float = 0.2,
                 refresh_s: float = REFRESH_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if page_size < 1:
            raise ValueError(f"page_size must be ≥ 1, got {page_size}")
        gui = server.gui
        self.select, self.submit = select, submit
        self.page_size, self.battery_low = int(page_size), float(battery_low)
        self.html = gui.add_html(fleet_html([], [], [], first=0, total=0, selected=None),
                                 order=0)
        self.page = gui.add_slider("Page", 1, 2, 1, 1, order=1, visible=False)
        self._slots: list[Any] = []
        self._shown: list[int] = []  # fleet index of each slot's vehicle
        self._html = ""
        self._key: Any = None
        self._sent_at = -math.inf
        self.refresh_s, self.clock = float(refresh_s), clock
        with gui.add_folder("Vehicles on this page", order=2, expand_by_default=True):
            for k in range(self.page_size):
                g = gui.add_button_group(f"row {k + 1}", ("Select", "HOLD"), visible=False)
                g.on_click(self._on_click(k))
                self._slots.append(g)

    def _on_click(self, k: int) -> Callable[[Any], None]:
        def cb(event: Any) -> None:
            if event.client is None or k >= len(self._shown):
                return
            i = self._shown[k]
            value = event.target.value
            if value == "Select":
                self.select(i, event.client)
            else:
                self.submit(Hold(agent=i, on=value == "HOLD"), event.client)
        return cb

    @property
    def shown(self) -> list[int]:
        """Fleet indices on the current page, in table order."""
        return list(self._shown)

    def update(self, snap: dict[str, Any], selected: int | None) -> None:
        """Redraw from a snapshot (only what changed goes to the browsers)."""
        rows = fleet_rows(snap, battery_low=self.battery_low)
        pages = max(1, math.ceil(len(rows) / self.page_size))
        if pages > 1:
            if self.page.max != pages:
                self.page.max = pages
            self.page.visible = True
        elif self.page.visible:
            self.page.visible = False
        page = min(max(int(self.page.value), 1), pages)
        first = (page - 1) * self.page_size
        on_page = rows[first:first + self.page_size]
        key = (page, selected, tuple((r["index"], attention(r, self.battery_low)[0],
                                      link_text(r), mode_text(r)) for r in on_page))
        now = self.clock()
        if key != self._key or now - self._sent_at >= self.refresh_s:
            html = fleet_html(on_page, list(snap.get("options") or []),
                              list(snap.get("option_colors") or []), first=first,
                              total=len(rows), selected=selected,
                              battery_low=self.battery_low)
            self._key, self._sent_at = key, now
            if html != self._html:
                self._html = html
                self.html.content = html
        self._shown = [int(r["index"]) for r in on_page]
        for k, g in enumerate(self._slots):
            if k >= len(on_page):
                if g.visible:
                    g.visible = False
                continue
            r = on_page[k]
            label = str(r["name"]) + (" ⚠" if attention(r, self.battery_low)[0] < 5 else "")
            options = ("Select", "Release" if r.get("held") else "HOLD")
            if g.label != label:
                g.label = label
            if tuple(g.options) != options:
                g.options = options
            if not g.visible:
                g.visible = True


__all__ = ["PAGE_SIZE", "STALE_GREY", "FleetTable", "attention", "fleet_html", "fleet_rows"]
