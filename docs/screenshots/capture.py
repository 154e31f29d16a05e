"""Regenerate the console screenshots in this folder (headless Chromium, HVU scenario).

Run ``python docs/screenshots/capture.py [--view]``; needs Playwright and
``/usr/bin/chromium``. ``--view`` takes only the per-operator view shots (1366×768: two
operators with their own selections, follow, the Help tab, a replay after a scrub).
"""

from __future__ import annotations

import re
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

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


LAPTOP = {"width": 1366, "height": 768}


def _open(p: Any, profile: str, url: str) -> Any:
    ctx = p.chromium.launch_persistent_context(
        profile, executable_path="/usr/bin/chromium", args=FLAGS, headless=True,
        viewport=LAPTOP)
    page = ctx.new_page()
    page.goto(url)
    page.locator("[data-testid=status]").wait_for(timeout=120_000)
    return page


def _dismiss(page: Any) -> None:
    close = page.locator("button.mantine-Notification-closeButton")
    for k in range(close.count()):
        close.nth(k).click()


def view_shots() -> None:
    """Two operators, follow mode, the Help tab and a replay scrubbed back (1366×768)."""
    from playwright.sync_api import sync_playwright

    runner = Runner(make_simulation("hvu", 0), warp=5.0)
    server = ConsoleServer(runner, port=0, api_port=0).start()
    ui = server.ui
    assert ui is not None
    try:
        with tempfile.TemporaryDirectory() as prof_a, tempfile.TemporaryDirectory(
                ) as prof_b, sync_playwright() as p:
            a = _open(p, prof_a, server.urls.ui)
            b = _open(p, prof_b, server.urls.ui)
            runner.wait_for(lambda s: s["t"] > 90, timeout=120)
            runner.submit(Warp(factor=1.0)).result(10)
            while len(ui.views) < 2:
                time.sleep(0.1)
            for page, k in ((a, 1), (b, 5)):  # each operator selects in its own browser
                _dismiss(page)
                page.get_by_text("Vehicle", exact=True).first.click()
                field = page.locator("label").filter(has_text=re.compile("^Vehicle$"))
                page.locator(f'[id="{field.first.get_attribute("for")}"]').click()
                page.get_by_role("option", name=runner.sim.names[k], exact=True).click()
                page.get_by_text("Inspector", exact=True).first.click()
            time.sleep(6.0)
            a.screenshot(path=str(HERE / "console-view-operator-a.png"))
            b.screenshot(path=str(HERE / "console-view-operator-b.png"))
            # Operator A follows its vehicle from closer in, and opens the Help tab.
            view = next(v for v in ui.views.values() if v.state.selected == 1)
            cam = view.client.camera
            look = np.asarray(cam.look_at, dtype=float)
            cam.position = look + np.array([0.0, -0.2, 260.0])  # closer in (moves look_at)
            cam.look_at = look
            a.evaluate("() => document.activeElement && document.activeElement.blur()")
            a.keyboard.press("f")
            a.get_by_text("Help", exact=True).first.click()
            time.sleep(12.0)
            a.screenshot(path=str(HERE / "console-view-follow-help.png"))
    finally:
        server.stop()
    _replay_shot()


def _replay_shot() -> None:
    """An HVU replay scrubbed back from 240 s to 150 s: plots and trails from the log."""
    import socket

    from playwright.sync_api import sync_playwright

    from console.server.recording.log import open_log
    from console.server.recording.recorder import Recorder
    from console.server.recording.replay import ReplaySource
    from console.server.ui.replay import start_replay_viewer

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "hvu.mcap"
        sim = make_simulation("hvu", 0)
        rec = Recorder.for_simulation(sim, path)
        hx, hy = (float(v) for v in sim.scenario.hvu_xy)
        while sim.t < 260.0:
            if sim.tick_count == 400:
                cmd = AddIntruder(x=hx + 110.0, y=hy + 90.0, heading=225.0, speed=1.0)
                sim.apply(cmd)
                rec.on_command(sim, cmd)
            sim.tick()
        rec.close()
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        server, rc = start_replay_viewer(ReplaySource(open_log(path)), port=port)
        try:
            with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
                ctx = p.chromium.launch_persistent_context(
                    profile, executable_path="/usr/bin/chromium", args=FLAGS,
                    headless=True, viewport=LAPTOP)
                page = ctx.new_page()
                page.goto(f"http://127.0.0.1:{server.get_port()}")
                page.locator("[data-testid=timeline]").wait_for(timeout=120_000)
                time.sleep(4.0)
                _dismiss(page)
                rc.on_scrub(240.0)
                time.sleep(6.0)
                rc.on_scrub(150.0)  # back: the plots and trails are rebuilt, not blank
                time.sleep(8.0)
                page.screenshot(path=str(HERE / "console-replay-scrubbed.png"))
                ctx.close()
        finally:
            rc.stop()
            server.stop()


if __name__ == "__main__":
    import sys

    if "--view" in sys.argv[1:]:
        view_shots()
    else:
        main()
