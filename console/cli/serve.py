"""``cbpa serve``: the operator console on a live (simulated or MAVLink) fleet."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from console.cli import CLIError
from console.scenarios.config import ConfigError, parse_overrides

DEFAULT_SCENARIO = "hvu"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``serve`` subcommand."""
    p = sub.add_parser(
        "serve", help="open the operator console (browser UI + REST API)",
        description="Run a fleet live and open the operator console: a viser map and "
                    "controls in the browser, and a REST API (OpenAPI at /docs).")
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
    p.add_argument("--warp", type=float, default=1.0, help="start time warp, 1 to 50")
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
    p.set_defaults(func=run)


def _backend_factory(args: argparse.Namespace, origin: Any) -> Any:
    if args.mavlink is None and args.fleet is None:
        return None
    try:
        from console.server.mavlink.fleet import backend_factory_from_args
    except ImportError:
        raise CLIError("MAVLink support not installed") from None
    return backend_factory_from_args(args.mavlink, args.fleet, origin,
                                     passphrase=args.signing_passphrase)


def run(args: argparse.Namespace) -> int:
    """Carry out ``cbpa serve``."""
    from console.scenarios import available
    from console.server.app import serve
    from console.server.runner import Runner, make_simulation, mcap_recorder_factory
    from console.server.security import resolve_token

    if args.scenario not in available():
        raise CLIError(f"unknown scenario {args.scenario!r}; available: "
                       f"{', '.join(available())}")
    if not 1.0 <= args.warp <= 50.0:
        raise CLIError(f"--warp must be within 1..50, got {args.warp}")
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
        probe = make_simulation(args.scenario, args.seed, args.config, overrides)
    except ConfigError as exc:
        raise CLIError(str(exc)) from None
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

    recorder = None if args.no_record else mcap_recorder_factory(Path(args.out))
    runner = Runner(sim, factory=factory, warp=args.warp, paused=args.paused,
                    recorder_factory=recorder)
    try:
        serve(runner, host=args.host, port=args.port, api_port=args.api_port, token=token,
              allow_origins=tuple(args.allow_origins))
    finally:
        close = getattr(backend, "close", None)
        if callable(close):
            close()  # MAVLink links and their threads
    return 0
