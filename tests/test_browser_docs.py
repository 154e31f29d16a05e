"""The API documentation pages render in a real browser with no internet: every request
that leaves 127.0.0.1 is blocked, and /docs (Swagger UI) and /redoc still show the API
(/docs asks for nothing outside; /redoc only for ReDoc's "powered by" logo)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from typing import Any
from urllib.parse import urlsplit

import pytest
from test_browser import CHROMIUM, FLAGS, VIEWPORT, serve_console, shot

from console.runtime import Simulation
from console.scenarios import make_scenario
from console.server.app import ConsoleServer

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def console() -> Iterator[ConsoleServer]:
    with serve_console(Simulation(make_scenario("demo"), seed=0)) as server:
        yield server


@pytest.fixture
def offline_page() -> Iterator[tuple[Any, list[str]]]:
    """A page whose requests outside 127.0.0.1 are aborted (and listed)."""
    if not os.path.exists(CHROMIUM):
        pytest.skip(f"{CHROMIUM} is not installed (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install playwright)")
    blocked: list[str] = []

    def only_loopback(route: Any) -> None:
        url = route.request.url
        if urlsplit(url).hostname == "127.0.0.1":
            route.continue_()
        else:
            blocked.append(url)
            route.abort()

    with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, args=FLAGS, headless=True, viewport=VIEWPORT)
        try:
            ctx.route("**/*", only_loopback)
            pg = ctx.new_page()
            pg.set_default_timeout(60_000)
            yield pg, blocked
        finally:
            ctx.close()


def test_swagger_ui_renders_offline(console: ConsoleServer,
                                    offline_page: tuple[Any, list[str]]) -> None:
    page, blocked = offline_page
    page.goto(console.urls.docs)
    page.locator(".swagger-ui .info .title").filter(has_text="cbpa-console API").wait_for()
    page.locator(".opblock-summary-path", has_text="/api/state").first.wait_for()
    img = shot(page, "docs-swagger-offline")
    assert img.std() > 5, "the /docs page is blank"
    assert blocked == [], f"/docs asked outside this machine: {blocked}"


def test_redoc_renders_offline(console: ConsoleServer,
                               offline_page: tuple[Any, list[str]]) -> None:
    page, blocked = offline_page
    page.goto(console.urls.docs.replace("/docs", "/redoc"))
    page.get_by_role("heading", name="cbpa-console API").first.wait_for()
    page.get_by_text("/api/state").first.wait_for()
    assert shot(page, "docs-redoc-offline").std() > 5, "the /redoc page is blank"
    # The ReDoc bundle asks for its own "powered by" logo; blocked, the page loses it only.
    assert all(u.startswith("https://cdn.redoc.ly/redoc/logo") for u in blocked), blocked
