"""REST API: every endpoint, good and bad input; a refused request changes nothing."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

from console.server.api import create_app
from console.server.runner import Runner


@pytest.fixture
def client(runner: Runner) -> Iterator[TestClient]:
    with TestClient(create_app(runner)) as c:
        yield c


def _params(client: TestClient) -> dict:
    r = client.get("/api/parameters")
    assert r.status_code == 200
    return r.json()


def test_health_and_state(client: TestClient) -> None:
    h = client.get("/api/health").json()
    assert h["status"] == "ok" and h["scenario"] == "demo" and h["vehicles"] == 5
    assert h["paused"] is True
    s = client.get("/api/state").json()
    assert [v["name"] for v in s["fleet"]] == ["abe", "ben", "cal", "deb", "eve"]
    assert set(s["census"]) == {"station_a", "station_b", "undecided"}
    assert "metrics" in s and "edges" in s and s["clock"]["paused"] is True


def test_openapi_lists_every_endpoint(client: TestClient) -> None:
    paths = set(client.get("/openapi.json").json()["paths"])
    for p in ("/api/health", "/api/state", "/api/parameters", "/api/intruders",
              "/api/signal", "/api/clock/pause", "/api/clock/resume", "/api/clock/step",
              "/api/clock/warp", "/api/clock/reset", "/api/vehicles/{ref}/comms/cut",
              "/api/vehicles/{ref}/comms/restore", "/api/hold", "/api/commands"):
        assert p in paths, p


def test_scenario_and_vehicle(client: TestClient) -> None:
    info = client.get("/api/scenario").json()
    assert info["options"] == ["station_a", "station_b"]
    assert "add_intruder" in info["actions"]
    tunable = {f["name"] for f in info["fields"] if f["tunable"]}
    assert tunable == {"transit_speed", "input_gain"}
    v = client.get("/api/vehicles/ben").json()
    assert v["index"] == 1 and isinstance(v["neighbors"], list)
    assert client.get("/api/vehicles/2").json()["name"] == "cal"
    assert client.get("/api/vehicles/zed").status_code == 422


def test_clock_step_pause_resume_warp(client: TestClient, runner: Runner) -> None:
    r = client.post("/api/clock/step", json={"ticks": 3})
    assert r.status_code == 200 and r.json()["tick"] == 3
    assert client.post("/api/clock/step").json()["tick"] == 4
    assert client.post("/api/clock/warp", json={"factor": 20}).status_code == 200
    assert runner.warp == 20
    assert client.post("/api/clock/resume").status_code == 200
    runner.wait_for(lambda s: s["tick"] >= 10, timeout=20)
    assert client.post("/api/clock/pause").status_code == 200
    t = client.get("/api/health").json()["t"]
    # Paused: a step still advances by exactly one tick.
    assert client.post("/api/clock/step", json={"ticks": 1}).json()["t"] == pytest.approx(
        t + 0.1)


@pytest.mark.parametrize("path,body", [
    ("/api/clock/step", {"ticks": 0}),
    ("/api/clock/step", {"ticks": 1.5}),
    ("/api/clock/step", {"ticks": "3"}),
    ("/api/clock/warp", {"factor": 51}),
    ("/api/clock/warp", {"factor": 0.5}),
    ("/api/clock/warp", {}),
    ("/api/clock/reset", {"seed": -1}),
    ("/api/clock/reset", {"seed": True}),
    ("/api/clock/reset", {"scenario": "nope"}),
    ("/api/clock/reset", {"seed": 1, "extra": 2}),
])
def test_clock_bad_input(client: TestClient, path: str, body: dict) -> None:
    before = client.get("/api/health").json()
    r = client.post(path, json=body)
    assert r.status_code == 422, r.text
    after = client.get("/api/health").json()
    assert (after["tick"], after["warp"]) == (before["tick"], before["warp"])


def test_warp_rejects_nan_and_inf(client: TestClient) -> None:
    for raw in ('{"factor": NaN}', '{"factor": Infinity}', '{"factor": -Infinity}'):
        r = client.post("/api/clock/warp", content=raw,
                        headers={"content-type": "application/json"})
        assert r.status_code == 422, raw


def test_reset_with_seed(client: TestClient) -> None:
    client.post("/api/clock/step", json={"ticks": 5})
    r = client.post("/api/clock/reset", json={"seed": 7})
    assert r.status_code == 200 and r.json()["tick"] == 0
    s = client.get("/api/state").json()
    assert s["seed"] == 7 and s["t"] == 0
    assert s["events"][-1]["command"]["kind"] == "reset"


def test_parameters_put_and_reset(client: TestClient) -> None:
    from console.scenarios.demo import DemoConfig

    p = _params(client)
    default_range = DemoConfig().comm_range
    assert p["nod"]["fleet"]["u"] == 2.0 and p["comms"]["comm_range"] == default_range
    r = client.put("/api/parameters", json={"nod": {"u": 1.2, "dynamic_attention": True},
                                            "scenario": {"input_gain": 0.6},
                                            "comms": {"comm_range": 80.0}})
    assert r.status_code == 200, r.text
    p = _params(client)
    assert p["nod"]["fleet"]["u"] == 1.2 and p["nod"]["fleet"]["dynamic_attention"]
    assert p["scenario"]["input_gain"] == 0.6 and p["comms"]["comm_range"] == 80.0
    r = client.put("/api/parameters", json={"nod": {"u_max": 2.5}, "agents": ["ben", 3]})
    assert r.status_code == 200
    agents = _params(client)["nod"]["agents"]
    assert agents["ben"]["u_max"] == 2.5 and agents["deb"]["u_max"] == 2.5
    assert agents["abe"]["u_max"] != 2.5
    assert client.post("/api/parameters/reset").status_code == 200
    p = _params(client)
    assert p["nod"]["fleet"]["u"] == 2.0 and p["scenario"]["input_gain"] == 0.3
    assert p["comms"]["comm_range"] == default_range
    assert p["nod"]["heterogeneous"] == []


@pytest.mark.parametrize("body", [
    {"nod": {"u": -1.0}},
    {"nod": {"u": "1"}},
    {"nod": {"bogus": 1.0}},
    {"nod": {"u": 1.0}, "agents": ["nobody"]},
    {"nod": {"u": 1.0}, "agents": [99]},
    {"scenario": {"input_gain": 99.0}},
    {"scenario": {"boats": 3}},              # not tunable while running
    {"scenario": {"no_such_key": 1}},
    {"comms": {"comm_range": -5}},
    {"comms": {"comm_range": "far"}},
    {"agents": ["abe"]},
    {},
    {"nod": {"u": 1.0}, "comms": {"comm_range": -1}},  # first part valid: still nothing
    {"nod": {"u": 1.0}, "colour": "red"},
])
def test_parameters_bad_input_changes_nothing(client: TestClient, body: dict) -> None:
    before = _params(client)
    r = client.put("/api/parameters", json=body)
    assert r.status_code == 422, r.text
    assert "detail" in r.json()
    assert _params(client) == before


def test_parameters_nan_refused(client: TestClient) -> None:
    before = _params(client)
    for raw in ('{"nod": {"u": NaN}}', '{"comms": {"comm_range": Infinity}}',
                '{"scenario": {"input_gain": NaN}}'):
        r = client.put("/api/parameters", content=raw,
                       headers={"content-type": "application/json"})
        assert r.status_code == 422, raw
    assert _params(client) == before


def test_intruder(client: TestClient, runner: Runner) -> None:
    r = client.post("/api/intruders", json={"x": 12.5, "y": -40.0, "heading": 370,
                                            "speed": 1.5})
    assert r.status_code == 200, r.text
    objs = client.get("/api/state").json()["world"]["objects"]
    assert objs[-1]["x"] == 12.5 and objs[-1]["y"] == -40.0 and objs[-1]["heading"] == 10
    assert runner.sim.events[-1]["command"]["kind"] == "add_intruder"


@pytest.mark.parametrize("body", [
    {"x": 1.0}, {"x": "1", "y": 2}, {"x": 1, "y": 2, "speed": 11},
    {"x": 1, "y": 2, "speed": -1}, {"x": 1e9, "y": 0}, {"x": 1, "y": 2, "colour": 1},
])
def test_intruder_bad_input(client: TestClient, runner: Runner, body: dict) -> None:
    assert client.post("/api/intruders", json=body).status_code == 422
    assert runner.sim.scenario.intruders == []


def test_intruder_refused_by_scenario_without_it(runner: Runner) -> None:
    from console.runtime import Simulation
    from console.scenarios.demo import DemoScenario

    plain = Runner(Simulation(DemoScenario()), paused=True).start()
    try:
        with TestClient(create_app(plain)) as c:
            r = c.post("/api/intruders", json={"x": 0, "y": 0})
            assert r.status_code == 422 and "does not accept" in r.json()["detail"]
    finally:
        plain.stop()


def test_signal(client: TestClient, runner: Runner) -> None:
    assert client.post("/api/signal", json={"name": "migrate"}).status_code == 200
    assert client.post("/api/signal", json={"name": "migrate", "agent": "cal"}
                       ).status_code == 200
    assert runner.sim.scenario.signals_received == [("migrate", None), ("migrate", 2)]
    assert client.post("/api/signal", json={"name": "explode"}).status_code == 422
    assert client.post("/api/signal", json={"agent": "nobody"}).status_code == 422
    assert len(runner.sim.scenario.signals_received) == 2


def test_comms_cut_restore(client: TestClient, runner: Runner) -> None:
    assert client.post("/api/vehicles/ben/comms/cut").status_code == 200
    assert runner.sim.radio_cut.tolist() == [False, True, False, False, False]
    client.post("/api/clock/step", json={"ticks": 2})
    s = client.get("/api/state").json()
    assert s["fleet"][1]["radio_cut"] and s["fleet"][1]["degree"] == 0
    assert all(1 not in e for e in s["edges"])
    assert client.post("/api/vehicles/1/comms/restore").status_code == 200
    assert not runner.sim.radio_cut.any()
    assert client.post("/api/vehicles/nobody/comms/cut").status_code == 422
    assert client.post("/api/vehicles/17/comms/cut").status_code == 422
    assert not runner.sim.radio_cut.any()


def test_hold(client: TestClient, runner: Runner) -> None:
    assert client.post("/api/hold", json={"agent": "abe"}).status_code == 200
    assert runner.sim.held.tolist() == [True, False, False, False, False]
    r = client.post("/api/hold", json={"on": True})
    assert r.status_code == 422 and "confirm" in r.json()["detail"]
    assert runner.sim.held.sum() == 1
    assert client.post("/api/hold", json={"on": True, "confirm": True}).status_code == 200
    assert runner.sim.held.all()
    assert client.post("/api/hold", json={"on": False, "confirm": True}).status_code == 200
    assert not runner.sim.held.any()
    assert client.post("/api/hold", json={"agent": "x", "on": True}).status_code == 422
    assert client.post("/api/hold", json={"agent": 0, "on": "yes"}).status_code == 422


def test_generic_commands(client: TestClient, runner: Runner) -> None:
    assert client.post("/api/commands", json={"kind": "step", "ticks": 2}).json()["tick"] == 2
    for bad in ({"kind": "launch"}, {"kind": "step", "ticks": 0},
                {"kind": "step", "tickz": 1}, {"kind": "hold", "agent": None, "on": True}):
        assert client.post("/api/commands", json=bad).status_code == 422, bad
    r = client.post("/api/commands", content='{"kind": "warp", "factor": Infinity}',
                    headers={"content-type": "application/json"})
    assert r.status_code == 422
    assert runner.sim.tick_count == 2 and not runner.sim.held.any()


def test_events_log_every_command(client: TestClient) -> None:
    client.post("/api/clock/step", json={"ticks": 2})
    client.put("/api/parameters", json={"nod": {"u": 1.1}})
    ev = client.get("/api/events").json()
    assert [e["command"]["kind"] for e in ev] == ["step", "set_nod"]
    assert ev[1]["t"] == pytest.approx(0.2)


def test_token_required_when_set(runner: Runner) -> None:
    token = "s3cret-token-123"
    with TestClient(create_app(runner, token=token)) as c:
        assert c.get("/api/health").status_code == 401
        assert c.get("/api/health", headers={"Authorization": "Bearer wrong"}
                     ).status_code == 401
        assert c.post("/api/clock/step").status_code == 401
        assert runner.sim.tick_count == 0
        assert c.get("/api/health", headers={"Authorization": f"Bearer {token}"}
                     ).status_code == 200
        assert c.get("/api/health", headers={"X-CBPA-Token": token}).status_code == 200
        # ?token= sets a cookie so that /docs can fetch /openapi.json afterwards.
        assert c.get(f"/docs?token={token}").status_code == 200
        assert c.get("/openapi.json").status_code == 200
