"""Run every benchmark in this folder, one after another, and print their tables.

    python benchmarks/run_all.py [--only nod,helm] [--skip server]

Each ``bench_<topic>.py`` prints its figures next to a floor measured in the same run;
results vary with machine load, so compare ratios to the floor rather than raw times.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> int:
    """Run the selected benchmarks; non-zero if any failed."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", default="", help="comma-separated topics to run")
    ap.add_argument("--skip", default="", help="comma-separated topics to skip")
    args = ap.parse_args(argv)
    only = {t for t in args.only.split(",") if t}
    skip = {t for t in args.skip.split(",") if t}
    failed = []
    for path in sorted(HERE.glob("bench_*.py")):
        topic = path.stem.removeprefix("bench_")
        if (only and topic not in only) or topic in skip:
            continue
        print(f"\n=== {topic} ({path.name}) ===", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call([sys.executable, str(path)], cwd=HERE.parent)
        print(f"--- {topic}: exit {rc}, {time.perf_counter() - t0:.1f} s", flush=True)
        if rc:
            failed.append(topic)
    if failed:
        print(f"failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
