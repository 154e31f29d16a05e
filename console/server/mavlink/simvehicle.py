"""The project's own MAVLink boat: the USV dynamics behind an ArduRover-like autopilot.

For tests and demos without hardware or SITL. It answers what the console (and
QGroundControl or MAVProxy) sends the way ArduRover (motorboat frame) does:

* HEARTBEAT at 1 Hz (type SURFACE_BOAT, autopilot ARDUPILOTMEGA, ``custom_mode`` = the
  Rover mode number, armed flag in ``base_mode``); GLOBAL_POSITION_INT and ATTITUDE at
  10 Hz; SYS_STATUS and BATTERY_STATUS at 1 Hz.
* Modes MANUAL (0, the start mode), HOLD (4) and GUIDED (15) by SET_MODE or
  MAV_CMD_DO_SET_MODE; arming by MAV_CMD_COMPONENT_ARM_DISARM; each COMMAND_LONG gets a
  COMMAND_ACK (SET_MODE too, with ``command`` = the SET_MODE message id, as ArduPilot).
* In GUIDED, SET_POSITION_TARGET_GLOBAL_INT with velocity + yaw (type_mask 2503): ``vx``
  is the speed (m/s, ≤ 0 stops: this boat has no reverse), ``yaw`` the heading (rad).
  Targets are never ACKed and expire after 3 s, after which the boat stops.
  MAV_CMD_DO_CHANGE_SPEED is refused in GUIDED (MAV_RESULT_FAILED), as ArduRover does.
* Disarmed, in MANUAL without a radio, or in HOLD, the boat gets no thrust and coasts.
* RTL (11) steers home at the cruise speed and stops within :data:`RTL_RADIUS_M`.
* Parameters by PARAM_SET / PARAM_REQUEST_READ / PARAM_REQUEST_LIST (answered with
  PARAM_VALUE): the GCS failsafe's FS_GCS_ENABLE, FS_GCS_TIMEOUT, FS_TIMEOUT, FS_ACTION
  and SYSID_MYGCS, with ArduRover's defaults (failsafe off). A value out of range is not
  taken (the PARAM_VALUE answer shows the value kept).
* The GCS failsafe as ArduRover's ``gcs_failsafe_check`` / ``failsafe_trigger``: once a
  HEARTBEAT from SYSID_MYGCS has been heard, no such heartbeat for FS_GCS_TIMEOUT s
  starts a failsafe; when it has lasted FS_TIMEOUT s more and the boat is not already in
  RTL or HOLD, FS_ACTION is carried out (0 nothing, 1 and 3 RTL, 2, 4 and 6 HOLD,
  5 disarm) and a STATUSTEXT "GCS Failsafe" is sent. The mode stays after the ground
  station is heard again.

The boat moves with :class:`console.agents.dynamics.FleetDynamics` for one vehicle in a
local frame centred on ``home``.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from console.agents.dynamics import FleetDynamics, FleetState, get_model
from console.agents.geodesy import GeoOrigin
from console.server.mavlink.link import MavlinkLink, mavlink
from console.server.mavlink.vehicle import GUIDED, HOLD, MANUAL, RTL

TARGET_TIMEOUT_S = 3.0
"""A GUIDED heading/speed target older than this (s) is dropped and the boat stops."""
SUPPORTED_MODES = {MANUAL: "MANUAL", HOLD: "HOLD", RTL: "RTL", GUIDED: "GUIDED"}
RTL_RADIUS_M = 2.0
"""RTL stops within this distance (m) of home."""


@dataclass(frozen=True)
class Param:
    """One autopilot parameter of the simulated boat.

    Attributes:
        default: ArduRover's default value.
        low, high: accepted range (inclusive).
        integer: only whole values.
        mav_type: MAV_PARAM_TYPE reported in PARAM_VALUE.
    """

    default: float
    low: float
    high: float
    integer: bool = True
    mav_type: int = mavlink.MAV_PARAM_TYPE_INT8

    def accepts(self, value: float) -> bool:
        """True when ``value`` is finite, within range and (if integer) whole."""
        return (math.isfinite(value) and self.low <= value <= self.high
                and (not self.integer or float(value).is_integer()))


PARAMS: dict[str, Param] = {
    "FS_GCS_ENABLE": Param(0, 0, 2),  # 0 off, 1 on, 2 on but continue a mission in AUTO
    "FS_GCS_TIMEOUT": Param(5.0, 2.0, 120.0, integer=False,
                            mav_type=mavlink.MAV_PARAM_TYPE_REAL32),  # s
    "FS_TIMEOUT": Param(1.5, 1.0, 100.0, integer=False,
                        mav_type=mavlink.MAV_PARAM_TYPE_REAL32),  # s
    "FS_ACTION": Param(2, 0, 6),  # 0 nothing, 1 RTL, 2 HOLD, 3 SmartRTL/RTL, 4 SmartRTL/HOLD,
                                  # 5 terminate (disarm), 6 loiter/HOLD
    "SYSID_MYGCS": Param(255, 1, 255, mav_type=mavlink.MAV_PARAM_TYPE_INT16),
}
"""The parameters the simulated boat knows (names and meanings as ArduRover's)."""
_PARAM_NAMES = list(PARAMS)
_POS_IGNORE = 0b111
_VEL_IGNORE = 0b111000
_YAW_IGNORE = 1 << 10
BATTERY_FULL_V = 16.8
BATTERY_EMPTY_V = 13.2


class SimVehicle:
    """One simulated ArduRover boat on one MAVLink link.

    Args:
        url: link URL (``udpin:`` / ``tcpin:`` to listen, ``udpout:`` / ``tcp:`` to connect).
        sysid: the boat's system id (1..254).
        home: (lat, lon) degrees where the boat starts.
        model: USV dynamics model name (``heron`` …).
        heading: start heading (nautical degrees).
        offset: start position relative to home, (x east, y north) m.
        battery: start battery, fraction remaining (0..1].
        passphrase: MAVLink 2 signing passphrase (refuses unsigned messages when set).
        physics_hz: dynamics step rate (Hz).
        start: start the simulation thread now.
    """

    def __init__(
        self,
        url: str,
        sysid: int,
        home: tuple[float, float] = (42.3580, -71.0870),
        *,
        model: str = "heron",
        heading: float = 0.0,
        offset: tuple[float, float] = (0.0, 0.0),
        battery: float = 1.0,
        passphrase: str | None = None,
        physics_hz: float = 20.0,
        start: bool = True,
    ) -> None:
        if not 1 <= int(sysid) <= 254:
            raise ValueError(f"sysid must be within 1..254, got {sysid}")
        if not (math.isfinite(physics_hz) and 5.0 <= physics_hz <= 200.0):
            raise ValueError(f"physics_hz must be within 5..200 Hz, got {physics_hz}")
        self.sysid = int(sysid)
        self.home = GeoOrigin(float(home[0]), float(home[1]))
        self.model = get_model(model)
        self.dynamics = FleetDynamics([self.model])
        if not (math.isfinite(battery) and 0.0 < battery <= 1.0):
            raise ValueError(f"battery must be a fraction in (0, 1], got {battery}")
        self.state = FleetState.at(np.array([offset], dtype=float), float(heading),
                                   battery=float(battery))
        self.physics_dt = 1.0 / physics_hz
        self.mode = MANUAL
        self.armed = False
        self.target: tuple[float, float, float] | None = None  # heading deg, speed, time
        self.cruise_speed = 1.0
        self.refused: dict[str, int] = {"change_speed": 0, "target_not_guided": 0,
                                        "target_unsupported_mask": 0, "param": 0}
        self.params: dict[str, float] = {k: float(v.default) for k, v in PARAMS.items()}
        self.gcs_heard: float | None = None  # monotonic time of the last GCS HEARTBEAT
        self._fs_since: float | None = None  # a GCS failsafe condition started (monotonic)
        self.failsafe = False  # the GCS failsafe's action has been taken for this loss
        self.failsafe_count = 0
        self._lock = threading.Lock()
        self._boot = time.monotonic()
        self.link = MavlinkLink(url, source_system=self.sysid,
                                source_component=mavlink.MAV_COMP_ID_AUTOPILOT1,
                                passphrase=passphrase)
        self.link.subscribe(self._on_message)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if start:
            self.start()

    # -- incoming ----------------------------------------------------------------------------

    def _ack(self, command: int, result: int, to: Any) -> None:
        self.link.send(self.link.mav.command_ack_encode(
            command, result, 0, 0, to.get_srcSystem(), to.get_srcComponent()),
            sysid=to.get_srcSystem())

    def _set_mode(self, custom_mode: int) -> bool:
        if custom_mode not in SUPPORTED_MODES:
            return False
        with self._lock:
            if custom_mode != self.mode:
                self.target = None  # a new mode starts without an old target
            self.mode = custom_mode
        return True

    def _on_message(self, m: Any) -> None:
        t = m.get_type()
        if t == "HEARTBEAT":
            if m.get_srcSystem() == int(self.params["SYSID_MYGCS"]):
                self.gcs_heard = time.monotonic()
        elif t == "PARAM_SET":
            if m.target_system != self.sysid:
                return
            self._param_set(str(m.param_id), float(m.param_value), m)
        elif t == "PARAM_REQUEST_READ":
            if m.target_system != self.sysid:
                return
            name = str(m.param_id)
            if m.param_index >= 0:
                name = _PARAM_NAMES[m.param_index] if m.param_index < len(PARAMS) else ""
            if name in PARAMS:
                self._param_value(name, m)
        elif t == "PARAM_REQUEST_LIST":
            if m.target_system != self.sysid:
                return
            for name in PARAMS:
                self._param_value(name, m)
        elif t == "SET_MODE":
            if m.target_system != self.sysid:
                return
            ok = bool(m.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) and (
                self._set_mode(int(m.custom_mode)))
            self._ack(mavlink.MAVLINK_MSG_ID_SET_MODE,
                      mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_FAILED, m)
        elif t == "COMMAND_LONG":
            if m.target_system not in (0, self.sysid):
                return
            self._ack(m.command, self._command(m), m)
        elif t == "SET_POSITION_TARGET_GLOBAL_INT":
            if m.target_system != self.sysid:
                return
            self._position_target(m)

    def _param_set(self, name: str, value: float, m: Any) -> None:
        spec = PARAMS.get(name)
        if spec is None:  # ArduPilot ignores unknown names: no answer
            self.refused["param"] += 1
            return
        if spec.accepts(value):
            with self._lock:
                self.params[name] = float(value)
        else:
            self.refused["param"] += 1
        self._param_value(name, m)  # the value now in force

    def _param_value(self, name: str, to: Any) -> None:
        self.link.send(self.link.mav.param_value_encode(
            name.encode("ascii"), self.params[name], PARAMS[name].mav_type, len(PARAMS),
            _PARAM_NAMES.index(name)), sysid=to.get_srcSystem())

    def check_gcs_failsafe(self, now: float) -> None:
        """ArduRover's GCS failsafe at monotonic time ``now`` (s): see the module notes."""
        p = self.params
        heard = self.gcs_heard
        lost = (p["FS_GCS_ENABLE"] != 0 and heard is not None
                and now - heard >= p["FS_GCS_TIMEOUT"])
        if not lost:
            self._fs_since = None
            self.failsafe = False
            return
        if self._fs_since is None:
            self._fs_since = now
        if self.failsafe or now - self._fs_since <= p["FS_TIMEOUT"] or self.mode in (RTL, HOLD):
            return
        self.failsafe = True
        self.failsafe_count += 1
        action = int(p["FS_ACTION"])
        if action in (1, 3):
            self._set_mode(RTL)
        elif action in (2, 4, 6):
            self._set_mode(HOLD)
        elif action == 5:
            with self._lock:
                self.armed = False
                self.target = None
        self.link.send(self.link.mav.statustext_encode(
            mavlink.MAV_SEVERITY_WARNING, b"GCS Failsafe", 0, 0))

    def _command(self, m: Any) -> int:
        c = m.command
        if c == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(m.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mavlink.MAV_RESULT_UNSUPPORTED
            ok = float(m.param2).is_integer() and self._set_mode(int(m.param2))
            return mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_FAILED
        if c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 not in (0.0, 1.0):
                return mavlink.MAV_RESULT_DENIED
            with self._lock:
                self.armed = m.param1 == 1.0
                if not self.armed:
                    self.target = None
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if self.mode == GUIDED:
                self.refused["change_speed"] += 1
                return mavlink.MAV_RESULT_FAILED
            if not 0 < m.param2 <= self.model.max_speed:
                return mavlink.MAV_RESULT_DENIED
            self.cruise_speed = float(m.param2)
            return mavlink.MAV_RESULT_ACCEPTED
        return mavlink.MAV_RESULT_UNSUPPORTED

    def _position_target(self, m: Any) -> None:
        if self.mode != GUIDED:
            self.refused["target_not_guided"] += 1
            return
        mask = int(m.type_mask)
        if (mask & _POS_IGNORE) != _POS_IGNORE or mask & _VEL_IGNORE or mask & _YAW_IGNORE:
            # position targets and yaw-rate steering are not simulated
            self.refused["target_unsupported_mask"] += 1
            return
        heading = math.degrees(m.yaw) % 360.0
        speed = max(0.0, min(float(m.vx), self.model.max_speed))
        with self._lock:
            self.target = (heading, speed, time.monotonic())

    # -- the boat ----------------------------------------------------------------------------

    def desired(self, now: float) -> tuple[float, float, bool]:
        """(heading deg, speed m/s, thrust enabled) the autopilot steers to right now."""
        with self._lock:
            h = float(self.state.heading[0])
            if self.armed and self.mode == RTL:
                x, y = float(self.state.x[0]), float(self.state.y[0])
                if math.hypot(x, y) <= RTL_RADIUS_M:
                    return h, 0.0, True
                return math.degrees(math.atan2(-x, -y)) % 360.0, self.cruise_speed, True
            if not self.armed or self.mode != GUIDED:
                return h, 0.0, self.armed and self.mode == HOLD
            tgt = self.target
            if tgt is None or now - tgt[2] > TARGET_TIMEOUT_S:
                self.target = None
                return h, 0.0, True
            return tgt[0], tgt[1], True

    def step(self, dt: float) -> None:
        """Advance the dynamics by dt seconds toward the current target."""
        h, v, on = self.desired(time.monotonic())
        with self._lock:
            self.dynamics.step(self.state, np.array([h]), np.array([v]), dt,
                               enabled=np.array([on]))

    @property
    def position_geodetic(self) -> tuple[float, float]:
        """(lat, lon) degrees now."""
        lat, lon = self.home.to_geodetic(float(self.state.x[0]), float(self.state.y[0]))
        return float(lat), float(lon)

    # -- outgoing ----------------------------------------------------------------------------

    def _boot_ms(self) -> int:
        return int((time.monotonic() - self._boot) * 1000) & 0xFFFFFFFF

    def send_heartbeat(self) -> None:
        """HEARTBEAT as ArduRover sends it."""
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode == GUIDED:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self.link.send(self.link.mav.heartbeat_encode(
            mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
            self.mode, status))

    def send_position(self) -> None:
        """GLOBAL_POSITION_INT and ATTITUDE."""
        st = self.state
        lat, lon = self.position_geodetic
        h = float(st.heading[0])
        v = float(st.speed[0])
        vn, ve = v * math.cos(math.radians(h)), v * math.sin(math.radians(h))
        mav = self.link.mav
        self.link.send(mav.global_position_int_encode(
            self._boot_ms(), round(lat * 1e7), round(lon * 1e7), 0, 0, round(vn * 100),
            round(ve * 100), 0, round(h * 100) % 36000))
        yaw = math.radians(h if h <= 180.0 else h - 360.0)
        self.link.send(mav.attitude_encode(self._boot_ms(), 0.0, 0.0, yaw, 0.0, 0.0,
                                           math.radians(float(st.yaw_rate[0]))))

    def send_battery(self) -> None:
        """SYS_STATUS and BATTERY_STATUS from the model's battery fraction."""
        frac = float(self.state.battery[0])
        mv = int((BATTERY_EMPTY_V + (BATTERY_FULL_V - BATTERY_EMPTY_V) * frac) * 1000)
        pct = round(frac * 100)
        mav = self.link.mav
        self.link.send(mav.sys_status_encode(0, 0, 0, 0, mv, -1, pct, 0, 0, 0, 0, 0, 0))
        cells = [mv, *([65535] * 9)]
        used_wh = float(self.state.energy_wh[0])
        self.link.send(mav.battery_status_encode(
            0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767, cells,
            -1, -1, int(used_wh * 36), pct))

    # -- lifetime ----------------------------------------------------------------------------

    def _run(self) -> None:
        last = time.monotonic()
        next_pos = next_hb = last
        while not self._stop.is_set():
            now = time.monotonic()
            dt = min(max(now - last, 1e-3), 0.5)
            last = now
            try:
                self.step(dt)
                self.check_gcs_failsafe(now)
                if now >= next_hb:
                    next_hb = now + 1.0
                    self.send_heartbeat()
                    self.send_battery()
                if now >= next_pos:
                    next_pos = now + 0.1
                    self.send_position()
            except Exception as exc:  # keep the boat alive whatever one step did
                self.link.stats.last_error = f"sim: {type(exc).__name__}: {exc}"
            self._stop.wait(max(0.0, self.physics_dt - (time.monotonic() - now)))

    def start(self) -> None:
        """Start simulating and talking (idempotent)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, daemon=True,
                                            name=f"sim-vehicle {self.sysid}")
            self._thread.start()

    def stop(self) -> None:
        """Stop the thread and close the link."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self.link.close()

    def status(self) -> dict[str, Any]:
        """A JSON-able summary."""
        lat, lon = self.position_geodetic
        return {"sysid": self.sysid, "mode": SUPPORTED_MODES.get(self.mode, str(self.mode)),
                "armed": self.armed, "lat": lat, "lon": lon,
                "x": float(self.state.x[0]), "y": float(self.state.y[0]),
                "heading": float(self.state.heading[0]), "speed": float(self.state.speed[0]),
                "battery": float(self.state.battery[0]), "refused": dict(self.refused),
                "failsafe": self.failsafe, "failsafe_count": self.failsafe_count,
                "params": dict(self.params),
                "link": self.link.stats.as_dict()}
