"""The field map in a real browser: the measuring tool, the scale bar, the clicked point's
coordinates, and a georeferenced background image on the map.

Same set-up as ``test_browser.py`` (Playwright, Debian's headless Chromium); checks are
made on the server side and on screenshot pixels, with bounded polls.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import make_action_sim
from test_browser import LOADED_S, canvas_box, crop, shot, wait_until

# test_browser's module fixtures: the action demo served at 1×, and Chromium on it
from test_browser import console as console
from test_browser import page as page

from console.agents.geodesy import DEFAULT_ORIGIN
from console.server.app import ConsoleServer
from console.server.runner import Runner
from console.server.ui.background import load_background, write_world_file
from console.server.ui.measure import MapReadout

pytestmark = pytest.mark.browser


def _readout(console: ConsoleServer) -> MapReadout:
    assert console.ui is not None
    return wait_until(lambda: next(iter(console.ui.readouts._by_client.values()), None),
                      LOADED_S, "the browser's map readout")


def _to_screen(console: ConsoleServer, page: Any, x: float, y: float
               ) -> tuple[float, float]:
    """Where ground point (x, y) m is on the page: a pinhole camera looking straight
    down from the browser's reported camera (independent of the server's click ray)."""
    client = next(iter(console.viser.get_clients().values()))
    cam = client.camera
    look = np.asarray(cam.look_at, dtype=float)
    height = float(np.linalg.norm(np.asarray(cam.position, dtype=float) - look))
    box = canvas_box(page)
    mpp = 2 * height * math.tan(float(cam.fov) / 2) / box["height"]
    return (box["x"] + box["width"] / 2 + (x - look[0]) / mpp,
            box["y"] + box["height"] / 2 - (y - look[1]) / mpp)


def test_measuring_tool_gives_the_distance_between_two_clicks(
        page: Any, console: ConsoleServer) -> None:
    readout = _readout(console)
    wait_until(lambda: "scale-bar" in readout.scale.content, LOADED_S,
               "the scale bar from the browser's camera")
    page.get_by_text("Measure (click two points)").click()
    wait_until(lambda: readout.measuring, LOADED_S, "the measuring tool on")
    client = next(iter(console.viser.get_clients().values()))
    look = np.asarray(client.camera.look_at, dtype=float)
    a = (float(look[0]) - 30.0, float(look[1]) - 20.0)
    b = (float(look[0]) + 40.0, float(look[1]) + 25.0)
    intruders = len(console.runner.sim.scenario.intruders)
    page.mouse.click(*_to_screen(console, page, *a))
    wait_until(lambda: len(readout.tool.points) == 1, LOADED_S, "point A on the server")
    page.mouse.click(*_to_screen(console, page, *b))
    wait_until(lambda: readout.tool.result is not None, LOADED_S, "point B on the server")
    distance, bearing = readout.tool.result
    true_d = math.hypot(b[0] - a[0], b[1] - a[1])
    assert abs(distance - true_d) < 1.0, (distance, true_d)
    assert abs(bearing - math.degrees(math.atan2(70.0, 45.0))) < 2.0
    # the operator reads it in the panel; the clicks neither dropped nor selected
    panel = page.locator("[data-testid=measure]")
    wait_until(lambda: f"{distance:.1f} m" in panel.inner_text(), LOADED_S,
               "the distance in the Map panel")
    assert len(console.runner.sim.scenario.intruders) == intruders
    view = console.ui.view_of(client)
    assert view is not None and view.state.selected is None
    where = page.locator("[data-testid=map-click]").inner_text()
    assert "m E" in where and "° N" in where and "° W" in where  # the default origin
    shot(page, "map-measure")
    page.mouse.click(*_to_screen(console, page, *a))  # a third click starts again
    wait_until(lambda: len(readout.tool.points) == 1, LOADED_S, "a new point A")
    page.evaluate("() => { if (document.activeElement) document.activeElement.blur(); }")

    def escaped() -> bool:
        page.keyboard.press("Escape")  # clears this browser's measurement (and selection)
        return readout.tool.points == [] and readout.tool.result is None
    wait_until(escaped, LOADED_S, "Esc to clear the measurement")
    assert readout.measuring  # the tool stays on
    page.get_by_text("Measure (click two points)").click()
    wait_until(lambda: not readout.measuring, LOADED_S, "the measuring tool off")


@contextlib.contextmanager
def _background_console(tmp: Path) -> Iterator[ConsoleServer]:
    from PIL import Image

    img = np.zeros((64, 64, 3), np.uint8)
    img[...] = (0, 190, 210)  # cyan: no boat, region or mark uses it
    Image.fromarray(img).save(tmp / "chart.png")
    write_world_file(tmp / "chart.pgw", west=-60.0, north=160.0, pixel_x=2.0, pixel_y=2.0)
    bg = load_background(tmp / "chart.png", DEFAULT_ORIGIN, frame="local")
    server = ConsoleServer(Runner(make_action_sim(), warp=1.0), port=0, api_port=0,
                           background=bg).start()
    try:
        yield server
    finally:
        server.stop()


def test_background_image_is_drawn_where_its_world_file_puts_it(page: Any,
                                                                tmp_path: Path) -> None:
    ms = LOADED_S * 1000
    with _background_console(tmp_path) as server:
        pg = page.context.new_page()  # one Playwright per process: a page of the same one
        try:
            pg.set_default_timeout(ms)
            pg.goto(server.urls.ui)
            wait_until(lambda: server.viser.get_clients(), LOADED_S, "the browser")
            pg.locator("[data-testid=status]").wait_for(timeout=ms)

            def drawn() -> tuple[np.ndarray, np.ndarray] | None:
                area = crop(shot(pg, "map-background"), canvas_box(pg)).astype(int)
                r, g, b = area[..., 0], area[..., 1], area[..., 2]
                cyan = (r < 60) & (g > 150) & (b > 170)
                magenta = (r > 200) & (g < 90) & (b > 200)  # the demo's target square
                return (cyan, magenta) if cyan.sum() > 500 and magenta.sum() > 20 else None

            cyan, magenta = wait_until(drawn, LOADED_S, "the cyan background on the map")

            cam = next(iter(server.viser.get_clients().values())).camera
            height = float(np.linalg.norm(np.asarray(cam.position) - np.asarray(cam.look_at)))
            mpp = 2 * height * math.tan(float(cam.fov) / 2) / canvas_box(pg)["height"]
            # The image spans x −60..68 m, y 32..160 m; the target square is centred on
            # (0, 100) m. Read the image's edges along the row and the column through the
            # target's centre (the stations' translucent boxes lie elsewhere over it).
            ys, xs = np.nonzero(magenta)
            tx, ty = (xs.min() + xs.max()) / 2, (ys.min() + ys.max()) / 2
            row = np.nonzero(cyan[round(ty)])[0]
            col = np.nonzero(cyan[:, round(tx)])[0]
            west, east = (tx - row.min()) * mpp, (row.max() + 1 - tx) * mpp
            north, south = (ty - col.min()) * mpp, (col.max() + 1 - ty) * mpp
            tol = 3 * mpp + 0.5
            assert (west, east) == pytest.approx((60.0, 68.0), abs=tol), (west, east)
            assert (north, south) == pytest.approx((60.0, 68.0), abs=tol), (north, south)
        finally:
            pg.close()
