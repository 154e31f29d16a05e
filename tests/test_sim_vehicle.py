"""The simulated ArduRover boat over a UDP loopback pair: modes, arming, targets, expiry."""

from __future__ import annotations

import contextlib
import functools
import math
import queue
import time

import pytest
from conftest import poll_until

from console.server.mavlink.link import MavlinkLink, mavlink
from console.server.mavlink.simvehicle import TARGET_TIMEOUT_S, SimVehicle
from console.server.mavlink.vehicle import GUIDED, HOLD, MANUAL, TYPE_MASK_VELOCITY_YAW

WAIT_S = 30.0


class Gcs:
    """A bare ground station: send raw messages, wait for the boat's answers."""

    def __init__(self, port: int) -> None:
        self.link = MavlinkLink(f"udpout:127.0.0.1:{port}", accept_sysids={1})
        self.q: queue.Queue = queue.Queue()
        self.link.subscribe(self.q.put, 1)
        self.mav = self.link.mav

    def wait(self, kind: str, pred=lambda m: True):
        end = time.monotonic() + WAIT_S
        while time.monotonic() < end:
            try:
                m = self.q.get(timeout=0.1)
            except queue.Empty:
                continue
            if m.get_type() == kind and pred(m):
                return m
        raise AssertionError(f"no {kind} within {WAIT_S} s")

    def command(self, cmd: int, *params: float):
        p = [*params, *([0.0] * (7 - len(params)))]
        self.link.send(self.mav.command_long_encode(1, 1, cmd, 0, *p))
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd)

    def target(self, heading_deg: float, speed: float, mask: int = TYPE_MASK_VELOCITY_YAW):
        self.link.send(self.mav.set_position_target_global_int_encode(
            0, 1, 1, mavlink.MAV_FRAME_GLOBAL_INT, mask, 0, 0, 0.0, speed, 0.0, 0.0, 0.0, 0.0,
            0.0, math.radians(heading_deg), 0.0))


@pytest.fixture
def pair():
    boat = SimVehicle("udpin:127.0.0.1:0", 1, (42.0, -71.0), start=False)
    gcs = Gcs(boat.link.port)
    gcs.link.send_heartbeat()  # the boat learns where the ground station is
    wait_until(lambda: boat.link.stats.accepted >= 1, "ground station heard")
    yield boat, gcs
    gcs.link.close()
    boat.stop()


def set_mode(gcs: Gcs, mode: int):
    return gcs.command(mavlink.MAV_CMD_DO_SET_MODE,
                       mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)


def test_heartbeat_identifies_an_ardurover_boat(pair):
    boat, gcs = pair
    boat.send_heartbeat()
    hb = gcs.wait("HEARTBEAT")
    assert hb.type == mavlink.MAV_TYPE_SURFACE_BOAT
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == MANUAL
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def test_modes_arming_and_acks(pair):
    boat, gcs = pair
    assert set_mode(gcs, GUIDED).result == mavlink.MAV_RESULT_ACCEPTED
    assert set_mode(gcs, 99).result == mavlink.MAV_RESULT_FAILED
    assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == (
        mavlink.MAV_RESULT_ACCEPTED)
    boat.send_heartbeat()
    hb = gcs.wait("HEARTBEAT")
    assert hb.custom_mode == GUIDED
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    # The legacy SET_MODE message is answered with an ACK naming the message id.
    gcs.link.send(gcs.mav.set_mode_encode(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, HOLD))
    ack = gcs.wait("COMMAND_ACK", lambda m: m.command == mavlink.MAVLINK_MSG_ID_SET_MODE)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert boat.mode == HOLD
    assert gcs.command(12345).result == mavlink.MAV_RESULT_UNSUPPORTED


def test_change_speed_refused_in_guided_only(pair):
    boat, gcs = pair
    assert gcs.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 1.5).result == (
        mavlink.MAV_RESULT_ACCEPTED)
    set_mode(gcs, GUIDED)
    assert gcs.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 1.5).result == (
        mavlink.MAV_RESULT_FAILED)
    assert boat.refused["change_speed"] == 1


wait_until = functools.partial(poll_until, timeout=WAIT_S)


def test_targets_drive_the_boat_and_expire(pair):
    boat, gcs = pair
    gcs.target(90.0, 1.5)  # not GUIDED yet: ignored
    wait_until(lambda: boat.refused["target_not_guided"] == 1, "refused")
    set_mode(gcs, GUIDED)
    gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.target(90.0, 1.5, mask=0b110111111000)  # a position target: not simulated
    wait_until(lambda: boat.refused["target_unsupported_mask"] == 1, "refused")
    gcs.target(90.0, 1.5)
    wait_until(lambda: boat.target is not None, "targeted")
    h, v, t0 = boat.target
    assert h == pytest.approx(90.0) and v == pytest.approx(1.5)
    for _ in range(100):  # 10 s of dynamics
        boat.step(0.1)
    assert boat.state.speed[0] > 0.5
    assert abs(boat.state.heading[0] - 90.0) < 5.0
    assert boat.state.x[0] > 3.0  # moved east
    assert boat.desired(t0 + TARGET_TIMEOUT_S - 0.1)[1] == pytest.approx(1.5)
    assert boat.desired(t0 + TARGET_TIMEOUT_S + 0.1)[1] == 0.0
    assert boat.target is None  # expired: the boat stops
    _lat, lon = boat.position_geodetic
    assert lon > -71.0


def test_disarmed_boat_does_not_move(pair):
    boat, gcs = pair
    set_mode(gcs, GUIDED)
    gcs.target(45.0, 2.0)
    wait_until(lambda: boat.target is not None, "targeted")
    for _ in range(50):
        boat.step(0.1)
    assert boat.state.speed[0] == 0.0


def test_running_boat_streams_telemetry():
    boat = SimVehicle("udpin:127.0.0.1:0", 1, (42.0, -71.0))
    gcs = Gcs(boat.link.port)
    try:
        gcs.link.send_heartbeat()
        pos = gcs.wait("GLOBAL_POSITION_INT")
        assert pos.lat == pytest.approx(42.0e7, abs=2) and pos.lon == pytest.approx(-71.0e7, abs=2)
        gcs.wait("ATTITUDE")
        assert 0 <= gcs.wait("SYS_STATUS").battery_remaining <= 100
        assert gcs.wait("BATTERY_STATUS").battery_remaining > 90
        gcs.wait("HEARTBEAT")
    finally:
        gcs.link.close()
        boat.stop()


def test_signed_link_refuses_an_unsigned_ground_station():
    boat = SimVehicle("udpin:127.0.0.1:0", 1, (42.0, -71.0), passphrase="harbour", start=False)
    plain = Gcs(boat.link.port)
    signed = MavlinkLink(f"udpout:127.0.0.1:{boat.link.port}", accept_sysids={1},
                         passphrase="harbour")
    answers: queue.Queue = queue.Queue()
    signed.subscribe(answers.put, 1)
    try:
        plain.link.send(plain.mav.command_long_encode(
            1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        wait_until(lambda: boat.link.stats.bad_signature >= 1, "unsigned refused")
        assert not boat.armed
        signed.send(signed.mav.command_long_encode(
            1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        wait_until(lambda: boat.armed, "armed by the signed ground station")
        ack = answers.get(timeout=WAIT_S)
        assert ack.get_type() == "COMMAND_ACK" and ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert ack._signed  # the boat signs its answers too
    finally:
        plain.link.close()
        signed.close()
        boat.stop()


def test_tcp_listen_and_connect():
    boat = SimVehicle("tcpin:127.0.0.1:0", 1, (42.0, -71.0))
    link = MavlinkLink(f"tcp:127.0.0.1:{boat.link.port}", accept_sysids={1}, heartbeat=True)
    q: queue.Queue = queue.Queue()
    link.subscribe(q.put, 1)
    try:
        end = time.monotonic() + WAIT_S
        kinds: set[str] = set()
        while time.monotonic() < end and not {"HEARTBEAT", "GLOBAL_POSITION_INT"} <= kinds:
            with contextlib.suppress(queue.Empty):
                kinds.add(q.get(timeout=0.2).get_type())
        assert {"HEARTBEAT", "GLOBAL_POSITION_INT"} <= kinds
    finally:
        link.close()
        boat.stop()


def test_pymavlink_client_sees_an_ardurover():
    """pymavlink's own ArduPilot-aware client names the modes and arms the boat."""
    import os

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    boat = SimVehicle("udpin:127.0.0.1:0", 1, (42.0, -71.0))
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{boat.link.port}",
                                      source_system=255)
    try:
        end = time.monotonic() + WAIT_S
        hb = None
        while hb is None and time.monotonic() < end:
            conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        assert hb is not None
        assert mavutil.mode_string_v10(hb) == "MANUAL"
        assert "GUIDED" in conn.mode_mapping()  # pymavlink recognises a Rover
        conn.set_mode("GUIDED")
        conn.arducopter_arm()
        wait_until(lambda: boat.mode == GUIDED and boat.armed, "GUIDED and armed")
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=WAIT_S)
        while hb is not None and not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=WAIT_S)
        assert hb is not None and mavutil.mode_string_v10(hb) == "GUIDED"
    finally:
        conn.close()
        boat.stop()
