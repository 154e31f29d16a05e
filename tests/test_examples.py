"""Every example in examples/ runs, as a user would run it, and says what it should."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
EXPECT = {
    "00_headless_run.py": (["--seconds", "5"], "demo: 5.0 s simulated, fleet count"),
    "01_new_scenario.py": ([], "buoys: 6 boats, fleet count after 60 s"),
    "02_new_behavior.py": ([], "desired headings (deg): [90.0, 90.0, 90.0, 90.0, 90.0]"),
    "03_rest_client.py": ([], "warp 1000: 422"),
    "04_custom_vehicle_backend.py": ([], "the current moved the fleet's centre by ["),
}


def test_every_example_is_listed() -> None:
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(EXPECT)


@pytest.mark.parametrize("name", sorted(EXPECT))
def test_example_runs(name: str) -> None:
    args, expected = EXPECT[name]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, str(EXAMPLES / name), *args], env=env,
                          capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    assert expected in done.stdout, done.stdout[-3000:]
    if name.startswith("04_"):  # a 0.3 m/s current east for 30 s: metres east, not north
        east, north = (float(v) for v in done.stdout.split("[")[-1].split("]")[0].split(","))
        assert east > 3.0 and abs(north) < 1.0
