"""GCS-loss behaviour: the console sets ArduRover's GCS failsafe on every boat it engages,
and ``cbpa sim-vehicle`` honours it (issue 16, defect 7: when the console died, boats
stayed GUIDED and armed and coasted).
"""

from __future__ import annotations

import functools
import math
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from conftest import poll_until

from console.server.mavlink.fleet import load_fleet
from console.server.mavlink.link import MavlinkLink, mavlink
from console.server.mavlink.simvehicle import PARAMS, SimVehicle
from console.server.mavlink.vehicle import (
    FAILSAFE_MAX_REQUESTS,
    FAILSAFE_WAIT_S,
    GUIDED,
    HOLD,
    MANUAL,
    RTL,
    GcsFailsafe,
    MavlinkVehicle,
)

WAIT_S = 30.0
GCS = ("127.0.0.1", 9)


wait_until = functools.partial(poll_until, timeout=WAIT_S)


def gcs_mav() -> mavlink.MAVLink:
    return mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def pack(e: mavlink.MAVLink, msg) -> bytes:
    b = msg.pack(e)
    e.seq = (e.seq + 1) % 256
    return b


# -- the simulated boat --------------------------------------------------------------


@pytest.fixture
def boat():
    b = SimVehicle("udpin:127.0.0.1:0", 1, (42.0, -71.0), start=False)
    yield b
    b.stop()


def param_set(boat: SimVehicle, e: mavlink.MAVLink, name: str, value: float) -> None:
    boat.link.feed(pack(e, e.param_set_encode(1, 1, name.encode(), value,
                                               mavlink.MAV_PARAM_TYPE_REAL32)),
                   peer=GCS, datagram=True)


def test_boat_parameters_set_read_and_refused(boat):
    e = gcs_mav()
    assert boat.params["FS_GCS_ENABLE"] == 0  # ArduRover's default: off
    param_set(boat, e, "FS_GCS_ENABLE", 1)
    param_set(boat, e, "FS_GCS_TIMEOUT", 3.0)
    param_set(boat, e, "FS_ACTION", 1)
    assert boat.params["FS_GCS_ENABLE"] == 1 and boat.params["FS_GCS_TIMEOUT"] == 3.0
    for name, bad in (("FS_GCS_TIMEOUT", 0.5), ("FS_ACTION", 9), ("FS_ACTION", 1.5),
                      ("FS_GCS_ENABLE", math.inf), ("NOT_A_PARAM", 1)):
        param_set(boat, e, name, bad)
    assert boat.params["FS_GCS_TIMEOUT"] == 3.0 and boat.params["FS_ACTION"] == 1
    assert boat.refused["param"] == 4  # NaN/inf never reaches the boat: dropped by the link
    assert boat.link.stats.out_of_range == 1
    assert set(boat.status()["params"]) == set(PARAMS)


def gcs_failsafe_case(boat: SimVehicle, action: int, mode: int = GUIDED) -> float:
    """Enable the failsafe (timeout 2 s, FS_TIMEOUT 1 s), arm in ``mode``, hear the GCS."""
    e = gcs_mav()
    for name, value in (("FS_GCS_ENABLE", 1), ("FS_GCS_TIMEOUT", 2.0), ("FS_TIMEOUT", 1.0),
                        ("FS_ACTION", action)):
        param_set(boat, e, name, value)
    boat.mode, boat.armed = mode, True
    boat.link.feed(pack(e, e.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                              mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)),
                   peer=GCS, datagram=True)
    assert boat.gcs_heard is not None
    return boat.gcs_heard


@pytest.mark.parametrize(("action", "mode", "armed"), [
    (2, HOLD, True), (4, HOLD, True), (6, HOLD, True), (1, RTL, True), (3, RTL, True),
    (5, GUIDED, False), (0, GUIDED, True)])
def test_boat_failsafe_actions(boat, action, mode, armed):
    t0 = gcs_failsafe_case(boat, action)
    boat.check_gcs_failsafe(t0 + 1.9)
    boat.check_gcs_failsafe(t0 + 2.0)  # the condition starts: FS_GCS_TIMEOUT without a GCS
    boat.check_gcs_failsafe(t0 + 2.9)
    assert boat.mode == GUIDED and not boat.failsafe  # … and must last FS_TIMEOUT more
    boat.check_gcs_failsafe(t0 + 3.1)
    assert (boat.mode, boat.armed, boat.failsafe) == (mode, armed, True)
    assert boat.failsafe_count == 1


def test_boat_failsafe_needs_a_gcs_heard_and_enabled(boat):
    boat.mode, boat.armed = GUIDED, True
    boat.check_gcs_failsafe(time.monotonic() + 1000)  # never heard a GCS: nothing
    t0 = gcs_failsafe_case(boat, 2)
    param_set(boat, gcs_mav(), "FS_GCS_ENABLE", 0)
    boat.check_gcs_failsafe(t0 + 100)
    boat.check_gcs_failsafe(t0 + 200)
    assert boat.mode == GUIDED and not boat.failsafe


def test_boat_in_manual_holds_and_a_heard_gcs_clears_the_failsafe(boat):
    t0 = gcs_failsafe_case(boat, 2, mode=MANUAL)  # ArduRover acts in any mode but RTL/HOLD
    boat.check_gcs_failsafe(t0 + 2.0)
    boat.check_gcs_failsafe(t0 + 3.5)
    assert boat.mode == HOLD
    boat.gcs_heard = t0 + 4.0  # heard again: cleared, and the mode stays
    boat.check_gcs_failsafe(t0 + 4.1)
    assert not boat.failsafe and boat.mode == HOLD


def test_rtl_steers_home_and_stops(boat):
    boat.state.x[0], boat.state.y[0] = 30.0, 40.0
    boat.mode, boat.armed = RTL, True
    h, v, on = boat.desired(time.monotonic())
    assert on and v == pytest.approx(boat.cruise_speed)
    assert h == pytest.approx(math.degrees(math.atan2(-30.0, -40.0)) % 360.0)
    for _ in range(1200):  # 120 s at 10 Hz
        boat.step(0.1)
    assert math.hypot(boat.state.x[0], boat.state.y[0]) < 5.0
    assert boat.desired(time.monotonic())[1] == 0.0 or math.hypot(
        boat.state.x[0], boat.state.y[0]) > 2.0


# -- the console ------------------------------------------------------------------------


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def sent_messages(link: MavlinkLink) -> list:
    out: list = []

    def record(msg, *, sysid=None):
        out.append(msg)
        return True
    link.send = record  # type: ignore[method-assign]
    return out


def boat_heartbeat(e: mavlink.MAVLink, mode: int = MANUAL, armed: bool = False) -> bytes:
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
        mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return pack(e, e.heartbeat_encode(mavlink.MAV_TYPE_SURFACE_BOAT,
                                      mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode, 0))


def param_value(e: mavlink.MAVLink, name: str, value: float) -> bytes:
    return pack(e, e.param_value_encode(name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32,
                                        5, 0))


def test_console_sets_the_failsafe_before_it_engages():
    link = MavlinkLink("udpin:127.0.0.1:0", accept_sysids={1})
    try:
        clock = FakeClock()
        v = MavlinkVehicle(link, 1, clock=clock, start=False,
                           gcs_failsafe=GcsFailsafe(timeout_s=4.0, action="rtl"))
        sent = sent_messages(link)
        e = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        link.feed(boat_heartbeat(e))
        v.service()
        sets = {m.param_id: m.param_value for m in sent if m.get_type() == "PARAM_SET"}
        assert sets == {"FS_GCS_ENABLE": 1.0, "FS_GCS_TIMEOUT": 4.0, "FS_ACTION": 1.0}
        assert all(m.get_type() == "PARAM_SET" for m in sent)  # no GUIDED, no arming yet
        assert v.status()["gcs_failsafe"] == "pending"
        link.feed(param_value(e, "FS_GCS_ENABLE", 1.0))
        link.feed(param_value(e, "FS_GCS_TIMEOUT", 4.0))
        link.feed(param_value(e, "FS_ACTION", 2.0))  # not what was asked: not confirmed
        sent.clear()
        clock.t += 1.0
        v.service()
        assert [m.param_id for m in sent if m.get_type() == "PARAM_SET"] == ["FS_ACTION"]
        link.feed(param_value(e, "FS_ACTION", 1.0))
        sent.clear()
        clock.t += 1.0
        v.service()
        assert v.failsafe_state == "set"
        kinds = [(m.get_type(), getattr(m, "command", None)) for m in sent]
        assert ("COMMAND_LONG", mavlink.MAV_CMD_DO_SET_MODE) in kinds
        assert ("COMMAND_LONG", mavlink.MAV_CMD_COMPONENT_ARM_DISARM) in kinds
        assert not any(m.get_type() == "PARAM_SET" for m in sent)
    finally:
        link.close()


def test_console_engages_a_boat_that_never_confirms_and_says_so():
    link = MavlinkLink("udpin:127.0.0.1:0", accept_sysids={1})
    try:
        clock = FakeClock()
        v = MavlinkVehicle(link, 1, clock=clock, start=False)
        sent = sent_messages(link)
        e = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        link.feed(boat_heartbeat(e))
        v.service()
        assert not any(m.get_type() == "COMMAND_LONG" for m in sent)
        clock.t += FAILSAFE_WAIT_S
        link.feed(boat_heartbeat(e))
        v.service()
        assert v.status()["gcs_failsafe"] == "unconfirmed"
        assert any(m.get_type() == "COMMAND_LONG" for m in sent)
        for _ in range(2 * FAILSAFE_MAX_REQUESTS):  # it keeps asking, a bounded number of times
            clock.t += 1.0
            link.feed(boat_heartbeat(e, mode=GUIDED, armed=True))
            v.service()
        rounds = sum(m.get_type() == "PARAM_SET" for m in sent) // 3
        assert rounds == FAILSAFE_MAX_REQUESTS == v.failsafe_requests
    finally:
        link.close()


def test_a_watched_boat_is_left_alone():
    link = MavlinkLink("udpin:127.0.0.1:0", accept_sysids={1})
    try:
        v = MavlinkVehicle(link, 1, clock=FakeClock(), start=False, engage=False)
        sent = sent_messages(link)
        link.feed(boat_heartbeat(mavlink.MAVLink(None, srcSystem=1, srcComponent=1)))
        v.service()
        assert sent == [] and v.status()["gcs_failsafe"] == "off"
    finally:
        link.close()


def test_fleet_file_failsafe_keys(tmp_path):
    f = tmp_path / "fleet.toml"
    row = '[[vehicle]]\nurl = "udpout:127.0.0.1:14551"\n'
    f.write_text(row)
    assert load_fleet(f).gcs_failsafe == GcsFailsafe(5.0, "hold")
    f.write_text('gcs_failsafe = "rtl"\ngcs_failsafe_timeout = 10\n' + row)
    assert load_fleet(f).gcs_failsafe == GcsFailsafe(10.0, "rtl")
    f.write_text('gcs_failsafe = "off"\n' + row)
    assert load_fleet(f).gcs_failsafe is None
    for bad in ('gcs_failsafe = "drift"\n', "gcs_failsafe_timeout = 1\n",
                'gcs_failsafe_timeout = "5"\n'):
        f.write_text(bad + row)
        with pytest.raises(ValueError, match=r"GCS failsafe|gcs_failsafe"):
            load_fleet(f)


# -- end to end: kill the console -------------------------------------------------------

CONSOLE = textwrap.dedent("""
    import sys, time
    from console.server.mavlink.link import MavlinkLink
    from console.server.mavlink.vehicle import GUIDED, GcsFailsafe, MavlinkVehicle
    link = MavlinkLink("udpout:127.0.0.1:" + sys.argv[1], accept_sysids=(), heartbeat=True)
    v = MavlinkVehicle(link, 1, gcs_failsafe=GcsFailsafe(timeout_s=2.0, action="hold"))
    v.command(90.0, 1.5)
    while not (v.mode == GUIDED and v.armed and v.failsafe_state == "set"):
        time.sleep(0.05)
    print("engaged", flush=True)
    time.sleep(600)
""")


def test_killed_console_leaves_the_boat_holding():
    boat = SimVehicle("udpin:127.0.0.1:0", 1, (42.0, -71.0))
    boat.params["FS_TIMEOUT"] = 1.0
    console = subprocess.Popen([sys.executable, "-c", CONSOLE, str(boat.link.port)],
                               stdout=subprocess.PIPE, text=True)
    try:
        assert console.stdout.readline().strip() == "engaged"
        assert boat.params["FS_GCS_ENABLE"] == 1 and boat.params["FS_GCS_TIMEOUT"] == 2.0
        wait_until(lambda: boat.state.speed[0] > 0.5, "under way")
        console.send_signal(signal.SIGKILL)
        console.wait(timeout=10.0)
        killed = time.monotonic()
        wait_until(lambda: boat.mode == HOLD, "HOLD after the console died")
        assert time.monotonic() - killed >= 2.0  # not before FS_GCS_TIMEOUT + FS_TIMEOUT
        assert boat.failsafe and boat.armed
        assert boat.desired(time.monotonic())[1] == 0.0  # the autopilot steers to a stop
        speed = float(boat.state.speed[0])
        wait_until(lambda: boat.state.speed[0] < speed / 2, "slowing down")
    finally:
        if console.poll() is None:
            console.kill()
            console.wait()
        boat.stop()
