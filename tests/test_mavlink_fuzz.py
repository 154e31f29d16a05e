"""Fuzzing the MAVLink input (seeded, bounded, a few seconds).

Random bytes, truncated and bit-flipped frames, lying headers, MAVLink 1 on a signed link,
spoofed system ids, forged signatures and replayed signed frames go into the console's
link (datagrams and a byte stream) and into the simulated boat, interleaved with genuine
traffic. Nothing raises, the reader thread keeps running, every genuine datagram is
delivered and nothing else is: the vehicle's state ends exactly as if only the genuine
frames had been sent.
"""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from console.server.mavlink.link import MavlinkLink, mavlink, signing_key, signing_timestamp
from console.server.mavlink.simvehicle import SimVehicle
from console.server.mavlink.vehicle import GUIDED, HOLD, MANUAL, MavlinkVehicle

PASS = "harbour"
SEED = 16
ROUNDS = 1500
GCS = ("127.0.0.1", 9)  # a peer address nobody listens on: answers go nowhere


class Encoder:
    """Genuine (or, with another key, forged) frames of one sender, signed or not."""

    def __init__(self, sysid: int, compid: int = 1, key: bytes | None = None) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = signing_timestamp(time.time())

    def pack(self, msg) -> bytes:
        b = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return b


def telemetry_frames(e: Encoder, rng: np.random.Generator) -> bytes:
    """One of the boat's telemetry messages with random but valid values."""
    m = e.mav
    k = int(rng.integers(4))
    if k == 0:
        return e.pack(m.heartbeat_encode(
            mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(rng.choice([0, 4, 15])), 4))
    if k == 1:
        return e.pack(m.global_position_int_encode(
            0, int(rng.integers(41e7, 43e7)), int(rng.integers(-72e7, -70e7)), 0, 0,
            int(rng.integers(-300, 300)), int(rng.integers(-300, 300)), 0, 0))
    if k == 2:
        return e.pack(m.attitude_encode(0, 0.0, 0.0, float(rng.uniform(-3.1, 3.1)), 0.0, 0.0,
                                        0.0))
    return e.pack(m.sys_status_encode(0, 0, 0, 0, 15000, -1, int(rng.integers(0, 101)),
                                      0, 0, 0, 0, 0, 0))


def mutate(frame: bytes, rng: np.random.Generator, *, tail: bool = True) -> bytes:
    """A corrupted copy of a frame (one of several kinds; ``tail``: may append junk, which
    leaves the frame itself intact — a replay, refused only when signed)."""
    b = bytearray(frame)
    k = int(rng.integers(6 if tail else 5))
    if k == 0:  # cut short
        return bytes(b[:int(rng.integers(0, len(b)))])
    if k == 1:  # one to three bytes flipped (never left unchanged)
        for i in rng.choice(len(b), size=int(rng.integers(1, 4)), replace=False):
            b[i] ^= int(rng.integers(1, 256))
        return bytes(b)
    if k == 2:  # the length field lies
        b[1] = (b[1] + int(rng.integers(1, 255))) % 256
        return bytes(b)
    if k == 3:  # unknown incompat flags
        b[2] |= int(rng.integers(1, 128)) << 1
        return bytes(b)
    if k == 4:  # the signature (or the CRC of an unsigned frame) replaced
        b[-6:] = rng.integers(0, 256, 6, dtype=np.uint8).tobytes()
        return bytes(b)
    return bytes(b) + rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8).tobytes()


def random_bytes(rng: np.random.Generator) -> bytes:
    data = rng.integers(0, 256, int(rng.integers(0, 300)), dtype=np.uint8).tobytes()
    if data and rng.random() < 0.5:  # start like a frame to get past the quick checks
        data = b"\xfd" + data[1:]
    return data


class FixedClock:
    def __call__(self) -> float:
        return 100.0


def build(passphrase: str | None) -> tuple[MavlinkLink, MavlinkVehicle]:
    link = MavlinkLink("udpin:127.0.0.1:0", accept_sysids={1}, passphrase=passphrase)
    return link, MavlinkVehicle(link, 1, clock=FixedClock(), start=False)


def hostile(rng: np.random.Generator, genuine: list[bytes], signed: bool,
            forger: Encoder, spoofer: Encoder) -> bytes:
    """One hostile datagram."""
    k = int(rng.integers(6 if signed else 4))
    if k == 0:
        return random_bytes(rng)
    if k == 1 and genuine:
        return mutate(genuine[int(rng.integers(len(genuine)))], rng, tail=signed)
    if k == 2:  # another system id (not listened for / not holding the key)
        return telemetry_frames(spoofer, rng)
    if k == 3:  # MAVLink 1 (never signed)
        m = spoofer.mav
        return m.heartbeat_encode(6, 8, 0, 0, 0).pack(m, force_mavlink1=True)
    if k == 4:  # the boat's own sysid with a random key, now or far in the future
        if rng.random() < 0.5:
            forger.mav.signing.timestamp = 2**48 - 2 - int(rng.integers(1000))
        return telemetry_frames(forger, rng)
    if genuine:  # a replay of a genuine signed frame
        return genuine[int(rng.integers(len(genuine)))]
    return random_bytes(rng)


@pytest.mark.parametrize("passphrase", [None, PASS], ids=["unsigned", "signed"])
def test_fuzzed_datagrams_change_nothing_but_genuine_state(passphrase):
    rng = np.random.default_rng(SEED)
    signed = passphrase is not None
    key = signing_key(PASS) if signed else None
    boat = Encoder(1, key=key)
    forger = Encoder(1, key=rng.integers(0, 256, 32, dtype=np.uint8).tobytes())
    spoofer = Encoder(int(rng.integers(2, 255)), key=key)
    link, v = build(passphrase)
    ref_link, ref = build(passphrase)
    genuine: list[bytes] = []
    try:
        for _ in range(ROUNDS):
            if rng.random() < 0.25:
                frame = telemetry_frames(boat, rng)
                genuine.append(frame)
                assert len(link.feed(frame, peer=("127.0.0.1", 5000), datagram=True)) == 1
                ref_link.feed(frame, peer=("127.0.0.1", 5000), datagram=True)
            else:
                bad = hostile(rng, genuine, signed, forger, spoofer)
                src = ("127.0.0.1", 6000 + int(rng.integers(100)))
                assert link.feed(bad, peer=src, datagram=True) == []
        assert link.stats.accepted == len(genuine)
        assert (link.stats.bad_signature > 0) == signed
        assert link.stats.unknown_sysid > 0 and link.stats.bad_crc > 0
        assert v.telemetry == ref.telemetry
        assert link.stats.dropped > ROUNDS // 2
    finally:
        link.close()
        ref_link.close()


def test_fuzzed_byte_stream_delivers_only_genuine_frames():
    """A TCP-like stream: junk between frames; what comes out is always a genuine frame."""
    rng = np.random.default_rng(SEED + 1)
    link, _ = build(PASS)
    boat = Encoder(1, key=signing_key(PASS))
    forger = Encoder(1, key=rng.integers(0, 256, 32, dtype=np.uint8).tobytes())
    genuine: set[bytes] = set()
    try:
        for _ in range(ROUNDS // 3):
            parts = []
            for _ in range(int(rng.integers(1, 6))):
                if rng.random() < 0.4:
                    f = telemetry_frames(boat, rng)
                    genuine.add(f)
                    parts.append(f)
                else:
                    parts.append(hostile(rng, list(genuine), True, forger, forger))
            blob = b"".join(parts)
            cut = int(rng.integers(0, len(blob) + 1))
            for chunk in (blob[:cut], blob[cut:]):  # split anywhere, as TCP does
                for m in link.feed(chunk, peer="stream"):
                    assert bytes(m.get_msgbuf()) in genuine
        assert link.stats.accepted > 0
    finally:
        link.close()


def test_reader_thread_survives_a_fuzz_burst():
    rng = np.random.default_rng(SEED + 2)
    link = MavlinkLink("udpin:127.0.0.1:0", accept_sysids={1}, passphrase=PASS)
    got: list[str] = []
    link.subscribe(lambda m: got.append(m.get_type()), 1)
    forger = Encoder(1, key=rng.integers(0, 256, 32, dtype=np.uint8).tobytes())
    spoofer = Encoder(7, key=signing_key(PASS))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _ in range(2000):
            s.sendto(hostile(rng, [], True, forger, spoofer), ("127.0.0.1", link.port))
        boat = Encoder(1, key=signing_key(PASS))
        end = time.monotonic() + 20.0
        while not got and time.monotonic() < end:
            s.sendto(telemetry_frames(boat, rng), ("127.0.0.1", link.port))
            time.sleep(0.05)
        assert got, link.stats.as_dict()
        assert all(th.is_alive() for th in link._threads)
    finally:
        s.close()
        link.close()


def test_fuzzed_commands_move_the_boat_only_as_the_ground_station_says():
    """The simulated boat: forged and replayed commands never change its mode, arming or
    failsafe parameters."""
    rng = np.random.default_rng(SEED + 3)
    boat = SimVehicle("udpin:127.0.0.1:0", 1, (42.0, -71.0), passphrase=PASS, start=False)
    gcs = Encoder(255, 190, key=signing_key(PASS))
    forger = Encoder(255, 190, key=rng.integers(0, 256, 32, dtype=np.uint8).tobytes())

    def command(e: Encoder, cmd: int, *p: float) -> bytes:
        params = [*p, *([0.0] * (7 - len(p)))]
        return e.pack(e.mav.command_long_encode(1, 1, cmd, 0, *params))

    def set_mode(e: Encoder, mode: int) -> bytes:
        return command(e, mavlink.MAV_CMD_DO_SET_MODE,
                       mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def arm(e: Encoder, on: bool) -> bytes:
        return command(e, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if on else 0.0)

    def param_set(e: Encoder, value: float) -> bytes:
        return e.pack(e.mav.param_set_encode(1, 1, b"FS_GCS_ENABLE", value,
                                             mavlink.MAV_PARAM_TYPE_INT8))

    sent: list[bytes] = []
    want_mode, want_armed, want_fs = MANUAL, False, 0.0
    try:
        for _ in range(ROUNDS // 3):
            if rng.random() < 0.3:  # the ground station's own command
                k = int(rng.integers(3))
                if k == 0:
                    want_mode = int(rng.choice([MANUAL, HOLD, GUIDED]))
                    frame = set_mode(gcs, want_mode)
                elif k == 1:
                    want_armed = bool(rng.random() < 0.5)
                    frame = arm(gcs, want_armed)
                else:  # the failsafe switch: a forgery must not turn it off (or on)
                    want_fs = float(rng.integers(2))
                    frame = param_set(gcs, want_fs)
                sent.append(frame)
                boat.link.feed(frame, peer=GCS, datagram=True)
            else:
                k = int(rng.integers(4))
                if k == 0 and sent:  # replay an old genuine command
                    bad = sent[int(rng.integers(len(sent)))]
                elif k == 1:  # forged as the ground station, maybe far in the future
                    if rng.random() < 0.5:
                        forger.mav.signing.timestamp = 2**48 - 2
                    bad = [set_mode(forger, int(rng.choice([MANUAL, HOLD, GUIDED]))),
                           arm(forger, bool(rng.random() < 0.5)),
                           param_set(forger, float(rng.integers(2)))][int(rng.integers(3))]
                elif k == 2 and sent:
                    bad = mutate(sent[int(rng.integers(len(sent)))], rng)
                else:
                    bad = random_bytes(rng)
                boat.link.feed(bad, peer=("127.0.0.1", 7000 + int(rng.integers(50))),
                               datagram=True)
            assert (boat.mode, boat.armed) == (want_mode, want_armed)
            assert boat.params["FS_GCS_ENABLE"] == want_fs
        assert boat.link.stats.accepted == len(sent)
    finally:
        boat.stop()
