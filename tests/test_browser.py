"""The console in a real browser: Playwright driving Debian's headless Chromium.

Checks happen server-side (viser's websocket lives in a Web Worker that Playwright's
network events do not see) and on screenshot pixels (a blank canvas fails). Waits are
bounded polls, never fixed sleeps. Set ``CBPA_SCREENSHOTS=DIR`` to keep the screenshots.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import re
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import ActionDemo, make_action_sim

from console.commands import Resume, Warp
from console.runtime import Simulation
from console.server.app import ConsoleServer
from console.server.runner import Runner

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
VIEWPORT = {"width": 1600, "height": 900}
LOADED_S = float(os.environ.get("CBPA_BROWSER_TIMEOUT_S", "120"))
"""Generous bound (s) on each wait of the multi-browser tests: on a loaded machine (load
8–16 on 2 cores) a page takes tens of seconds to become usable and a click seconds to
reach the server. Waits are conditions; this only bounds a failure."""


def wait_until(pred: Callable[[], Any], timeout: float = 30.0, what: str = "condition") -> Any:
    """Poll ``pred`` until it returns something truthy; fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = pred()
        if value is not None and value is not False and (
                isinstance(value, np.ndarray) or value):
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)


def pixels(png: bytes) -> np.ndarray:
    """A screenshot as (H, W, 3) uint8."""
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def hue_mask(img: np.ndarray, color: str, *, tol: float = 0.035) -> np.ndarray:
    """Pixels with the hue of ``color`` and clear saturation (shading changes value)."""
    from matplotlib.colors import rgb_to_hsv, to_rgb

    target = rgb_to_hsv(np.array(to_rgb(color)))[0]
    hsv = rgb_to_hsv(img.astype(float) / 255.0)
    dh = np.abs(hsv[..., 0] - target)
    dh = np.minimum(dh, 1.0 - dh)
    return (dh < tol) & (hsv[..., 1] > 0.35) & (hsv[..., 2] > 0.2)


@contextlib.contextmanager
def serve_console(sim: Simulation) -> Iterator[ConsoleServer]:
    """The console on ``sim`` at real time, on free loopback ports, stopped afterwards."""
    server = ConsoleServer(Runner(sim, warp=1.0), port=0, api_port=0).start()
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="module")
def console() -> Iterator[ConsoleServer]:
    with serve_console(make_action_sim()) as server:
        yield server


@contextlib.contextmanager
def open_console_page(console: ConsoleServer) -> Iterator[Any]:
    """Headless Chromium on ``console``'s UI, connected and showing its status line."""
    if not os.path.exists(CHROMIUM):
        pytest.skip(f"{CHROMIUM} is not installed (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install playwright)")
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, args=FLAGS, headless=True, viewport=VIEWPORT)
        try:
            pg = ctx.new_page()
            pg.set_default_timeout(LOADED_S * 1000)
            pg.goto(console.urls.ui)
            # Bounded, and long enough for a first load on a busy machine (seek_sample's
            # took over 30 s at load 13).
            wait_until(lambda: console.viser.get_clients(), LOADED_S,
                       "the browser to connect")
            pg.locator("[data-testid=status]").wait_for(timeout=LOADED_S * 1000)
            yield pg
        finally:
            ctx.close()


@pytest.fixture(scope="module")
def page(console: ConsoleServer) -> Iterator[Any]:
    with open_console_page(console) as pg:
        yield pg


def shot(page: Any, name: str) -> np.ndarray:
    """Screenshot the page; keep it under $CBPA_SCREENSHOTS when that is set."""
    png = page.screenshot()
    keep = os.environ.get("CBPA_SCREENSHOTS")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        Path(keep, f"{name}.png").write_bytes(png)
    return pixels(png)


def selected(console: ConsoleServer) -> list[int]:
    """The vehicles the connected browsers have selected (their own view state)."""
    assert console.ui is not None
    return [v.state.selected for v in console.ui.views.values() if v.state.selected is not None]


def canvas_box(page: Any) -> dict[str, float]:
    return page.locator("canvas").first.bounding_box()


def crop(img: np.ndarray, box: dict[str, float]) -> np.ndarray:
    x0, y0 = int(box["x"]), int(box["y"])
    return img[y0:y0 + int(box["height"]), x0:x0 + int(box["width"])]


def test_page_renders_the_fleet(page: Any, console: ConsoleServer) -> None:
    colors = ActionDemo.option_colors

    def boats_drawn() -> np.ndarray | None:
        img = shot(page, "01-fleet")
        area = crop(img, canvas_box(page))
        counts = [int(hue_mask(area, c).sum()) for c in colors]
        return img if sum(counts) > 60 else None

    img = wait_until(boats_drawn, 40, "option-coloured boats on the map")
    area = crop(img, canvas_box(page))
    assert area.std() > 5, "the map canvas is blank"
    # The fleet is five boats, not a flood of colour: the counts stay small.
    assert sum(int(hue_mask(area, c).sum()) for c in colors) < 0.05 * area.shape[0] * area.shape[1]
    assert "demo" in page.locator("[data-testid=status]").inner_text()
    # the console's stylesheet (static/console.css) reached the page and styles its panels
    # (polled: the status panel's element is replaced at every refresh)
    wait_until(lambda: page.evaluate(
        "() => { const e = document.querySelector('[data-testid=status]');"
        " return e !== null && getComputedStyle(e).fontFamily.includes('system-ui'); }"),
        30, "the console's stylesheet on the status panel")


def test_click_on_map_drops_an_intruder_where_clicked(page: Any,
                                                      console: ConsoleServer) -> None:
    scenario = console.runner.sim.scenario
    box = canvas_box(page)

    def target_px() -> tuple[float, float] | None:
        area = crop(shot(page, "02-before-click"), box).astype(int)
        m = (area[..., 0] > 200) & (area[..., 1] < 90) & (area[..., 2] > 200)
        if m.sum() < 20:
            return None
        ys, xs = np.nonzero(m)
        return box["x"] + (xs.min() + xs.max()) / 2, box["y"] + (ys.min() + ys.max()) / 2

    x, y = wait_until(target_px, 30, "the magenta click target on the map")
    page.mouse.click(x, y)
    wait_until(lambda: scenario.intruders, 30, "the intruder to reach the server")
    got = scenario.intruders[-1]
    tx, ty = ActionDemo.TARGET
    assert np.hypot(got["x"] - tx, got["y"] - ty) < 2.0, (got, ActionDemo.TARGET)
    assert console.runner.sim.events[-1]["command"]["kind"] == "add_intruder"
    page.get_by_text("Events", exact=True).first.click()
    page.locator("[data-testid=events]").get_by_text("add_intruder").first.wait_for()
    shot(page, "03-intruder-dropped")


def test_attention_slider_changes_u_on_the_server(page: Any, console: ConsoleServer) -> None:
    sim = console.runner.sim
    assert np.allclose(sim.params.u_static, 2.0)
    page.get_by_text("Tune", exact=True).first.click()
    label = page.locator("label", has_text="u (static attention)").first
    slider_id = label.get_attribute("for")
    track = page.locator(f'[id="{slider_id}"] .mantine-Slider-track').first
    def moved() -> bool:
        # Click (again) until the server has it: the same point sets the same value, and a
        # click before the tab has laid out its slider is otherwise lost.
        if abs(float(sim.params.u_static[0]) - 2.0) > 0.5:
            return True
        b = track.bounding_box()
        if b is not None:
            page.mouse.click(b["x"] + 0.8 * b["width"], b["y"] + b["height"] / 2)
        time.sleep(1.0)
        return abs(float(sim.params.u_static[0]) - 2.0) > 0.5

    wait_until(moved, LOADED_S, "the new attention on the server")
    assert np.allclose(sim.params.u_static, sim.params.u_static[0])  # fleet-wide
    assert 3.5 < float(sim.params.u_static[0]) <= 5.0
    wait_until(lambda: all(abs(v["u"] - sim.params.u_static[0]) < 1e-9
                           for v in console.runner.latest_snapshot()["fleet"]), 10,
               "u in the snapshot")
    shot(page, "04-tuned")


def test_migration_button_reaches_the_server(page: Any, console: ConsoleServer) -> None:
    scenario = console.runner.sim.scenario
    page.get_by_text("Run", exact=True).first.click()
    page.get_by_role("button", name="Send “migrate” signal").click()
    wait_until(lambda: scenario.signals_received, 30, "the signal on the server")
    assert scenario.signals_received[-1][0] == "migrate"


def test_pause_stops_sim_time(page: Any, console: ConsoleServer) -> None:
    runner = console.runner
    page.get_by_role("button", name="Pause", exact=True).click()
    wait_until(lambda: runner.paused, 30, "the clock to pause")
    t0 = runner.latest_snapshot()["t"]
    with pytest.raises(TimeoutError):
        runner.wait_for(lambda s: s["t"] > t0, timeout=1.5)
    assert runner.sim.t == t0
    page.locator("[data-testid=status]").get_by_text("paused").wait_for()
    shot(page, "05-paused")
    page.get_by_role("button", name="Resume", exact=True).click()
    runner.wait_for(lambda s: s["t"] > t0, timeout=30)


def test_vehicle_tab_cuts_comms_and_holds_the_fleet(page: Any,
                                                     console: ConsoleServer) -> None:
    sim = console.runner.sim
    page.get_by_text("Vehicle", exact=True).first.click()
    _pick(page, "Vehicle", "cal")
    wait_until(lambda: selected(console) == [2], 30, "the selection")
    page.get_by_role("button", name="Cut comms").click()
    wait_until(lambda: bool(sim.radio_cut[2]), 30, "the radio cut")
    page.get_by_text("Inspector", exact=True).first.click()
    page.locator("[data-testid=inspector]").get_by_text("radio cut").wait_for()
    page.get_by_role("button", name="Restore comms").click()
    wait_until(lambda: not sim.radio_cut.any(), 30, "the radio restored")
    page.get_by_role("button", name="HOLD whole fleet…").click()
    page.get_by_role("button", name="HOLD all vehicles").click()
    wait_until(lambda: bool(sim.held.all()), 30, "the fleet hold")
    page.get_by_role("button", name="Release whole fleet").click()
    wait_until(lambda: not sim.held.any(), 30, "the release")
    shot(page, "06-vehicle-tab")
    page.get_by_text("Run", exact=True).first.click()


def click_until(button: Any, done: Callable[[], bool], what: str,
                timeout: float = LOADED_S, every: float = 10.0) -> None:
    """Click ``button`` until ``done()`` holds (the server saw it); fail after ``timeout``.

    A click the browser made before its websocket had caught up can be lost on a loaded
    machine; clicking again is safe for the idempotent clock buttons this is used with.
    """
    deadline = time.monotonic() + timeout
    while True:
        button.click(timeout=max(1.0, deadline - time.monotonic()) * 1000)
        next_try = min(deadline, time.monotonic() + every)
        while time.monotonic() < next_try:
            if done():
                return
            time.sleep(0.05)
        if time.monotonic() >= deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")


def test_two_browsers_share_one_console(page: Any, console: ConsoleServer) -> None:
    runner = console.runner
    ms = LOADED_S * 1000
    # The second browser shares the first one's context: its own page, its own socket.
    other = page.context.new_page()
    other.set_default_timeout(ms)
    other.set_default_navigation_timeout(ms)
    try:
        if runner.paused:  # whatever an earlier test left: start from a running clock
            runner.submit(Resume()).result(30)
        other.goto(console.urls.ui)
        other.locator("[data-testid=status]").get_by_text("running").wait_for(timeout=ms)
        wait_until(lambda: len(console.viser.get_clients()) >= 2, LOADED_S,
                   "the second browser")
        click_until(other.get_by_role("button", name="Pause", exact=True),
                    lambda: runner.paused, "the second browser's pause")
        # The first browser shows what the second one did.
        page.locator("[data-testid=status]").get_by_text("paused").wait_for(timeout=ms)
        page.get_by_text("Events", exact=True).first.click(timeout=ms)
        page.locator("[data-testid=events]").get_by_text("pause").first.wait_for(timeout=ms)
        page.get_by_text("Run", exact=True).first.click(timeout=ms)
        click_until(page.get_by_role("button", name="Resume", exact=True),
                    lambda: not runner.paused, "the first browser's resume")
        other.locator("[data-testid=status]").get_by_text("running").wait_for(timeout=ms)
    finally:
        other.close()


def _pick(page: Any, label: str, option: str) -> None:
    """Choose ``option`` in the dropdown labelled ``label``."""
    field_id = page.locator("label").filter(
        has_text=re.compile(rf"^{re.escape(label)}$")).first.get_attribute("for")
    page.locator(f'[id="{field_id}"]').click()
    page.get_by_role("option", name=option, exact=True).click()


@pytest.mark.skipif("hvu" not in __import__("console.scenarios").scenarios.available(),
                    reason="the HVU scenario is not installed")
def test_switch_to_hvu_and_an_intruder_raises_intercept_opinion(
        page: Any, console: ConsoleServer) -> None:
    runner = console.runner
    page.get_by_text("Run", exact=True).first.click()
    _pick(page, "Scenario", "hvu")
    page.get_by_role("button", name="Reset run").click()
    wait_until(lambda: runner.sim.scenario.name == "hvu", 30, "the switch to hvu")
    wait_until(lambda: console.ui.map.extent[2] - console.ui.map.extent[0] > 500, 30,
               "the HVU map")
    runner.submit(Warp(factor=5.0)).result(10)
    sim = runner.sim
    intercept = sim.scenario.options.index("intercept")
    box = canvas_box(page)

    def drops() -> list[dict[str, Any]]:
        return [e["command"] for e in runner.sim.events
                if e["command"]["kind"] == "add_intruder"]

    def click_until_dropped(px: float, py: float
                            ) -> tuple[tuple[float, float], tuple[float, float]]:
        """Click (nudging right when a boat is hit); (pixel clicked, intruder's point)."""
        for k in range(6):
            for view in console.ui.views.values():  # a stale selection must not count
                view.select(None)
            n = len(drops())
            at = (px + 9 * k, py)
            page.mouse.click(*at)
            wait_until(lambda n=n: len(drops()) > n or selected(console), 30,
                       "the click to land")
            if len(drops()) > n:
                cmd = drops()[n]
                return at, (cmd["x"], cmd["y"])
        pytest.fail("every click landed on a boat")

    z_before = float(runner.sim.Z[:, intercept].max())  # no intruder yet
    # Two clicks calibrate the top-down view (north up): world = a + s·px, b − s·py.
    p1 = (box["x"] + 0.30 * box["width"], box["y"] + 0.25 * box["height"])
    p2 = (box["x"] + 0.70 * box["width"], box["y"] + 0.80 * box["height"])
    p1, w1 = click_until_dropped(*p1)
    p2, w2 = click_until_dropped(*p2)
    s = (w2[0] - w1[0]) / (p2[0] - p1[0])
    assert s > 0 and abs((w1[1] - w2[1]) / (p2[1] - p1[1]) - s) < 0.05 * s
    # Now drop one 40 m from a protector: well inside the intercept input's range, on the
    # side farthest from every boat (the fleet sits within tens of metres of the HVU, so
    # a fixed side can fall on another hull, and a click on a hull selects it).
    fleet = runner.latest_snapshot()["fleet"]
    v = fleet[0]
    hulls = np.array([(b["x"], b["y"]) for b in fleet])
    sides = [(v["x"] + 40.0 * math.sin(a), v["y"] + 40.0 * math.cos(a))
             for a in np.linspace(0.0, 2.0 * math.pi, 16, endpoint=False)]
    target = max(sides, key=lambda q: float(np.min(np.hypot(*(hulls - q).T))))
    px = p1[0] + (target[0] - w1[0]) / s
    py = p1[1] - (target[1] - w1[1]) / s
    click_until_dropped(px, py)
    wait_until(lambda: float(runner.sim.Z[:, intercept].max()) > max(z_before, 0.0) + 0.2,
               LOADED_S, "some protector's intercept opinion to rise")
    shot(page, "07-hvu-intercept")
