"""Each operator's map readout: scale bar, grid cell, clicked point, and a measuring tool.

One :class:`MapReadout` per browser, in a small floating panel of that browser's own
(``client.gui``) over the bottom-right of the map, drawing in that browser's own scene
(``client.scene``), so one operator's measurement never shows on another's screen.

* **Scale bar**: recomputed from the browser's camera each time it reports a move
  (viser sends the camera on every pan and zoom): metres per pixel at the centre of the
  view (:func:`~console.server.ui.geo.metres_per_pixel`), the longest 1-2-5 length up to
  :data:`BAR_MAX_PX` pixels.
* **Coordinates** of the **last clicked point**, in local metres and latitude/longitude
  from the scenario's geodetic origin. viser 1.1 sends the server clicks and rectangle
  selections only (``ScenePointerEventType = Literal["click", "rect-select"]``), no pointer
  moves, so the readout cannot follow the cursor.
* **Measure** (a checkbox): while on, clicks on the map measure instead of selecting or
  dropping: the first click sets A, the second B and draws the line A–B with its
  distance (m) and bearing (° nautical, A to B); a third click starts again from A.
  Unticking it (or :meth:`MeasureTool.clear`, e.g. bound to Esc) clears it.
"""

from __future__ import annotations

import logging
import math
import threading
from typing import Any

import numpy as np

from console.agents.geodesy import GeoOrigin
from console.server.ui.geo import (
    distance_bearing,
    metres_per_pixel,
    position_text,
    scale_bar,
)

log = logging.getLogger(__name__)

BAR_MAX_PX = 140.0
"""Longest scale bar (CSS px)."""
LINE_COLOR = (20, 20, 20)
"""The measured line: near-black, a hue no option uses."""


class MeasureTool:
    """Two clicks → a line with its distance and bearing, for one browser.

    Args:
        scene: where to draw (a client's own scene, or any object with viser's
            ``add_line_segments`` / ``add_label``).
    """

    def __init__(self, scene: Any) -> None:
        self.scene = scene
        self.points: list[tuple[float, float]] = []
        self._handles: list[Any] = []
        self._lock = threading.Lock()

    @property
    def result(self) -> tuple[float, float] | None:
        """(distance m, bearing °) once two points are set, else None."""
        if len(self.points) < 2:
            return None
        return distance_bearing(self.points[0], self.points[1])

    def click(self, x: float, y: float) -> None:
        """Add a point (m): the first, the second (drawing the line), or a new first."""
        with self._lock:
            if len(self.points) >= 2:
                self.points = []
            self.points.append((float(x), float(y)))
            self._redraw()

    def clear(self) -> None:
        """Forget the points and remove the drawing (the operator's Esc)."""
        with self._lock:
            self.points = []
            self._redraw()

    def text(self) -> str:
        """What the panel shows."""
        res = self.result
        if res is not None:
            d, b = res
            return f"<b>{d:.1f} m</b> · bearing <b>{b:.0f}°</b> (A → B)"
        if self.points:
            return "A set: click the second point"
        return "click two points on the map"

    def _redraw(self) -> None:
        for h in self._handles:
            h.remove()
        self._handles = []
        if not self.points:
            return
        z = 0.6
        pts = np.array([[x, y, z] for x, y in self.points], dtype=np.float32)
        for k, (x, y) in enumerate(self.points):
            self._handles.append(self.scene.add_label(
                f"/measure/{'AB'[k]}", "AB"[k], position=(x, y, z), anchor="bottom-center",
                font_screen_scale=0.8))
        if len(pts) == 2:
            self._handles.append(self.scene.add_line_segments(
                "/measure/line", pts[None], LINE_COLOR, thickness=3.0,
                thickness_units="screen"))
            d, b = distance_bearing(self.points[0], self.points[1])
            mid = pts.mean(axis=0)
            self._handles.append(self.scene.add_label(
                "/measure/text", f"{d:.1f} m · {b:.0f}°", position=tuple(mid),
                anchor="center-center", font_screen_scale=0.8))


class MapReadout:
    """The floating map panel of one browser: scale bar, last click, measuring tool.

    Args:
        client: the viser client (browser) it belongs to.
        origin: the scenario's geodetic origin, for latitude and longitude (None: metres).
        cell_m: the map grid's cell size (m), shown beside the scale bar.
    """

    def __init__(self, client: Any, origin: GeoOrigin | None, cell_m: float) -> None:
        self.client = client
        self.origin = origin
        self.cell_m = float(cell_m)
        self.tool = MeasureTool(client.scene)
        self.bar_html = ""
        self.click_text = "click the map for its coordinates"
        gui = client.gui
        self.panel = gui.add_panel()
        with self.panel.add_tab("Map"):
            self.scale = gui.add_html(self._scale_html(None), order=0)
            self.where = gui.add_html(self._where_html(), order=1)
            self.toggle = gui.add_checkbox("Measure (click two points)", False, order=2)
            self.readout = gui.add_html(self._measure_html(), order=3, visible=False)
        self.panel.float(x=-12, y=-12, width=340, height=178)  # the map's bottom-right
        self.toggle.on_update(self._on_toggle)
        client.camera.on_update(self._on_camera)

    @property
    def measuring(self) -> bool:
        """True while clicks measure (the Measure box is ticked)."""
        return bool(self.toggle.value)

    def remove(self) -> None:
        """Take the panel and the drawing away (the scenario changed)."""
        self.tool.clear()
        self.panel.remove()

    def set_map(self, origin: GeoOrigin | None, cell_m: float) -> None:
        """A new scenario's origin and grid cell."""
        self.origin, self.cell_m = origin, float(cell_m)
        self.tool.clear()
        self.click_text = "click the map for its coordinates"
        self.where.content = self._where_html()

    def on_click(self, x: float, y: float) -> bool:
        """A click on the map at (x, y) m; True if the measuring tool took it (so it
        neither selects a vehicle nor drops an intruder)."""
        self.click_text = position_text(x, y, self.origin)
        self.where.content = self._where_html()
        if not self.measuring:
            return False
        self.tool.click(x, y)
        self.readout.content = self._measure_html()
        return True

    def clear(self) -> None:
        """Clear the measurement (the tool stays on)."""
        self.tool.clear()
        self.readout.content = self._measure_html()

    def _on_toggle(self, _: Any) -> None:
        self.tool.clear()
        self.readout.visible = self.measuring
        self.readout.content = self._measure_html()

    def _on_camera(self, cam: Any) -> None:
        try:
            look = np.asarray(cam.look_at, dtype=float)
            pos = np.asarray(cam.position, dtype=float)
            height = float(np.linalg.norm(pos - look))
            mpp = metres_per_pixel(height, float(cam.fov), float(cam.image_height))
        except (AssertionError, ValueError):
            return  # not reported yet, or a degenerate camera
        html = self._scale_html(mpp)
        if html != self.bar_html:
            self.bar_html = html
            self.scale.content = html

    def _scale_html(self, m_per_px: float | None) -> str:
        if m_per_px is None or not math.isfinite(m_per_px):
            bar = '<span class="cbpa-dim">scale: waiting for the view</span>'
        else:
            sb = scale_bar(m_per_px, BAR_MAX_PX)
            bar = (f'<span class="cbpa-scalebar" data-testid="scale-bar" '
                   f'data-metres="{sb.length_m:g}" style="width:{sb.pixels:.0f}px"></span>'
                   f" <b>{sb.text}</b>")
        return (f'<div class="cbpa cbpa-small">{bar} &nbsp; '
                f'<span class="cbpa-dim">grid {self.cell_m:g} m</span></div>')

    def _where_html(self) -> str:
        return (f'<div class="cbpa cbpa-small" data-testid="map-click">'
                f'<span class="cbpa-dim">clicked:</span> {self.click_text}</div>')

    def _measure_html(self) -> str:
        res = self.tool.result
        data = (f' data-distance="{res[0]:.3f}" data-bearing="{res[1]:.3f}"'
                if res is not None else "")
        return (f'<div class="cbpa cbpa-small" data-testid="measure"{data}>'
                f"{self.tool.text()}</div>")


class MapReadouts:
    """One :class:`MapReadout` per connected browser, made as each one connects.

    Args:
        server: the viser server.
    """

    def __init__(self, server: Any) -> None:
        self.origin: GeoOrigin | None = None
        self.cell_m = 10.0
        self._by_client: dict[int, MapReadout] = {}
        self._lock = threading.Lock()
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)

    def get(self, client: Any) -> MapReadout | None:
        """The readout of ``client`` (None for a programmatic event or an unknown one)."""
        cid = getattr(client, "client_id", None)
        with self._lock:
            return self._by_client.get(cid) if cid is not None else None

    def set_map(self, origin: GeoOrigin | None, cell_m: float) -> None:
        """A new run's origin and grid cell, for every browser."""
        self.origin, self.cell_m = origin, float(cell_m)
        with self._lock:
            readouts = list(self._by_client.values())
        for r in readouts:
            r.set_map(origin, cell_m)

    def on_click(self, client: Any, x: float, y: float) -> bool:
        """A browser's click at (x, y) m; True if its measuring tool took it."""
        r = self.get(client)
        return r.on_click(x, y) if r is not None else False

    def _connect(self, client: Any) -> None:
        try:
            r = MapReadout(client, self.origin, self.cell_m)
        except Exception:
            log.exception("could not build the map readout")
            return
        with self._lock:
            self._by_client[client.client_id] = r

    def _disconnect(self, client: Any) -> None:
        with self._lock:
            self._by_client.pop(client.client_id, None)
