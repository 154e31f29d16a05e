"""``cbpa agent``: one CBPA agent beside one autopilot, deciding with its peers (onboard mode).

One agent (fleet row SYSID-1) reads its autopilot's telemetry, exchanges its opinion
vector with its peers over MAVLink (DEBUG_FLOAT_ARRAY 'cbpa_z') and drives the autopilot
in GUIDED. Every agent of a fleet must run the same scenario, configuration and seed.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading

from console.cli import CLIError, add_mavlink_options, config_file


def register(p: argparse.ArgumentParser) -> None:
    """The ``cbpa agent`` options."""
    p.add_argument("--sysid", type=int, required=True, help="this boat's system id (1..N)")
    p.add_argument("--vehicle", required=True, metavar="URL",
                   help="link to the own autopilot (udpout:/tcp:/udpin:/tcpin:HOST:PORT)")
    p.add_argument("--peers", required=True, metavar="URL[,URL…]",
                   help="links to the peers: a radio, or on one machine a UDP mesh "
                        "(udpin: on the own port, udpout: to every other agent's port)")
    p.add_argument("--scenario", default="hvu", help="scenario name (default: hvu)")
    p.add_argument("--config", default=None, help="scenario TOML file")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override one scenario parameter (repeatable)")
    p.add_argument("--seed", type=int, default=0, help="the fleet's seed (same on every boat)")
    p.add_argument("--dt", type=float, default=0.1, help="tick length (s)")
    p.add_argument("--duration", type=float, default=600.0, help="run time (s)")
    p.add_argument("--wait-peers", type=float, default=20.0, metavar="S",
                   help="wait up to S seconds for the autopilot and every peer before "
                        "starting (0: start at once)")
    p.add_argument("--no-engage", action="store_true",
                   help="do not switch the autopilot to GUIDED or arm it")
    add_mavlink_options(p, status_at_zero="only at the end")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Carry out ``cbpa agent``; prints the final status as one JSON line."""
    from console.scenarios import make_scenario
    from console.scenarios.config import ConfigError, parse_overrides
    from console.server.mavlink.agent import OnboardAgent

    if not 0 < args.duration < 1e7:
        raise CLIError(f"--duration must be a positive number of seconds, got {args.duration}")
    try:
        scenario = make_scenario(args.scenario, config_file(args.config),
                                 parse_overrides(args.overrides))
    except ConfigError as exc:
        raise CLIError(str(exc)) from None
    peers = [u.strip() for u in args.peers.split(",") if u.strip()]
    if not peers:
        raise CLIError("--peers needs at least one URL")
    try:
        agent = OnboardAgent(scenario, args.sysid, args.vehicle, peers, seed=args.seed,
                             dt=args.dt, passphrase=args.signing_passphrase,
                             engage=not args.no_engage)
    except OSError as exc:
        raise CLIError(f"cannot open a link: {exc.strerror or exc}") from None
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    printer: threading.Thread | None = None
    if args.status_every > 0:
        def report() -> None:
            while not stop.wait(args.status_every):
                print(json.dumps(agent.status()), flush=True)
        printer = threading.Thread(target=report, daemon=True)
        printer.start()
    try:
        ready = agent.wait_ready(args.wait_peers) if args.wait_peers > 0 else True
        if not ready:
            print(f"cbpa agent {args.sysid}: starting without every peer "
                  f"(heard {agent.heard_peers()})", file=sys.stderr, flush=True)
        agent.run(args.duration, stop)
        status = agent.status()
    finally:
        stop.set()
        agent.close()
    print(json.dumps({"final": True, **status}), flush=True)
    return 0
