"""The MAVLink link: hostile bytes are dropped and counted, never fatal; the watchdog."""

from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.server.mavlink.fleet import (
    VehicleEntry,
    backend_factory_from_args,
    load_fleet_file,
    parse_mavlink_arg,
)
from console.server.mavlink.link import MavlinkLink, mavlink, parse_url, signing_key
from console.server.mavlink.vehicle import GUIDED, MavlinkVehicle


def enc(sysid: int = 1, passphrase: str | None = None) -> mavlink.MAVLink:
    m = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if passphrase:
        m.signing.secret_key = signing_key(passphrase)
        m.signing.sign_outgoing = True
        m.signing.timestamp = int((time.time() - 1_420_070_400) * 1e5)
    return m


def heartbeat(e: mavlink.MAVLink, mode: int = GUIDED, armed: bool = True) -> bytes:
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
        mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    b = e.heartbeat_encode(mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                           base, mode, mavlink.MAV_STATE_ACTIVE).pack(e)
    e.seq = (e.seq + 1) % 256
    return b


def position(e: mavlink.MAVLink, lat: float, lon: float, vx: int = 0, vy: int = 0) -> bytes:
    return e.global_position_int_encode(0, int(lat * 1e7), int(lon * 1e7), 0, 0, vx, vy, 0,
                                        0).pack(e)


@pytest.fixture
def link():
    lk = MavlinkLink("udpin:127.0.0.1:0", accept_sysids={1})
    yield lk
    lk.close()


def test_parse_url_kinds_and_errors():
    assert str(parse_url("udpout:127.0.0.1:14550")) == "udpout:127.0.0.1:14550"
    assert parse_url("udp:0.0.0.0:14550").kind == "udpin"
    assert parse_url("tcp:localhost:5760").port == 5760
    for bad in ("serial:/dev/ttyUSB0", "udpout:127.0.0.1:x", "udpout:127.0.0.1:0", "nonsense"):
        with pytest.raises(ValueError, match="MAVLink URL"):
            parse_url(bad)


def test_garbage_then_good_message(link):
    got = []
    link.subscribe(got.append, 1)
    rng = np.random.default_rng(7)
    junk = bytes(rng.integers(0, 256, 500, dtype=np.uint8).tolist())
    junk = junk.replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x00")  # no false frame starts
    assert link.feed(junk) == []
    assert link.stats.garbage >= 1
    assert link.stats.accepted == 0
    good = link.feed(heartbeat(enc(1)))
    assert [m.get_type() for m in good] == ["HEARTBEAT"]
    assert len(got) == 1
    assert link.stats.accepted == 1


def test_bad_crc_counted(link):
    b = bytearray(heartbeat(enc(1)))
    b[-1] ^= 0xFF
    assert link.feed(bytes(b)) == []
    assert link.stats.bad_crc == 1
    assert link.stats.dropped == 1


def test_unknown_sysid_dropped(link):
    got = []
    link.subscribe(got.append)
    assert link.feed(heartbeat(enc(7))) == []
    assert link.stats.unknown_sysid == 1
    assert got == []


@pytest.mark.parametrize("payload", [
    lambda e: position(e, 95.0, 10.0),                     # latitude beyond the pole
    lambda e: position(e, 0.0, 0.0),                       # "no fix"
    lambda e: position(e, 42.0, -71.0, vx=10_000),         # 100 m/s
    lambda e: e.attitude_encode(0, 0.0, 0.0, math.nan, 0.0, 0.0, 0.0).pack(e),
    lambda e: e.sys_status_encode(0, 0, 0, 0, 12000, 0, 120, 0, 0, 0, 0, 0, 0).pack(e),
])
def test_out_of_range_values_dropped(link, payload):
    got = []
    link.subscribe(got.append, 1)
    assert link.feed(payload(enc(1))) == []
    assert link.stats.out_of_range == 1
    assert got == []
    assert link.feed(position(enc(1), 42.0, -71.0))  # the next good one still goes through


def test_handler_exception_does_not_stop_link(link):
    def boom(m):
        raise RuntimeError("handler bug")
    link.subscribe(boom, 1)
    assert link.feed(heartbeat(enc(1)))
    assert "handler bug" in link.stats.last_error
    assert link.feed(heartbeat(enc(1)))


def test_signing_refuses_unsigned_and_wrong_key():
    lk = MavlinkLink("udpin:127.0.0.1:0", accept_sysids={1}, passphrase="sesame")
    try:
        assert lk.feed(heartbeat(enc(1))) == []
        assert lk.feed(heartbeat(enc(1, "wrong")), peer="b") == []
        assert lk.stats.bad_signature == 2
        assert [m.get_type() for m in lk.feed(heartbeat(enc(1, "sesame")), peer="c")] == [
            "HEARTBEAT"]
    finally:
        lk.close()


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=400))
def test_arbitrary_bytes_never_raise(data):
    lk = _shared_link()
    before = lk.stats.accepted
    lk.feed(data, peer="fuzz", datagram=True)
    lk.feed(heartbeat(enc(1)), peer="fuzz", datagram=True)  # the same peer resyncs
    assert lk.stats.accepted == before + 1


_LINK: list[MavlinkLink] = []


def _shared_link() -> MavlinkLink:
    if not _LINK:
        _LINK.append(MavlinkLink("udpin:127.0.0.1:0", accept_sysids={1}))
    return _LINK[0]


def test_reader_thread_survives_garbage_datagrams(link):
    got = threading.Event()
    link.subscribe(lambda m: got.set(), 1)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        dest = ("127.0.0.1", link.port)
        for k in range(20):
            s.sendto(bytes([k]) * 64 + b"\xfd\x09\x00garbage", dest)
        s.sendto(heartbeat(enc(9)), dest)  # unknown sysid
        s.sendto(heartbeat(enc(1)), dest)
        assert got.wait(20.0)
    finally:
        s.close()
    assert link.stats.garbage + link.stats.bad_crc >= 1
    assert link.stats.unknown_sysid == 1


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_watchdog_lost_after_3_s_and_rejoin(link):
    clock = FakeClock()
    v = MavlinkVehicle(link, 1, clock=clock, start=False)
    assert v.lost  # never heard
    link.feed(heartbeat(enc(1)))
    assert not v.lost and v.mode == GUIDED and v.armed
    clock.t += 2.9
    assert not v.lost
    clock.t += 0.2
    assert v.lost and v.lost_count == 1
    link.feed(heartbeat(enc(1), armed=False))
    assert not v.lost and v.rejoin_count == 1 and not v.armed


def test_vehicle_telemetry_and_bad_commands(link):
    v = MavlinkVehicle(link, 1, start=False)
    e = enc(1)
    link.feed(position(e, 42.0, -71.0, vx=100, vy=100))
    link.feed(e.attitude_encode(0, 0.0, 0.0, -math.pi / 2, 0.0, 0.0, 0.0).pack(e))
    tel = v.telemetry
    assert tel.lat == pytest.approx(42.0) and tel.lon == pytest.approx(-71.0)
    assert tel.speed == pytest.approx(math.sqrt(2.0))
    assert tel.heading == pytest.approx(270.0)
    with pytest.raises(ValueError, match="speed"):
        v.command(10.0, -1.0)
    with pytest.raises(ValueError, match="heading"):
        v.command(math.nan, 1.0)


def test_fleet_arguments(tmp_path):
    e = parse_mavlink_arg("udpout:127.0.0.1:14551,udpin:127.0.0.1:14550@7")
    assert [(x.url, x.sysid) for x in e] == [("udpout:127.0.0.1:14551", 1),
                                             ("udpin:127.0.0.1:14550", 7)]
    with pytest.raises(ValueError, match="system id"):
        parse_mavlink_arg("udpout:127.0.0.1:14551@x")
    with pytest.raises(ValueError, match="kind"):
        VehicleEntry("boat")
    f = tmp_path / "fleet.toml"
    f.write_text('signing_passphrase = "pw"\n[[vehicle]]\nname = "abe"\nkind = "mavlink"\n'
                 'url = "udpout:127.0.0.1:14551"\nsysid = 3\n[[vehicle]]\nkind = "sim"\n')
    entries, pw = load_fleet_file(f)
    assert pw == "pw" and [x.kind for x in entries] == ["mavlink", "sim"]
    assert entries[0].sysid == 3
    f.write_text('[[vehicle]]\nkind = "mavlink"\nurl = "udpout:127.0.0.1:1"\nsysid = 300\n')
    with pytest.raises(ValueError, match="sysid"):
        load_fleet_file(f)
    f.write_text('[[vehicle]]\nkind = "sim"\ncolour = "red"\n')
    with pytest.raises(ValueError, match="unknown keys"):
        load_fleet_file(f)
    assert backend_factory_from_args(None, None) is None
    with pytest.raises(ValueError, match="not both"):
        backend_factory_from_args("udpout:127.0.0.1:1", str(f))


def sent_kinds(link: MavlinkLink) -> list[tuple[str, int]]:
    """Replace ``link.send`` by a recorder; returns the list it fills."""
    out: list[tuple[str, int]] = []

    def record(msg, *, sysid=None):
        cmd = getattr(msg, "command", -1) if msg.get_type() == "COMMAND_LONG" else -1
        out.append((msg.get_type(), cmd))
        return True
    link.send = record  # type: ignore[method-assign]
    return out


def test_engagement_and_operator_override(link):
    clock = FakeClock()
    v = MavlinkVehicle(link, 1, clock=clock, start=False, gcs_failsafe=None)
    sent = sent_kinds(link)
    e = enc(1)
    v.command(90.0, 1.0)
    link.feed(heartbeat(e, mode=0, armed=False))  # MANUAL, disarmed: engage it
    v.service()
    assert ("COMMAND_LONG", mavlink.MAV_CMD_DO_SET_MODE) in sent
    assert ("COMMAND_LONG", mavlink.MAV_CMD_COMPONENT_ARM_DISARM) in sent
    sent.clear()
    link.feed(heartbeat(e, mode=GUIDED, armed=True))
    v.service()
    assert sent == [("SET_POSITION_TARGET_GLOBAL_INT", -1)]
    # A pilot switches to MANUAL: the console lets go instead of fighting back.
    sent.clear()
    clock.t += 1.0
    link.feed(heartbeat(e, mode=0, armed=True))
    for _ in range(5):
        clock.t += 1.0
        link.feed(heartbeat(e, mode=0, armed=True))
        v.service()
    assert v.override and sent == []
    # Asked explicitly, it engages again.
    v.engage_now()
    v.service()
    assert ("COMMAND_LONG", mavlink.MAV_CMD_DO_SET_MODE) in sent
    # A loss and rejoin (a reboot into MANUAL, disarmed) is not an override either.
    link.feed(heartbeat(e, mode=GUIDED, armed=True))
    v.service()
    clock.t += 4.0
    assert v.lost
    link.feed(heartbeat(e, mode=0, armed=False))
    sent.clear()
    v.service()
    assert not v.override
    assert ("COMMAND_LONG", mavlink.MAV_CMD_COMPONENT_ARM_DISARM) in sent


def test_hold_and_release(link):
    clock = FakeClock()
    v = MavlinkVehicle(link, 1, clock=clock, start=False, gcs_failsafe=None)
    sent = sent_kinds(link)
    e = enc(1)
    v.command(0.0, 1.5)
    link.feed(heartbeat(e, mode=GUIDED, armed=True))
    v.hold()
    assert sent[-1] == ("COMMAND_LONG", mavlink.MAV_CMD_DO_SET_MODE)
    link.feed(heartbeat(e, mode=4, armed=True))
    sent.clear()
    clock.t += 1.0
    v.service()
    assert sent == []  # in HOLD: no targets, no mode requests, not an override
    v.release()
    v.service()
    assert sent == [("COMMAND_LONG", mavlink.MAV_CMD_DO_SET_MODE)]
    assert not v.override


def test_quick_hold_release_is_not_an_override(link):
    """A HOLD the console asked for must not look like a pilot's takeover once released,
    even when the heartbeat confirming it arrives after the release."""
    clock = FakeClock()
    v = MavlinkVehicle(link, 1, clock=clock, start=False, gcs_failsafe=None)
    sent = sent_kinds(link)
    e = enc(1)
    link.feed(heartbeat(e, mode=GUIDED, armed=True))
    v.service()
    clock.t += 0.1
    v.hold()
    clock.t += 0.1
    v.release()  # before any heartbeat showed HOLD
    v.service()  # still sees the stale GUIDED heartbeat
    clock.t += 0.5
    link.feed(heartbeat(e, mode=4, armed=True))  # the HOLD we asked for, reported late
    sent.clear()
    v.service()
    assert not v.override
    assert ("COMMAND_LONG", mavlink.MAV_CMD_DO_SET_MODE) in sent


def test_unknown_message_id_counted(link):
    b = bytearray(heartbeat(enc(1)))
    b[7:10] = (0x123456).to_bytes(3, "little")  # a message id outside the dialect
    assert link.feed(bytes(b)) == []
    assert link.stats.unknown_msgid == 1
    assert link.feed(heartbeat(enc(1)))
