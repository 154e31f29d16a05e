"""Regenerate the console screenshots in this folder (headless Chromium, HVU scenario).

Run ``python docs/screenshots/capture.py`` (all), ``… capture.py alerts`` (the Fleet and
Alerts tabs only) or ``… capture.py map`` (only the 1366 × 768 map ones); needs
Playwright and ``/usr/bin/chromium``.
"""

from __future__ import annotations

import contextlib
import math
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from console.commands import AddIntruder, CutComms, Hold, Pause, Warp
from console.server.app import ConsoleServer
from console.server.runner import Runner, make_simulation
from console.server.ui.map import frame_camera

HERE = Path(__file__).parent
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


@contextlib.contextmanager
def hvu_page(*, warp: float, viewport: dict[str, int]
             ) -> Iterator[tuple[Runner, ConsoleServer, Any]]:
    """The HVU console at ``warp`` in headless Chromium: (runner, server, page), viser's
    software-rendering notice closed; everything stopped afterwards."""
    from playwright.sync_api import Error, sync_playwright

    runner = Runner(make_simulation("hvu", 0), warp=warp)
    server = ConsoleServer(runner, port=0, api_port=0).start()
    try:
        with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(
                profile, executable_path="/usr/bin/chromium", args=FLAGS, headless=True,
                viewport=viewport)
            page = ctx.new_page()
            page.goto(server.urls.ui)
            page.locator("[data-testid=status]").wait_for(timeout=60_000)
            soft = page.locator(".mantine-Notification-root", has_text="Software WebGL")
            with contextlib.suppress(Error):  # viser's notice, when it shows
                soft.first.wait_for(timeout=10_000)
                soft.first.locator("button").first.click()
            yield runner, server, page
            ctx.close()
    finally:
        server.stop()


def tab_shot(page: Any, tab: str, name: str, *, settle_s: float = 2.0) -> None:
    """Open a tab (by its title), let it draw for ``settle_s`` s, screenshot it here."""
    page.get_by_text(tab, exact=True).first.click()
    time.sleep(settle_s)
    page.screenshot(path=str(HERE / name))


def main() -> None:
    with hvu_page(warp=5.0, viewport={"width": 1600, "height": 900}) as (runner, server, page):
        runner.wait_for(lambda s: s["t"] > 40, timeout=60)
        hx, hy = (float(v) for v in runner.sim.scenario.hvu_xy)
        runner.submit(AddIntruder(x=hx + 110.0, y=hy + 90.0, heading=225.0, speed=1.0))
        runner.wait_for(lambda s: s["t"] > 60, timeout=60)
        runner.submit(Warp(factor=1.0)).result(10)
        assert server.ui is not None
        server.ui._select(0)
        time.sleep(3.0)
        tab_shot(page, "Inspector", "console-hvu-inspector.png")
        tab_shot(page, "Opinions", "console-hvu-opinions.png")
        tab_shot(page, "Bifurcation", "console-hvu-bifurcation.png", settle_s=4.0)
        page.get_by_text("Metrics", exact=True).first.click()
        tab_shot(page, "Tune", "console-hvu-tune-metrics.png")
        runner.submit(CutComms(agent=3)).result(10)  # show that the rest carry on
        page.get_by_text("Events", exact=True).first.click()
        tab_shot(page, "Vehicle", "console-hvu-vehicle-events.png", settle_s=6.0)


def alerts() -> None:
    """The Fleet and Alerts tabs of HVU at 1366×768: an intruder detected, a boat held,
    one with its radio cut (``python docs/screenshots/capture.py alerts``)."""
    with hvu_page(warp=5.0, viewport={"width": 1366, "height": 768}) as (runner, _, page):
        runner.wait_for(lambda s: s["t"] > 20, timeout=60)
        hx, hy = (float(v) for v in runner.sim.scenario.hvu_xy)
        runner.submit(AddIntruder(x=hx + 60.0, y=hy + 50.0, heading=225.0, speed=1.0))
        runner.submit(Hold(agent=2, on=True)).result(10)
        runner.submit(CutComms(agent=4)).result(10)
        runner.wait_for(lambda s: s["t"] > 45, timeout=60)
        runner.submit(Warp(factor=1.0)).result(10)
        page.get_by_text("Re-centre map", exact=True).first.click()  # the HVU moves on
        tab_shot(page, "Fleet", "console-hvu-fleet.png", settle_s=3.0)
        tab_shot(page, "Alerts", "console-hvu-alerts.png")


def _screen(client: Any, box: dict[str, float], x: float, y: float) -> tuple[float, float]:
    """Page pixel of ground point (x, y) m under a camera looking straight down."""
    cam = client.camera
    look = [float(v) for v in cam.look_at]
    pos = [float(v) for v in cam.position]
    height = math.dist(pos, look)
    mpp = 2 * height * math.tan(float(cam.fov) / 2) / box["height"]
    return (box["x"] + box["width"] / 2 + (x - look[0]) / mpp,
            box["y"] + box["height"] / 2 - (y - look[1]) / mpp)


def _until(pred: Any, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > end:
            raise TimeoutError("the browser's click did not reach the server")
        time.sleep(0.1)


def capture_map() -> None:
    """The HVU map at a laptop's 1366 × 768, and the measuring tool on it (from the HVU to
    the farthest protector)."""
    with hvu_page(warp=10.0, viewport={"width": 1366, "height": 768}) as (
            runner, server, page):
        runner.wait_for(lambda s: s["t"] > 30, timeout=60)
        hx, hy = (float(v) for v in runner.sim.scenario.hvu_xy)
        runner.submit(AddIntruder(x=hx + 60.0, y=hy + 75.0, heading=225.0, speed=1.0))
        runner.submit(AddIntruder(x=hx - 150.0, y=hy + 40.0, heading=90.0, speed=1.0))
        runner.wait_for(lambda s: s["t"] > 70, timeout=60)
        runner.submit(Warp(factor=1.0)).result(10)
        time.sleep(4.0)
        page.screenshot(path=str(HERE / "console-hvu-map.png"))
        page.get_by_text("Measure (click two points)").click()
        client = next(iter(server.viser.get_clients().values()))
        runner.submit(Pause()).result(10)  # so the points stay where they are clicked
        snap = runner.latest_snapshot()
        hvu = next(o for o in snap["world"]["objects"] if o["kind"] == "hvu")
        boat = max(snap["fleet"], key=lambda v: math.hypot(v["x"] - hvu["x"],
                                                             v["y"] - hvu["y"]))
        # zoom in on the HVU (the scale bar follows the camera)
        frame_camera(client, [hvu["x"] - 110, hvu["y"] - 70, hvu["x"] + 110,
                              hvu["y"] + 70])
        time.sleep(3.0)
        box = page.locator("canvas").first.bounding_box()
        assert server.ui is not None
        readout = server.ui.readouts.get(client)
        assert readout is not None
        _until(lambda: readout.measuring)
        page.mouse.click(*_screen(client, box, hvu["x"], hvu["y"]))
        _until(lambda: len(readout.tool.points) == 1)
        page.mouse.click(*_screen(client, box, boat["x"], boat["y"]))
        _until(lambda: readout.tool.result is not None)
        time.sleep(2.0)
        page.screenshot(path=str(HERE / "console-hvu-measure.png"))



if __name__ == "__main__":
    shots = {"alerts": alerts, "map": capture_map}
    if sys.argv[1:] and sys.argv[1] in shots:
        shots[sys.argv[1]]()
    else:
        main()
        alerts()
        capture_map()
