"""The map's pure helpers: scale bar, distance and bearing, label placement, colours."""

from __future__ import annotations

import colorsys
import math

import numpy as np
import pytest

from console.agents.geodesy import GeoOrigin
from console.runtime import Simulation
from console.scenarios import available, scenario_class
from console.server.runner import make_simulation
from console.server.ui import map as map_module
from console.server.ui import panels
from console.server.ui.geo import (
    distance_bearing,
    metres_per_pixel,
    nice_length,
    position_text,
    scale_bar,
)
from console.server.ui.labels import RINGS, any_overlap, label_size, place_labels


@pytest.mark.parametrize(("at_most", "nice"), [
    (173.0, 100.0), (199.99, 100.0), (200.0, 200.0), (499.0, 200.0), (500.0, 500.0),
    (999.0, 500.0), (1.0, 1.0), (0.3, 0.2), (0.07, 0.05), (12_345.0, 10_000.0)])
def test_nice_length_is_the_largest_1_2_5_length_that_fits(at_most: float,
                                                          nice: float) -> None:
    assert nice_length(at_most) == pytest.approx(nice)


def test_nice_length_of_nothing_is_zero() -> None:
    for v in (0.0, -3.0, math.nan, math.inf):
        assert nice_length(v) == 0.0


def test_scale_bar_fits_and_names_its_length() -> None:
    for mpp in np.geomspace(0.01, 500.0, 60):
        sb = scale_bar(float(mpp), 140.0)
        assert 140.0 / 2.5 - 1e-6 <= sb.pixels <= 140.0 + 1e-6  # 1-2-5: never < 40 %
        assert sb.length_m == pytest.approx(sb.pixels * mpp)
    assert scale_bar(0.5, 140.0).text == "50 m"
    assert scale_bar(20.0, 140.0).text == "2 km"
    with pytest.raises(ValueError, match="positive"):
        scale_bar(0.0)


def test_metres_per_pixel_of_a_camera_looking_down() -> None:
    # 100 m up with a 90° field of view sees 200 m over the canvas height.
    assert metres_per_pixel(100.0, math.pi / 2, 800.0) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="image_height_px"):
        metres_per_pixel(100.0, 1.0, 0.0)


def test_distance_and_nautical_bearing() -> None:
    assert distance_bearing((0, 0), (0, 10)) == pytest.approx((10.0, 0.0))
    assert distance_bearing((0, 0), (10, 0)) == pytest.approx((10.0, 90.0))
    assert distance_bearing((0, 0), (0, -10)) == pytest.approx((10.0, 180.0))
    assert distance_bearing((5, 5), (2, 9)) == pytest.approx(
        (5.0, math.degrees(math.atan2(-3, 4)) % 360))


def test_position_text_gives_metres_and_lat_lon_from_the_origin() -> None:
    o = GeoOrigin(42.358, -71.087)
    assert position_text(0.0, 0.0, o) == "x 0.0 m E, y 0.0 m N · 42.358000° N, 71.087000° W"
    north = position_text(0.0, 1000.0, o)
    lat = float(north.split("· ")[1].split("°")[0])
    assert lat == pytest.approx(42.358 + 1000.0 / 111_090.0, abs=2e-5)  # ~111 km per degree
    assert position_text(3.0, 4.0, None) == "x 3.0 m E, y 4.0 m N"


def _hvu_labels() -> tuple[np.ndarray, list[str]]:
    sim = make_simulation("hvu", 0)
    snap = sim.snapshot()
    objs = snap["world"]["objects"]
    xy = np.array([[v["x"], v["y"]] for v in snap["fleet"]]
                  + [[o["x"], o["y"]] for o in objs])
    return xy, [v["name"] for v in snap["fleet"]] + [o["name"] for o in objs]


@pytest.mark.parametrize("suffix", ["", " ◌ isolated"])
def test_hvu_start_labels_do_not_overlap_each_other_or_hulls(suffix: str) -> None:
    xy, names = _hvu_labels()
    boat = map_module.boat_length_for(make_simulation("hvu", 0).snapshot())
    font = map_module.LABEL_HEIGHT * boat
    sizes = [label_size(n + suffix, font) for n in names]
    boxes = place_labels(xy, sizes, hull_radius=0.55 * boat)
    assert not any_overlap(boxes)
    r = 0.55 * boat
    for b in boxes:  # ... nor covers any hull's centre (two hulls here touch each other)
        for x, y in xy:
            assert not (b.x0 < x < b.x1 and b.y0 < y < b.y1)
    # each label sits beside its own hull (at most the farthest ring out)
    far = RINGS[-1] * r
    for (x, y), b, (w, h) in zip(xy, boxes, sizes, strict=True):
        cx, cy = b.centre
        assert abs(cx - x) <= w / 2 + far + 1e-9 and abs(cy - y) <= h / 2 + far + 1e-9


def test_crowded_labels_overlap_least() -> None:
    # Nine boats on top of one another cannot all be clear; none may be skipped.
    boxes = place_labels(np.zeros((9, 2)), [(4.0, 1.0)] * 9, hull_radius=1.0)
    assert len(boxes) == 9
    with pytest.raises(ValueError, match="sizes"):
        place_labels(np.zeros((2, 2)), [(1.0, 1.0)], hull_radius=1.0)


def _hue(rgb: tuple[int, int, int]) -> tuple[float, float]:
    h, _, s = colorsys.rgb_to_hls(*(c / 255.0 for c in rgb))
    return h * 360.0, s


def _hue_distance(a: float, b: float) -> float:
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


MIN_HUE_GAP = 20.0
"""Degrees of hue between an option's colour and anything else coloured on the map."""


def _chromatic(rgb: tuple[int, int, int]) -> bool:
    _, s = _hue(rgb)
    return s > 0.25 and max(rgb) - min(rgb) > 40


@pytest.mark.parametrize("name", sorted(available()))
def test_marks_and_objects_never_take_an_options_hue(name: str) -> None:
    sim: Simulation = make_simulation(name, 0)
    options = [map_module.hex_rgb(c) for c in sim.scenario.option_colors[
        : len(sim.scenario.options)]]
    option_hues = [_hue(c)[0] for c in options if _chromatic(c)]
    marks = [map_module.MARK_LOST, map_module.MARK_HELD, map_module.MARK_ISOLATED,
             map_module.MARK_SELECTED, map_module.RING_COLOR, map_module.EDGE_COLOR]
    world = sim.snapshot()["world"]
    objects = [map_module.hex_rgb(o["color"]) for o in world.get("objects") or []
               if "color" in o]
    # every kind the legend names (HVU intruders, CTF's red team, seek-and-sample points)
    objects += [map_module.hex_rgb(c) for _, c in scenario_class(name).legend_markers]
    for rgb in marks + objects:
        if not _chromatic(rgb):
            continue
        for h in option_hues:
            assert _hue_distance(_hue(rgb)[0], h) >= MIN_HUE_GAP, (name, rgb, h)


@pytest.mark.parametrize("name", sorted(available()))
def test_plot_lines_never_take_an_options_hue(name: str) -> None:
    colors = list(scenario_class(name).option_colors)
    palette = panels.agent_palette(colors)
    assert len(palette) >= 8
    option_hues = [_hue(map_module.hex_rgb(c))[0] for c in colors
                   if _chromatic(map_module.hex_rgb(c))]
    for c in palette:
        rgb = map_module.hex_rgb(c)
        if _chromatic(rgb):
            assert all(_hue_distance(_hue(rgb)[0], h) >= MIN_HUE_GAP for h in option_hues), c


def test_legend_shows_each_kind_of_intruder_in_its_map_colour() -> None:
    hvu = scenario_class("hvu")
    assert {c for _, c in hvu.legend_markers} >= {hvu.INTRUDER_KNOWN, hvu.INTRUDER_UNKNOWN}
    html = panels.legend_html(list(hvu.options), list(hvu.option_colors),
                              markers=hvu.legend_markers)
    for label, color in hvu.legend_markers:
        assert label in html and color in html


def test_legend_items_wrap_whole() -> None:
    """A narrow panel breaks the legend between items, never inside one ("comm range"
    used to wrap after "comm"): every chip and its label sit in one nowrap span."""
    import re

    html = panels.legend_html(["attack", "defend"], ["#ff9900", "#229944"])
    units = re.findall(r'<span class="cbpa-nowrap">(.*?</span>[^<]*)</span>', html)
    labels = [re.sub(r"<[^>]+>", "", u).strip() for u in units]
    assert labels == ["attack", "defend", "undecided (pale)", "stale (link lost)",
                      "no link", "hold", "isolated", "comm range"]
    assert all(u.startswith('<span class="cbpa-swatch') for u in units)


def test_plot_axes_write_ticks_in_a_margin() -> None:
    from console.server.ui import axes

    assert axes.ticks(0.0, 2.04, 6) == pytest.approx([0.0, 0.4, 0.8, 1.2, 1.6, 2.0])
    assert axes.tick_text(-0.4) == "−0.4" and axes.tick_text(1e-15) == "0"
    plot = np.full((220, 360, 3), 255, np.uint8)
    out = axes.cartesian(plot, (0.0, 2.0, -1.0, 1.0), pad=6, xlabel="u (1/s)", ylabel="z")
    assert out.shape[0] > 220 and out.shape[1] > 360
    left = out[:, :40]
    below = out[-30:, :]
    assert (left < 128).any() and (below < 128).any()  # tick labels were drawn
    polar = axes.polar(np.full((220, 220, 3), 200, np.uint8), 2.0)
    assert polar.shape == (280, 280, 3)
    assert (polar[:30] < 128).any()  # "0°" above the rim
