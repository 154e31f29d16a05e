"""Onboard mode: three ``cbpa agent`` processes, each beside a ``cbpa sim-vehicle``,
exchange opinions over MAVLink and reach the same team split as the in-process fleet
from the same starting state (demo scenario, two stations, a dissensus 2–1 split).

The seed is one whose in-process split is robust to comms latency (0–3 ticks) and to
1 % opinion noise, so the comparison tests the distributed update, not a coin flip; and
one where isolated boats would split differently, so ignoring the peers cannot pass.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from console.runtime import Simulation
from console.scenarios.demo import DemoConfig, DemoScenario
from console.server.mavlink.backend import scenario_origin

pytestmark = pytest.mark.slow

SEED = 3
BOATS = 3
DURATION_S = 10.0


def free_udp_ports(n: int) -> list[int]:
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    ports = [int(s.getsockname()[1]) for s in socks]
    for s in socks:
        s.close()
    return ports


def test_three_agents_reach_the_in_process_split():
    reference = Simulation(DemoScenario(DemoConfig(boats=BOATS)), SEED)
    start = reference.position.copy()
    headings = reference.state.heading.copy()
    reference.run(DURATION_S)
    expected = [int(o) for o in reference.option]
    assert len(set(expected)) == 2  # a real split, not a consensus
    # Boats that ignored each other would split differently: the comparison below can
    # only pass if the agents really exchange and use their opinions.
    alone = Simulation(DemoScenario(DemoConfig(boats=BOATS, comm_range=1.0)), SEED)
    alone.run(DURATION_S)
    assert [int(o) for o in alone.option] != expected

    origin = scenario_origin(reference.scenario)
    ports = free_udp_ports(2 * BOATS)
    boat_ports, peer_ports = ports[:BOATS], ports[BOATS:]
    cmd = [sys.executable, "-m", "console"]
    procs: list[subprocess.Popen] = []
    try:
        for k in range(BOATS):
            lat, lon = origin.to_geodetic(start[k, 0], start[k, 1])
            procs.append(subprocess.Popen(
                [*cmd, "sim-vehicle", "--sysid", str(k + 1), "--listen",
                 f"udpin:127.0.0.1:{boat_ports[k]}", "--home", f"{lat:.9f},{lon:.9f}",
                 "--heading", str(headings[k])],
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
        agents = []
        for k in range(BOATS):
            peers = [f"udpin:127.0.0.1:{peer_ports[k]}"] + [
                f"udpout:127.0.0.1:{peer_ports[j]}" for j in range(BOATS) if j != k]
            agents.append(subprocess.Popen(
                [*cmd, "agent", "--sysid", str(k + 1), "--vehicle",
                 f"udpout:127.0.0.1:{boat_ports[k]}", "--peers", ",".join(peers),
                 "--scenario", "demo", "--set", f"boats={BOATS}", "--seed", str(SEED),
                 "--duration", str(DURATION_S), "--wait-peers", "20"],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        procs += agents
        finals = []
        for a in agents:
            out, err = a.communicate(timeout=DURATION_S + 45.0)
            assert a.returncode == 0, err
            lines = [json.loads(x) for x in out.splitlines() if x.startswith("{")]
            finals.append(lines[-1])
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 5.0
        for p in procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
    got = [f["option_index"] for f in finals]
    assert got == expected, (got, expected, [f["z"] for f in finals])
    for k, f in enumerate(finals):
        assert f["sysid"] == k + 1
        assert sorted(f["peers"]) == sorted(j for j in range(BOATS) if j != k)  # all heard
        assert f["vehicle"]["mode"] == "GUIDED" and f["vehicle"]["armed"]
        moved = np.hypot(f["x"] - start[k, 0], f["y"] - start[k, 1])
        assert moved > 2.0  # the autopilot followed the agent's helm
