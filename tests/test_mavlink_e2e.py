"""End to end: three ``cbpa sim-vehicle`` processes driven by the server's runner.

The boats move as the helm commands; killing one process marks it lost and takes it out
of the comm graph while the other two carry on and re-balance; restarting it rejoins.

Every step waits on a condition with a generous deadline (:data:`DEADLINE_S`, more for
process start-up): on a quiet machine each is met in seconds, on a loaded one (load 8–16)
the processes start and the boats turn more slowly, and that is not a failure. How soon a
boat is marked lost (3 s without a heartbeat) is the watchdog's own test, with a fake
clock, in ``test_mavlink_link.py``.

Uses the HVU mission with three protectors when ``console/scenarios/hvu.py`` exists,
else the 3-boat demo; either way the fleet splits 2–1, and when the boat that holds an
option alone is lost the other two re-balance onto different options.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from console.scenarios import available
from console.server.mavlink.backend import scenario_origin
from console.server.mavlink.fleet import backend_factory_from_args
from console.server.runner import Runner, make_simulation

pytestmark = pytest.mark.slow

SEED = 0
DEADLINE_S = 60.0
"""Deadline of each awaited condition (s): generous, so a loaded machine passes."""
STARTUP_S = 120.0
"""Deadline for freshly spawned sim-vehicle processes to be heard (s): imports are slow
under load."""
USE_HVU = "hvu" in available()
SCENARIO = "hvu" if USE_HVU else "demo"
OVERRIDES: dict = {"protectors": 3} if USE_HVU else {"boats": 3}


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return int(port)


def spawn(sysid: int, port: int, home: tuple[float, float], heading: float,
          battery: float) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "console", "sim-vehicle", "--sysid", str(sysid), "--listen",
         f"udpin:127.0.0.1:{port}", "--home", f"{home[0]:.9f},{home[1]:.9f}",
         "--heading", str(heading), "--battery", str(battery)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def stop_all(procs: list[subprocess.Popen]) -> None:
    """Terminate the sim-vehicle processes still running (killed if they linger)."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            p.kill()


def rows(snap: dict, k: int) -> dict:
    return snap["fleet"][k]


def test_three_sim_vehicles_lost_and_rejoined():
    probe = make_simulation(SCENARIO, SEED, overrides=OVERRIDES)
    origin = scenario_origin(probe.scenario)
    start = probe.position[:3].copy()
    homes = [tuple(float(v) for v in origin.to_geodetic(x, y)) for x, y in start]
    ports = [free_udp_port() for _ in range(3)]
    heads = [float(h) for h in probe.state.heading[:3]]
    batts = [float(b) for b in probe.state.battery[:3]]
    procs = [spawn(k + 1, ports[k], homes[k], heads[k], batts[k]) for k in range(3)]
    fleet = backend_factory_from_args(",".join(f"udpout:127.0.0.1:{p}" for p in ports), None)
    runner = None
    try:
        sim = make_simulation(SCENARIO, SEED, overrides=OVERRIDES, backend_factory=fleet)
        runner = Runner(sim, warp=1.0).start()
        runner.wait_for(lambda s: all(rows(s, k)["link_up"] for k in range(3)), timeout=STARTUP_S)

        def moving(s: dict) -> bool:
            return all(np.hypot(rows(s, k)["x"] - start[k, 0], rows(s, k)["y"] - start[k, 1])
                       > 2.0 for k in range(3))
        runner.wait_for(moving, timeout=DEADLINE_S)

        def on_course(s: dict) -> bool:
            return all(abs((rows(s, k)["heading"] - rows(s, k)["desired_heading"] + 180.0)
                           % 360.0 - 180.0) < 30.0 for k in range(3))
        # They go where the helm points them: every boat within 30° of its desired
        # heading at once (a fresh turn of the helm takes a few seconds to follow, more
        # on a loaded machine, so this is awaited rather than read at one instant).
        snap = runner.wait_for(on_course, timeout=DEADLINE_S)

        # Kill the boat that holds an option alone: the other two must re-balance.
        opts = [rows(snap, k)["option_index"] for k in range(3)]
        assert len(set(opts)) == 2, opts
        victim = next(k for k in range(3) if opts.count(opts[k]) == 1)
        others = [k for k in range(3) if k != victim]
        procs[victim].send_signal(signal.SIGKILL)
        procs[victim].wait(timeout=DEADLINE_S)
        # Lost, while the other two are linked (awaited together: on a loaded machine a
        # snapshot can be published between two boats' heartbeats being read).
        runner.wait_for(lambda s: not rows(s, victim)["link_up"]
                        and all(rows(s, k)["link_up"] for k in others), timeout=DEADLINE_S)
        # Out of the comm graph once its last report goes stale (comms staleness_s, 5 s).
        runner.wait_for(lambda s: not any(victim in e for e in s["edges"]), timeout=DEADLINE_S)
        runner.wait_for(lambda s: rows(s, others[0])["option_index"]
                        != rows(s, others[1])["option_index"], timeout=DEADLINE_S)
        before = {k: (rows(runner.latest_snapshot(), k)["x"],
                      rows(runner.latest_snapshot(), k)["y"]) for k in others}
        runner.wait_for(lambda s: all(np.hypot(rows(s, k)["x"] - before[k][0],
                                               rows(s, k)["y"] - before[k][1]) > 0.5
                                      for k in others), timeout=DEADLINE_S)  # they carry on

        procs[victim] = spawn(victim + 1, ports[victim], homes[victim], heads[victim],
                              batts[victim])
        runner.wait_for(lambda s: rows(s, victim)["link_up"], timeout=STARTUP_S)
        v = fleet.vehicles[victim]
        assert v.lost_count >= 1 and v.rejoin_count == v.lost_count
        deadline = time.monotonic() + DEADLINE_S
        while not (v.status()["mode"] == "GUIDED" and v.armed) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert v.status()["mode"] == "GUIDED" and v.armed  # re-engaged after the restart
        assert runner.last_error is None
    finally:
        if runner is not None:
            runner.stop()
        fleet.close()
        stop_all(procs)
