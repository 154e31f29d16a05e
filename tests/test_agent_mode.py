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
from console.server.mavlink.agent import OnboardAgent, encode_report
from console.server.mavlink.backend import scenario_origin
from console.server.mavlink.link import mavlink

SEED = 3
BOATS = 3
DURATION_S = 10.0
WAIT_PEERS_S = 90.0
"""How long each agent waits for its autopilot and both peers before its clock starts
(s). On a quiet machine all six processes are up in a few seconds; at load 16 on 2 cores
one agent's imports alone took 5.4 s, and six start at once. An agent that stops waiting
starts its clock without a peer; the test once failed under load. The wait ends as soon
as all are heard, so a long bound costs nothing when things go well."""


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


@pytest.mark.slow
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
                 "--duration", str(DURATION_S), "--wait-peers", str(WAIT_PEERS_S)],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        procs += agents
        finals = []
        for a in agents:
            out, err = a.communicate(timeout=WAIT_PEERS_S + DURATION_S + 45.0)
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


def feed_own_telemetry(agent: OnboardAgent, x: float, y: float, heading: float,
                       speed: float) -> None:
    e = mavlink.MAVLink(None, srcSystem=agent.sysid, srcComponent=1)
    lat, lon = agent.origin.to_geodetic(x, y)
    msgs = [e.heartbeat_encode(mavlink.MAV_TYPE_SURFACE_BOAT,
                               mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, 15, 4),
            e.global_position_int_encode(0, round(float(lat) * 1e7), round(float(lon) * 1e7),
                                         0, 0, round(speed * np.cos(np.radians(heading)) * 100),
                                         round(speed * np.sin(np.radians(heading)) * 100), 0,
                                         0),
            e.attitude_encode(0, 0.0, 0.0, float(np.radians(heading)), 0.0, 0.0, 0.0)]
    for m in msgs:
        assert agent.vehicle_link.feed(m.pack(e))


def test_agent_step_is_the_runtime_update_of_its_row():
    """Agent 1's tick from its inbox equals row 1 of the in-process fleet's tick."""
    scenario = lambda: DemoScenario(DemoConfig(boats=BOATS))  # noqa: E731
    reference = Simulation(scenario(), SEED)
    agent = OnboardAgent(scenario(), 2, "udpin:127.0.0.1:0", ["udpin:127.0.0.1:0"],
                         seed=SEED, engage=False)
    try:
        i = agent.index
        # The peers start from opinions the agent cannot know but through their reports.
        others = [k for k in range(BOATS) if k != i]
        reference.Z[others] += np.array([[0.4, -0.4], [-0.3, 0.3]])
        for _ in range(5):
            feed_own_telemetry(agent, reference.state.x[i], reference.state.y[i],
                               reference.state.heading[i], reference.state.speed[i])
            peer_link = agent.peer_links[0]
            for k in range(BOATS):
                if k == i:
                    continue
                e = mavlink.MAVLink(None, srcSystem=k + 1, srcComponent=191)
                m = encode_report(peer_link, k + 1, reference.state.x[k], reference.state.y[k],
                                  reference.state.heading[k], reference.state.speed[k],
                                  int(reference.option[k]), reference.Z[k],
                                  int(time.time() * 1e6))
                assert peer_link.feed(m.pack(e))
            agent.step()
            reference.tick()
            np.testing.assert_allclose(agent.sim.Z[i], reference.Z[i], atol=1e-6)
            assert agent.sim.option[i] == reference.option[i]
            assert agent.sim.desired_heading[i] == pytest.approx(reference.desired_heading[i],
                                                                 abs=1.5)
        assert agent.heard_peers() == [0, 2]
    finally:
        agent.close()


def test_agent_rejects_bad_reports():
    agent = OnboardAgent(DemoScenario(DemoConfig(boats=BOATS)), 1, "udpin:127.0.0.1:0",
                         ["udpin:127.0.0.1:0"], seed=SEED, engage=False)
    try:
        link = agent.peer_links[0]
        e = mavlink.MAVLink(None, srcSystem=2, srcComponent=191)

        def report(array_id: int, option: int, sent: int) -> bytes:
            m = encode_report(link, array_id, 1.0, 2.0, 90.0, 1.0, option, [0.1, -0.1], sent)
            return m.pack(e)

        link.feed(report(3, 0, 10))   # claims another boat's id
        link.feed(report(2, 7, 11))   # no such option
        link.feed(report(2, 1, 12))   # good
        link.feed(report(2, 0, 12))   # a duplicate or reordered one
        assert agent.rejected == {"bad_sysid": 1, "bad_shape": 1, "stale": 1}
        assert agent.reports[1].option == 1 and agent.heard_peers() == [1]
        with pytest.raises(ValueError, match="sysid 9"):
            OnboardAgent(DemoScenario(DemoConfig(boats=BOATS)), 9, "udpin:127.0.0.1:0",
                         ["udpin:127.0.0.1:0"])
    finally:
        agent.close()
