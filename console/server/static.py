"""The console's own web assets: the top-level ``static/`` folder (shipped in the wheel
as ``console/static``, a link to it)."""

from __future__ import annotations

from functools import cache
from pathlib import Path

STATIC_DIR = Path(__file__).resolve().parents[1] / "static"
"""The folder of the console's web assets."""
STATIC_URL = "/static"
"""Where the REST API serves :data:`STATIC_DIR`."""
DOCS_ASSETS_URL = f"{STATIC_URL}/docs"
"""Where the REST API serves the Swagger UI and ReDoc scripts (from ``fastapi-offline``)."""
ICON_URL = f"{STATIC_URL}/icons/cbpa.svg"
"""The console's icon."""


@cache
def stylesheet() -> str:
    """The operator console's stylesheet (``static/console.css``)."""
    return (STATIC_DIR / "console.css").read_text(encoding="utf-8")


def stylesheet_html() -> str:
    """The stylesheet as a ``<style>`` element, for the console's one HTML element that
    carries it into the viser page."""
    return f"<style>{stylesheet()}</style>"
