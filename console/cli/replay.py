"""``cbpa replay RUN.mcap``: watch a recorded run in the console, or ``--verify`` it.

``--verify`` rebuilds the recorded scenario from the log's header (name, config, seed,
dt), re-applies the recorded operator commands before the ticks they preceded, and
compares the opinions z and attention u of every agent at every recorded tick with the
log. It prints a verdict and exits 0 when they match within ``--tolerance``, 1 when not.

Without ``--verify`` the log plays in the console UI with a timeline (play, pause,
speed 0.25×–20×, scrub); ``--info`` prints what the log holds.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from console.cli import CLIError


def register(p: argparse.ArgumentParser) -> None:
    """The ``cbpa replay`` options."""
    p.add_argument("log", help="the .mcap file written by cbpa run / cbpa serve")
    p.add_argument("--verify", action="store_true",
                   help="re-run the scenario and compare opinions with the log")
    p.add_argument("--tolerance", type=float, default=1e-9,
                   help="largest allowed |Δz| and |Δu| when verifying (default 1e-9)")
    p.add_argument("--info", action="store_true", help="print what the log holds and exit")
    p.add_argument("--port", type=int, default=8080,
                   help="viewer port on 127.0.0.1 (default 8080)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="initial playback speed, 0.25 to 20 (× real time)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)


def describe_log(log: Any) -> str:
    """A few lines on what a log holds."""
    m = log.meta
    kinds: dict[str, int] = {}
    for c in log.commands:
        kinds[c.get("kind", "?")] = kinds.get(c.get("kind", "?"), 0) + 1
    cmds = ", ".join(f"{k} ×{v}" for k, v in kinds.items()) or "none"
    lines = [
        f"{log.path}: scenario {m['scenario']}, seed {m['seed']}, dt {m['dt']} s, "
        f"recorded {m.get('start_utc', '?')} by cbpa {m.get('version', '?')}",
        f"  {len(log.names)} vehicles ({', '.join(log.names)}); options "
        f"{', '.join(log.options)}",
        f"  {len(log)} ticks, t = {log.start:.1f} … {log.duration:.1f} s"
        + _gaps(log),
        f"  operator commands: {cmds}",
    ]
    note = _read_note(log)
    if note:
        lines.insert(3, f"  [{note}]")
    headline = _last_headline(log)
    if headline:
        lines.append(f"  at t = {headline[0]:.1f} s: {headline[1]}")
    return "\n".join(lines)


def _gaps(log: Any) -> str:
    """", N ticks missing" when recorded ticks are missing between the first and last."""
    if not len(log):
        return ""
    missing = int(log.ticks[-1] - log.ticks[0] + 1) - len(log)
    return f" ({missing} ticks missing in between)" if missing > 0 else ""


def _read_note(log: Any) -> str:
    """What reading the file lost ("" if it was whole): cut short, or damaged with the
    number of messages recovered (``RunLog.report``)."""
    report = getattr(log, "report", None)
    if report is not None:
        return report.note()
    return "" if log.complete else "cut short: no summary, read up to the last whole chunk"


def _last_headline(log: Any) -> tuple[float, str] | None:
    """The scenario's one-line summary of the last recorded metrics, if it can say one
    (None for a scenario this install lacks or metrics it cannot read)."""
    if not log.metrics:
        return None
    from console.server.recording.verify import rebuild_scenario

    last = log.metrics[-1]
    try:
        text = rebuild_scenario(log.meta).summary(last.get("metrics") or {})
    except (KeyError, TypeError, ValueError):
        return None
    return (float(last.get("t", 0.0)), text) if text else None


def run(args: argparse.Namespace) -> int:
    """Carry out ``cbpa replay``."""
    from console.server.recording.log import open_log
    from console.server.recording.scan import LogError
    from console.server.recording.verify import verify_log

    try:
        log = open_log(args.log)
    except LogError as exc:
        raise CLIError(str(exc)) from None
    if args.info:
        print(describe_log(log))
        return 0
    if args.verify:
        if not len(log):
            raise CLIError(f"{args.log} holds no complete tick to verify")
        show = sys.stderr.isatty() and not args.quiet
        end = log.duration

        def progress(t: float) -> None:
            if show:
                sys.stderr.write(f"\rre-running t={t:8.1f} / {end:.1f} s")
                sys.stderr.flush()

        result = verify_log(log, tolerance=args.tolerance, progress=progress)
        if show:
            sys.stderr.write("\n")
        verdict = "MATCH" if result.ok else "MISMATCH"
        print(f"{verdict}: {args.log} ({log.meta['scenario']}, seed {log.meta['seed']})")
        print(f"  ticks compared {result.ticks_compared} of {len(log)}, operator commands "
              f"re-applied {result.commands_applied}")
        print(f"  max |Δz| {result.max_dz:.3g}, max |Δu| {result.max_du:.3g} "
              f"(tolerance {result.tolerance:g}); max |Δposition| {result.max_dpos:.3g} m; "
              f"option mismatches {result.option_mismatches}")
        if log.damaged:
            print(f"  note: the log is {_read_note(log)}; verified the ticks it holds "
                  "(commands in the lost parts could not be re-applied)")
        elif not log.complete:
            print("  note: the log was cut short; verified the ticks it holds")
        if result.reason:
            print(f"  {result.reason}")
        return 0 if result.ok else 1
    return _view(log, args)


def _view(log: Any, args: argparse.Namespace) -> int:
    """Play the log in the console UI."""
    from console.server.recording.replay import ReplaySource

    note = _read_note(log)
    if note:
        print(f"{args.log}: {note}; replaying the {len(log)} ticks it holds", file=sys.stderr)
    try:
        source = ReplaySource(log, speed=args.speed)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    try:
        from console.server.ui.replay import serve_replay
    except ImportError:
        raise CLIError("the console UI is not available in this installation; "
                       "use --verify, --info or cbpa export") from None
    from console.server.app import PortInUseError

    try:
        return serve_replay(source, host="127.0.0.1", port=args.port)
    except PortInUseError as exc:
        raise CLIError(str(exc)) from None
