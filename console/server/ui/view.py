"""Per-operator view state: what one browser selects, follows, shows and plots.

Each connected browser gets one :class:`ClientView`, created when it connects and
dropped when it leaves. It holds that browser's choices (:class:`ViewState`) and the GUI
elements and scene nodes only that browser receives (``client.gui`` / ``client.scene``):
the vehicle picker, the map toggles, the inspector, the opinion plots, the selection and
comm-range rings, the comm links and the trails. One operator's click therefore never
changes another's inspector or plots; only commands (intruders, clock, reset, tuning,
HOLD) change the shared run, and those go through :class:`~console.server.ui.ConsoleUI`.

Bandwidth is by design: trails go out as one small node per trail step (a new step adds
N segments, the oldest step is removed), rings move by their position only, comm links
refresh at :data:`EDGES_HZ`, and the plots are resent only when a new history sample is
due, at most every :data:`PLOT_INTERVAL_S` wall seconds, as float32, and only to a
browser that has them on.

All viser calls on a view come from the console's render thread (connect callbacks only
queue the client); the browser's own widget callbacks only change :class:`ViewState`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from console.server.ui import axes, controls, panels
from console.server.ui.map import (
    MARK_SELECTED,
    RING_COLOR,
    MapLayer,
    TrailStep,
    circle_segments,
    frame_camera,
    move_node,
)

if TYPE_CHECKING:
    from console.server.ui.console import ConsoleUI

log = logging.getLogger(__name__)

EDGES_HZ = 2.0
"""Comm-link redraws per second per browser (the links lag a boat by < 0.5 s)."""
EDGES_BYTES_PER_S = 30_000
"""A dense comm graph is redrawn less often, to stay under this many bytes per second
per browser (100 boats in comm range of each other: ~4,000 links, ~96 KB a redraw)."""
EDGES_DEFAULT_MAX_FLEET = 50
"""Above this many vehicles a browser starts with the comm links hidden (a hairball on
the map and most of the bandwidth); its operator can show them."""
PLOT_INTERVAL_S = 4.0
"""Least wall time (s) between two plot updates to one browser (each resends the whole
120 s window: uPlot in viser takes no increments; about 8 KB for the 7-boat HVU)."""
INSPECT_INTERVAL_S = 1.0
"""Least wall time (s) between two helm inspections for one browser (its text)."""
UTILITY_IMAGE_INTERVAL_S = 5.0
"""Least wall time (s) between two utility images to one browser (a JPEG of ~6 KB)."""
BELIEF_INTERVAL_S = 1.0
"""Least wall time (s) between two redraws of one browser's belief image."""
FOLLOW_TOLERANCE_M = 0.1
"""The camera moves when the followed vehicle is more than this (m) off its centre."""


@dataclasses.dataclass
class ViewState:
    """One browser's choices; none of them changes the shared run."""

    selected: int | None = None
    """The vehicle this browser inspects (fleet index), or None."""
    follow: bool = False
    """Keep the camera centred on the selected vehicle."""
    edges: bool = True
    """Show the comm links."""
    trails: bool = True
    """Show the trails (about 40 s of track)."""
    belief: bool = False
    """Show the selected (or first) vehicle's belief grid (scenarios with one)."""
    plots: bool = True
    """Draw the live opinion and attention plots (off: they send nothing)."""


class ClientView:
    """The view of one browser: its state, its own GUI elements and scene nodes.

    Args:
        ui: the console the browser is connected to (its containers hold this view's
            elements).
        client: the browser.
    """

    def __init__(self, ui: ConsoleUI, client: viser.ClientHandle) -> None:
        self.ui = ui
        self.client = client
        self.state = ViewState()
        self._names: list[str] = []
        self._plots: list[Any] = []
        self._plot_agents: list[int] = []
        self._plot_options: list[int] = []
        self._plot_version = -1
        self._plot_at = -math.inf
        self._inspect_at = -math.inf
        self._image_at = -math.inf
        self._weights: dict[str, float] | None = None
        self._inspect_html = ""
        self._ring: Any = None
        self._ring_r = -1.0
        self._range: Any = None
        self._range_r = -1.0
        self._edges: Any = None
        self._edges_at = -math.inf
        self._trails: dict[int, Any] = {}
        self._belief: Any = None
        self._belief_key: Any = None
        self._belief_at = -math.inf
        self._build()

    # -- GUI ------------------------------------------------------------------------------

    def _build(self) -> None:
        gui, ui = self.client.gui, self.ui
        with ui.tab_vehicle:
            self.vehicle_dd = gui.add_dropdown("Vehicle", (controls.NONE,), order=-1,
                                               hint="the vehicle this browser inspects "
                                                    "(other operators pick their own)")
        self.vehicle_dd.on_update(self._from_browser(self._on_pick))
        with ui.map_folder:
            self.edges_cb = gui.add_checkbox("Show comm links", True)
            self.trails_cb = gui.add_checkbox("Show trails", True)
            self.belief_cb = gui.add_checkbox(
                "Show belief grid", False, visible=False,
                hint="the selected vehicle's belief E[φ] (the first vehicle's when none is "
                     "selected), for scenarios that keep one (seek_sample)")
            self.follow_cb = gui.add_checkbox("Follow selected vehicle (f)", False)
            recentre = gui.add_button("Re-centre map", icon=viser.Icon.FOCUS_CENTERED)
        self.edges_cb.on_update(self._from_browser(lambda h: self._set("edges", h.value)))
        self.trails_cb.on_update(self._from_browser(lambda h: self._set("trails", h.value)))
        self.belief_cb.on_update(self._from_browser(lambda h: self._set("belief", h.value)))
        self.follow_cb.on_update(self._from_browser(lambda h: self.set_follow(h.value)))
        recentre.on_click(self._from_browser(lambda _: self.recentre()))
        with ui.tab_inspect:
            self.inspect_text = gui.add_html(
                '<div class="cbpa-note">Click a vehicle on the map '
                "(or pick one in the Vehicle tab) to inspect it.</div>", order=0)
            self.inspect_image = gui.add_image(np.full((220, 220, 3), 245, np.uint8),
                                               label="combined IvP utility: course (angle, "
                                                     "north up) × speed (radius)",
                                               format="jpeg", jpeg_quality=75, order=1,
                                               visible=False)
        with ui.tab_opinions:
            self.plots_cb = gui.add_checkbox(
                "Live plots", True, order=0.5,
                hint="off: this browser's plots stop (and cost no bandwidth)")
        self.plots_cb.on_update(self._from_browser(lambda h: self._set("plots", h.value)))

    @staticmethod
    def _from_browser(fn: Callable[[Any], object]) -> Callable[[Any], None]:
        """Run ``fn(handle)`` for the browser's own change, not for our echo of it."""
        def cb(event: Any) -> None:
            if getattr(event, "client", None) is None:
                return
            try:
                fn(event.target)
            except Exception:
                log.exception("view callback failed")
        return cb

    def _set(self, key: str, value: bool) -> None:
        setattr(self.state, key, bool(value))
        if key == "belief":
            self.ui.layers_changed()
        elif key == "plots":
            for p in self._plots:
                p.visible = self.state.plots
            self._plot_version, self._plot_at = -1, -math.inf  # resent when back on

    def _on_pick(self, handle: Any) -> None:
        v = handle.value
        self.select(self._names.index(v) if v in self._names else None, from_dropdown=True)

    def rebuild(self, snap: dict[str, Any], names: list[str], *, belief: bool) -> None:
        """Lay the view out for a (new) run: vehicle names, plots, no selection."""
        self._names = list(names)
        self.vehicle_dd.options = (controls.NONE, *names)
        self.belief_cb.visible = belief
        edges = len(names) <= EDGES_DEFAULT_MAX_FLEET
        self.state.edges = edges
        self.edges_cb.value = edges  # type: ignore[misc]  # viser: setter apart from getter
        if self.state.selected is not None and self.state.selected >= len(names):
            self.select(None)
        self._clear_scene()
        self._build_plots(snap)

    def _build_plots(self, snap: dict[str, Any]) -> None:
        for p in self._plots:
            p.remove()
        with self.ui.tab_opinions:
            self._plots, self._plot_agents, self._plot_options = controls.opinion_plots(
                self.client.gui, snap, self.state.selected)
        for p in self._plots:
            p.visible = self.state.plots
        self._plot_version = -1

    # -- selection and camera ---------------------------------------------------------------

    def select(self, index: int | None, *, from_dropdown: bool = False) -> None:
        """Inspect vehicle ``index`` (None: nothing); only this browser's view changes."""
        if index is not None and not 0 <= index < len(self._names):
            index = None
        self.state.selected = index
        if index is None:
            self.set_follow(False)
        if not from_dropdown:
            self.vehicle_dd.value = (  # type: ignore[misc]  # viser: setter apart from getter
                self._names[index] if index is not None else controls.NONE)
        self.inspect_image.visible = index is not None
        self._inspect_at = self._image_at = -math.inf
        self._weights = None

    def set_follow(self, on: bool) -> bool:
        """Follow the selected vehicle (False, with no change, when none is selected)."""
        on = bool(on) and self.state.selected is not None
        self.state.follow = on
        if bool(self.follow_cb.value) != on:
            self.follow_cb.value = on  # type: ignore[misc]  # viser: setter apart from getter
        return on

    def recentre(self) -> None:
        """Frame this browser's camera on the whole map (and stop following)."""
        self.set_follow(False)
        frame_camera(self.client, self.ui.map.extent)

    def _follow(self, xy: np.ndarray) -> None:
        sel = self.state.selected
        if not self.state.follow or sel is None or sel >= len(xy):
            return
        target = np.array([xy[sel, 0], xy[sel, 1], 0.0])
        try:
            cam = self.client.camera
            look = np.asarray(cam.look_at, dtype=float)
            if np.hypot(*(target - look)[:2]) < FOLLOW_TOLERANCE_M:
                return  # on target (and a pan by the operator is undone next frame)
            # viser moves look_at with position: one shift keeps the height and tilt
            cam.position = np.asarray(cam.position, dtype=float) + (target - look)
        except AssertionError:
            return  # the browser has not reported its camera yet

    # -- per frame ------------------------------------------------------------------------------

    def draw_map(self, snap: dict[str, Any], comm_range: float | None) -> None:
        """This browser's map layers: rings, comm links, trails, belief; then follow."""
        shared = self.ui.map
        xy = shared.xy
        if xy is None:
            return
        scene = self.client.scene
        with self.client.atomic():
            self._draw_rings(scene, shared, xy, comm_range)
            self._draw_edges(scene, shared)
            self._draw_trails(scene, shared.trail_steps)
            self._draw_belief(scene, snap)
            self._follow(xy)

    def _draw_rings(self, scene: Any, shared: MapLayer, xy: np.ndarray,
                    comm_range: float | None) -> None:
        sel = self.state.selected
        if sel is None or sel >= len(xy):
            for name in ("_ring", "_range"):
                h = getattr(self, name)
                if h is not None:
                    h.remove()
                    setattr(self, name, None)
            return
        at = (float(xy[sel, 0]), float(xy[sel, 1]), 0.0)
        r = 0.75 * 1.25 * shared.boat_length
        if self._ring is None or self._ring_r != r:
            if self._ring is not None:
                self._ring.remove()
            self._ring = ring_node(scene, "/view/selected", r, MARK_SELECTED, n=32)
            self._ring_r = r
        move_node(self._ring, at, shared.tolerance)
        rr = float(comm_range or 0.0)
        if self._range is not None and self._range_r != rr:
            self._range.remove()
            self._range = None
        if rr > 0 and self._range is None:
            self._range = ring_node(scene, "/view/comm_range", rr, RING_COLOR, n=96,
                                    dashed=True, z=0.05)
            self._range_r = rr
        if self._range is not None:
            move_node(self._range, at, shared.tolerance)

    def _draw_edges(self, scene: Any, shared: MapLayer) -> None:
        seg = shared.edge_segments if self.state.edges else None
        if seg is None or not len(seg):
            if self._edges is not None:
                self._edges.remove()
                self._edges = None
            return
        now = time.monotonic()
        every = max(1.0 / EDGES_HZ, seg.nbytes / EDGES_BYTES_PER_S)
        if self._edges is not None and now - self._edges_at < every:
            return
        self._edges_at = now
        if self._edges is not None:
            self._edges.points = seg  # one colour: only the points change
        else:
            self._edges = scene.add_line_segments(
                "/view/edges", seg, shared.edge_color, thickness=1.2,
                thickness_units="screen")

    def _draw_trails(self, scene: Any, steps: list[TrailStep]) -> None:
        """One node per trail step: add the new ones, remove the ones that aged out."""
        want = {s.id: s for s in steps} if self.state.trails else {}
        for k in [k for k in self._trails if k not in want]:
            self._trails.pop(k).remove()
        for k, s in want.items():
            if k not in self._trails:
                self._trails[k] = scene.add_line_segments(
                    f"/view/trails/{k}", s.segments, s.colors, thickness=1.5,
                    thickness_units="screen")

    def _draw_belief(self, scene: Any, snap: dict[str, Any]) -> None:
        bel = (snap.get("world") or {}).get("belief") if self.state.belief else None
        if not bel or not bel.get("mean"):
            if self._belief is not None:
                self._belief.remove()
                self._belief, self._belief_key = None, None
            return
        names = [v["name"] for v in snap["fleet"]]
        sel = self.state.selected
        name = names[sel] if sel is not None and sel < len(names) else next(iter(bel["mean"]))
        key = (name, bel.get("zone"))
        now = time.monotonic()
        if key == self._belief_key and now - self._belief_at < BELIEF_INTERVAL_S:
            return
        drawn = belief_image(bel, name)
        if drawn is None:
            return
        img, position, (w, h) = drawn
        if self._belief is not None:
            self._belief.remove()
        self._belief = scene.add_image("/view/belief", img, render_width=w, render_height=h,
                                       format="png", position=position)
        self._belief_key, self._belief_at = key, now

    def _clear_scene(self) -> None:
        for h in (self._ring, self._range, self._edges, self._belief,
                  *self._trails.values()):
            if h is not None:
                h.remove()
        self._ring = self._range = self._edges = self._belief = None
        self._ring_r = self._range_r = -1.0
        self._belief_key = None
        self._trails = {}

    def draw_panels(self, snap: dict[str, Any], history: panels.History,
                    ustar: float | None, call: Callable[..., Any] | None) -> None:
        """This browser's inspector and plots."""
        self._draw_inspector(snap, call)
        self._draw_plots(snap, history, ustar)

    def _draw_plots(self, snap: dict[str, Any], history: panels.History,
                    ustar: float | None) -> None:
        if not self.state.plots:
            return
        want = panels.plotted_agents(len(snap["fleet"]), self.state.selected)
        if want != self._plot_agents:
            self._build_plots(snap)
        now = time.monotonic()
        if history.version == self._plot_version or now - self._plot_at < PLOT_INTERVAL_S:
            return
        data = plot_data(history, self._plot_agents, self._plot_options, ustar)
        if data is None:
            return
        for handle, series in zip(self._plots, data, strict=True):
            handle.data = series
        self._plot_version, self._plot_at = history.version, now

    def plotted(self) -> list[tuple[np.ndarray, ...]]:
        """The series last sent to this browser's plots (z plots first, u last)."""
        return [tuple(p.data) for p in self._plots]

    def _draw_inspector(self, snap: dict[str, Any], call: Callable[..., Any] | None) -> None:
        i = self.state.selected
        if i is None or i >= len(snap["fleet"]):
            return
        v = snap["fleet"][i]
        now = time.monotonic()
        if call is not None and now - self._inspect_at >= INSPECT_INTERVAL_S:
            self._inspect_at = now
            try:
                ins = call(lambda sim, k=i: controls.inspect_agent(sim, k)).result(timeout=1.0)
            except Exception:
                ins = None
            if ins is not None:
                self._weights = ins["weights"]
            if ins is not None and now - self._image_at >= UTILITY_IMAGE_INTERVAL_S:
                self._image_at = now
                self.inspect_image.image = axes.polar(panels.utility_image(
                    ins["combined"], ins["speeds"], decision=ins["decision"],
                    actual=(v["heading"], v["speed"])), float(ins["speeds"][-1]))
        options = list(snap.get("options") or [])
        colors = list(snap.get("option_colors") or [])
        nbrs = [snap["fleet"][b if a == i else a]["name"]
                for a, b in snap.get("edges") or [] if i in (a, b)]
        content = panels.vehicle_html(v, options, colors, nbrs, self._weights)
        if content != self._inspect_html:
            self._inspect_html = content
            self.inspect_text.content = content


def ring_node(scene: Any, name: str, r: float, color: tuple[int, int, int], *, n: int,
              dashed: bool = False, z: float = 0.2) -> Any:
    """A circle of radius ``r`` (m) about the node's origin: moved by its position only."""
    seg = circle_segments(0.0, 0.0, r, n, z=z, dashed=dashed).astype(np.float32)
    return scene.add_line_segments(name, seg, color, thickness=2.5, thickness_units="screen")


def plot_data(history: panels.History, agents: list[int], options: list[int],
              ustar: float | None) -> list[tuple[np.ndarray, ...]] | None:
    """The plots' series from the history, float32: one tuple per z plot, then u.

    The u plot's last series is u* (constant), or the plotted agents' mean u when u* is
    unknown (the series stays defined). None when there is nothing to plot yet.
    """
    t, Z, U = history.arrays()
    if t.size == 0 or Z.ndim != 3 or max(agents, default=-1) >= Z.shape[1]:
        return None
    f4 = np.float32
    t4 = t.astype(f4)
    out: list[tuple[np.ndarray, ...]] = [
        (t4, *(Z[:, i, j].astype(f4) for i in agents)) for j in options]
    line = (np.full(t.size, ustar, dtype=f4) if ustar is not None
            else U[:, agents].mean(axis=1).astype(f4))
    out.append((t4, *(U[:, i].astype(f4) for i in agents), line))
    return out


def belief_image(bel: dict[str, Any], name: str
                 ) -> tuple[np.ndarray, tuple[float, float, float], tuple[float, float]] | None:
    """A vehicle's belief grid E[φ] as (RGB image, centre position, (width, height) m).

    Blue (nothing here) through white (0.5, unknown) to red (region of interest); None
    when the grid does not match its declared shape.
    """
    ny, nx = (int(v) for v in bel["shape"])
    grid = np.asarray(bel["mean"].get(name, []), dtype=float)
    if grid.size != ny * nx:
        return None
    grid = np.clip(grid.reshape(ny, nx), 0.0, 1.0)
    lo, mid, hi = (np.array([49, 99, 206.0]), np.array([245, 245, 245.0]),
                   np.array([214, 39, 40.0]))
    g = grid[..., None]
    rgb = np.where(g < 0.5, lo + (mid - lo) * (g / 0.5), mid + (hi - mid) * ((g - 0.5) / 0.5))
    img = np.flipud(rgb).astype(np.uint8)  # image row 0 is the north edge
    res = float(bel["resolution"])
    x0, y0 = (float(v) for v in bel["origin"])
    w, h = nx * res, ny * res
    return img, (x0 + w / 2, y0 + h / 2, -0.1), (w, h)


__all__ = ["ClientView", "ViewState", "belief_image", "plot_data", "ring_node"]
