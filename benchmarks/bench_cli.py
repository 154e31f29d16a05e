"""Start-up time of ``cbpa --help`` against its floor, ``python -c "import numpy"``.

Both are run as fresh processes, interleaved (floor, cbpa, floor, cbpa, …) so that load
from other jobs falls on both alike, and the medians of the wall times are compared.
The target is ``cbpa --help`` within 3× of the floor. ``cbpa`` is the installed console
script next to this Python if there is one, else ``python -m console``.

    python benchmarks/bench_cli.py [--repeats 9] [--command run]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

TARGET = 3.0
"""Largest accepted ratio of ``cbpa --help`` to ``import numpy`` (median wall times)."""


def cbpa_argv() -> tuple[list[str], str]:
    """How to start ``cbpa``: the console script beside ``sys.executable`` if installed."""
    script = Path(sys.executable).with_name("cbpa")
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)], str(script)
    return [sys.executable, "-m", "console"], "python -m console"


def wall_time(argv: list[str]) -> float:
    """Wall time (s) of one run of ``argv`` to its exit, output discarded."""
    t0 = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    """Measure and print the medians and their ratio against the target."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=9, help="runs of each (default 9)")
    ap.add_argument("--command", default=None,
                    help="also time `cbpa COMMAND --help` (imports that subcommand)")
    args = ap.parse_args(argv)
    cbpa, label = cbpa_argv()
    cases = {
        'python -c "import numpy"': [sys.executable, "-c", "import numpy"],
        "cbpa --help": [*cbpa, "--help"],
    }
    if args.command:
        cases[f"cbpa {args.command} --help"] = [*cbpa, args.command, "--help"]
    for cmd in cases.values():  # warm the file cache; not counted
        wall_time(cmd)
    times: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(args.repeats):
        for name, cmd in cases.items():
            times[name].append(wall_time(cmd))
    floor_name, cli_name = list(cases)[:2]
    floor = statistics.median(times[floor_name])
    print(f"start-up, median of {args.repeats} interleaved runs, cbpa = {label} "
          f"(load average {os.getloadavg()[0]:.1f}):")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"  {name:<26} {med * 1e3:7.1f} ms  (min {min(ts) * 1e3:.1f}, "
              f"max {max(ts) * 1e3:.1f})  {med / floor:5.2f}× the floor")
    ratio = statistics.median(times[cli_name]) / floor
    verdict = "ok" if ratio <= TARGET else "OVER TARGET"
    print(f"cbpa --help / import numpy = {ratio:.2f} (target ≤ {TARGET:g}): {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
