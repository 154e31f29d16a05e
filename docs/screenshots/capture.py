"""Regenerate the console screenshots in this folder (headless Chromium, HVU scenario).

Run ``python docs/screenshots/capture.py``; needs Playwright and ``/usr/bin/chromium``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from console.commands import AddIntruder, CutComms, Warp
from console.server.app import ConsoleServer
from console.server.runner import Runner, make_simulation

HERE = Path(__file__).parent
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def main() -> None:
    from playwright.sync_api import sync_playwright

    runner = Runner(make_simulation("hvu", 0), warp=5.0)
    server = ConsoleServer(runner, port=0, api_port=0).start()
    try:
        with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(
                profile, executable_path="/usr/bin/chromium", args=FLAGS, headless=True,
                viewport={"width": 1600, "height": 900})
            page = ctx.new_page()
            page.goto(server.urls.ui)
            page.locator("[data-testid=status]").wait_for(timeout=60_000)
            time.sleep(4.0)
            close = page.locator("button.mantine-Notification-closeButton")
            if close.count():
                close.first.click()
            runner.wait_for(lambda s: s["t"] > 40, timeout=60)
            hx, hy = (float(v) for v in runner.sim.scenario.hvu_xy)
            runner.submit(AddIntruder(x=hx + 110.0, y=hy + 90.0, heading=225.0, speed=1.0))
            runner.wait_for(lambda s: s["t"] > 60, timeout=60)
            runner.submit(Warp(factor=1.0)).result(10)
            for view in server.ui.views.values():  # this browser's own selection
                view.select(0)
            time.sleep(3.0)
            page.get_by_text("Inspector", exact=True).first.click()
            time.sleep(2.0)
            page.screenshot(path=str(HERE / "console-hvu-inspector.png"))
            page.get_by_text("Opinions", exact=True).first.click()
            time.sleep(2.0)
            page.screenshot(path=str(HERE / "console-hvu-opinions.png"))
            page.get_by_text("Bifurcation", exact=True).first.click()
            time.sleep(4.0)
            page.screenshot(path=str(HERE / "console-hvu-bifurcation.png"))
            page.get_by_text("Metrics", exact=True).first.click()
            page.get_by_text("Tune", exact=True).first.click()
            time.sleep(2.0)
            page.screenshot(path=str(HERE / "console-hvu-tune-metrics.png"))
            runner.submit(CutComms(agent=3)).result(10)  # show that the rest carry on
            page.get_by_text("Events", exact=True).first.click()
            page.get_by_text("Vehicle", exact=True).first.click()
            time.sleep(6.0)
            page.screenshot(path=str(HERE / "console-hvu-vehicle-events.png"))
            ctx.close()
    finally:
        server.stop()


if __name__ == "__main__":
    main()
