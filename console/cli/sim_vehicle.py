"""``cbpa sim-vehicle``: the project's own ArduRover-like MAVLink boat, for tests and demos.

A simulated boat driven by the project's USV dynamics, answering MAVLink the way ArduRover
does (GUIDED heading+speed targets, HOLD, arming, 3 s target expiry).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading

from console.cli import CLIError, add_mavlink_options


def parse_latlon(text: str) -> tuple[float, float]:
    """``LAT,LON`` degrees → (lat, lon); a ``CLIError`` names the bad value."""
    try:
        lat_s, lon_s = text.split(",")
        lat, lon = float(lat_s), float(lon_s)
    except ValueError:
        raise CLIError(f"--home must be LAT,LON in degrees, got {text!r}") from None
    if not (-89.0 <= lat <= 89.0 and -180.0 <= lon <= 180.0):
        raise CLIError(f"--home out of range: lat within ±89°, lon within ±180°, got {text!r}")
    return lat, lon


def register(p: argparse.ArgumentParser) -> None:
    """The ``cbpa sim-vehicle`` options."""
    p.add_argument("--sysid", type=int, required=True, help="MAVLink system id (1..254)")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--listen", metavar="URL", help="udpin:HOST:PORT or tcpin:HOST:PORT")
    where.add_argument("--connect", metavar="URL", help="udpout:HOST:PORT or tcp:HOST:PORT")
    p.add_argument("--home", default="42.3580,-71.0870", metavar="LAT,LON",
                   help="start position (degrees); default: MIT Sailing Pavilion")
    p.add_argument("--heading", type=float, default=0.0, help="start heading (deg)")
    p.add_argument("--model", default="heron", help="USV dynamics model (heron, …)")
    p.add_argument("--battery", type=float, default=1.0,
                   help="start battery, fraction remaining (0..1]")
    add_mavlink_options(p, status_at_zero="never")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Carry out ``cbpa sim-vehicle``."""
    from console.server.mavlink.link import parse_url
    from console.server.mavlink.simvehicle import SimVehicle

    url = args.listen or args.connect
    ep = parse_url(url)
    if args.listen and ep.kind not in ("udpin", "tcpin"):
        raise CLIError(f"--listen needs a udpin: or tcpin: URL, got {url}")
    if args.connect and ep.kind not in ("udpout", "tcp"):
        raise CLIError(f"--connect needs a udpout: or tcp: URL, got {url}")
    home = parse_latlon(args.home)
    try:
        boat = SimVehicle(url, args.sysid, home, model=args.model, heading=args.heading,
                          battery=args.battery,
                          passphrase=args.signing_passphrase)
    except OSError as exc:
        raise CLIError(f"cannot open {url}: {exc.strerror or exc}") from None
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    shown = f"{ep.kind}:{ep.host}:{boat.link.port or ep.port}"  # the bound port if 0 given
    print(f"sim-vehicle sysid {args.sysid} on {shown}, home {home[0]:.6f},{home[1]:.6f}",
          flush=True)
    try:
        period = args.status_every if args.status_every > 0 else 0.5
        while not stop.wait(period):
            if args.status_every > 0:
                print(json.dumps(boat.status()), flush=True)
    finally:
        boat.stop()
    sys.stdout.flush()
    return 0
