"""Regenerate the console screenshots in this folder (headless Chromium, HVU scenario).

Run ``python docs/screenshots/capture.py`` (``… capture.py alerts``: the Fleet and
Alerts tabs only); needs Playwright and ``/usr/bin/chromium``.
"""

from __future__ import annotations

import contextlib
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from console.commands import AddIntruder, CutComms, Hold, Warp
from console.server.app import ConsoleServer
from console.server.runner import Runner, make_simulation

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


if __name__ == "__main__":
    import sys

    if sys.argv[1:] == ["alerts"]:
        alerts()
    else:
        main()
