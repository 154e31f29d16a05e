"""A georeferenced background for the map, from a local file (no internet).

Supported:

* **PNG or JPEG + world file** (``chart.png`` + ``chart.pgw``/``chart.pngw``/``chart.wld``,
  ``photo.jpg`` + ``photo.jgw``/``photo.jpgw``/``photo.wld``): the six-line ESRI world
  file (pixel size in x, two rotation terms, pixel size in y (negative), x and y of the
  *centre* of the top-left pixel). A world file carries no coordinate system, so the
  caller says which: ``"lonlat"`` (WGS-84 degrees, longitude then latitude, as QGIS or
  GDAL write for EPSG:4326) or ``"local"`` (the scenario's own metres, x east, y north).
* **GeoTIFF** read with Pillow's TIFF tags (ModelPixelScale 33550, ModelTiepoint 33922,
  GeoKeyDirectory 34735): a geographic one (GTModelTypeGeoKey = 2) is in degrees; a
  projected one (UTM and the like) only as ``"local"`` metres, since reprojecting needs
  PROJ (reproject it first: ``gdalwarp -t_srs EPSG:4326 in.tif out.tif``).

Rotated world files (non-zero rotation terms) are refused. In degrees, the image's
corners are mapped through the scenario's :class:`~console.agents.geodesy.GeoOrigin`
and the image is laid on the map as the east-north rectangle that holds them: the
meridians converge by Δlon·sin(lat) over the image, so a 2 km image at 42° N is drawn
up to ~0.3 m off at its far corners (its centre and scale are exact). Images larger
than :data:`MAX_SIDE_PX` on a side are downscaled (every client is sent the image once).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from console.agents.geodesy import GeoOrigin

Frame = Literal["lonlat", "local"]
FRAMES: tuple[Frame, ...] = ("lonlat", "local")
MAX_SIDE_PX = 2048
"""Longest side (px) of the image sent to the browsers; larger images are downscaled."""
MAX_DISTANCE_M = 50_000.0
"""A background whose centre lies farther than this from the origin is refused (m): the
local frame is meant for fields a few km across, and a wrong origin shows up this way."""
WORLD_FILE_SUFFIXES = {".png": (".pgw", ".pngw", ".wld"), ".jpg": (".jgw", ".jpgw", ".wld"),
                       ".jpeg": (".jgw", ".jpegw", ".jpgw", ".wld")}
Z_M = -0.15
"""Height (m) of the image: above the grid's plane (−0.2), under region fills (−0.1)."""


class BackgroundError(ValueError):
    """A background file that cannot be read or placed (the message says why)."""


@dataclass(frozen=True)
class WorldFile:
    """The six terms of an ESRI world file: x' = a·col + b·row + c, y' = d·col + e·row + f,
    with (col, row) = (0, 0) the centre of the top-left pixel."""

    a: float
    d: float
    b: float
    e: float
    c: float
    f: float


def parse_world_file(text: str, *, name: str = "world file") -> WorldFile:
    """The six numbers of a world file (one per line, blank lines ignored).

    Raises:
        BackgroundError: not six finite numbers, a zero pixel size, or a rotation.
    """
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if len(lines) != 6:
        raise BackgroundError(f"{name}: a world file has 6 numbers, one per line; "
                              f"found {len(lines)} lines")
    try:
        vals = [float(v) for v in lines]
    except ValueError:
        raise BackgroundError(f"{name}: every line must be a number, got "
                              f"{', '.join(lines)}") from None
    if not all(math.isfinite(v) for v in vals):
        raise BackgroundError(f"{name}: the numbers must be finite")
    wf = WorldFile(*vals)
    if wf.a == 0 or wf.e == 0:
        raise BackgroundError(f"{name}: the pixel size (lines 1 and 4) must not be 0")
    if wf.b != 0 or wf.d != 0:
        raise BackgroundError(f"{name}: rotated world files (lines 2 and 3 not 0) are not "
                              "supported; export the image north-up")
    return wf


@dataclass(frozen=True)
class Background:
    """An image laid on the map: RGB pixels (row 0 = the north edge) and its rectangle."""

    image: np.ndarray
    """(H, W, 3) uint8."""
    extent: tuple[float, float, float, float]
    """(xmin, ymin, xmax, ymax) in the scenario's local metres."""
    source: str
    """The file it came from."""

    @property
    def centre(self) -> tuple[float, float]:
        x0, y0, x1, y1 = self.extent
        return (x0 + x1) / 2.0, (y0 + y1) / 2.0

    def draw(self, scene: Any) -> Any:
        """Add the image to a viser scene (under everything else on the map)."""
        x0, y0, x1, y1 = self.extent
        cx, cy = self.centre
        return scene.add_image("/map/background", self.image, render_width=x1 - x0,
                               render_height=y1 - y0, format="jpeg",
                               position=(cx, cy, Z_M))


def _geotiff(img: Any, name: str) -> tuple[WorldFile, bool]:
    """(world terms, is geographic) from a GeoTIFF's tags."""
    tags = getattr(img, "tag_v2", None)
    if tags is None or 33550 not in tags or 33922 not in tags:
        raise BackgroundError(f"{name}: a TIFF without GeoTIFF tags (ModelPixelScale and "
                              "ModelTiepoint); give a PNG or JPEG with a world file")
    sx, sy = (float(v) for v in tuple(tags[33550])[:2])
    tie = [float(v) for v in tuple(tags[33922])]
    if len(tie) != 6:
        raise BackgroundError(f"{name}: only GeoTIFFs with one tie point are supported")
    i, j, _, x, y, _ = tie
    keys = [int(k) for k in tuple(tags.get(34735, ()))]
    geo = {keys[n]: keys[n + 3] for n in range(4, len(keys) - 3, 4)}
    geographic = geo.get(1024) == 2
    # PixelIsArea (the default): the tie point is the corner of pixel (i, j); a world
    # file names the centre of the top-left pixel, half a pixel in.
    half = 0.5 if geo.get(1025, 1) == 1 else 0.0
    c = x + (half - i) * sx
    f = y - (half - j) * sy
    if sx == 0 or sy == 0:
        raise BackgroundError(f"{name}: zero pixel size in ModelPixelScale")
    return WorldFile(sx, 0.0, 0.0, -sy, c, f), geographic


def _world_file_for(path: Path) -> Path:
    for suffix in WORLD_FILE_SUFFIXES.get(path.suffix.lower(), ()):
        for cand in (path.with_suffix(suffix), path.with_suffix(suffix.upper())):
            if cand.is_file():
                return cand
    wanted = "/".join(WORLD_FILE_SUFFIXES.get(path.suffix.lower(), (".wld",)))
    raise BackgroundError(f"{path}: no world file beside it (looked for {path.stem} + "
                          f"{wanted})")


def load_background(path: str | Path, origin: GeoOrigin, *, frame: Frame | None = None
                    ) -> Background:
    """Read a background image and place it in the local frame of ``origin``.

    Args:
        path: a PNG/JPEG with a world file beside it, or a GeoTIFF.
        origin: the scenario's geodetic origin (for images in degrees).
        frame: the world file's coordinates, ``"lonlat"`` or ``"local"``; None: degrees
            for a world file and as its tags say for a GeoTIFF.

    Raises:
        BackgroundError: a missing, unreadable or unplaceable file (nothing is drawn).
    """
    from PIL import Image, UnidentifiedImageError

    p = Path(path)
    if frame is not None and frame not in FRAMES:
        raise BackgroundError(f"frame must be one of {', '.join(FRAMES)}, got {frame!r}")
    if not p.is_file():
        raise BackgroundError(f"{p}: no such file")
    try:
        img = Image.open(p)
        img.load()
    except (UnidentifiedImageError, OSError) as exc:
        raise BackgroundError(f"{p}: not an image Pillow can read ({exc})") from None
    if img.format == "TIFF":
        wf, geographic = _geotiff(img, str(p))
        if frame is None:
            frame = "lonlat" if geographic else "local"
        elif frame == "lonlat" and not geographic:
            raise BackgroundError(f"{p}: a projected GeoTIFF is not in degrees; reproject "
                                  "it to EPSG:4326 or give the local frame")
    elif img.format in ("PNG", "JPEG"):
        wp = _world_file_for(p)
        try:
            text = wp.read_text(encoding="utf-8", errors="strict")
        except (OSError, UnicodeDecodeError) as exc:
            raise BackgroundError(f"{wp}: cannot read it ({exc})") from None
        wf = parse_world_file(text, name=str(wp))
        frame = frame or "lonlat"
    else:
        raise BackgroundError(f"{p}: {img.format} images are not supported (PNG, JPEG + "
                              "world file, or GeoTIFF)")
    width, height = img.size
    # Edges of the image (outer edges of the corner pixels) in the world file's frame.
    west, east = wf.c - wf.a / 2, wf.c + wf.a * (width - 0.5)
    north, south = wf.f - wf.e / 2, wf.f + wf.e * (height - 0.5)
    if frame == "lonlat":
        lons, lats = (west, east), (south, north)
        if not all(-180.0 <= v <= 180.0 for v in lons) or not all(
                -90.0 <= v <= 90.0 for v in lats):
            raise BackgroundError(f"{p}: corners {lons} E, {lats} N are not longitudes and "
                                  "latitudes; is the world file in metres (local frame)?")
        try:
            xs, ys = origin.to_local(np.array([lats[0], lats[0], lats[1], lats[1]]),
                                     np.array([lons[0], lons[1], lons[0], lons[1]]))
        except ValueError as exc:
            raise BackgroundError(f"{p}: {exc}") from None
        extent = (float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max()))
    else:
        extent = (min(west, east), min(south, north), max(west, east), max(south, north))
    cx, cy = (extent[0] + extent[2]) / 2, (extent[1] + extent[3]) / 2
    if math.hypot(cx, cy) > MAX_DISTANCE_M:
        raise BackgroundError(
            f"{p}: the image's centre lies {math.hypot(cx, cy) / 1000:.0f} km from the "
            f"scenario's origin ({origin.lat_deg:.5f}, {origin.lon_deg:.5f}); it must be "
            f"within {MAX_DISTANCE_M / 1000:.0f} km")
    rgb = img.convert("RGB")
    if wf.a < 0:
        rgb = rgb.transpose(Image.Transpose.FLIP_LEFT_RIGHT)
    if wf.e > 0:  # rows run south to north: turn it north-up
        rgb = rgb.transpose(Image.Transpose.FLIP_TOP_BOTTOM)
    if max(rgb.size) > MAX_SIDE_PX:
        rgb.thumbnail((MAX_SIDE_PX, MAX_SIDE_PX))
    return Background(np.asarray(rgb, dtype=np.uint8), extent, str(p))


def write_world_file(path: str | Path, *, west: float, north: float, pixel_x: float,
                     pixel_y: float) -> Path:
    """Write a north-up world file for an image whose top-left corner (outer edge) is at
    (``west``, ``north``) with pixels ``pixel_x`` wide and ``pixel_y`` tall (frame units)."""
    p = Path(path)
    terms = (pixel_x, 0.0, 0.0, -pixel_y, west + pixel_x / 2, north - pixel_y / 2)
    p.write_text("".join(f"{v!r}\n" for v in terms), encoding="utf-8")
    return p
