"""``cbpa serve``: the operator console on a live (simulated or MAVLink) fleet.

Runs the fleet live and opens the operator console: a viser map and controls in the
browser, and a REST API (OpenAPI at /docs).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from console.cli import CLIError, config_file
from console.commands import WARP_MAX, WARP_MIN
from console.scenarios.config import ConfigError, parse_overrides

DEFAULT_SCENARIO = "hvu"


def register(p: argparse.ArgumentParser) -> None:
    """The ``cbpa serve`` options."""
    p.add_argument("--scenario", default=DEFAULT_SCENARIO,
                   help=f"scenario name (default {DEFAULT_SCENARIO})")
    p.add_argument("--config", default=None, help="scenario TOML file")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override one scenario parameter (repeatable)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1; any host but 127.0.0.1 and "
                        "::1 requires a token, generated and printed if not given)")
    p.add_argument("--port", type=int, default=8080, help="UI port (default 8080)")
    p.add_argument("--api-port", type=int, default=8000, help="REST API port (default 8000)")
    p.add_argument("--token", default=None,
                   help="access token (generated and printed when binding off loopback)")
    p.add_argument("--allow-origin", dest="allow_origins", action="append", default=[],
                   metavar="ORIGIN", help="a browser origin (http://host:port) allowed to "
                   "use the console besides its own (repeatable)")
    p.add_argument("--warp", type=float, default=1.0,
                   help=f"start time warp, {WARP_MIN:g} to {WARP_MAX:g}")
    p.add_argument("--paused", action="store_true", help="start with the clock stopped")
    p.add_argument("--out", default="runs", metavar="PATH",
                   help="folder for the MCAP recording of each run (default runs/)")
    p.add_argument("--no-record", action="store_true", help="do not record")
    p.add_argument("--mavlink", default=None, metavar="URL[,URL…]",
                   help="drive real or SITL boats over MAVLink instead of simulating them")
    p.add_argument("--fleet", default=None, metavar="FILE",
                   help="fleet file mapping vehicles to MAVLink endpoints")
    p.add_argument("--signing-passphrase", default=None, metavar="PHRASE",
                   help="sign MAVLink 2 traffic with sha256(PHRASE) (as MAVProxy derives it)")
    p.add_argument("--alert-battery", type=float, default=20.0, metavar="PCT",
                   help="alert when a vehicle's battery falls below PCT %% (default 20)")
    p.add_argument("--alert-undecided", type=float, default=60.0, metavar="S",
                   help="alert when an agent stays undecided S sim seconds (default 60)")
    p.add_argument("--background", default=None, metavar="FILE",
                   help="a georeferenced image under the map: PNG/JPEG with a world file "
                        "beside it (.pgw/.jgw/.wld), or a GeoTIFF; read locally, no "
                        "internet")
    p.add_argument("--background-frame", default=None, choices=("lonlat", "local"),
                   help="the world file's coordinates: lonlat (WGS-84 degrees, the "
                        "default for world files) or local (the scenario's metres); a "
                        "GeoTIFF's own tags decide when not given")
    p.set_defaults(func=run)


def alert_config(args: argparse.Namespace) -> Any:
    """The alert thresholds of ``--alert-battery`` and ``--alert-undecided``.

    Raises:
        CLIError: a value out of range.
    """
    from console.server.alerts import AlertConfig

    try:
        return AlertConfig(battery_low_pct=args.alert_battery,
                           battery_clear_pct=min(100.0, args.alert_battery + 2.0),
                           undecided_after_s=args.alert_undecided)
    except ValueError as exc:
        raise CLIError(f"--alert-battery / --alert-undecided: {exc}") from None


def _backend_factory(args: argparse.Namespace, origin: Any) -> Any:
    if args.mavlink is None and args.fleet is None:
        return None
    try:
        from console.server.mavlink.fleet import backend_factory_from_args
    except ImportError:
        raise CLIError("MAVLink support not installed") from None
    return backend_factory_from_args(args.mavlink, args.fleet, origin,
                                     passphrase=args.signing_passphrase)


def recordings_folder(value: str) -> Path:
    """The folder ``cbpa serve --out`` records each run into, checked (and made) before
    the console starts, so that a bad ``--out`` is an error and not a silent run
    without recording.

    Raises:
        CLIError: it is a file (or looks like a file name), or cannot be written.
    """
    p = Path(value)
    if p.exists() and not p.is_dir():
        raise CLIError(f"--out {p} is a file; cbpa serve records each run to a file of "
                       "its own, so give a folder")
    if not p.exists() and p.suffix.lower() == ".mcap":
        raise CLIError(f"--out {p} looks like a file name; cbpa serve records each run "
                       "to a file of its own, so give a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=p):
            pass
    except OSError as exc:
        raise CLIError(f"--out {p}: cannot write there ({exc.strerror or exc})") from None
    return p


def recorder_factory(folder: Path, report: Callable[[str], None] | None = None,
                     ) -> Callable[[Any], Any]:
    """Open a recorder for each run the console starts, in ``folder``.

    Every run gets a file of its own, never overwriting another (exclusive names, so
    two resets within one millisecond still make two files). A recording that cannot
    start, or fails later, is reported with ``report`` (default: one line on stderr)
    and left as the runner's ``recorder`` in its failed state (``recorder.error``,
    ``recorder.status()``), for the console to show.
    """
    from console.server.recording.recorder import FailedRecording, Recorder
    from console.server.runner import recording_path

    tell = report or _print_error

    def factory(sim: Any) -> Any:
        path = recording_path(folder, sim)
        try:
            return Recorder.for_simulation(sim, path, exclusive=True,
                                           on_error=lambda _rec, msg: tell(msg))
        except (OSError, ValueError) as exc:
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            failed = FailedRecording(path, f"recording to {path} could not start: {why}")
            tell(failed.error or "")
            return failed

    return factory


def _print_error(message: str) -> None:
    print(f"cbpa serve: error: {message}", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    """Carry out ``cbpa serve``."""
    from console.scenarios import available
    from console.server.alerts import AlertBook
    from console.server.app import PortInUseError, serve
    from console.server.runner import Runner, make_simulation
    from console.server.security import resolve_token

    if args.scenario not in available():
        raise CLIError(f"unknown scenario {args.scenario!r}; available: "
                       f"{', '.join(available())}")
    if not WARP_MIN <= args.warp <= WARP_MAX:
        raise CLIError(f"--warp must be within {WARP_MIN:g}..{WARP_MAX:g}, got {args.warp}")
    alerts = alert_config(args)
    for flag, port in (("--port", args.port), ("--api-port", args.api_port)):
        if not 0 <= port <= 65535:
            raise CLIError(f"{flag} must be a TCP port (0..65535), got {port}")
    if args.port == args.api_port and args.port != 0:
        raise CLIError("--port and --api-port must differ")
    from console.server.security import normalise_origin

    for origin in args.allow_origins:
        try:
            normalise_origin(origin)
        except ValueError as exc:
            raise CLIError(f"--allow-origin: {exc}") from None
    try:
        token = resolve_token(args.host, args.token)
        overrides = parse_overrides(args.overrides)
        args.config = config_file(args.config)
        probe = make_simulation(args.scenario, args.seed, args.config, overrides)
    except ConfigError as exc:
        raise CLIError(str(exc)) from None
    background = None
    if args.background is not None:
        from console.agents.geodesy import scenario_origin
        from console.server.ui.background import BackgroundError, load_background

        try:
            background = load_background(args.background, scenario_origin(probe.scenario),
                                         frame=args.background_frame)
        except BackgroundError as exc:
            raise CLIError(f"--background: {exc}") from None
    folder = None if args.no_record else recordings_folder(args.out)
    backend = _backend_factory(args, getattr(probe.scenario, "origin", None))
    sim = probe if backend is None else make_simulation(
        args.scenario, args.seed, args.config, overrides, backend_factory=backend)

    def factory(name: str, seed: int) -> Any:
        # A scenario switch starts from that scenario's own defaults; the same file and
        # overrides only apply to the scenario they were written for.
        same = name == args.scenario
        return make_simulation(name, seed, args.config if same else None,
                               overrides if same else None, dt=sim.dt,
                               backend_factory=backend)

    recorder = None if folder is None else recorder_factory(folder)
    runner = Runner(sim, factory=factory, warp=args.warp, paused=args.paused,
                    recorder_factory=recorder, alerts=AlertBook(alerts))
    try:
        serve(runner, host=args.host, port=args.port, api_port=args.api_port, token=token,
              allow_origins=tuple(args.allow_origins), background=background)
    except PortInUseError as exc:
        raise CLIError(str(exc)) from None
    finally:
        close = getattr(backend, "close", None)
        if callable(close):
            close()  # MAVLink links and their threads
    return 0
