"""MAVLink 2 signing that cannot be poisoned: signatures are verified before any state
changes, and every (sysid, compid, link_id) stream has its own replay window.

The attack of issue 16: one frame signed with a random key whose timestamp is 2^48 − 2.
pymavlink's ``check_signature`` stores the stream timestamp before it compares the
signature, so every later genuine frame of that stream looked "old" and was refused.
"""

from __future__ import annotations

import functools
import queue
import socket
import time

import numpy as np
import pytest
from conftest import poll_until

from console.server.mavlink.link import (
    GCS_COMPID,
    GCS_SYSID,
    SIGNING_FUTURE_S,
    SIGNING_PAST_S,
    MavlinkLink,
    SignatureCheck,
    mavlink,
    signing_key,
    signing_timestamp,
)
from console.server.mavlink.simvehicle import SimVehicle
from console.server.mavlink.vehicle import GUIDED, HOLD, MavlinkVehicle

PASS = "harbour"
WAIT_S = 20.0
POISON_TS = 2**48 - 2


def forged(sysid: int, compid: int, *, key: bytes, timestamp: int, link_id: int = 0) -> bytes:
    """A HEARTBEAT signed with ``key`` at ``timestamp`` (10 µs units since 2015)."""
    e = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    e.signing.secret_key = key
    e.signing.sign_outgoing = True
    e.signing.link_id = link_id
    e.signing.timestamp = timestamp
    return e.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                              mavlink.MAV_STATE_ACTIVE).pack(e)


def random_key(seed: int) -> bytes:
    return bytes(np.random.default_rng(seed).integers(0, 256, 32, dtype=np.uint8).tolist())


def signed_heartbeat(sysid: int, compid: int = 1, *, passphrase: str = PASS,
                     timestamp: int | None = None, link_id: int = 0) -> bytes:
    ts = signing_timestamp(time.time()) if timestamp is None else timestamp
    return forged(sysid, compid, key=signing_key(passphrase), timestamp=ts, link_id=link_id)


wait_until = functools.partial(poll_until, timeout=WAIT_S)


# -- the check on its own ------------------------------------------------------------------


def test_forged_frame_changes_no_state():
    check = SignatureCheck(signing_key(PASS))
    good = signed_heartbeat(1)
    assert check.verify(good) is None
    before = dict(check.streams)
    for seed in range(5):
        bad = forged(1, 1, key=random_key(seed), timestamp=POISON_TS)
        assert check.verify(bad) == "bad signature"
    assert check.streams == before
    # The genuine stream carries on.
    assert check.verify(signed_heartbeat(1)) is None


def test_replay_window_per_stream():
    check = SignatureCheck(signing_key(PASS))
    now = signing_timestamp(time.time())
    first = signed_heartbeat(1, timestamp=now)
    assert check.verify(first) is None
    assert check.verify(first) == "replayed or old timestamp"  # the same frame again
    assert check.verify(signed_heartbeat(1, timestamp=now - 1)) == "replayed or old timestamp"
    # Another component, another link id: separate streams with their own windows.
    assert check.verify(signed_heartbeat(1, compid=191, timestamp=now - 5)) is None
    assert check.verify(signed_heartbeat(1, timestamp=now - 5, link_id=3)) is None
    assert check.verify(signed_heartbeat(1, timestamp=now + 1)) is None


def test_far_future_and_stale_new_streams_refused():
    check = SignatureCheck(signing_key(PASS))
    now = signing_timestamp(time.time())
    ahead = now + int((SIGNING_FUTURE_S + 30) * 1e5)
    assert check.verify(signed_heartbeat(1, timestamp=ahead)) == "timestamp too far ahead"
    assert check.verify(signed_heartbeat(1, timestamp=POISON_TS)) == "timestamp too far ahead"
    behind = now - int((SIGNING_PAST_S + 30) * 1e5)
    assert check.verify(signed_heartbeat(1, timestamp=behind)) == "stale new stream"
    assert not check.streams  # nothing refused was remembered
    assert check.verify(signed_heartbeat(1)) is None


def test_unsigned_and_mavlink1_refused():
    check = SignatureCheck(signing_key(PASS))
    e = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    plain = e.heartbeat_encode(6, 8, 0, 0, 0).pack(e)
    assert check.verify(plain) == "unsigned"
    v1 = e.heartbeat_encode(6, 8, 0, 0, 0).pack(e, force_mavlink1=True)
    assert check.verify(v1) == "unsigned"
    assert check.verify(b"") == "unsigned"


def test_link_refuses_a_forged_frame_and_keeps_the_stream():
    lk = MavlinkLink("udpin:127.0.0.1:0", accept_sysids={1}, passphrase=PASS)
    try:
        assert lk.feed(signed_heartbeat(1), peer="boat", datagram=True)
        poison = forged(1, 1, key=random_key(1), timestamp=POISON_TS)
        assert lk.feed(poison, peer="attacker", datagram=True) == []
        assert lk.stats.bad_signature == 1
        got = lk.feed(signed_heartbeat(1), peer="boat", datagram=True)
        assert [m.get_type() for m in got] == ["HEARTBEAT"]
        assert got[0]._signed
        # A replay of a genuine frame is refused too.
        frame = signed_heartbeat(1)
        assert lk.feed(frame, peer="boat", datagram=True)
        assert lk.feed(frame, peer="attacker", datagram=True) == []
        assert lk.stats.bad_signature == 2
    finally:
        lk.close()


def test_a_clock_step_moves_neither_bound(monkeypatch):
    """The link's signing clock reads the system clock once and then advances with the
    monotonic clock: stepping the system clock back ten minutes (NTP, an operator) does
    not make the peers' timestamps look far ahead, nor ours go back."""
    lk = MavlinkLink("udpin:127.0.0.1:0", accept_sysids={1}, passphrase=PASS)
    try:
        assert lk.signature_check is not None and lk.signature_check.clock is lk.clock
        real = time.time
        monkeypatch.setattr(time, "time", lambda: real() - 600.0)
        assert abs(lk.clock() - real()) < 1.0
        frame = signed_heartbeat(1, timestamp=signing_timestamp(real()))
        assert lk.feed(frame, peer=("127.0.0.1", 5000), datagram=True)
    finally:
        lk.close()


def test_outgoing_timestamps_follow_the_clock():
    """A long-running link signs with the wall clock, not a counter from its start, so a
    restarted peer (which only accepts a new stream at most a minute behind) accepts it."""
    lk = MavlinkLink("udpout:127.0.0.1:9", passphrase=PASS)
    try:
        lk.mav.signing.timestamp -= int(600 * 1e5)  # as if opened ten minutes ago
        lk.send_heartbeat()
        assert lk.mav.signing.timestamp >= signing_timestamp(time.time()) - int(1e5)
    finally:
        lk.close()


# -- both ways over the network --------------------------------------------------------


@pytest.fixture
def signed_pair():
    boat = SimVehicle("udpin:127.0.0.1:0", 1, (42.0, -71.0), passphrase=PASS)
    link = MavlinkLink(f"udpout:127.0.0.1:{boat.link.port}", accept_sysids=(),
                       passphrase=PASS, heartbeat=True)
    v = MavlinkVehicle(link, 1)
    yield boat, link, v
    v.stop()
    link.close()
    boat.stop()


def test_forged_timestamp_frame_leaves_the_link_working_both_ways(signed_pair):
    boat, link, v = signed_pair
    wait_until(lambda: not v.lost and boat.mode == GUIDED and boat.armed, "engaged")
    key = random_key(2026)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        # To the boat, as the ground station (sysid 255, compid 190, link 0) …
        attacker.sendto(forged(GCS_SYSID, GCS_COMPID, key=key, timestamp=POISON_TS),
                        ("127.0.0.1", boat.link.port))
        wait_until(lambda: boat.link.stats.bad_signature >= 1, "forgery refused by the boat")
        # … and to the console, as the boat (what its reader would be handed).
        for compid in (1, mavlink.MAV_COMP_ID_AUTOPILOT1):
            link.feed(forged(1, compid, key=key, timestamp=POISON_TS), peer=("127.0.0.1", 1),
                      datagram=True)
        assert link.stats.bad_signature >= 1
    finally:
        attacker.close()
    # Boat → console: heartbeats keep arriving, the boat never goes lost.
    heard = queue.Queue()
    link.subscribe(lambda m: heard.put(m.get_type()), 1)
    accepted = link.stats.accepted
    wait_until(lambda: link.stats.accepted >= accepted + 30, "telemetry still accepted")
    assert not v.lost and v.lost_count == 0
    # Console → boat: a HOLD is carried out, and a release goes back to GUIDED.
    v.hold()
    wait_until(lambda: boat.mode == HOLD, "HOLD carried out")
    v.release()
    wait_until(lambda: boat.mode == GUIDED, "GUIDED again")
    assert not v.lost


def test_cbpa_sim_vehicle_process_is_not_poisoned():
    """The same attack on a ``cbpa sim-vehicle`` process: it still obeys the console."""
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-m", "console", "sim-vehicle", "--sysid", "1", "--listen",
         "udpin:127.0.0.1:0", "--signing-passphrase", PASS],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    link = v = None
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        banner = proc.stdout.readline()  # "sim-vehicle sysid 1 on udpin:127.0.0.1:PORT, …"
        port = int(banner.split(" on ")[1].split(",")[0].rsplit(":", 1)[1])
        link = MavlinkLink(f"udpout:127.0.0.1:{port}", accept_sysids=(), passphrase=PASS,
                           heartbeat=True)
        v = MavlinkVehicle(link, 1)
        wait_until(lambda: not v.lost and v.mode == GUIDED and v.armed, "engaged")
        attacker.sendto(forged(GCS_SYSID, GCS_COMPID, key=random_key(7), timestamp=POISON_TS),
                        ("127.0.0.1", port))
        v.hold()
        wait_until(lambda: v.mode == HOLD, "HOLD carried out by the boat")
        v.release()
        wait_until(lambda: v.mode == GUIDED, "GUIDED again")
        assert v.lost_count == 0
    finally:
        attacker.close()
        if v is not None:
            v.stop()
        if link is not None:
            link.close()
        proc.terminate()
        try:
            proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
