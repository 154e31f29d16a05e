"""The console's top-down map in viser's scene: world, fleet, labels, status rings.

These are shared by every browser. What each browser chooses to see (comm links,
trails, its selection ring, a belief grid) is drawn by its
:class:`~console.server.ui.view.ClientView` from what this layer keeps
(:attr:`MapLayer.xy`, :attr:`MapLayer.edge_segments`, :attr:`MapLayer.trail_steps`).

Everything here is drawn from a snapshot dict (:meth:`Simulation.snapshot`), never from
the simulation itself, so a replay can feed the same map. The fleet is one batched mesh
(one draw call, one message per update) updated inside ``server.atomic()``.

Frame: x east, y north, z up (``scene.set_up_direction("+z")``), metres; headings are
nautical (0 = north, clockwise), so a boat's yaw about +z is 90° − heading.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
import viser

from console.server.alerts import is_stale, link_text
from console.server.ui.fleet_table import STALE_GREY
from console.server.ui.geo import nice_at_least
from console.server.ui.labels import label_size, place_labels

GREY = (150, 150, 150)
# Marks are rings around hulls; their hues are kept off every scenario's option hues
# (tests/test_map_aids.py checks it), so a ring never reads as an option.
MARK_LOST = (120, 40, 180)
MARK_ISOLATED = (110, 110, 110)
MARK_HELD = (235, 235, 0)
MARK_SELECTED = (20, 20, 20)
EDGE_COLOR = (120, 140, 160)
RING_COLOR = (70, 70, 70)
MARKS = {"lost": (MARK_LOST, False), "held": (MARK_HELD, False),
         "isolated": (MARK_ISOLATED, True)}
"""Status ring of a vehicle: colour and dashed."""

TRAIL_PERIOD_S = 1.0
"""Sim seconds between trail points."""
TRAIL_POINTS = 40
"""Trail length in points (so about 40 s of track)."""
MAX_LABELS = 50
"""Above this fleet size the vehicles are not labelled (labels cost bandwidth)."""
LABEL_PERIOD_S = 0.5
"""Wall seconds between label placements; in between, labels keep their side of the hull."""
LABEL_HEIGHT = 0.4
"""Label font height, as a fraction of the drawn boat length (labels are sized in metres,
so a placement clear of overlaps stays clear at every zoom)."""


@dataclass(frozen=True)
class TrailStep:
    """One trail step of the whole fleet: each vehicle's segment from its previous
    trail point to the next (sent to a browser once, removed when it ages out)."""

    id: int
    """Increasing over a console's life (a browser's node name)."""
    segments: np.ndarray
    """(N, 2, 3) float32 segment end points (m)."""
    colors: np.ndarray
    """(N, 2, 3) uint8 colours (the vehicle's option colour when it was drawn)."""


def hex_rgb(color: str) -> tuple[int, int, int]:
    """``"#1f77b4"`` -> (31, 119, 180); grey for anything unreadable."""
    c = color.lstrip("#")
    if len(c) == 3:
        c = "".join(ch * 2 for ch in c)
    try:
        return (int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16))
    except (ValueError, IndexError):
        return GREY


def yaw_wxyz(heading_deg: np.ndarray) -> np.ndarray:
    """Quaternions (N, 4) turning the +x-pointing boat mesh to nautical headings."""
    yaw = np.radians(90.0 - np.asarray(heading_deg, dtype=float))
    out = np.zeros((yaw.size, 4))
    out[:, 0] = np.cos(yaw / 2)
    out[:, 3] = np.sin(yaw / 2)
    return out


def boat_mesh() -> tuple[np.ndarray, np.ndarray]:
    """A unit-length flat hull pointing +x: vertices (V, 3) and faces (F, 3)."""
    outline = np.array([[0.55, 0.0], [0.25, 0.24], [-0.45, 0.22], [-0.45, -0.22],
                        [0.25, -0.24]])
    h = 0.12
    k = len(outline)
    verts = np.vstack([np.column_stack([outline, np.zeros(k)]),
                       np.column_stack([outline, np.full(k, h)])])
    faces = []
    for i in range(1, k - 1):
        faces.append([k, k + i, k + i + 1])     # deck (a convex fan)
        faces.append([0, i + 1, i])             # bottom
    for i in range(k):
        j = (i + 1) % k
        faces.append([i, j, k + j])
        faces.append([i, k + j, k + i])
    return verts.astype(np.float32), np.array(faces, dtype=np.uint32)


def diamond_mesh() -> tuple[np.ndarray, np.ndarray]:
    """A flat unit diamond (objects without a heading: flags, markers)."""
    verts = np.array([[0.5, 0, 0.1], [0, 0.5, 0.1], [-0.5, 0, 0.1], [0, -0.5, 0.1],
                      [0, 0, 0.35]], dtype=np.float32)
    faces = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4], [0, 2, 1], [0, 3, 2]],
                     dtype=np.uint32)
    return verts, faces


def circle_segments(cx: float, cy: float, r: float, n: int = 64, *, z: float = 0.05,
                    dashed: bool = False) -> np.ndarray:
    """A circle as (n, 2, 3) line segments (every other one when dashed)."""
    a = np.linspace(0.0, 2 * math.pi, n + 1)
    p = np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a), np.full(n + 1, z)])
    seg = np.stack([p[:-1], p[1:]], axis=1)
    return seg[::2] if dashed else seg


def polygon_triangles(points: list[list[float]]) -> tuple[np.ndarray, np.ndarray] | None:
    """Triangulate a simple polygon (concave allowed) for a filled region."""
    if len(points) < 3:
        return None
    poly = shapely.Polygon(points)
    if not poly.is_valid:
        poly = poly.buffer(0)
    if poly.is_empty or poly.area <= 0:
        return None
    tris = shapely.delaunay_triangles(poly)
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    for tri in shapely.get_parts(tris):
        if not poly.contains(tri.representative_point()):
            continue
        c = np.asarray(tri.exterior.coords)[:3]
        base = len(verts)
        verts.extend([[x, y, 0.0] for x, y in c])
        faces.append([base, base + 1, base + 2])
    if not faces:
        return None
    return np.array(verts, dtype=np.float32), np.array(faces, dtype=np.uint32)


def ray_to_ground(origin: tuple[float, float, float], direction: tuple[float, float, float]
                  ) -> tuple[float, float] | None:
    """Where a click ray meets the water plane z = 0, or None if it points away."""
    oz, dz = float(origin[2]), float(direction[2])
    if abs(dz) < 1e-9:
        return None
    s = -oz / dz
    if s <= 0:
        return None
    x, y = origin[0] + s * direction[0], origin[1] + s * direction[1]
    if not (math.isfinite(x) and math.isfinite(y)):
        return None
    return float(x), float(y)


def fleet_extent(bounds: list[float] | None, fleet: list[dict[str, Any]]) -> list[float]:
    """[xmin, ymin, xmax, ymax] to frame: the scenario's bounds, else the fleet's box."""
    if bounds and len(bounds) == 4 and all(math.isfinite(float(b)) for b in bounds):
        return [float(b) for b in bounds]
    xs = [v["x"] for v in fleet] or [0.0]
    ys = [v["y"] for v in fleet] or [0.0]
    pad = 50.0
    return [min(xs) - pad, min(ys) - pad, max(xs) + pad, max(ys) + pad]


def frame_camera(client: viser.ClientHandle, extent: list[float], *,
                 fov_deg: float = 50.0) -> None:
    """Look straight down on ``extent`` with north up on the screen."""
    xmin, ymin, xmax, ymax = extent
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    half_h = (ymax - ymin) / 2
    half_w = (xmax - xmin) / 2
    try:
        aspect = float(client.camera.aspect) or 1.6
    except Exception:
        aspect = 1.6
    # The control panels cover part of the canvas: frame a bit wider than the bounds.
    half = max(half_h, half_w / max(aspect, 0.3)) * 1.15
    height = half / math.tan(math.radians(fov_deg) / 2)
    cam = client.camera
    cam.fov = math.radians(fov_deg)
    cam.far = height * 20
    cam.near = max(height / 1000, 0.05)
    cam.up_direction = (0.0, 0.0, 1.0)
    # A hair south of straight down: north stays up and orbit controls have a pole.
    cam.position = (cx, cy - height * 1e-3, height)
    cam.look_at = (cx, cy, 0.0)


def boat_length_for(snap: dict[str, Any]) -> float:
    """The length (m) hulls are drawn at for a snapshot's map: 1/32 of the area framed, at
    least 3 m (real boats, 1–5 m, would vanish on a 400 m map)."""
    xmin, ymin, xmax, ymax = fleet_extent((snap.get("world") or {}).get("bounds"),
                                          snap.get("fleet") or [])
    return max(3.0, max(xmax - xmin, ymax - ymin) / 32.0)
def fleet_rgb(option: np.ndarray, undecided: np.ndarray, option_colors: list[str], *,
              stale: np.ndarray | None = None) -> np.ndarray:
    """Vehicle colours (..., 3) uint8 from option indices: the option's colour, pale
    while undecided, :data:`~console.server.ui.fleet_table.STALE_GREY` where ``stale``
    (link lost: drawn where it was last heard) (any leading shape, e.g. (N,) or (K, N))."""
    colors = np.array([hex_rgb(c) for c in option_colors] or [GREY], dtype=float)
    rgb = colors[np.asarray(option, dtype=int) % len(colors)]
    pale = np.asarray(undecided, dtype=bool)
    rgb[pale] = 0.45 * rgb[pale] + 0.55 * 255
    if stale is not None:
        rgb[np.asarray(stale, dtype=bool)] = hex_rgb(STALE_GREY)
    return rgb.astype(np.uint8)


MOVE_TOLERANCE = 0.03
"""A label, ring or hull is re-sent when it moved more than this fraction of the drawn
boat length (a quarter of a metre on the HVU map: under a pixel at the usual zoom), or
turned more than :data:`TURN_TOLERANCE_DEG`."""
TURN_TOLERANCE_DEG = 1.5
TRANSLATE_TOLERANCE_M = 0.05
"""How far (m) a region's points may stray from one common shift and still count as a
translation (scenarios round rendered points to the centimetre)."""


def move_node(handle: Any, position: tuple[float, float, float], tol: float) -> None:
    """Set a scene node's position if it moved more than ``tol`` (m): bandwidth."""
    old = np.asarray(handle.position, dtype=float)
    if old.shape != (3,) or float(np.max(np.abs(old - np.asarray(position)))) > tol:
        handle.position = position


def edge_segments(edges: list[list[int]], xy: np.ndarray) -> np.ndarray | None:
    """Comm links as (E, 2, 3) float32 segments just above the water (None: no links)."""
    if not edges:
        return None
    e = np.asarray(edges, dtype=int)
    seg = np.stack([xy[e[:, 0]], xy[e[:, 1]]], axis=1)
    return np.concatenate([seg, np.full((len(seg), 2, 1), 0.05)], axis=2).astype(np.float32)


def _world_key(world: dict[str, Any]) -> tuple[Any, ...]:
    """A cheap fingerprint of the static-looking world geometry (regions and lines)."""
    parts: list[Any] = []
    for item in (world.get("regions") or []) + (world.get("lines") or []):
        pts = item.get("points") or []
        parts.append((item.get("name"), len(pts),
                      tuple(round(float(c), 1) for c in (pts[0] if pts else ())),
                      tuple(round(float(c), 1) for c in (pts[-1] if pts else ()))))
    return tuple(parts)


def _world_points(world: dict[str, Any]) -> list[np.ndarray]:
    """The points of each region and line the map draws (those with two or more), in
    drawing order."""
    out = []
    for item in (world.get("regions") or []) + (world.get("lines") or []):
        pts = np.array(item.get("points") or [], dtype=float)
        if len(pts) >= 2:
            out.append(pts)
    return out


HULL_KINDS = frozenset({"boat", "intruder", "hvu"})
"""World object kinds drawn as a hull along their heading; others are flat markers."""


def _map_label(item: dict[str, Any]) -> str:
    """The map text of a region or object: its ``label`` if it has one ('' for none),
    else its name (an object's kind when it has no name)."""
    label = item.get("label")
    return str(label) if label is not None else str(item.get("name", item.get("kind", "")))


class MapLayer:
    """The scene graph of the map; :meth:`update` redraws it from a snapshot.

    Args:
        server: the viser server (scene is shared by every client).
    """

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        self.scene = server.scene
        self.xy: np.ndarray | None = None
        """(N, 2) fleet positions (m) of the last frame drawn."""
        self.edge_segments: np.ndarray | None = None
        """(E, 2, 3) float32 comm-link segments of the last frame (each browser draws
        them if it shows the links)."""
        self.edge_color = EDGE_COLOR
        self.trail_steps: list[TrailStep] = []
        """The trail steps now on the map, oldest first (at most TRAIL_POINTS − 1)."""
        self._boat_v, self._boat_f = boat_mesh()
        self._diamond_v, self._diamond_f = diamond_mesh()
        self._world_key: Any = None
        self._world_checked = -math.inf
        self._world_handles: list[Any] = []
        self._world_drawn: list[Any] = []
        self._world_items: list[tuple[np.ndarray, list[Any]]] = []
        """Each drawn region and line: its points (m) as drawn and its scene nodes."""
        self._fleet: Any = None
        self._fleet_n = -1
        self._object_meshes: dict[str, Any] = {}  # "hull" / "marker" → batched mesh
        self._objects_key: Any = None
        self._object_labels: list[Any] = []
        self._labels: list[Any] = []
        self._marks: dict[int, tuple[str, Any]] = {}  # vehicle → (kind, ring node)
        self._colors: np.ndarray | None = None
        self._sent_pose: tuple[np.ndarray, np.ndarray] | None = None
        self._objects_sent: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._trail_xy: np.ndarray | None = None
        self._trail_t = -math.inf
        self._label_offsets: dict[str, tuple[float, float]] = {}
        self._labels_placed = -math.inf
        self._trail_id = 0
        self.boat_length = 8.0
        self.cell_m = 10.0
        """The grid's cell size (m)."""
        self.extent = [-100.0, -100.0, 100.0, 100.0]
        self.scene.set_up_direction("+z")
        # The default HDR environment washes flat colours out seen from above; the
        # option colours must read true on the map, so light with the default lights only.
        self.scene.configure_environment_map(None, environment_intensity=0.0)
        self.scene.configure_default_lights(False, False)
        self.scene.add_light_ambient("/lights/ambient", intensity=0.5)
        self.scene.add_light_directional("/lights/sun", intensity=0.9, position=(0, -50, 200),
                                         cast_shadow=False)

    @property
    def label_texts(self) -> list[str]:
        """The text on each vehicle's map label now, fleet order ([] when unlabelled)."""
        return [h.text for h in self._labels]

    @property
    def object_label_texts(self) -> list[str]:
        """The text on each world object's map label now (flags, red boats, intruders)."""
        return [h.text for h in self._object_labels]

    # -- world ------------------------------------------------------------------------------

    def reset(self, snap: dict[str, Any]) -> None:
        """Rebuild everything for a new run or scenario."""
        for h in self._world_handles + self._labels + self._object_labels:
            h.remove()
        for h in (self._fleet, *self._object_meshes.values(),
                  *(node for _, node in self._marks.values())):
            if h is not None:
                h.remove()
        self._world_handles, self._labels, self._object_labels = [], [], []
        self._object_meshes, self._marks = {}, {}
        self._fleet, self._colors, self._sent_pose, self._objects_sent = None, None, None, {}
        self._fleet_n, self._objects_key, self._world_key = -1, None, None
        self.clear_trails()
        self._label_offsets, self._labels_placed = {}, -math.inf
        world = snap.get("world") or {}
        self.extent = fleet_extent(world.get("bounds"), snap["fleet"])
        self.boat_length = boat_length_for(snap)
        self._draw_grid()
        self._world_drawn = []
        self._world_key = _world_key(world)
        self._world_checked = -math.inf
        self._draw_world(world)

    def _refresh_world(self, world: dict[str, Any]) -> None:
        """Redraw regions and lines if they moved (HVU regions follow the HVU), ≤ 2 Hz."""
        now = time.monotonic()
        if now - self._world_checked < 0.5:
            return
        self._world_checked = now
        key = _world_key(world)
        if key == self._world_key:
            return
        self._world_key = key
        if self._translate_world(world):
            return
        for h in self._world_drawn:
            h.remove()
            if h in self._world_handles:
                self._world_handles.remove(h)
        self._world_drawn = []
        self._draw_world(world)

    def _draw_grid(self) -> None:
        xmin, ymin, xmax, ymax = self.extent
        w, h = xmax - xmin, ymax - ymin
        span = max(w, h)
        cell = nice_at_least(max(span / 20.0, 1.0))  # grid cells of 10, 20, 50, 100 m …
        self.cell_m = cell
        # Far wider than the area of interest, so zoomed out or on a wide screen the map
        # never ends in a white band; the lines fade out with distance.
        handle = self.scene.add_grid(
            "/map/grid", width=span * 60, height=span * 60, plane="xy",
            cell_size=cell, section_size=cell * 5, cell_color=(215, 222, 230),
            section_color=(175, 188, 200), plane_color=(236, 243, 248), plane_opacity=1.0,
            position=((xmin + xmax) / 2, (ymin + ymax) / 2, -0.2), shadow_opacity=0.0,
            fade_distance=span * 20)
        self._world_handles.append(handle)

    def _draw_world(self, world: dict[str, Any]) -> None:
        before = len(self._world_handles)
        self._world_items = []
        self._draw_world_items(world)
        self._world_drawn = self._world_handles[before:]

    def _translate_world(self, world: dict[str, Any]) -> bool:
        """Move the drawn regions and lines if each one only translated (the HVU's
        regions follow the HVU): a position per node instead of redrawn geometry.
        False, with nothing changed, when some shape changed otherwise."""
        items = _world_points(world)
        if len(items) != len(self._world_items) or any(
                new.shape != old.shape for new, (old, _) in zip(items, self._world_items,
                                                               strict=True)):
            return False
        deltas = [new[0] - old[0] for new, (old, _) in zip(items, self._world_items,
                                                          strict=True)]
        if not all(np.allclose(new - old, d, atol=TRANSLATE_TOLERANCE_M)
                   for new, (old, _), d in zip(items, self._world_items, deltas, strict=True)):
            return False
        for k, ((_, handles), d) in enumerate(zip(self._world_items, deltas, strict=True)):
            for h in handles:
                shift = np.array([d[0], d[1], 0.0])
                h.position = tuple(np.asarray(h.position, dtype=float) + shift)
            self._world_items[k] = (items[k], handles)
        return True

    def _draw_world_items(self, world: dict[str, Any]) -> None:
        for k, reg in enumerate(world.get("regions") or []):
            pts = [list(map(float, p)) for p in reg.get("points") or []]
            if len(pts) < 2:
                continue
            first = len(self._world_handles)
            rgb = hex_rgb(reg.get("color", "#888888"))
            closed = np.array([*pts, pts[0]])
            seg = np.stack([closed[:-1], closed[1:]], axis=1)
            seg = np.concatenate([seg, np.full((len(seg), 2, 1), 0.02)], axis=2)
            self._world_handles.append(self.scene.add_line_segments(
                f"/map/regions/{k}/outline", seg, rgb, thickness=2.0,
                thickness_units="screen"))
            if reg.get("fill", False):
                tri = polygon_triangles(pts)
                if tri is not None:
                    self._world_handles.append(self.scene.add_mesh_simple(
                        f"/map/regions/{k}/fill", tri[0], tri[1], color=rgb, opacity=0.18,
                        side="double", cast_shadow=False, receive_shadow=False,
                        position=(0.0, 0.0, -0.1)))
            name = _map_label(reg)
            if name:
                top = max(pts, key=lambda p: (p[1], -p[0]))
                self._world_handles.append(self.scene.add_label(
                    f"/map/regions/{k}/label", str(name), position=(top[0], top[1], 0.3),
                    font_screen_scale=0.75, anchor="bottom-left"))
            self._world_items.append((np.array(pts), self._world_handles[first:]))
        for k, line in enumerate(world.get("lines") or []):
            xy = np.array(line.get("points") or [], dtype=float)
            if len(xy) < 2:
                continue
            first = len(self._world_handles)
            seg = np.stack([xy[:-1], xy[1:]], axis=1)
            seg = np.concatenate([seg, np.full((len(seg), 2, 1), 0.03)], axis=2)
            self._world_handles.append(self.scene.add_line_segments(
                f"/map/lines/{k}", seg, hex_rgb(line.get("color", "#555555")), thickness=2.0,
                thickness_units="screen"))
            self._world_items.append((xy, self._world_handles[first:]))

    # -- per frame ----------------------------------------------------------------------

    def update(self, snap: dict[str, Any]) -> None:
        """Redraw the shared moving parts (fleet, labels, objects, status rings) and keep
        what each browser's own layers draw from (positions, comm links, trail steps)."""
        fleet = snap["fleet"]
        n = len(fleet)
        if n == 0:
            return
        xy = np.array([[v["x"], v["y"]] for v in fleet], dtype=float)
        heading = np.array([v["heading"] for v in fleet], dtype=float)
        rgb_u8 = fleet_rgb(np.array([v.get("option_index", 0) for v in fleet], dtype=int),
                           np.array([v.get("undecided", False) for v in fleet], dtype=bool),
                           snap.get("option_colors") or [],
                           stale=np.array([is_stale(v) for v in fleet], dtype=bool))
        pos = np.column_stack([xy, np.full(n, 0.1)])
        wxyz = yaw_wxyz(heading)
        scales = np.full(n, self.boat_length, dtype=np.float32)
        with self.server.atomic():
            if self._fleet is None or self._fleet_n != n:
                if self._fleet is not None:
                    self._fleet.remove()
                self._fleet = self.scene.add_batched_meshes_simple(
                    "/map/fleet", self._boat_v, self._boat_f, batched_wxyzs=wxyz,
                    batched_positions=pos, batched_scales=scales, batched_colors=rgb_u8,
                    lod="off", flat_shading=True, side="double", cast_shadow=False,
                    receive_shadow=False)
                self._fleet_n = n
                self._make_labels(fleet)
                self._sent_pose = (xy, heading)
            elif self._moved(xy, heading):
                self._fleet.batched_positions = pos
                self._fleet.batched_wxyzs = wxyz
                self._sent_pose = (xy, heading)
            if self._colors is not None and not np.array_equal(self._colors, rgb_u8):
                self._fleet.batched_colors = rgb_u8  # only when an option changed
            self._colors = rgb_u8
            self._update_labels(fleet, (snap.get("world") or {}).get("vehicle_notes"))
            self._refresh_world(snap.get("world") or {})
            self._update_objects(snap.get("world") or {})
            self._position_labels(xy, (snap.get("world") or {}).get("objects") or [])
            self._update_marks(fleet, xy)
        self.xy = xy
        self.edge_segments = edge_segments(snap.get("edges") or [], xy)
        self.add_trail_point(float(snap["t"]), xy, rgb_u8)

    @property
    def tolerance(self) -> float:
        """How far (m) a drawn thing may move before it is sent again."""
        return MOVE_TOLERANCE * self.boat_length

    def _moved(self, xy: np.ndarray, heading: np.ndarray) -> bool:
        """Whether any hull moved or turned visibly since the fleet was last sent."""
        if self._sent_pose is None or self._sent_pose[0].shape != xy.shape:
            return True
        sxy, sh = self._sent_pose
        turn = np.abs((heading - sh + 180.0) % 360.0 - 180.0)
        return bool(np.max(np.abs(xy - sxy)) > self.tolerance
                    or np.max(turn) > TURN_TOLERANCE_DEG)

    def _make_labels(self, fleet: list[dict[str, Any]]) -> None:
        for h in self._labels:
            h.remove()
        self._labels = []
        if len(fleet) > MAX_LABELS:
            return
        for i, v in enumerate(fleet):
            self._labels.append(self._add_label(f"/map/labels/{i}", v["name"],
                                                (v["x"], v["y"])))

    def _add_label(self, name: str, text: str, xy: tuple[float, float]) -> Any:
        """A map label sized in metres (see :data:`LABEL_HEIGHT`), centred on its box."""
        return self.scene.add_label(
            name, text, position=(float(xy[0]), float(xy[1]), 0.5), font_size_mode="scene",
            font_scene_height=LABEL_HEIGHT * self.boat_length, anchor="center-center")

    def _position_labels(self, xy: np.ndarray, objs: list[dict[str, Any]]) -> None:
        """Put every label beside its hull, clear of the others (:func:`place_labels`),
        re-placed every :data:`LABEL_PERIOD_S`; in between each keeps its offset."""
        handles = [*self._labels, *self._object_labels]
        keys = [f"v{i}" for i in range(len(self._labels))] + [
            f"o{o.get('name', k)!s}" for k, o in enumerate(objs[:len(self._object_labels)])]
        anchors = np.vstack([xy[:len(self._labels)].reshape(-1, 2),
                             np.array([[float(o["x"]), float(o["y"])] for o in objs]
                                      ).reshape(-1, 2)[:len(self._object_labels)]])
        now = time.monotonic()
        if now - self._labels_placed >= LABEL_PERIOD_S or any(
                k not in self._label_offsets for k in keys):
            self._labels_placed = now
            font = LABEL_HEIGHT * self.boat_length
            boxes = place_labels(anchors, [label_size(h.text, font) for h in handles],
                                 hull_radius=0.55 * self.boat_length)
            self._label_offsets = {k: (b.centre[0] - a[0], b.centre[1] - a[1])
                                   for k, b, a in zip(keys, boxes, anchors, strict=True)}
        for h, k, a in zip(handles, keys, anchors, strict=True):
            dx, dy = self._label_offsets[k]
            move_node(h, (float(a[0] + dx), float(a[1] + dy), 0.5), self.tolerance)

    def _update_labels(self, fleet: list[dict[str, Any]],
                       notes: dict[str, str] | None = None) -> None:
        """Each label: the name, the scenario's note on the vehicle, then its link state."""
        notes = notes or {}
        for i, h in enumerate(self._labels):
            v = fleet[i]
            note = notes.get(v["name"])
            flag = f" {note}" if note else ""
            if v.get("radio_cut") or not v.get("link_up", True):
                flag += f" ✕ {link_text(v)}"  # "lost 12 s": the age of its last report
            elif v.get("held"):
                flag += " ■ hold"
            elif v.get("degree", 1) == 0:
                flag += " ◌ isolated"
            text = v["name"] + flag
            if h.text != text:
                h.text = text

    def _update_objects(self, world: dict[str, Any]) -> None:
        """World objects: vessels (:data:`HULL_KINDS`) as hulls along their heading, the
        rest (flags, sample points, markers) as flat diamonds; each labelled below."""
        objs = world.get("objects") or []
        key = tuple(str(o.get("name", k)) for k, o in enumerate(objs))
        if key != self._objects_key:
            for h in self._object_meshes.values():
                h.remove()
            self._object_meshes, self._objects_sent = {}, {}
            for h in self._object_labels:
                h.remove()
            self._object_labels = []
            self._objects_key = key
            for k, o in enumerate(objs):
                self._object_labels.append(self._add_label(
                    f"/map/objects/labels/{k}", _map_label(o), (float(o["x"]), float(o["y"]))))
        if not objs:
            return
        pos = np.array([[float(o["x"]), float(o["y"]), 0.15] for o in objs])
        wxyz = yaw_wxyz(np.array([float(o.get("heading", 0.0) or 0.0) for o in objs]))
        rgb = np.array([hex_rgb(o.get("color", "#d62728")) for o in objs], dtype=np.uint8)
        hull = np.array([o.get("kind") in HULL_KINDS for o in objs])
        shapes = {"hull": (hull, self._boat_v, self._boat_f, 1.0),
                  "marker": (~hull, self._diamond_v, self._diamond_f, 0.7)}
        for shape, (rows, verts, faces, size) in shapes.items():
            if not rows.any():
                continue
            h = self._object_meshes.get(shape)
            if h is None:
                self._object_meshes[shape] = self.scene.add_batched_meshes_simple(
                    f"/map/objects/{shape}", verts, faces, batched_wxyzs=wxyz[rows],
                    batched_positions=pos[rows],
                    batched_scales=np.full(int(rows.sum()), size * self.boat_length,
                                           dtype=np.float32),
                    batched_colors=rgb[rows], lod="off", flat_shading=True, side="double",
                    cast_shadow=False, receive_shadow=False)
                self._objects_sent[shape] = (pos[rows], wxyz[rows], rgb[rows])
            else:
                sent = self._objects_sent.get(shape)
                now = (pos[rows], wxyz[rows], rgb[rows])
                if sent is None or sent[0].shape != now[0].shape or (
                        np.max(np.abs(sent[0] - now[0])) > self.tolerance
                        or not np.allclose(sent[1], now[1], atol=0.01)):
                    h.batched_positions = now[0]
                    h.batched_wxyzs = now[1]
                if sent is None or sent[2].shape != now[2].shape or not np.array_equal(
                        sent[2], now[2]):
                    h.batched_colors = now[2]
                self._objects_sent[shape] = now
        for h, o in zip(self._object_labels, objs, strict=False):
            text = _map_label(o)
            if h.text != text:
                h.text = text

    def clear_trails(self) -> None:
        """No trails (a new run, or the clock went back)."""
        self.trail_steps = []
        self._trail_xy, self._trail_t = None, -math.inf

    def add_trail_point(self, t: float, xy: np.ndarray, rgb: np.ndarray) -> None:
        """Take a trail point every TRAIL_PERIOD_S sim seconds: one new step.

        Time going back starts the trails again (a replay's scrub, forward or back, is
        rebuilt from the log instead: :meth:`seed_trails`).
        """
        if t < self._trail_t or (
                self._trail_xy is not None and self._trail_xy.shape != xy.shape):
            self.clear_trails()
        if self._trail_xy is not None and t - self._trail_t < TRAIL_PERIOD_S:
            return
        prev, self._trail_xy, self._trail_t = self._trail_xy, xy.copy(), t
        if prev is None:
            return
        seg = np.stack([prev, xy], axis=1)
        seg = np.concatenate([seg, np.full((len(seg), 2, 1), 0.04)], axis=2)
        self._trail_id += 1
        step = TrailStep(self._trail_id, seg.astype(np.float32),
                         np.repeat(rgb[:, None, :], 2, axis=1).astype(np.uint8))
        self.trail_steps = [*self.trail_steps, step][-(TRAIL_POINTS - 1):]

    def seed_trails(self, t: np.ndarray, xy: np.ndarray, rgb: np.ndarray) -> None:
        """Trails rebuilt from recorded positions: sim times (K,), positions (K, N, 2) and
        colours (K, N, 3) at trail-point spacing (a replay after a scrub)."""
        self.clear_trails()
        for k in range(len(t)):
            self.add_trail_point(float(t[k]), np.asarray(xy[k], dtype=float),
                                 np.asarray(rgb[k], dtype=np.uint8))

    def _update_marks(self, fleet: list[dict[str, Any]], xy: np.ndarray) -> None:
        """Rings on vehicles without a link (purple), held (yellow) or isolated (dashed
        grey) (:data:`MARKS`): one node each, drawn once and then moved by its position."""
        r = 0.75 * self.boat_length
        want: dict[int, str] = {}
        for i, v in enumerate(fleet):
            if v.get("radio_cut") or not v.get("link_up", True):
                want[i] = "lost"
            elif v.get("held"):
                want[i] = "held"
            elif v.get("degree", 1) == 0 and len(fleet) > 1:
                want[i] = "isolated"
        for i in [i for i, (kind, _) in self._marks.items() if want.get(i) != kind]:
            self._marks.pop(i)[1].remove()
        for i, kind in want.items():
            if i not in self._marks:
                color, dashed = MARKS[kind]
                seg = circle_segments(0.0, 0.0, r, 24, z=0.2, dashed=dashed)
                self._marks[i] = (kind, self.scene.add_line_segments(
                    f"/map/marks/{i}", seg.astype(np.float32), color, thickness=2.5,
                    thickness_units="screen"))
            move_node(self._marks[i][1], (float(xy[i, 0]), float(xy[i, 1]), 0.0),
                      self.tolerance)

    def nearest_vehicle(self, snap: dict[str, Any], x: float, y: float) -> int | None:
        """The vehicle under a click at (x, y) m, if any is within reach."""
        fleet = snap.get("fleet") or []
        if not fleet:
            return None
        xy = np.array([[v["x"], v["y"]] for v in fleet])
        d = np.hypot(xy[:, 0] - x, xy[:, 1] - y)
        i = int(np.argmin(d))
        return i if d[i] <= 0.9 * self.boat_length else None
