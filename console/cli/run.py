"""``cbpa run SCENARIO``: a headless run as fast as the machine allows, metrics as JSON.

The run is recorded to an MCAP file (``--out``, or ``runs/`` by default; ``--no-record``
to skip).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from console.cli import CLIError, config_file, output_path
from console.scenarios import available, make_scenario, spec
from console.scenarios.config import ConfigError, parse_overrides, to_dict


def register(p: argparse.ArgumentParser) -> None:
    """The ``cbpa run`` options."""
    p.add_argument("scenario", help=f"scenario name ({', '.join(available())})")
    p.add_argument("--duration", type=float, default=None,
                   help="sim time to run (s); default: the scenario's own duration")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    p.add_argument("--config", default=None, help="scenario TOML file")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override one scenario parameter (repeatable)")
    p.add_argument("--metrics", default=None, help="write metrics JSON here ('-' = stdout)")
    p.add_argument("--plots", default=None, help="write the scenario's figures to this folder")
    p.add_argument("--dt", type=float, default=0.1, help="tick length (s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--out", default=None, metavar="PATH",
                   help="record the run to this MCAP file (default "
                        "runs/<scenario>-seed<seed>-<UTC>.mcap)")
    p.add_argument("--no-record", dest="record", action="store_false",
                   help="do not record the run")
    p.set_defaults(func=run)


class Progress:
    """A one-line progress bar on a terminal; silent when output is piped."""

    def __init__(self, total: float, enabled: bool) -> None:
        self.total, self.enabled = total, enabled
        self.start = time.perf_counter()

    def __call__(self, t: float) -> None:
        if not self.enabled:
            return
        frac = min(1.0, t / self.total) if self.total > 0 else 1.0
        width = 30
        bar = "█" * int(frac * width) + "·" * (width - int(frac * width))
        wall = time.perf_counter() - self.start
        rtf = t / wall if wall > 0 else 0.0
        sys.stderr.write(f"\r{bar} {frac:6.1%}  t={t:7.1f} s  {rtf:6.1f}× real time")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def run_metrics(sim: Any) -> dict[str, Any]:
    """The metrics document of a finished run (deterministic for a seed)."""
    return {
        "scenario": sim.scenario.name,
        "seed": sim.seed,
        "duration_s": round(sim.t, 6),
        "dt": sim.dt,
        "config": to_dict(sim.scenario.config),
        "vehicles": sim.names,
        "options": list(sim.scenario.options),
        "census_final": sim.fleet_count(),
        "faults": dict(sim.faults),
        **sim.scenario.metrics(sim),
    }


def run(args: argparse.Namespace) -> int:
    """Carry out ``cbpa run``."""
    from console.runtime import Simulation

    try:
        overrides = parse_overrides(args.overrides)
        scenario = make_scenario(args.scenario, config_file(args.config), overrides)
    except ConfigError as exc:
        raise CLIError(str(exc)) from None
    duration = args.duration
    if duration is None:
        duration = scenario.mission_duration() or spec(args.scenario).default_duration
    if not (duration > 0 and duration < 1e7):
        raise CLIError(f"--duration must be a positive number of seconds, got {duration}")
    sim = Simulation(scenario, seed=args.seed, dt=args.dt)
    recorder = _start_recording(sim, args)
    if recorder is not None:
        sim.observers.append(_StopIfRecordingFailed(recorder))
    progress = Progress(duration, enabled=sys.stderr.isatty() and not args.quiet)
    stopped = False
    try:
        sim.run(duration, progress=progress)
    except _RecordingFailedError:
        stopped = True  # reported below, after the file is closed
    finally:
        progress.close()
        if recorder is not None:
            recorder.close()
    if recorder is not None and recorder.error is not None:
        what = "the run was stopped" if stopped else "the run finished, unrecorded at the end"
        raise CLIError(f"{recorder.error}; {what} (the file keeps what was written before; "
                       "--no-record runs without a file)")
    doc = run_metrics(sim)
    text = json.dumps(doc, indent=2, sort_keys=True, allow_nan=False)
    if args.metrics == "-":
        print(text)
    elif args.metrics:
        Path(args.metrics).parent.mkdir(parents=True, exist_ok=True)
        Path(args.metrics).write_text(text + "\n")
    else:
        census = ", ".join(f"{k} {v}" for k, v in doc["census_final"].items())
        print(f"{args.scenario}: seed {args.seed}, {sim.t:.1f} s simulated; fleet count: {census}")
        headline = scenario.summary(doc)
        if headline:
            print(f"{args.scenario}: {headline}")
    if args.plots:
        if "plots" not in spec(args.scenario).capabilities:
            raise CLIError(f"scenario {args.scenario} has no figures")
        for path in scenario.plots(sim, Path(args.plots)):
            print(f"wrote {path}")
    if recorder is not None and args.metrics != "-":
        print(f"recorded {recorder.path}")
    return 0


class _RecordingFailedError(Exception):
    """Raised out of the tick loop to stop a headless run whose recording failed."""


class _StopIfRecordingFailed:
    """A simulation observer that stops the run once its recorder has failed: a
    headless run asked to record is not worth finishing unrecorded."""

    def __init__(self, recorder: Any) -> None:
        self.recorder = recorder

    def __call__(self, sim: Any) -> None:
        if self.recorder.error is not None:
            raise _RecordingFailedError(self.recorder.error)


def _start_recording(sim: Any, args: argparse.Namespace) -> Any:
    """The MCAP recorder of this run, attached to ``sim``, or None with --no-record."""
    if not getattr(args, "record", True):
        return None
    from console.server.recording.recorder import Recorder, default_run_path

    path = (output_path(args.out, "--out") if args.out
            else default_run_path(sim.scenario.name, sim.seed))
    try:
        return Recorder.for_simulation(sim, path)
    except OSError as exc:
        raise CLIError(f"cannot record to {path}: {exc.strerror or exc}") from None
