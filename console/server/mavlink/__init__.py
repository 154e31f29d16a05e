"""MAVLink vehicles: real ArduRover/ArduBoat boats (or ``cbpa sim-vehicle``) in the fleet.

* :mod:`.link` — a connection (udpin/udpout/tcp/tcpin) with a reader thread and counted,
  checked parsing (:class:`LinkStats`).
* :mod:`.vehicle` — :class:`MavlinkVehicle`: telemetry, 3 s heartbeat watchdog, GUIDED
  heading/speed targets resent at 5 Hz, HOLD.
* :mod:`.backend` — :class:`MavlinkBackend`, the runtime's vehicle backend for mixed fleets.
* :mod:`.fleet` — ``--mavlink`` URLs and fleet files → a backend factory.
* :mod:`.simvehicle` — the project's own ArduRover-like MAVLink boat.
* :mod:`.agent` — onboard mode: one CBPA agent beside one autopilot.
"""
