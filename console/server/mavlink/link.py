"""One MAVLink link: a transport (UDP or TCP), a reader thread and counted, checked parsing.

URLs follow pymavlink/MAVProxy:

* ``udpin:HOST:PORT`` — bind and listen; replies go to whoever sent from which system id.
* ``udpout:HOST:PORT`` — send to HOST:PORT; read the replies on the same socket.
* ``tcp:HOST:PORT`` — connect as a client (reconnects when the peer goes away).
* ``tcpin:HOST:PORT`` — listen for TCP clients (any number).

Everything read is parsed by pymavlink's MAVLink 2 parser (one parser per TCP peer so
that interleaved byte streams cannot corrupt each other; UDP datagrams are each parsed on
their own) with robust parsing on, and then checked: garbage bytes, bad CRCs, bad
signatures, unknown message ids, unknown system ids and out-of-range values are dropped and
counted in :class:`LinkStats`; nothing a peer sends can stop the reader thread.

Signing is checked here, not by pymavlink: pymavlink's ``check_signature`` records a
stream's timestamp *before* it compares the signature, so one forged frame with a far-future
timestamp made every later genuine frame of that stream look replayed. :class:`SignatureCheck`
verifies the signature first and only then touches the per-stream replay window.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # signing and DEBUG_FLOAT_ARRAY need MAVLink 2

import contextlib
import hashlib
import hmac
import math
import select
import socket
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

GCS_SYSID = 255
"""System id of the console's own heartbeat (a ground station)."""
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER
"""Component id of the console (190, as ground stations use)."""
SIGNING_EPOCH = 1_420_070_400
"""MAVLink 2 signing timestamps count 10 µs units from 2015-01-01 (Unix s)."""

SIGNING_FUTURE_S = 60.0
"""A signed frame stamped more than this (s) ahead of the local clock is refused."""
SIGNING_PAST_S = 60.0
"""A new signed stream may start at most this (s) behind the local clock (MAVLink's rule)."""
MAX_SIGNING_STREAMS = 1024
"""Replay windows kept per link; only verified frames create one."""

MAX_SPEED_M_S = 50.0
"""Any speed above this (m/s) on the link is treated as corrupt."""

Peer = Any
"""Opaque peer key of a transport (a UDP address, a TCP socket, or None)."""


def signing_key(passphrase: str) -> bytes:
    """The 32-byte MAVLink 2 secret key of a passphrase: sha256, as MAVProxy derives it."""
    if not isinstance(passphrase, str) or not passphrase:
        raise ValueError("signing passphrase must be a non-empty string")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def signing_timestamp(unix_s: float) -> int:
    """A MAVLink 2 signing timestamp (10 µs units since 2015-01-01) of a Unix time (s)."""
    return int((max(unix_s, SIGNING_EPOCH) - SIGNING_EPOCH) * 1e5)


class SteadyWallClock:
    """Unix time (s) read once, then advanced by the monotonic clock.

    A step of the system clock (NTP, an operator) after the link opened then moves
    neither the signing timestamps we send nor the bound on those we accept.
    """

    def __init__(self) -> None:
        self._wall, self._mono = time.time(), time.monotonic()

    def __call__(self) -> float:
        return self._wall + (time.monotonic() - self._mono)


_SIGNED_V2 = 0x01  # MAVLINK_IFLAG_SIGNED
_SIGNATURE_LEN = 13  # link id (1), timestamp (6), signature (6)


class SignatureCheck:
    """Verify MAVLink 2 signatures with a secret key, then apply per-stream replay windows.

    A stream is (system id, component id, link id) of the frame. A frame is accepted
    only when its signature is right (checked first, in constant time) and its timestamp
    is newer than the last one accepted on its stream and not more than
    :data:`SIGNING_FUTURE_S` ahead of the local clock; a stream's first frame may be at
    most :data:`SIGNING_PAST_S` behind it. Nothing changes for a refused frame.

    Args:
        key: the 32-byte secret key.
        clock: Unix time source (s); default a :class:`SteadyWallClock`.
    """

    def __init__(self, key: bytes, clock: Callable[[], float] | None = None) -> None:
        if len(key) != 32:
            raise ValueError("a MAVLink 2 signing key has 32 bytes")
        self.key = bytes(key)
        self.clock = clock if clock is not None else SteadyWallClock()
        self.streams: dict[tuple[int, int, int], int] = {}
        self._lock = threading.Lock()

    def verify(self, frame: bytes | bytearray) -> str | None:
        """None when ``frame`` (one whole MAVLink frame) is accepted, else why not.

        Only an accepted frame advances its stream's timestamp.
        """
        frame = bytes(frame)
        if len(frame) < 12 + _SIGNATURE_LEN or frame[0] != mavlink.PROTOCOL_MARKER_V2 or not (
                frame[2] & _SIGNED_V2):
            return "unsigned"
        expected = hashlib.sha256(self.key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, frame[-6:]):
            return "bad signature"
        link_id = frame[-13]
        stamp = int.from_bytes(frame[-12:-6], "little")
        now = signing_timestamp(self.clock())
        if stamp > now + int(SIGNING_FUTURE_S * 1e5):
            return "timestamp too far ahead"
        stream = (frame[5], frame[6], link_id)
        with self._lock:
            last = self.streams.get(stream)
            if last is None:
                if stamp < now - int(SIGNING_PAST_S * 1e5):
                    return "stale new stream"
                if len(self.streams) >= MAX_SIGNING_STREAMS:  # forget the quietest stream
                    del self.streams[min(self.streams, key=self.streams.__getitem__)]
            elif stamp <= last:
                return "replayed or old timestamp"
            self.streams[stream] = stamp
        return None


@dataclass
class LinkStats:
    """Counters of one link (all counts since the link opened).

    Attributes:
        bytes_in: bytes read from the transport.
        accepted: messages parsed, checked and delivered.
        garbage: runs of bytes that were not MAVLink (bad prefix, bad length).
        bad_crc: frames whose checksum did not match.
        bad_signature: frames refused by signing.
        unknown_msgid: frames of a message id outside the dialect.
        unknown_sysid: good messages from a system id nobody listens for.
        out_of_range: good messages with values outside their range (NaN, lat/lon, speed).
        shed: datagrams from senders not yet heard valid, dropped unparsed because the
            reader was behind (a flood).
        sent: messages written.
        send_errors: writes that failed (peer gone, buffer full).
    """

    bytes_in: int = 0
    accepted: int = 0
    garbage: int = 0
    bad_crc: int = 0
    bad_signature: int = 0
    unknown_msgid: int = 0
    unknown_sysid: int = 0
    out_of_range: int = 0
    shed: int = 0
    sent: int = 0
    send_errors: int = 0
    last_error: str = field(default="", compare=False)

    @property
    def dropped(self) -> int:
        """Everything read and not delivered."""
        return (self.garbage + self.bad_crc + self.bad_signature + self.unknown_msgid
                + self.unknown_sysid + self.out_of_range + self.shed)

    def as_dict(self) -> dict[str, int | str]:
        """Plain counters for the API and logs."""
        d: dict[str, int | str] = {k: getattr(self, k) for k in (
            "bytes_in", "accepted", "garbage", "bad_crc", "bad_signature", "unknown_msgid",
            "unknown_sysid", "out_of_range", "shed", "sent", "send_errors")}
        d["dropped"] = self.dropped
        d["last_error"] = self.last_error
        return d


@dataclass(frozen=True)
class Endpoint:
    """A parsed link URL.

    Attributes:
        kind: ``udpin``, ``udpout``, ``tcp`` or ``tcpin``.
        host: address to bind (``*in``) or to reach.
        port: UDP/TCP port (1..65535).
    """

    kind: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


KINDS = ("udpin", "udpout", "tcp", "tcpin")


def parse_url(url: str) -> Endpoint:
    """Parse ``kind:host:port``; a ``ValueError`` names the bad part.

    ``udp:`` is read as ``udpin:`` (pymavlink's meaning) and a missing host as 127.0.0.1.
    A listening URL may give port 0 for any free port (see :attr:`MavlinkLink.port`).
    """
    if not isinstance(url, str) or ":" not in url:
        raise ValueError(f"MAVLink URL must look like udpin:HOST:PORT, got {url!r}")
    kind, _, rest = url.strip().partition(":")
    kind = {"udp": "udpin"}.get(kind.lower(), kind.lower())
    if kind not in KINDS:
        raise ValueError(f"MAVLink URL {url!r}: kind must be one of {', '.join(KINDS)}")
    host, sep, port_s = rest.rpartition(":")
    if not sep:
        host, port_s = "", rest
    host = host or "127.0.0.1"
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"MAVLink URL {url!r}: port must be an integer") from None
    lowest = 0 if kind in ("udpin", "tcpin") else 1  # port 0: any free port (tests)
    if not lowest <= port <= 65535:
        raise ValueError(f"MAVLink URL {url!r}: port must be within {lowest}..65535")
    return Endpoint(kind, host, port)


# -- transports --------------------------------------------------------------------------


class _Transport:
    """Bytes in and out, keyed by peer. ``recv`` waits at most ``timeout`` seconds."""

    def recv(self, timeout: float) -> list[tuple[bytes, Peer]]:
        raise NotImplementedError

    def send(self, data: bytes, peer: Peer | None) -> bool:
        """Write to ``peer`` (None: every known peer); False when nobody was there."""
        raise NotImplementedError

    def peers(self) -> list[Peer]:
        raise NotImplementedError

    def port(self) -> int:
        """The local port (the bound one for listeners)."""
        return 0

    def note_peer(self, peer: Peer) -> None:
        """A valid message came from ``peer``: broadcasts should reach it."""

    def known(self, peer: Peer) -> bool:
        """True when ``peer`` has sent valid MAVLink (or is the one peer of a connection)."""
        return True

    def close(self) -> None:
        raise NotImplementedError


MAX_UDP_PEERS = 64
"""Senders a ``udpin`` link answers (and prefers when busy); junk sources never count."""
MAX_BATCH = 512
"""Datagrams read per wake-up of the reader (bounded work between other threads' turns)."""
BUSY_BATCH = 64
"""A batch larger than this (datagrams) means the reader is behind: junk load is shed."""
MAX_UNKNOWN_PER_BATCH = 16
"""Datagrams from senders not yet heard valid that one batch parses; the rest are shed."""
MAX_UNKNOWN_PER_SOURCE = 2
"""… and at most this many of them from any one source address."""
MAX_STREAM_PARSERS = 64
"""Byte-stream (TCP) parsers a link keeps; the oldest is dropped beyond this."""
MAX_TCP_CLIENTS = 16
"""Clients a ``tcpin`` link serves at once; more are refused."""
RCVBUF_BYTES = 1 << 20
"""Receive buffer asked of the kernel (bytes; Linux caps it at net.core.rmem_max)."""


class _Udp(_Transport):
    def __init__(self, ep: Endpoint) -> None:
        # No SO_REUSEADDR: on Linux it would let two boats share one UDP port silently,
        # and UDP needs no TIME_WAIT reuse for a restarted process to bind again.
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with contextlib.suppress(OSError):
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        self.listen = ep.kind == "udpin"
        self.target = (ep.host, ep.port)
        self.connected = False
        if self.listen:
            self.sock.bind(self.target)
        else:
            self._connect()
        self.sock.setblocking(False)
        self._peers: dict[Peer, float] = {}

    def _connect(self) -> None:
        """Connect a ``udpout`` socket to its target: the kernel then delivers only the
        target's datagrams, so no other sender can flood or spoof this link's input. A
        target not reachable yet (no route, name not resolving) is tried again on send."""
        if self.connected:
            return
        try:
            self.sock.connect(self.target)
        except OSError:
            return
        self.connected = True

    def recv(self, timeout: float) -> list[tuple[bytes, Peer]]:
        r, _, _ = select.select([self.sock], [], [], timeout)
        if not r:
            return []
        out: list[Any] = []
        while len(out) < MAX_BATCH:
            try:
                data, addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                break
            except OSError:  # ICMP port unreachable surfaces here on Linux: peer not up yet
                break
            out.append((data, addr))
        return out

    def send(self, data: bytes, peer: Peer | None) -> bool:
        if not self.listen:
            self._connect()
            if not self.connected:
                raise OSError(f"cannot reach {self.target[0]}:{self.target[1]} yet")
            self.sock.send(data)
            return True
        targets = [peer] if peer is not None else list(self._peers)
        for addr in targets:
            self.sock.sendto(data, addr)
        return bool(targets)

    def peers(self) -> list[Peer]:
        return list(self._peers) if self.listen else [self.target]

    def known(self, peer: Peer) -> bool:
        """True for a sender that has sent valid MAVLink (always, for ``udpout``)."""
        return not self.listen or peer in self._peers

    def note_peer(self, peer: Peer) -> None:
        # Only senders of valid MAVLink are answered, and only so many of them.
        if self.listen and peer is not None:
            self._peers[peer] = time.monotonic()
            if len(self._peers) > MAX_UDP_PEERS:  # forget the longest-silent sender
                del self._peers[min(self._peers, key=self._peers.__getitem__)]

    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def close(self) -> None:
        self.sock.close()


class _TcpClient(_Transport):
    def __init__(self, ep: Endpoint) -> None:
        self.target = (ep.host, ep.port)
        self.sock: socket.socket | None = None
        self._next_try = 0.0

    def _connect(self) -> socket.socket | None:
        if self.sock is None and time.monotonic() >= self._next_try:
            self._next_try = time.monotonic() + 1.0
            try:
                self.sock = socket.create_connection(self.target, timeout=1.0)
                self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            except OSError:
                self.sock = None
        return self.sock

    def recv(self, timeout: float) -> list[tuple[bytes, Peer]]:
        sock = self._connect()
        if sock is None:
            time.sleep(timeout)
            return []
        r, _, _ = select.select([sock], [], [], timeout)
        if not r:
            return []
        try:
            data = sock.recv(65536)
        except OSError:
            data = b""
        if not data:
            self._drop()
            return []
        return [(data, None)]

    def _drop(self) -> None:
        if self.sock is not None:
            self.sock.close()
        self.sock = None

    def send(self, data: bytes, peer: Peer | None) -> bool:
        sock = self._connect()
        if sock is None:
            raise OSError(f"not connected to {self.target}")
        try:
            sock.sendall(data)
        except OSError:
            self._drop()
            raise
        return True

    def peers(self) -> list[Peer]:
        return [None] if self.sock is not None else []

    def close(self) -> None:
        self._drop()


class _TcpServer(_Transport):
    def __init__(self, ep: Endpoint) -> None:
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind((ep.host, ep.port))
        self.server.listen(8)
        self.clients: list[socket.socket] = []
        self.refused = 0  # connections closed at once: MAX_TCP_CLIENTS reached
        self._lock = threading.Lock()

    def recv(self, timeout: float) -> list[tuple[bytes, Peer]]:
        with self._lock:
            socks = [self.server, *self.clients]
        r, _, _ = select.select(socks, [], [], timeout)
        out = []
        for s in r:
            if s is self.server:
                try:
                    conn, _ = self.server.accept()
                except OSError:
                    continue
                with self._lock:
                    full = len(self.clients) >= MAX_TCP_CLIENTS
                    if not full:
                        self.clients.append(conn)
                if full:
                    self.refused += 1
                    conn.close()
                else:
                    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                continue
            try:
                data = s.recv(65536)
            except OSError:
                data = b""
            if data:
                out.append((data, s))
            else:
                self._drop(s)
        return out

    def _drop(self, s: socket.socket) -> None:
        with self._lock:
            if s in self.clients:
                self.clients.remove(s)
        s.close()

    def send(self, data: bytes, peer: Peer | None) -> bool:
        with self._lock:
            targets = [peer] if peer is not None else list(self.clients)
        sent = False
        for s in targets:
            try:
                s.sendall(data)
                sent = True
            except OSError:
                self._drop(s)
        return sent

    def peers(self) -> list[Peer]:
        with self._lock:
            return list(self.clients)

    def port(self) -> int:
        return int(self.server.getsockname()[1])

    def close(self) -> None:
        for s in self.peers():
            self._drop(s)
        self.server.close()


def _open(ep: Endpoint) -> _Transport:
    if ep.kind in ("udpin", "udpout"):
        return _Udp(ep)
    if ep.kind == "tcp":
        return _TcpClient(ep)
    return _TcpServer(ep)


# -- value checks ------------------------------------------------------------------------


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def check_values(msg: Any) -> str | None:
    """Why a decoded message's values are out of range, or None when they are fine.

    Checks what the console and the simulated boat consume: positions (lat/lon within
    ±90/±180°, not exactly 0/0 which is "no fix"), speeds (≤ 50 m/s), angles and floats
    (finite), battery percentages (−1..100), parameter values (finite), the opinion array
    (finite, |v| ≤ 1e6).
    """
    t = msg.get_type()
    if t == "GLOBAL_POSITION_INT":
        if not (-900_000_000 <= msg.lat <= 900_000_000 and -1_800_000_000 <= msg.lon
                <= 1_800_000_000):
            return "lat/lon out of range"
        if msg.lat == 0 and msg.lon == 0:
            return "no position fix (0, 0)"
        if math.hypot(msg.vx, msg.vy) > MAX_SPEED_M_S * 100:
            return "absurd ground speed"
        if msg.hdg != 65535 and msg.hdg > 35999:
            return "heading out of range"
    elif t == "ATTITUDE":
        if not _finite(msg.roll, msg.pitch, msg.yaw, msg.yawspeed) or abs(msg.yaw) > 7.0:
            return "non-finite or out-of-range attitude"
    elif t in ("SYS_STATUS", "BATTERY_STATUS"):
        if not -1 <= msg.battery_remaining <= 100:
            return "battery_remaining out of range"
    elif t == "SET_POSITION_TARGET_GLOBAL_INT":
        if not _finite(msg.vx, msg.vy, msg.vz, msg.yaw, msg.yaw_rate):
            return "non-finite target"
        if math.hypot(msg.vx, msg.vy) > MAX_SPEED_M_S:
            return "absurd target speed"
    elif t == "COMMAND_LONG":
        if not _finite(msg.param1, msg.param2, msg.param3, msg.param4):
            return "non-finite command parameter"
    elif t in ("PARAM_SET", "PARAM_VALUE"):
        if not _finite(msg.param_value):
            return "non-finite parameter value"
    elif t == "DEBUG_FLOAT_ARRAY" and not all(math.isfinite(v) and abs(v) <= 1e6
                                              for v in msg.data):
        return "non-finite or huge array value"
    return None


def _starts_with_frame(data: bytes) -> bool:
    """True when ``data`` begins with a MAVLink 1 or 2 header whose frame fits in it."""
    if len(data) >= 12 and data[0] == mavlink.PROTOCOL_MARKER_V2:
        signed = _SIGNATURE_LEN if data[2] & _SIGNED_V2 else 0
        return 12 + data[1] + signed <= len(data)
    if len(data) >= 8 and data[0] == mavlink.PROTOCOL_MARKER_V1:
        return 8 + data[1] <= len(data)
    return False


# -- the link ------------------------------------------------------------------------------

Handler = Callable[[Any], None]


class MavlinkLink:
    """A MAVLink 2 connection with a reader thread, per-sysid dispatch and counters.

    Args:
        url: ``udpin:``, ``udpout:``, ``tcp:`` or ``tcpin:`` HOST:PORT.
        source_system: our own system id (255 for the console, the boat's sysid for a
            simulated boat).
        source_component: our component id.
        accept_sysids: system ids whose messages are delivered; None accepts every id
            (a vehicle or an agent listening to a ground station and peers). Others are
            dropped and counted as ``unknown_sysid``.
        passphrase: MAVLink 2 signing passphrase; when set, outgoing messages are signed
            and unsigned or badly signed incoming ones are refused.
        heartbeat: send our own HEARTBEAT at 1 Hz (a ground station's by default).
        heartbeat_type: MAV_TYPE of that heartbeat (``MAV_TYPE_ONBOARD_CONTROLLER`` for
            an onboard agent).
    """

    def __init__(
        self,
        url: str,
        *,
        source_system: int = GCS_SYSID,
        source_component: int = GCS_COMPID,
        accept_sysids: Iterable[int] | None = None,
        passphrase: str | None = None,
        heartbeat: bool = False,
        heartbeat_type: int = mavlink.MAV_TYPE_GCS,
    ) -> None:
        self.endpoint = parse_url(url)
        if not 1 <= int(source_system) <= 255:
            raise ValueError(f"source_system must be within 1..255, got {source_system}")
        self.url = str(self.endpoint)
        self.stats = LinkStats()
        self.accept_sysids: set[int] | None = (
            None if accept_sysids is None else {int(s) for s in accept_sysids})
        self._key = signing_key(passphrase) if passphrase else None
        self.clock = SteadyWallClock()  # signing time, Unix s
        self.signature_check = (SignatureCheck(self._key, self.clock) if self._key is not None
                                else None)
        # The encoder: its own MAVLink object gives seq numbers and signing timestamps.
        self.mav = mavlink.MAVLink(None, srcSystem=int(source_system),
                                   srcComponent=int(source_component))
        self._setup_signing(self.mav)
        # Parsers never hold the key: signatures are checked by self.signature_check.
        self._parsers: dict[Any, mavlink.MAVLink] = {}  # byte streams, by peer
        self._datagram_parser = self._new_parser()  # every UDP datagram, reset after each
        self._sysid_peer: dict[int, Peer] = {}
        self._handlers: dict[int | None, list[Handler]] = {}
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._transport = _open(self.endpoint)
        self._datagrams = self.endpoint.kind.startswith("udp")
        self._heartbeat_type = int(heartbeat_type)
        self._threads = [threading.Thread(target=self._read_loop, daemon=True,
                                          name=f"mavlink-read {self.url}")]
        if heartbeat:
            self._threads.append(threading.Thread(target=self._heartbeat_loop, daemon=True,
                                                  name=f"mavlink-hb {self.url}"))
        for th in self._threads:
            th.start()

    @property
    def port(self) -> int:
        """The local port a listening link is bound to (resolves a URL's port 0)."""
        return self._transport.port()

    # -- setup ---------------------------------------------------------------------------

    def _setup_signing(self, mav: mavlink.MAVLink) -> None:
        """Sign everything ``mav`` packs (outgoing only: incoming is checked by us)."""
        if self._key is None:
            return
        mav.signing.secret_key = self._key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 0
        mav.signing.timestamp = signing_timestamp(self.clock())
        mav.signing.allow_unsigned_callback = None

    def subscribe(self, handler: Handler, sysid: int | None = None) -> None:
        """Call ``handler(msg)`` for every accepted message from ``sysid`` (None: all).

        Handlers run on the reader thread and must be quick; an exception in one is
        counted in ``stats.last_error`` and never stops the link.
        """
        self._handlers.setdefault(None if sysid is None else int(sysid), []).append(handler)
        if sysid is not None and self.accept_sysids is not None:
            self.accept_sysids.add(int(sysid))

    # -- sending -------------------------------------------------------------------------

    def send(self, msg: Any, *, sysid: int | None = None) -> bool:
        """Pack and write one message; to the peer last heard as ``sysid`` when known.

        Returns False when nobody could be written to: a listening link that has heard
        no one yet, or a write that failed (counted in ``send_errors``).
        """
        peer = self._sysid_peer.get(sysid) if sysid is not None else None
        with self._send_lock:
            if self._key is not None:  # stamp with the clock, never behind it (s → 10 µs)
                self.mav.signing.timestamp = max(self.mav.signing.timestamp,
                                                 signing_timestamp(self.clock()))
            buf = msg.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
            try:
                written = self._transport.send(buf, peer)
            except OSError as exc:
                self.stats.send_errors += 1
                self.stats.last_error = f"send: {exc}"
                return False
        if written:
            self.stats.sent += 1
        return written

    def send_heartbeat(self) -> None:
        """One HEARTBEAT of a non-autopilot (type GCS by default, autopilot INVALID)."""
        self.send(self.mav.heartbeat_encode(self._heartbeat_type, mavlink.MAV_AUTOPILOT_INVALID,
                                            0, 0, mavlink.MAV_STATE_ACTIVE))

    def _heartbeat_loop(self) -> None:
        while not self._stop.is_set():
            self.send_heartbeat()
            self._stop.wait(1.0)

    # -- reading -------------------------------------------------------------------------

    def feed(self, data: bytes, peer: Peer = None, *, datagram: bool = False) -> list[Any]:
        """Parse raw bytes as if read from ``peer``; deliver and return the good messages.

        The reader thread calls this; tests call it directly with crafted bytes. A
        ``datagram`` is self-contained (UDP): it must begin with a whole frame (else it is
        garbage, dropped before any parsing), a frame cut short at its end is garbage, and
        no parser state outlives it — so UDP keeps one parser for every sender instead of
        one per source address. Byte streams (TCP) keep one parser per peer, at most
        :data:`MAX_STREAM_PARSERS`.
        """
        self.stats.bytes_in += len(data)
        if datagram:
            if not _starts_with_frame(data):
                self.stats.garbage += 1
                self.stats.last_error = "datagram does not begin with a MAVLink frame"
                return []
            parser = self._datagram_parser
        else:
            parser = self._parsers.get(peer)
            if parser is None:
                parser = self._new_parser()
                self._parsers[peer] = parser
                while len(self._parsers) > MAX_STREAM_PARSERS:  # the oldest peer's goes
                    del self._parsers[next(iter(self._parsers))]
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception as exc:  # a parser bug must not stop the link
            self.stats.garbage += 1
            self.stats.last_error = f"parse: {exc}"
            if datagram:
                self._datagram_parser = self._new_parser()
            else:
                self._parsers.pop(peer, None)
            return []
        good = [m for m in msgs if self._accept(m, peer)]
        if datagram:
            if parser.buf_len() > 0:
                self.stats.garbage += 1
                self.stats.last_error = "truncated frame at the end of a datagram"
            parser.buf, parser.buf_index = bytearray(), 0
            parser.expected_length = mavlink.HEADER_LEN_V1 + 2
            parser.have_prefix_error = False
        return good

    def _new_parser(self) -> mavlink.MAVLink:
        parser = mavlink.MAVLink(None, srcSystem=self.mav.srcSystem)
        parser.robust_parsing = True
        return parser

    def _accept(self, m: Any, peer: Peer) -> bool:
        t = m.get_type()
        if t == "BAD_DATA":
            reason = str(getattr(m, "reason", ""))
            if "CRC" in reason:
                self.stats.bad_crc += 1
            elif "signature" in reason.lower():
                self.stats.bad_signature += 1
            else:
                self.stats.garbage += 1
            self.stats.last_error = reason[:120]
            return False
        if t.startswith("UNKNOWN"):
            self.stats.unknown_msgid += 1
            return False
        if self.signature_check is not None:
            frame = m.get_msgbuf()
            why = self.signature_check.verify(frame)
            if why is not None:
                self.stats.bad_signature += 1
                self.stats.last_error = f"{t} from {m.get_srcSystem()}: {why}"
                return False
            m._signed, m._link_id = True, frame[-13]
            with self._send_lock:  # never sign behind a verified peer (MAVLink's rule)
                self.mav.signing.timestamp = max(self.mav.signing.timestamp,
                                                 int.from_bytes(frame[-12:-6], "little"))
        src = m.get_srcSystem()
        if self.accept_sysids is not None and src not in self.accept_sysids:
            self.stats.unknown_sysid += 1
            return False
        why = check_values(m)
        if why is not None:
            self.stats.out_of_range += 1
            self.stats.last_error = f"{t} from {src}: {why}"
            return False
        self._sysid_peer[src] = peer
        self._transport.note_peer(peer)
        self.stats.accepted += 1
        for h in (*self._handlers.get(src, ()), *self._handlers.get(None, ())):
            try:
                h(m)
            except Exception as exc:  # one bad handler must not stop the link
                self.stats.last_error = f"handler: {type(exc).__name__}: {exc}"
        return True

    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                chunks = self._transport.recv(0.1)
            except (OSError, ValueError) as exc:
                if self._stop.is_set():
                    return
                self.stats.last_error = f"recv: {exc}"
                time.sleep(0.1)
                continue
            if self._datagrams:
                chunks = self._prioritise(chunks)
            for data, peer in chunks:
                self.feed(data, peer, datagram=self._datagrams)

    def _prioritise(self, batch: list[tuple[bytes, Peer]]) -> list[tuple[bytes, Peer]]:
        """A batch of datagrams in the order to parse them, junk load shed.

        A batch of up to :data:`BUSY_BATCH` is parsed as it came. A bigger one means the
        reader is behind: senders already heard valid come first, all of them; from the
        others at most :data:`MAX_UNKNOWN_PER_BATCH` datagrams
        (:data:`MAX_UNKNOWN_PER_SOURCE` a source) are parsed and the rest counted as
        ``shed``. A flood of junk then costs one read per datagram and never delays the
        boats' heartbeats behind it.
        """
        if len(batch) <= BUSY_BATCH:
            return batch
        known: list[tuple[bytes, Peer]] = []
        unknown: list[tuple[bytes, Peer]] = []
        per_source: dict[Peer, int] = {}
        for item in batch:
            peer = item[1]
            if self._transport.known(peer):
                known.append(item)
                continue
            n = per_source.get(peer, 0)
            if n < MAX_UNKNOWN_PER_SOURCE and len(unknown) < MAX_UNKNOWN_PER_BATCH:
                per_source[peer] = n + 1
                unknown.append(item)
            else:
                self.stats.shed += 1
                self.stats.bytes_in += len(item[0])
        return known + unknown

    # -- lifetime ------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the threads and close the transport (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        for th in self._threads:
            if th is not threading.current_thread():
                th.join(timeout=1.0)
        self._transport.close()

    def __enter__(self) -> MavlinkLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
