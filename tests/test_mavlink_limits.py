"""Bounded MAVLink input: no per-source growth, and a junk flood cannot cut a boat off.

Issue 16, defect 6: one parser per UDP source with no cap (3.5 KB each), and a 54 k
datagram/s junk flood on loopback marked the real boat lost 89 % of the time.
"""

from __future__ import annotations

import functools
import socket
import subprocess
import sys
import time

import pytest
from conftest import poll_until

from console.server.mavlink.link import (
    BUSY_BATCH,
    MAX_STREAM_PARSERS,
    MAX_TCP_CLIENTS,
    MAX_UNKNOWN_PER_BATCH,
    MavlinkLink,
    mavlink,
)
from console.server.mavlink.simvehicle import SimVehicle
from console.server.mavlink.vehicle import GUIDED, MavlinkVehicle

WAIT_S = 20.0
FLOOD_S = 5.0
AFTER_S = 1.0  # keep watching after the flood: a loss shows 3 s after the last heartbeat
FLOOD_MAX = 400_000  # datagrams, whatever the machine's speed

FLOODER = r"""
import random, socket, sys, time
rng = random.Random(int(sys.argv[3]))
ports = [int(p) for p in sys.argv[1].split(",")]
end = time.monotonic() + float(sys.argv[2])
limit = int(sys.argv[4])
socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(8)]  # 8 sources
junk = []
for k in range(256):
    n = rng.randint(13, 267)
    b = bytearray(rng.getrandbits(8) for _ in range(n))
    if k % 2:  # half look like MAVLink 2 frames of the right length (bad CRC, unknown id)
        b[0], b[1], b[2] = 0xFD, n - 12, 0
    junk.append(bytes(b))
sent = 0
while time.monotonic() < end and sent < limit:
    for i in range(64):
        for p in ports:
            try:
                socks[i & 7].sendto(junk[(sent + i) & 255], ("127.0.0.1", p))
            except OSError:
                pass
    sent += 64
print(sent)
"""


def heartbeat(sysid: int = 1) -> bytes:
    e = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return e.heartbeat_encode(mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                              0, 0, 0).pack(e)


wait_until = functools.partial(poll_until, timeout=WAIT_S)


def test_udp_sources_do_not_grow_parsers():
    lk = MavlinkLink("udpin:127.0.0.1:0", accept_sysids={1})
    try:
        for k in range(1000):  # a thousand source addresses
            lk.feed(bytes([k % 256]) * 40, peer=("127.0.0.1", 20000 + k), datagram=True)
            lk.feed(heartbeat(9), peer=("127.0.0.1", 20000 + k), datagram=True)
        assert len(lk._parsers) == 0  # one datagram parser serves every source
        assert lk.feed(heartbeat(1), peer=("127.0.0.1", 1), datagram=True)
        for k in range(3 * MAX_STREAM_PARSERS):  # byte streams: bounded too
            lk.feed(b"\x00" * 10, peer=f"tcp{k}")
        assert len(lk._parsers) == MAX_STREAM_PARSERS
        assert len(lk._transport.peers()) == 1  # only the sender of sysid 1 is answered
    finally:
        lk.close()


def test_a_busy_batch_keeps_known_senders_and_sheds_junk():
    lk = MavlinkLink("udpin:127.0.0.1:0", accept_sysids={1})
    try:
        boat = ("127.0.0.1", 5000)
        assert lk.feed(heartbeat(1), peer=boat, datagram=True)  # now a known sender
        junk = [(b"\xfd" + bytes(40), ("127.0.0.1", 6000 + k % 50)) for k in range(500)]
        batch = [*junk[:250], (heartbeat(1), boat), *junk[250:]]
        order = lk._prioritise(batch)
        assert order[0] == (heartbeat(1), boat)  # the boat first, whatever arrived before
        assert len(order) == 1 + MAX_UNKNOWN_PER_BATCH
        assert lk.stats.shed == 500 - MAX_UNKNOWN_PER_BATCH
        assert lk._prioritise(junk[:BUSY_BATCH]) == junk[:BUSY_BATCH]  # not behind: all parsed
    finally:
        lk.close()


def test_tcp_clients_are_capped():
    lk = MavlinkLink("tcpin:127.0.0.1:0", accept_sysids={1})
    clients = []
    try:
        for _ in range(MAX_TCP_CLIENTS + 4):
            clients.append(socket.create_connection(("127.0.0.1", lk.port), timeout=2.0))
        wait_until(lambda: lk._transport.refused >= 4, "extra clients refused")
        assert len(lk._transport.peers()) == MAX_TCP_CLIENTS
    finally:
        for c in clients:
            c.close()
        lk.close()


@pytest.mark.parametrize("console_listens", [False, True], ids=["udpout", "udpin"])
def test_junk_flood_does_not_mark_the_boat_lost(console_listens):
    if console_listens:
        link = MavlinkLink("udpin:127.0.0.1:0", accept_sysids=(), heartbeat=True)
        boat = SimVehicle(f"udpout:127.0.0.1:{link.port}", 1, (42.0, -71.0))
        boat_port = boat.link._transport.sock.getsockname()[1]
        console_port = link.port
    else:
        boat = SimVehicle("udpin:127.0.0.1:0", 1, (42.0, -71.0))
        link = MavlinkLink(f"udpout:127.0.0.1:{boat.link.port}", accept_sysids=(),
                           heartbeat=True)
        boat_port = boat.link.port
        console_port = link._transport.sock.getsockname()[1]
    v = MavlinkVehicle(link, 1)
    flood = None
    try:
        wait_until(lambda: not v.lost and boat.mode == GUIDED and boat.armed, "engaged")
        heard_by_boat = boat.link.stats.accepted
        flood = subprocess.Popen(
            [sys.executable, "-c", FLOODER, f"{boat_port},{console_port}", str(FLOOD_S), "16",
             str(FLOOD_MAX)], stdout=subprocess.PIPE, text=True)
        samples = lost = 0
        gcs_age = 0.0  # longest the boat went without the console's heartbeat (s)
        end = None
        while end is None or time.monotonic() < end:
            if end is None and flood.poll() is not None:
                end = time.monotonic() + AFTER_S
            samples += 1
            lost += v.lost
            if boat.gcs_heard is not None:
                gcs_age = max(gcs_age, time.monotonic() - boat.gcs_heard)
            time.sleep(0.05)
        sent = int(flood.stdout.read().strip() or 0)
        assert sent > 10_000, "the flood did not run"
        assert lost == 0 and v.lost_count == 0, (lost, samples, link.stats.as_dict())
        # The boat kept hearing the console: its GCS failsafe (≥ 2 s + FS_TIMEOUT ≥ 1 s)
        # would not have fired either.
        assert gcs_age < 2.5, (gcs_age, boat.link.stats.as_dict())
        assert boat.link.stats.accepted - heard_by_boat >= 3
    finally:
        if flood is not None and flood.poll() is None:
            flood.kill()
            flood.wait()
        v.stop()
        link.close()
        boat.stop()


def test_udpout_hears_only_its_target():
    target = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    target.bind(("127.0.0.1", 0))
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    link = MavlinkLink(f"udpout:127.0.0.1:{target.getsockname()[1]}", accept_sysids={1})
    try:
        here = ("127.0.0.1", link._transport.sock.getsockname()[1])
        for _ in range(5):  # a valid heartbeat, from a stranger: the kernel drops it
            other.sendto(heartbeat(1), here)
        target.sendto(heartbeat(1), here)
        wait_until(lambda: link.stats.accepted >= 1, "the target heard")
        time.sleep(0.2)
        assert link.stats.accepted == 1 and link.stats.bytes_in == len(heartbeat(1))
    finally:
        link.close()
        target.close()
        other.close()


def test_udpout_to_an_unreachable_target_opens_and_counts_send_errors():
    # Broadcast without SO_BROADCAST: connect and send fail at once, nothing leaves.
    link = MavlinkLink("udpout:255.255.255.255:14550")
    try:
        assert not link._transport.connected
        assert link.send(link.mav.heartbeat_encode(6, 8, 0, 0, 0)) is False
        assert link.stats.send_errors == 1 and "cannot reach" in link.stats.last_error
    finally:
        link.close()
