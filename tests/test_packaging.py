"""Every third-party module the package imports is one of its declared dependencies.

A module that is only there as another package's dependency (or only in the test extra)
works in the development checkout and fails on a plain ``pip install``: the token relay
of ``cbpa serve --token`` once imported httpx, which nothing installed.
"""

from __future__ import annotations

import ast
import importlib.metadata as md
import re
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OPTIONAL = {"pyarrow": "cbpa export --parquet, which says to install it when it is missing"}


def _imported_top_level(package: Path) -> set[str]:
    names: set[str] = set()
    for path in package.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return {n for n in names if n not in sys.stdlib_module_names and n != "console"}


def _declared() -> set[str]:
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    return {re.split(r"[<>=!~\[; ]", d, maxsplit=1)[0].lower().replace("_", "-") for d in deps}


def test_every_imported_distribution_is_declared() -> None:
    dists = md.packages_distributions()
    declared = _declared()
    missing = []
    for module in sorted(_imported_top_level(ROOT / "console")):
        if module in OPTIONAL:
            continue
        names = {d.lower().replace("_", "-") for d in dists.get(module, [module])}
        if not names & declared:
            missing.append(f"{module} (from {', '.join(sorted(names))})")
    assert not missing, f"imported but not in [project].dependencies: {missing}"


def test_the_scan_sees_the_imports() -> None:
    """The scan itself: it finds imports at module level and inside functions."""
    found = _imported_top_level(ROOT / "console")
    assert {"numpy", "viser", "fastapi", "httpx", "websockets", "msgspec"} <= found
    assert "console" not in found and "math" not in found
