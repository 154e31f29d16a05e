"""The paper's per-agent census in a real browser: select a boat, its inspector shows what
that boat counts of the opinions it heard, per option, beside its own opinion.

Same set-up as ``test_browser.py`` (Playwright, Debian's headless Chromium); the values
shown are checked against the server's snapshot with the clock paused, with bounded
polls. ``CBPA_SCREENSHOTS=DIR`` keeps the screenshot.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from test_browser import LOADED_S, _pick, open_console_page, serve_console, shot, wait_until

from console.commands import Pause, Resume, Warp
from console.server.app import ConsoleServer
from console.server.runner import make_simulation
from console.server.ui.panels import fmt

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def console() -> Iterator[ConsoleServer]:
    with serve_console(make_simulation("hvu", 0)) as server:
        yield server


@pytest.fixture(scope="module")
def page(console: ConsoleServer) -> Iterator[Any]:
    with open_console_page(console) as pg:
        yield pg


def _cells(page: Any) -> list[list[str]]:
    """The inspector's option rows as text: [option, z, b, census Σz, census boats]."""
    rows = page.locator("[data-testid=inspector] [data-testid=inspector-option]")
    return [[c.strip() for c in rows.nth(k).locator("td").all_inner_texts()]
            for k in range(rows.count())]


def test_selected_boat_shows_its_own_census(page: Any, console: ConsoleServer) -> None:
    runner = console.runner
    if runner.paused:
        runner.submit(Resume()).result(30)
    runner.submit(Warp(factor=5.0)).result(30)
    # run until some boat holds reports, then stop the clock so the panel holds still
    runner.wait_for(lambda s: s["t"] > 15 and any(v["degree"] >= 2 for v in s["fleet"]),
                    timeout=LOADED_S)
    runner.submit(Pause()).result(30)
    snap = wait_until(lambda: (s := runner.latest_snapshot())["clock"]["paused"] and s,
                      LOADED_S, "the paused snapshot")
    boat = max(snap["fleet"], key=lambda v: (v["degree"], -v["index"]))
    assert boat["degree"] >= 2 and any(abs(x) > 1e-3 for x in boat["census"])

    page.get_by_text("Vehicle", exact=True).first.click()
    _pick(page, "Vehicle", boat["name"])
    page.get_by_text("Inspector", exact=True).first.click()
    title = page.locator("[data-testid=inspector] .cbpa-title").first
    wait_until(lambda: boat["name"] in title.inner_text(), LOADED_S,
               f"the inspector to show {boat['name']}")

    want = [[o, fmt(boat["z"][j]), fmt(boat["b"][j]), fmt(boat["census"][j]),
             fmt(boat["census_count"][j])] for j, o in enumerate(snap["options"])]
    got = wait_until(lambda: (c := _cells(page)) == want and c, LOADED_S,
                     f"the inspector's census rows to read {want}")
    assert sum(float(r[4]) for r in got) == boat["degree"]
    note = page.locator("[data-testid=inspector-census]").first.inner_text()
    assert f"{boat['name']} counts of the {boat['degree']} reports" in note
    # the census is this boat's own: another boat's inbox gives other numbers
    other = next(v for v in snap["fleet"] if v["name"] != boat["name"]
                 and v["census"] != boat["census"])
    assert [fmt(x) for x in other["census"]] != [r[3] for r in got]

    img = shot(page, "census-inspector")
    panel = page.locator("[data-testid=inspector]").first.bounding_box()
    x0, y0 = int(panel["x"]), int(panel["y"])
    crop = img[y0:y0 + int(panel["height"]), x0:x0 + int(panel["width"])]
    assert crop.size and float(np.std(crop)) > 10.0  # text drawn, not a blank panel
