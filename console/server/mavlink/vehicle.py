"""One MAVLink boat as the console sees it: telemetry, link watchdog, mode and targets.

:class:`MavlinkVehicle` listens to one system id on a :class:`MavlinkLink`. It keeps the
latest telemetry (HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE, SYS_STATUS, BATTERY_STATUS),
marks the boat *lost* after ``timeout_s`` without a HEARTBEAT and *rejoined* when one
arrives again, and drives it the way ArduRover wants to be driven in GUIDED: a sender
thread resends the latest heading and speed target as SET_POSITION_TARGET_GLOBAL_INT
(type_mask 2503: velocity + yaw) at ``rate_hz`` because the autopilot drops a target
after 3 s, and keeps asking for the wanted mode (GUIDED, or HOLD while held) and arming
until HEARTBEAT confirms them — a COMMAND_ACK alone is not proof (an early GUIDED
request is ACKed and then fails before the EKF has a GPS fix).

Operator override: once a boat has been GUIDED and armed, a change the console did not
ask for (a pilot's RC switch, another ground station, an autopilot failsafe, a disarm)
is respected — the console stops asking for GUIDED, stops arming and stops sending
targets (``override`` in :meth:`MavlinkVehicle.status`). It engages again only when told
(:meth:`MavlinkVehicle.engage_now`, or releasing a HOLD) or after the boat was lost and
heard again (a reboot).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from console.server.background import BackgroundLoop
from console.server.mavlink.link import MavlinkLink, mavlink

# ArduRover custom_mode numbers (Rover/mode.h).
MANUAL = 0
HOLD = 4
RTL = 11
GUIDED = 15
MODE_NAMES = {0: "MANUAL", 1: "ACRO", 3: "STEERING", 4: "HOLD", 5: "LOITER", 6: "FOLLOW",
              7: "SIMPLE", 10: "AUTO", 11: "RTL", 12: "SMART_RTL", 15: "GUIDED",
              16: "INITIALISING"}

TYPE_MASK_VELOCITY_YAW = 2503
"""SET_POSITION_TARGET type_mask: ignore position, acceleration and yaw rate; use vx, yaw."""


FAILSAFE_ACTIONS = {"hold": 2, "rtl": 1}
"""ArduRover FS_ACTION values the console can ask for on GCS loss."""
FAILSAFE_WAIT_S = 3.0
"""Engage a boat that has not confirmed the failsafe parameters after this long (s)."""
FAILSAFE_MAX_REQUESTS = 10
"""Rounds of PARAM_SET (1 s apart) before the console stops asking an unanswering boat."""


@dataclass(frozen=True)
class GcsFailsafe:
    """The GCS-loss behavior the console sets on every boat it engages.

    The console writes ArduRover's FS_GCS_ENABLE = 1, FS_GCS_TIMEOUT = ``timeout_s`` and
    FS_ACTION (2 HOLD or 1 RTL) by PARAM_SET and reads each PARAM_VALUE answer back: when
    the console dies or its link does, the boat stops (HOLD) or goes home (RTL) about
    ``timeout_s`` + FS_TIMEOUT (1.5 s by default) after the last console heartbeat.

    Attributes:
        timeout_s: FS_GCS_TIMEOUT, s (ArduRover's range 2..120).
        action: ``hold`` or ``rtl``.
    """

    timeout_s: float = 5.0
    action: str = "hold"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.timeout_s) and 2.0 <= self.timeout_s <= 120.0):
            raise ValueError(f"GCS failsafe timeout must be within 2..120 s, got {self.timeout_s}")
        if self.action not in FAILSAFE_ACTIONS:
            raise ValueError(f"GCS failsafe action must be one of {', '.join(FAILSAFE_ACTIONS)},"
                             f" got {self.action!r}")

    def params(self) -> dict[str, float]:
        """Parameter name → value, as written by PARAM_SET."""
        return {"FS_GCS_ENABLE": 1.0, "FS_GCS_TIMEOUT": float(self.timeout_s),
                "FS_ACTION": float(FAILSAFE_ACTIONS[self.action])}


DEFAULT_GCS_FAILSAFE = GcsFailsafe()
"""HOLD 5 s (+ FS_TIMEOUT) after the console's last heartbeat."""


def mode_name(custom_mode: int | None) -> str:
    """ArduRover mode name of a custom_mode (``?`` when unknown)."""
    if custom_mode is None:
        return "?"
    return MODE_NAMES.get(int(custom_mode), f"MODE{int(custom_mode)}")


@dataclass(frozen=True)
class Telemetry:
    """The latest telemetry of one boat (None where not yet received).

    Attributes:
        lat, lon: position (degrees).
        heading: nautical degrees (from ATTITUDE yaw, else GLOBAL_POSITION_INT hdg).
        speed: ground speed (m/s).
        battery: fraction remaining (0..1), None when the autopilot does not know.
        voltage: battery voltage (V).
        custom_mode: ArduRover mode number from HEARTBEAT.
        armed: from HEARTBEAT base_mode.
        last_heartbeat: monotonic time of the last HEARTBEAT (s).
        last_position: monotonic time of the last position (s).
    """

    lat: float | None = None
    lon: float | None = None
    heading: float | None = None
    speed: float | None = None
    battery: float | None = None
    voltage: float | None = None
    custom_mode: int | None = None
    armed: bool = False
    last_heartbeat: float | None = None
    last_position: float | None = None


class MavlinkVehicle:
    """One autopilot (one system id) on a link.

    Args:
        link: the link that carries it (possibly shared with other system ids).
        sysid: the boat's MAVLink system id (1..254).
        name: display name.
        timeout_s: no HEARTBEAT for this long (s) → lost.
        rate_hz: resend rate of the heading/speed target (Hz, ≥ 4: ArduRover drops a
            target after 3 s, and 4 Hz matches the MOOS helm).
        engage: ask for GUIDED and arm the boat when heard; False only watches.
        gcs_failsafe: the GCS-loss behavior written to an engaged boat before it is
            switched to GUIDED and armed (None: leave the boat's parameters alone).
        clock: monotonic time source (s), replaceable in tests.
        start: start the sender thread now.
    """

    def __init__(
        self,
        link: MavlinkLink,
        sysid: int,
        *,
        name: str | None = None,
        timeout_s: float = 3.0,
        rate_hz: float = 5.0,
        engage: bool = True,
        gcs_failsafe: GcsFailsafe | None = DEFAULT_GCS_FAILSAFE,
        clock: Callable[[], float] = time.monotonic,
        start: bool = True,
    ) -> None:
        if not 1 <= int(sysid) <= 254:
            raise ValueError(f"sysid must be within 1..254, got {sysid}")
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"timeout_s must be a positive number of seconds, got {timeout_s}")
        if not (math.isfinite(rate_hz) and 4.0 <= rate_hz <= 50.0):
            raise ValueError(f"rate_hz must be within 4..50 Hz, got {rate_hz}")
        self.link, self.sysid = link, int(sysid)
        self.name = name or f"sysid{sysid}"
        self.timeout_s, self.rate_hz, self.engage = float(timeout_s), float(rate_hz), engage
        self.clock = clock
        self._lock = threading.Lock()
        self._tel = Telemetry()
        self._target: tuple[float, float] | None = None
        self._held = False
        self._was_engaged = False  # seen GUIDED and armed since the last (re)engagement
        self._epoch = -math.inf  # heartbeats older than our last hold/engage are stale
        self._cmd_lock = threading.RLock()  # the tick thread and the sender thread
        self.override = False  # someone else took the boat: do not fight them
        self._was_lost = True
        self.lost_count = 0
        self.rejoin_count = 0
        self.acks: dict[int, int] = {}
        self.opinion: list[float] | None = None  # DEBUG_FLOAT_ARRAY "cbpa_z", agent mode
        self._last_mode_req = -math.inf
        self._last_arm_req = -math.inf
        self.targets_sent = 0
        self.gcs_failsafe = gcs_failsafe
        # Only boats the console engages get the failsafe; a watched boat is left alone.
        self._fs_wanted = (gcs_failsafe.params() if gcs_failsafe is not None and engage
                           else {})
        self.failsafe_confirmed: dict[str, float] = {}  # PARAM_VALUE answers that match
        self._fs_first_req: float | None = None
        self._last_param_req = -math.inf
        self.failsafe_requests = 0  # rounds of PARAM_SET since the last (re)engagement
        self._sender = BackgroundLoop(f"mavlink-vehicle {self.name}", 1.0 / self.rate_hz,
                                      self.service, what="target sender",
                                      on_error=self._sender_failed)
        link.subscribe(self._on_message, self.sysid)
        if start:
            self.start()

    # -- telemetry ---------------------------------------------------------------------------

    def _on_message(self, m: Any) -> None:
        t = m.get_type()
        now = self.clock()
        with self._lock:
            tel = self._tel
            if t == "HEARTBEAT":
                if m.autopilot == mavlink.MAV_AUTOPILOT_INVALID or m.type in (
                        mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER):
                    return  # a ground station or companion computer, not the autopilot
                tel = replace(tel, custom_mode=int(m.custom_mode),
                              armed=bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
                              last_heartbeat=now)
            elif t == "GLOBAL_POSITION_INT":
                hdg = tel.heading if m.hdg == 65535 or tel.heading is not None else m.hdg / 100
                tel = replace(tel, lat=m.lat * 1e-7, lon=m.lon * 1e-7,
                              speed=math.hypot(m.vx, m.vy) / 100.0, heading=hdg,
                              last_position=now)
            elif t == "ATTITUDE":
                tel = replace(tel, heading=math.degrees(m.yaw) % 360.0)
            elif t == "SYS_STATUS":
                tel = replace(tel, voltage=m.voltage_battery / 1000.0 if m.voltage_battery
                              != 65535 else tel.voltage,
                              battery=(m.battery_remaining / 100.0 if m.battery_remaining >= 0
                                       else tel.battery))
            elif t == "BATTERY_STATUS":
                if m.battery_remaining >= 0:
                    tel = replace(tel, battery=m.battery_remaining / 100.0)
            elif t == "COMMAND_ACK":
                self.acks[int(m.command)] = int(m.result)
            elif t == "PARAM_VALUE":
                name = str(m.param_id)
                want = self._fs_wanted.get(name)
                if want is not None and abs(float(m.param_value) - want) < 1e-3:
                    self.failsafe_confirmed[name] = float(m.param_value)
            elif t == "DEBUG_FLOAT_ARRAY" and m.name == "cbpa_z":
                self.opinion = [float(v) for v in m.data]
            self._tel = tel

    @property
    def telemetry(self) -> Telemetry:
        """The latest telemetry (an immutable snapshot)."""
        return self._tel

    @property
    def lost(self) -> bool:
        """True when never heard or no HEARTBEAT for ``timeout_s``; counts transitions."""
        hb = self._tel.last_heartbeat
        lost = hb is None or self.clock() - hb > self.timeout_s
        with self._lock:  # the sender thread and the tick both ask
            self._count_transition(lost)
        return lost

    def _count_transition(self, lost: bool) -> None:
        if lost != self._was_lost:
            if lost:
                self.lost_count += 1
            elif self.lost_count:
                self.rejoin_count += 1
                # Heard again after a loss (often a reboot into MANUAL, disarmed): engage
                # afresh instead of reading the new state as an operator override.
                self.override = False
                self._was_engaged = False
                self._epoch = self.clock()
                self.failsafe_confirmed = {}  # maybe another autopilot: write them again
                self._fs_first_req = None
                self.failsafe_requests = 0
            self._was_lost = lost

    @property
    def mode(self) -> int | None:
        """ArduRover custom_mode as last confirmed by HEARTBEAT."""
        return self._tel.custom_mode

    @property
    def armed(self) -> bool:
        """Armed, as last confirmed by HEARTBEAT."""
        return self._tel.armed

    @property
    def held(self) -> bool:
        """True while the console holds this boat."""
        return self._held

    # -- commands ----------------------------------------------------------------------------

    def command(self, heading_deg: float, speed: float) -> None:
        """Set the heading (nautical degrees) and speed (m/s) target; the sender resends it.

        Raises:
            ValueError: a non-finite heading, or a speed outside 0..50 m/s.
        """
        if not math.isfinite(heading_deg):
            raise ValueError(f"heading_deg must be finite, got {heading_deg}")
        if not (math.isfinite(speed) and 0.0 <= speed <= 50.0):
            raise ValueError(f"speed must be within 0..50 m/s, got {speed}")
        self._target = (float(heading_deg) % 360.0, float(speed))

    def hold(self) -> None:
        """Stop in place: switch to HOLD and stop sending targets until released."""
        with self._cmd_lock:
            if not self._held:
                self._held = True
                self._was_engaged = False
                self._epoch = self.clock()
                self.set_mode(HOLD)

    def release(self) -> None:
        """Leave HOLD: back to GUIDED (when engaged) and resume the targets."""
        with self._cmd_lock:
            if self._held:
                self._held = False
                self.engage_now()

    def engage_now(self) -> None:
        """Clear an operator override: ask for GUIDED and arming again (when engaged)."""
        with self._cmd_lock:
            self.override = False
            self._was_engaged = False
            self._epoch = self.clock()
            self._last_mode_req = self._last_arm_req = -math.inf

    def set_mode(self, custom_mode: int) -> None:
        """Ask for an ArduRover mode (MAV_CMD_DO_SET_MODE); HEARTBEAT confirms it."""
        self._last_mode_req = self.clock()
        self.link.send(self.link.mav.command_long_encode(
            self.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1, mavlink.MAV_CMD_DO_SET_MODE, 0,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(custom_mode), 0, 0, 0, 0, 0),
            sysid=self.sysid)

    def arm(self, on: bool = True) -> None:
        """Arm (or disarm) with MAV_CMD_COMPONENT_ARM_DISARM; HEARTBEAT confirms it."""
        self._last_arm_req = self.clock()
        self.link.send(self.link.mav.command_long_encode(
            self.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
            0, 1.0 if on else 0.0, 0, 0, 0, 0, 0, 0), sysid=self.sysid)

    @property
    def failsafe_state(self) -> str:
        """``off`` (not asked for), ``set`` (every parameter confirmed), ``pending``
        (asked, waiting for the answers) or ``unconfirmed`` (engaged without them)."""
        if not self._fs_wanted:
            return "off"
        if len(self.failsafe_confirmed) == len(self._fs_wanted):
            return "set"
        first = self._fs_first_req
        if first is not None and self.clock() - first >= FAILSAFE_WAIT_S:
            return "unconfirmed"
        return "pending"

    def request_failsafe(self) -> None:
        """PARAM_SET every GCS-failsafe parameter the boat has not confirmed yet."""
        now = self.clock()
        self._last_param_req = now
        self.failsafe_requests += 1
        if self._fs_first_req is None:
            self._fs_first_req = now
        for name, value in self._fs_wanted.items():
            if name in self.failsafe_confirmed:
                continue
            kind = (mavlink.MAV_PARAM_TYPE_REAL32 if name == "FS_GCS_TIMEOUT"
                    else mavlink.MAV_PARAM_TYPE_INT8)
            self.link.send(self.link.mav.param_set_encode(
                self.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1, name.encode("ascii"), value, kind),
                sysid=self.sysid)

    def send_target(self) -> None:
        """Send the current heading/speed target once (velocity + yaw, frame GLOBAL_INT)."""
        target = self._target
        if target is None:
            return
        heading, speed = target
        self.link.send(self.link.mav.set_position_target_global_int_encode(
            int(self.clock() * 1000) & 0xFFFFFFFF, self.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1,
            mavlink.MAV_FRAME_GLOBAL_INT, TYPE_MASK_VELOCITY_YAW, 0, 0, 0.0,
            speed, 0.0, 0.0, 0.0, 0.0, 0.0, math.radians(heading), 0.0), sysid=self.sysid)
        self.targets_sent += 1

    def service(self) -> None:
        """One round of the sender: mode and arming requests (1 Hz retry) and the target."""
        with self._cmd_lock:
            self._service()

    def _service(self) -> None:
        if self.lost:
            return
        now = self.clock()
        tel = self._tel
        mode, armed = tel.custom_mode, tel.armed
        # Only a heartbeat newer than our last hold/engage tells what the boat does now.
        fresh = tel.last_heartbeat is not None and tel.last_heartbeat > self._epoch
        if self.engage and not self._held and not self.override and fresh:
            if mode == GUIDED and armed:
                self._was_engaged = True
            elif self._was_engaged:
                self.override = True  # left GUIDED or disarmed without our asking
                self._was_engaged = False
        if self.override and not self._held:
            return
        if self.engage and not self._held:
            # The failsafe first: a boat must not be GUIDED and armed with nothing to stop
            # it when the console goes away (unless it never answers, see failsafe_state).
            fs = self.failsafe_state
            if (fs in ("pending", "unconfirmed") and now - self._last_param_req >= 1.0
                    and self.failsafe_requests < FAILSAFE_MAX_REQUESTS):
                self.request_failsafe()
            if fs == "pending":
                return
        want = HOLD if self._held else (GUIDED if self.engage else None)
        if want is not None and mode != want and now - self._last_mode_req >= 1.0:
            self.set_mode(want)
        if (self.engage and not self._held and not armed
                and now - self._last_arm_req >= 1.0):
            self.arm(True)
        if not self._held and mode == GUIDED:
            self.send_target()

    def _sender_failed(self, exc: Exception) -> None:
        # keep commanding whatever one round did; the link's stats show the failure
        self.link.stats.last_error = f"{self.name} sender: {exc}"

    def start(self) -> None:
        """Start the sender thread (idempotent): :meth:`service` at ``rate_hz``."""
        self._sender.start()

    def stop(self) -> None:
        """Stop the sender thread."""
        self._sender.stop(timeout=1.0)

    def status(self) -> dict[str, Any]:
        """A JSON-able summary for the API and logs."""
        tel = self._tel
        return {"name": self.name, "sysid": self.sysid, "url": self.link.url,
                "lost": self.lost, "mode": mode_name(tel.custom_mode), "armed": tel.armed,
                "held": self._held, "override": self.override, "lat": tel.lat,
                "lon": tel.lon, "heading": tel.heading,
                "speed": tel.speed, "battery": tel.battery, "lost_count": self.lost_count,
                "rejoin_count": self.rejoin_count, "targets_sent": self.targets_sent,
                "gcs_failsafe": self.failsafe_state}
