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

The boat moves with :class:`console.agents.dynamics.FleetDynamics` for one vehicle in a
local frame centred on ``home``.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np

from console.agents.dynamics import FleetDynamics, FleetState, get_model
from console.agents.geodesy import GeoOrigin
from console.server.mavlink.link import MavlinkLink, mavlink
from console.server.mavlink.vehicle import GUIDED, HOLD, MANUAL

TARGET_TIMEOUT_S = 3.0
"""A GUIDED heading/speed target older than this (s) is dropped and the boat stops."""
SUPPORTED_MODES = {MANUAL: "MANUAL", HOLD: "HOLD", GUIDED: "GUIDED"}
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
                                        "target_unsupported_mask": 0}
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
        if t == "SET_MODE":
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

    def run_forever(self) -> None:
        """Block until :meth:`stop` (or Ctrl-C) — the CLI's main loop."""
        self.start()
        try:
            while not self._stop.wait(0.5):
                pass
        finally:
            self.stop()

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
                "link": self.link.stats.as_dict()}
