"""The seek-and-sample console in a real browser: the migrate button and the belief grid.

Same set-up as ``test_browser.py`` (Playwright, Debian's headless Chromium); checks
happen on the server side, with bounded polls.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from test_browser import open_console_page, serve_console, shot, wait_until

from console.server.app import ConsoleServer
from console.server.runner import make_simulation

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def console() -> Iterator[ConsoleServer]:
    with serve_console(make_simulation("seek_sample", 0)) as server:
        yield server


@pytest.fixture(scope="module")
def page(console: ConsoleServer) -> Iterator[Any]:
    with open_console_page(console) as pg:
        yield pg


def test_migrate_button_signals_one_vehicle(page: Any, console: ConsoleServer) -> None:
    scenario = console.runner.sim.scenario
    assert not scenario.signal.any()
    page.get_by_text("Run", exact=True).first.click()
    page.get_by_role("button", name="Send “migrate” signal").click()
    wait_until(lambda: scenario.signal.any(), 30, "a vehicle to perceive the signal")
    # The operator's signal reaches one vehicle; the rest must hear of it by cascade.
    assert int(np.count_nonzero(scenario.signal)) == 1
    assert scenario.migrations and scenario.migrations[-1]["trigger"] == "operator"
    # ... and the operator sees it: the HUD reports the migration under way.
    page.get_by_text("X-ray→Yankee under way").first.wait_for(timeout=30_000)
    shot(page, "seek_sample_migrate_signal")


def test_belief_toggle_reaches_the_scenario(page: Any, console: ConsoleServer) -> None:
    scenario = console.runner.sim.scenario
    assert "belief" not in scenario.layers_shown
    page.get_by_text("Show belief grid").click()
    wait_until(lambda: "belief" in scenario.layers_shown, 30, "the belief layer on the server")
    shot(page, "seek_sample_belief")
