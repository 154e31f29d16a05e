"""The capture-the-flag console in a real browser: field, flags, HUD, tagged and
carrying boats on the map.

Same set-up as ``test_browser.py`` (Playwright, Debian's headless Chromium); the game
state is set on the clock thread with the clock paused, so what the page must show is
known exactly.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from test_browser import (
    canvas_box,
    crop,
    hue_mask,
    open_console_page,
    serve_console,
    shot,
    wait_until,
)

from console.commands import Pause, Step, Warp
from console.runtime import Simulation
from console.scenarios.ctf.rules import BLUE, RED
from console.server.app import ConsoleServer
from console.server.runner import make_simulation

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def console() -> Iterator[ConsoleServer]:
    with serve_console(make_simulation("ctf", 0)) as server:
        yield server


@pytest.fixture(scope="module")
def page(console: ConsoleServer) -> Iterator[Any]:
    with open_console_page(console) as pg:
        yield pg


def test_field_flags_and_hud_show(page: Any, console: ConsoleServer) -> None:
    console.runner.submit(Warp(factor=4.0)).result(10)
    hud = page.locator("[data-testid=hud]")
    hud.get_by_text("game clock:").wait_for(timeout=30_000)
    hud.get_by_text("left)").wait_for(timeout=30_000)
    for text in ("score:", "grabs:", "tags:", "attack defend:", "red policy:"):
        assert hud.get_by_text(text).count() >= 1, text
    # Map labels are drawn in WebGL, not the DOM: read them on the server.
    labels = console.ui.map
    wait_until(lambda: {"blue flag", "red flag", "red-1"} <= set(labels.object_label_texts),
               30, "the flag and red boat labels")
    img = crop(shot(page, "ctf_field"), canvas_box(page))
    h, w = img.shape[:2]
    # Both halves are drawn (pale fills: bluer than the background on the left, redder
    # on the right), blue on the left of red.
    rgb = img.astype(int)
    bluish = rgb[..., 2] - rgb[..., 0] > 25
    reddish = (rgb[..., 0] - rgb[..., 2] > 8) & (rgb[..., 0] > 150)
    cols_blue = np.nonzero(bluish.sum(axis=0) > 0.2 * h)[0]
    cols_red = np.nonzero(reddish.sum(axis=0) > 0.2 * h)[0]
    assert cols_blue.size > 0.15 * w and cols_red.size > 0.15 * w
    assert np.median(cols_blue) < np.median(cols_red)
    # Our boats wear their option's colour, which is neither team's.
    sc = console.runner.sim.scenario
    boats = sum(int(hue_mask(img, c).sum()) for c in sc.option_colors)
    assert boats > 30, boats


def test_tagged_and_carrying_boats_are_marked(page: Any, console: ConsoleServer) -> None:
    runner = console.runner
    runner.submit(Pause()).result(10)

    def stage(sim: Simulation) -> tuple[str, str]:
        sc = sim.scenario
        g, n = sc.game, sc.rules.team_size
        # Each one set where it stays as set for a tick: a carrier on its own side would
        # capture, a tagged boat at its flag would untag, a carrier near an enemy could
        # be tagged; so the carriers go to the open spot of the enemy half.
        st, red = sim.state, sc.red_fleet

        def open_spot(x0: float, x1: float, others: list[tuple[float, float]]
                      ) -> tuple[float, float]:
            spots = [(x, y) for x in np.linspace(x0, x1, 9) for y in np.linspace(12, 68, 8)]
            return max(spots, key=lambda p: min(np.hypot(p[0] - a, p[1] - b)
                                                for a, b in others))

        st.x[0], st.y[0] = open_spot(95.0, 125.0, list(zip(red.x, red.y, strict=True)))
        g.tagged[0], g.has_flag[0] = False, True
        g.flag_carrier[RED] = 0  # abe carries the red flag
        st.x[1], st.y[1] = 60.0, 20.0
        g.tagged[1] = True  # ben, tagged on the way home
        red.x[0], red.y[0] = open_spot(35.0, 65.0, list(zip(st.x[1:], st.y[1:], strict=True)))
        g.tagged[n], g.has_flag[n] = False, True
        g.flag_carrier[BLUE] = n  # red-1 carries ours
        return sim.names[0], sim.names[1]

    carrier, tagged = runner.call(stage).result(10)
    runner.submit(Step(ticks=1)).result(10)
    labels = console.ui.map
    wait_until(lambda: {f"{tagged} (tagged)", f"{carrier} ⚑"} <= set(labels.label_texts),
               30, "our boats' labels to say tagged and carrying")
    wait_until(lambda: "red-1 ⚑" in labels.object_label_texts, 30, "red-1's label")
    # The carried flags' own labels are blank: they would sit on their carriers'.
    assert not {"blue flag", "red flag"} & set(labels.object_label_texts)
    hud = page.locator("[data-testid=hud]")
    hud.get_by_text("red has flag: red-1").wait_for(timeout=30_000)
    assert f"blue tagged: {tagged}" in hud.inner_text()
    assert f"blue has flag: {carrier}" in hud.inner_text()
    shot(page, "ctf_tagged_and_carrying")
