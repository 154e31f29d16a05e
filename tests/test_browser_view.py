"""Per-operator view state in real browsers: own selections, follow, keys, replay scrubs.

Same set-up as ``test_browser.py`` (Playwright, Debian's headless Chromium); checks are
made on the server side (each browser's :class:`~console.server.ui.view.ClientView`,
the camera each browser reports) with bounded polls, and on screenshot pixels.
"""

from __future__ import annotations

import contextlib
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_browser import (  # the action-demo console and one browser page on it
    LOADED_S,
    _pick,
    canvas_box,
    console,
    crop,
    page,
    shot,
    wait_until,
)

from console.commands import Pause, Resume, Warp
from console.runtime import Simulation
from console.scenarios import make_scenario
from console.server.app import ConsoleServer
from console.server.recording.log import RunLog, open_log
from console.server.recording.recorder import Recorder
from console.server.recording.replay import ReplaySource
from console.server.ui.map import TRAIL_PERIOD_S
from console.server.ui.view import ClientView

pytestmark = pytest.mark.browser
__all__ = ["console", "page"]  # fixtures, used by name


def views(console: ConsoleServer) -> list[ClientView]:
    assert console.ui is not None
    return list(console.ui.views.values())


def inspector_name(page: Any) -> str:
    page.get_by_text("Inspector", exact=True).first.click()
    box = page.locator("[data-testid=inspector] .cbpa-title")
    box.first.wait_for(timeout=LOADED_S * 1000)
    return str(box.first.inner_text())


def test_two_browsers_keep_their_own_selection(page: Any, console: ConsoleServer) -> None:
    names = [v["name"] for v in console.runner.latest_snapshot()["fleet"]]
    ms = LOADED_S * 1000
    other = page.context.new_page()
    other.set_default_timeout(ms)
    try:
        other.goto(console.urls.ui)
        other.locator("[data-testid=status]").wait_for(timeout=ms)
        wait_until(lambda: len(views(console)) >= 2, LOADED_S, "a view for each browser")
        for pg, name in ((page, names[1]), (other, names[3])):
            pg.get_by_text("Vehicle", exact=True).first.click()
            _pick(pg, "Vehicle", name)
        wait_until(lambda: sorted(v.state.selected for v in views(console)
                                  if v.state.selected is not None) == [1, 3], LOADED_S,
                   "each browser's own selection on the server")
        # Each inspector shows its own browser's vehicle, not the last one picked anywhere.
        wait_until(lambda: names[1] in inspector_name(page), LOADED_S, "page 1's inspector")
        wait_until(lambda: names[3] in inspector_name(other), LOADED_S, "page 2's inspector")
        assert names[3] not in inspector_name(page) and names[1] not in inspector_name(other)
        # Esc in one browser clears its selection and leaves the other one's alone.
        _blur(page)
        mine = next(v for v in views(console) if v.state.selected == 1)
        theirs = next(v for v in views(console) if v.state.selected == 3)

        def cleared() -> bool:
            page.keyboard.press("Escape")
            return mine.state.selected is None
        wait_until(cleared, LOADED_S, "Esc to clear page 1's selection")
        assert theirs.state.selected == 3
        other.get_by_text("Inspector", exact=True).first.click()
        shot(other, "view-two-browsers")
    finally:
        other.close()
    # The closed browser's view is freed (no leak over connects and disconnects).
    wait_until(lambda: len(views(console)) == 1, LOADED_S, "the second view to be dropped")


def _blur(page: Any) -> None:
    page.evaluate("() => { if (document.activeElement) document.activeElement.blur(); }")


def test_keys_pause_warp_follow_and_clear(page: Any, console: ConsoleServer) -> None:
    runner = console.runner
    if runner.paused:
        runner.submit(Resume()).result(30)
    runner.submit(Warp(factor=2.0)).result(30)
    [view] = views(console)
    page.get_by_text("Vehicle", exact=True).first.click()
    _pick(page, "Vehicle", runner.latest_snapshot()["fleet"][0]["name"])
    wait_until(lambda: view.state.selected == 0, LOADED_S, "the selection")
    _blur(page)

    def press_until(key: str, done: Any, what: str) -> None:
        def attempt() -> bool:
            if done():
                return True
            page.keyboard.press(key)
            try:
                wait_until(done, 10, what)
            except pytest.fail.Exception:
                return False
            return True
        wait_until(attempt, LOADED_S, what)

    press_until("=", lambda: runner.latest_snapshot()["clock"]["warp"] == 5.0, "+ to warp 5×")
    press_until("-", lambda: runner.latest_snapshot()["clock"]["warp"] == 2.0, "− to warp 2×")
    press_until("Space", lambda: runner.paused, "space to pause")
    press_until("Space", lambda: not runner.paused, "space to resume")
    press_until("f", lambda: view.state.follow, "f to follow")

    # Following: the camera this browser reports comes back onto the vehicle after the
    # operator pans away, and stays on it as it moves.
    runner.submit(Warp(factor=5.0)).result(30)
    track: list[tuple[float, np.ndarray]] = []

    def on_target() -> bool:
        # The browser reports its camera with some delay on a loaded machine: the camera
        # must be on the vehicle as it was within the last few seconds.
        v = runner.latest_snapshot()["fleet"][0]
        now = time.monotonic()
        track.append((now, np.array([v["x"], v["y"]])))
        recent = [p for w, p in track if now - w < 5.0]
        look = np.asarray(view.client.camera.look_at)[:2]
        return min(float(np.hypot(*(look - p))) for p in recent) < 2.0

    wait_until(on_target, LOADED_S, "the camera on the vehicle")
    cam = view.client.camera
    cam.position = np.asarray(cam.position) + np.array([80.0, 60.0, 0.0])  # a pan away
    wait_until(lambda: not on_target(), LOADED_S, "the pan to reach the browser")
    wait_until(on_target, LOADED_S, "the camera back on the vehicle")
    t0 = runner.latest_snapshot()["t"]
    wait_until(lambda: runner.latest_snapshot()["t"] > t0 + 10.0 and on_target(), LOADED_S,
               "the camera still on the vehicle 10 sim-seconds later")
    img = crop(shot(page, "view-follow"), canvas_box(page))
    assert img.std() > 5, "the map canvas is blank"
    press_until("Escape", lambda: view.state.selected is None, "Esc to clear the selection")
    assert not view.state.follow  # nothing selected, nothing followed
    runner.submit(Warp(factor=1.0)).result(30)
    page.get_by_text("Help", exact=True).first.click()
    page.locator("[data-testid=help]").get_by_text("follow the selected vehicle").wait_for()
    shot(page, "view-help")


def test_the_fleet_tabs_select_sets_the_clicking_browsers_selection(
        page: Any, console: ConsoleServer) -> None:
    [view] = views(console)
    view.select(None)
    assert console.ui is not None
    table = console.ui.fleet_table
    console.runner.submit(Pause()).result(30)  # the rows keep their order (attention first)
    try:
        page.get_by_text("Fleet", exact=True).first.click()
        wait_until(lambda: len(table.shown) > 1, LOADED_S, "the Fleet table's rows")
        row = page.get_by_role("button", name="Select", exact=True).nth(1)
        row.wait_for(timeout=LOADED_S * 1000)
        want = table.shown[1]
        row.click()
        wait_until(lambda: view.state.selected == want, LOADED_S,
                   "the second row's vehicle selected in this browser's view")
    finally:
        console.runner.submit(Resume()).result(30)
        view.select(None)


# -- replay -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 300 s demo run (so the plots' 120 s window can be full at a scrub position)."""
    path = tmp_path_factory.mktemp("view") / "demo.mcap"
    sim = Simulation(make_scenario("demo", overrides={"boats": 4}), seed=3)
    rec = Recorder.for_simulation(sim, path)
    while sim.t < 300.0:
        sim.tick()
    rec.close()
    return path


@contextlib.contextmanager
def replay_page(browser_page: Any, path: Path) -> Iterator[tuple[Any, Any, Any]]:
    """The replay viewer on ``path`` and a page on it in ``browser_page``'s browser:
    (page, ReplayConsole, log)."""
    from console.server.ui.replay import start_replay_viewer

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = open_log(path)
    server, rc = start_replay_viewer(ReplaySource(log), port=port)
    try:
        pg = browser_page.context.new_page()
        try:
            pg.set_default_timeout(LOADED_S * 1000)
            pg.goto(f"http://127.0.0.1:{server.get_port()}")
            pg.locator("[data-testid=timeline]").wait_for()
            yield pg, rc, log
        finally:
            pg.close()
    finally:
        rc.stop()
        server.stop()


def plotted_matches_log(view: ClientView, log: RunLog, pos: float) -> bool:
    """The browser's plots hold the log's z and u over the window up to ``pos``."""
    series = view.plotted()
    if not series or len(series[0][0]) < 2:
        return False
    hist = view.ui.history
    t = np.asarray(series[0][0], dtype=float)
    first = max(log.start, pos - (hist.points - 1) * hist.period)
    if abs(t[-1] - pos) > 0.15 or abs(t[0] - first) > hist.period + 0.1:
        return False  # not yet rebuilt at this position
    assert np.all(np.diff(t) < 1.5 * hist.period), "a gap: the plot would draw a ramp"
    k = np.array([log.index_at(x) for x in t])
    agents = range(len(series[0]) - 1)
    for i in agents:
        assert np.allclose(series[0][1 + i], log.z[k, i, 0], atol=1e-5)
        assert np.allclose(series[-1][1 + i], log.u[k, i], atol=1e-5)
    return True


def trails_match_log(rc: Any, log: RunLog, pos: float) -> bool:
    """The trails end at the log's positions at ``pos`` and jump nowhere."""
    steps = rc.ui.map.trail_steps
    if len(steps) < 5:
        return False
    end = steps[-1].segments[:, 1, :2]
    k = log.index_at(pos)
    if not np.allclose(end, np.column_stack([log.x[k], log.y[k]]), atol=3.0):
        return False
    for s in steps:  # each step is at most one trail period of motion (≤ 2 m/s)
        assert np.all(np.hypot(*(s.segments[:, 1, :2] - s.segments[:, 0, :2]).T)
                      < 4.0 * TRAIL_PERIOD_S + 1.0), "a straight jump in a trail"
    return True


def test_replay_scrub_rebuilds_plots_and_trails_from_the_log(page: Any, recorded: Path
                                                             ) -> None:
    with replay_page(page, recorded) as (page, rc, log):
        ui = rc.ui
        wait_until(lambda: ui.views, LOADED_S, "the browser's view")
        [view] = list(ui.views.values())
        # One set of timeline controls: the Timeline's, not the live Clock's as well.
        page.get_by_role("button", name="Play").first.wait_for()
        assert not page.get_by_role("button", name="Resume", exact=True).is_visible()
        assert not ui.clock_folder.visible
        # forward, back, back, forward, then one tick back (the step button)
        for target in (250.0, 140.0, 60.0, 200.0, None):
            if target is None:
                rc.on_step("◀ 1 tick")
            else:
                rc.on_scrub(target)
            pos = rc.source.position()
            wait_until(lambda pos=pos: plotted_matches_log(view, log, pos), LOADED_S,
                       f"the plots rebuilt from the log at {pos} s")
            wait_until(lambda pos=pos: trails_match_log(rc, log, pos), LOADED_S,
                       f"the trails rebuilt from the log at {pos} s")
        page.get_by_text("Opinions", exact=True).first.click()
        img = shot(page, "view-replay-scrubbed")
        assert img.std() > 5
