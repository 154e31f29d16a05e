"""Which boats are MAVLink and which are simulated: ``--mavlink`` URLs or a fleet file.

``--mavlink URL[,URL…]``: one MAVLink boat per URL, in fleet order, system id = its
position (1, 2, …) unless the URL ends in ``@SYSID``. URLs that repeat share one link
(one connection carrying many system ids), e.g.
``udpin:127.0.0.1:14550@1,udpin:127.0.0.1:14550@2``. Fleet rows beyond the list are
simulated.

A fleet file (TOML) lists the vehicles in fleet order::

    signing_passphrase = "optional"      # MAVLink 2 signing on every link
    gcs_failsafe = "hold"                # on console loss: "hold" (default), "rtl" or "off"
    gcs_failsafe_timeout = 5             # FS_GCS_TIMEOUT, s (2..120)
    [[vehicle]]
    name = "abe"
    kind = "mavlink"                     # or "sim"
    url = "udpout:127.0.0.1:14551"
    sysid = 1
    engage = true                        # ask for GUIDED and arm (default true)
    [[vehicle]]
    name = "ben"
    kind = "sim"
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from console.agents.geodesy import GeoOrigin
from console.server.mavlink.backend import MavlinkBackend
from console.server.mavlink.link import MavlinkLink, parse_url
from console.server.mavlink.vehicle import DEFAULT_GCS_FAILSAFE, GcsFailsafe, MavlinkVehicle

if TYPE_CHECKING:
    from console.runtime import Simulation, VehicleBackend


@dataclass(frozen=True)
class VehicleEntry:
    """One row of a fleet.

    Attributes:
        kind: ``sim`` or ``mavlink``.
        name: display name (the scenario's name when None).
        url: link URL (MAVLink only).
        sysid: MAVLink system id (1..254).
        engage: ask for GUIDED and arm when heard (MAVLink only).
    """

    kind: str
    name: str | None = None
    url: str | None = None
    sysid: int = 1
    engage: bool = True

    def __post_init__(self) -> None:
        if self.kind not in ("sim", "mavlink"):
            raise ValueError(f"vehicle kind must be 'sim' or 'mavlink', got {self.kind!r}")
        if self.kind == "mavlink":
            if not self.url:
                raise ValueError(f"vehicle {self.name or self.sysid}: a mavlink vehicle needs url")
            parse_url(self.url)
            if isinstance(self.sysid, bool) or not isinstance(self.sysid, int) or not (
                    1 <= self.sysid <= 254):
                raise ValueError(f"vehicle {self.name}: sysid must be an integer 1..254, "
                                 f"got {self.sysid!r}")


def parse_mavlink_arg(text: str) -> list[VehicleEntry]:
    """Entries of ``--mavlink URL[@SYSID][,URL[@SYSID]…]``."""
    out = []
    for pos, raw in enumerate(p.strip() for p in text.split(",")):
        if not raw:
            raise ValueError(f"--mavlink: empty URL in {text!r}")
        url, sep, sid = raw.rpartition("@")
        if not sep:
            url, sid = raw, str(pos + 1)
        try:
            sysid = int(sid)
        except ValueError:
            raise ValueError(
                f"--mavlink: system id after @ must be an integer in {raw!r}") from None
        out.append(VehicleEntry("mavlink", url=url, sysid=sysid))
    return out


_ENTRY_KEYS = {"name", "kind", "url", "sysid", "engage"}


@dataclass(frozen=True)
class FleetFile:
    """A fleet file's contents.

    Attributes:
        entries: fleet rows in order.
        passphrase: MAVLink 2 signing passphrase or None.
        gcs_failsafe: the GCS-loss behavior set on every engaged boat (None: off).
    """

    entries: list[VehicleEntry]
    passphrase: str | None = None
    gcs_failsafe: GcsFailsafe | None = DEFAULT_GCS_FAILSAFE


def load_fleet_file(path: str | Path) -> tuple[list[VehicleEntry], str | None]:
    """Read a fleet TOML file → (entries, signing passphrase or None)."""
    f = load_fleet(path)
    return f.entries, f.passphrase


def load_fleet(path: str | Path) -> FleetFile:
    """Read a fleet TOML file (see the module notes); a ``ValueError`` names the bad key."""
    try:
        doc = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise ValueError(f"fleet file {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"fleet file {path}: {exc}") from None
    unknown = set(doc) - {"vehicle", "signing_passphrase", "gcs_failsafe",
                          "gcs_failsafe_timeout"}
    if unknown:
        raise ValueError(f"fleet file {path}: unknown keys {', '.join(sorted(unknown))}")
    rows = doc.get("vehicle", [])
    if not isinstance(rows, list) or not rows:
        raise ValueError(f"fleet file {path}: needs at least one [[vehicle]]")
    entries = []
    for k, row in enumerate(rows):
        bad = set(row) - _ENTRY_KEYS
        if bad:
            raise ValueError(f"fleet file {path}: vehicle {k + 1}: unknown keys "
                             f"{', '.join(sorted(bad))}")
        try:
            entries.append(VehicleEntry(**{"kind": "mavlink", **row}))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"fleet file {path}: vehicle {k + 1}: {exc}") from None
    passphrase = doc.get("signing_passphrase")
    if passphrase is not None and (not isinstance(passphrase, str) or not passphrase):
        raise ValueError(f"fleet file {path}: signing_passphrase must be a non-empty string")
    action = doc.get("gcs_failsafe", "hold")
    timeout = doc.get("gcs_failsafe_timeout", 5.0)
    if isinstance(timeout, bool) or not isinstance(timeout, int | float):
        raise ValueError(f"fleet file {path}: gcs_failsafe_timeout must be a number of seconds")
    if action == "off":
        failsafe = None
    else:
        try:
            failsafe = GcsFailsafe(float(timeout), action)
        except ValueError as exc:
            raise ValueError(f"fleet file {path}: {exc}") from None
    return FleetFile(entries, passphrase, failsafe)


class MavlinkFleet:
    """Owns the links and vehicles of a fleet and builds a backend at every reset.

    Calling it with a :class:`Simulation` returns a :class:`MavlinkBackend` over the same
    (long-lived) vehicles, so a reset of the run does not reconnect the boats.

    Args:
        entries: fleet rows in order.
        origin: geodetic origin (default: the scenario's, see :func:`scenario_origin`).
        passphrase: MAVLink 2 signing passphrase for every link.
        timeout_s: heartbeat watchdog (s).
        rate_hz: target resend rate (Hz).
        gcs_failsafe: the GCS-loss behavior set on every engaged boat (None: leave the
            boats' parameters alone).
    """

    def __init__(self, entries: list[VehicleEntry], *, origin: GeoOrigin | None = None,
                 passphrase: str | None = None, timeout_s: float = 3.0,
                 rate_hz: float = 5.0,
                 gcs_failsafe: GcsFailsafe | None = DEFAULT_GCS_FAILSAFE) -> None:
        self.entries = entries
        self.gcs_failsafe = gcs_failsafe
        self.origin = origin
        self.passphrase = passphrase
        self.timeout_s, self.rate_hz = timeout_s, rate_hz
        self.links: dict[str, MavlinkLink] = {}
        self.vehicles: list[MavlinkVehicle | None] | None = None
        seen: set[tuple[str, int]] = set()
        for e in entries:
            if e.kind == "mavlink":
                key = (str(parse_url(e.url or "")), e.sysid)
                if key in seen:
                    raise ValueError(f"system id {e.sysid} appears twice on {key[0]}")
                seen.add(key)

    def _open(self, sim: Simulation) -> list[MavlinkVehicle | None]:
        vehicles: list[MavlinkVehicle | None] = []
        try:
            for k, e in enumerate(self.entries):
                if e.kind == "sim":
                    vehicles.append(None)
                    continue
                url = str(parse_url(e.url or ""))
                link = self.links.get(url)
                if link is None:
                    link = MavlinkLink(url, accept_sysids=(), passphrase=self.passphrase,
                                       heartbeat=True)
                    self.links[url] = link
                name = e.name or (sim.names[k] if k < sim.n_agents else f"sysid{e.sysid}")
                vehicles.append(MavlinkVehicle(link, e.sysid, name=name,
                                               timeout_s=self.timeout_s, rate_hz=self.rate_hz,
                                               engage=e.engage,
                                               gcs_failsafe=self.gcs_failsafe))
        except Exception:
            self.close()
            raise
        return vehicles

    def __call__(self, sim: Simulation) -> VehicleBackend:
        if self.vehicles is None:
            if len(self.entries) > sim.n_agents:
                raise ValueError(
                    f"{len(self.entries)} vehicles listed but scenario {sim.scenario.name} "
                    f"has {sim.n_agents} boats; set the scenario's boat count")
            self.vehicles = self._open(sim)
        return MavlinkBackend(sim, self.vehicles, origin=self.origin)

    def stats(self) -> dict[str, Any]:
        """Counters of every link, by URL."""
        return {url: link.stats.as_dict() for url, link in self.links.items()}

    def status(self) -> list[dict[str, Any] | None]:
        """Per fleet row: the MAVLink vehicle's status or None (simulated)."""
        return [v.status() if v is not None else None for v in (self.vehicles or [])]

    def close(self) -> None:
        """Stop every vehicle's sender and close every link."""
        for v in self.vehicles or []:
            if v is not None:
                v.stop()
        for link in self.links.values():
            link.close()
        self.links.clear()


def backend_factory_from_args(
    mavlink: str | None,
    fleet_file: str | None,
    origin: GeoOrigin | tuple[float, float] | None = None,
    *,
    passphrase: str | None = None,
) -> Callable[[Simulation], VehicleBackend] | None:
    """The ``backend_factory`` for :class:`Simulation` from ``cbpa serve`` options.

    Args:
        mavlink: ``--mavlink URL[@SYSID][,…]`` or None.
        fleet_file: path of a fleet TOML file or None (not both).
        origin: geodetic origin (lat, lon degrees); None: the scenario's or the default.
        passphrase: MAVLink 2 signing passphrase (overrides the fleet file's).

    Returns:
        A :class:`MavlinkFleet` (callable; call ``.close()`` at shutdown), or None when
        neither option is given (the simulation's own backend).
    """
    if mavlink and fleet_file:
        raise ValueError("give either --mavlink or --fleet, not both")
    if not mavlink and not fleet_file:
        return None
    if isinstance(origin, tuple):
        origin = GeoOrigin(float(origin[0]), float(origin[1]))
    f = FleetFile(parse_mavlink_arg(mavlink)) if mavlink else load_fleet(str(fleet_file))
    return MavlinkFleet(f.entries, origin=origin, passphrase=passphrase or f.passphrase,
                        gcs_failsafe=f.gcs_failsafe)
