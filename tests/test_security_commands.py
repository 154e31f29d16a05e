"""One validated command path (issue 16, defects 3 and 7).

``/api/commands``, the typed endpoints and the UI build the same command dataclasses,
which refuse invalid text (lone surrogates, control characters), over-long strings,
non-finite or out-of-range numbers and seeds outside 0..2^63 − 1. A refused command
changes nothing, gets a 422 with a JSON body, and the state stays readable.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from console.commands import (
    SEED_MAX,
    AddIntruder,
    CommandError,
    Reset,
    SetComms,
    Signal,
    command_from_dict,
)
from console.server.api import create_app
from console.server.runner import Runner


@pytest.fixture
def client(runner: Runner) -> Iterator[TestClient]:
    with TestClient(create_app(runner)) as c:
        yield c


def _post_raw(client: TestClient, path: str, raw: str) -> Any:
    return client.post(path, content=raw.encode("utf-8"),
                       headers={"content-type": "application/json"})


def _state_is_served(client: TestClient) -> dict[str, Any]:
    r = client.get("/api/state")
    assert r.status_code == 200, r.text
    json.dumps(r.json(), ensure_ascii=False).encode("utf-8")  # valid UTF-8 all through
    assert client.get("/api/events").status_code == 200
    return r.json()


def test_lone_surrogate_name_is_refused_and_the_state_stays_readable(
        client: TestClient, runner: Runner) -> None:
    # The JSON escape "\ud800" decodes to a lone surrogate: not text, not encodable.
    raw = '{"kind": "add_intruder", "x": 1, "y": 2, "name": "\\ud800"}'
    r = _post_raw(client, "/api/commands", raw)
    assert r.status_code == 422, r.text
    assert "name" in r.json()["detail"]
    r = _post_raw(client, "/api/intruders", '{"x": 1, "y": 2, "name": "\\udfff"}')
    assert r.status_code == 422, r.text
    assert runner.sim.scenario.intruders == []
    _state_is_served(client)


BAD_COMMANDS = [
    {"kind": "add_intruder", "x": 0, "y": 0, "heading": 1e300},
    {"kind": "add_intruder", "x": 0, "y": 0, "heading": -1e300},
    {"kind": "add_intruder", "x": 1e7, "y": 0},
    {"kind": "add_intruder", "x": 0, "y": 0, "name": "x" * 100_000},
    {"kind": "add_intruder", "x": 0, "y": 0, "name": "bad\x00name"},
    {"kind": "add_intruder", "x": 0, "y": 0, "name": "\x1b[31mred"},
    {"kind": "add_intruder", "x": 0, "y": 0, "name": "abc\u202edef"},
    {"kind": "add_intruder", "x": 0, "y": 0, "speed": 10**400},
    {"kind": "reset", "seed": 2**64},
    {"kind": "reset", "seed": 2**63},
    {"kind": "reset", "seed": -1},
    {"kind": "reset", "seed": 0, "scenario": "y" * 1000},
    {"kind": "warp", "factor": 1e308},
    {"kind": "step", "ticks": 10**30},
    {"kind": "signal", "name": "m" * 41},
    {"kind": "signal", "name": "migrate", "agent": 10**20},
    {"kind": "set_comms", "values": {"comm_range": 1e308}},
    {"kind": "set_comms", "values": {"comm_range": 10_001}},
    {"kind": "set_comms", "values": {"no_such": 1}},
    {"kind": "set_nod", "values": {"u": 1e308}},
    {"kind": "set_nod", "values": {"u": 1.0}, "agents": list(range(2000))},
    {"kind": "set_scenario", "values": {"input_gain": "z" * 10_000}},
    {"kind": "set_scenario", "values": {"input_gain": [[[[[1]]]]]}},
    {"kind": "set_scenario", "values": {"k" * 100: 1}},
    {"kind": "cut_comms", "agent": "n" * 50},
    {"kind": "no_such_kind"},
    {"kind": "pause", "extra": 1},
]


@pytest.mark.parametrize("body", BAD_COMMANDS, ids=lambda b: str(b)[:50])
def test_bad_commands_are_refused_and_change_nothing(client: TestClient, runner: Runner,
                                                     body: dict[str, Any]) -> None:
    before = (len(runner.sim.events), runner.sim.tick_count, runner.warp, runner.sim.seed,
              json.dumps(client.get("/api/parameters").json()))
    r = client.post("/api/commands", json=body)
    assert r.status_code == 422, r.text
    err = r.json()
    assert isinstance(err["detail"], str) and err["detail"]
    after = (len(runner.sim.events), runner.sim.tick_count, runner.warp, runner.sim.seed,
             json.dumps(client.get("/api/parameters").json()))
    assert after == before
    assert runner.sim.scenario.intruders == []
    _state_is_served(client)


def test_a_surrogate_in_a_key_or_kind_still_gets_a_json_answer(client: TestClient) -> None:
    for raw in ('{"kind": "\\ud800"}',
                '{"kind": "set_nod", "values": {"\\ud800": 1.0}}',
                '{"kind": "set_scenario", "values": {"input_gain": "\\udc00"}}',
                '{"nod": {"\\ud800": 1.0}}'):
        path = "/api/parameters" if raw.startswith('{"nod"') else "/api/commands"
        r = client.request("PUT" if path == "/api/parameters" else "POST", path,
                           content=raw.encode(), headers={"content-type": "application/json"})
        assert r.status_code == 422, (raw, r.text)
        r.json()  # a JSON body, not a 500
    _state_is_served(client)


def test_typed_endpoints_have_the_same_bounds(client: TestClient, runner: Runner) -> None:
    before = client.get("/api/parameters").json()
    for path, method, body in (
            ("/api/parameters", "PUT", {"comms": {"comm_range": 1e308}}),
            ("/api/parameters", "PUT", {"comms": {"comm_range": 20_000.0}}),
            ("/api/intruders", "POST", {"x": 0, "y": 0, "name": "x" * 41}),
            ("/api/intruders", "POST", {"x": 0, "y": 0, "heading": 1e300}),
            ("/api/signal", "POST", {"name": "migrate\x07"}),
            ("/api/clock/reset", "POST", {"seed": 2**64}),
            ("/api/hold", "POST", {"agent": "\x00", "on": True})):
        r = client.request(method, path, json=body)
        assert r.status_code == 422, (path, body, r.text)
    assert client.get("/api/parameters").json() == before
    assert runner.sim.scenario.intruders == [] and not runner.sim.held.any()


def test_largest_seed_is_accepted_and_served(client: TestClient, runner: Runner) -> None:
    r = client.post("/api/commands", json={"kind": "reset", "seed": SEED_MAX})
    assert r.status_code == 200, r.text
    assert _state_is_served(client)["seed"] == SEED_MAX
    r = client.post("/api/commands", json={"kind": "add_intruder", "x": 1, "y": 2,
                                           "heading": 370, "name": "Ωmega ⚓"})
    assert r.status_code == 200, r.text
    assert runner.sim.scenario.intruders[-1]["name"] == "Ωmega ⚓"
    assert runner.sim.scenario.intruders[-1]["heading"] == pytest.approx(10.0)


def test_live_comm_range_has_the_files_bound(client: TestClient) -> None:
    from console.scenarios.config import describe
    from console.scenarios.demo import DemoConfig

    file_max = next(f.max for f in describe(DemoConfig) if f.name == "comm_range")
    ok = client.put("/api/parameters", json={"comms": {"comm_range": float(file_max)}})
    assert ok.status_code == 200, ok.text
    too_far = client.put("/api/parameters", json={"comms": {"comm_range": file_max * 1.5}})
    assert too_far.status_code == 422
    assert client.get("/api/parameters").json()["comms"]["comm_range"] == file_max


def test_non_ascii_digits_are_not_a_vehicle_index(client: TestClient,
                                                  runner: Runner) -> None:
    assert client.get("/api/vehicles/3").json()["name"] == "deb"
    for ref in ("٣", "３", "³", "0" * 40):
        assert client.get(f"/api/vehicles/{ref}").status_code == 422, ref
        assert client.post(f"/api/vehicles/{ref}/comms/cut").status_code == 422, ref
    assert not runner.sim.radio_cut.any()


def test_commands_built_by_the_ui_are_checked_the_same_way() -> None:
    for build in (lambda: AddIntruder(name="\ud800"), lambda: AddIntruder(heading=1e300),
                  lambda: Reset(seed=2**64), lambda: Reset(seed=int(1e300)),
                  lambda: SetComms(values={"comm_range": 1e308}),
                  lambda: Signal(name="mig\nrate")):
        with pytest.raises(CommandError):
            build()


def test_the_ui_seed_field_refuses_what_a_seed_cannot_be(runner: Runner) -> None:
    """The Reset button with 1e300 (or 2^64) typed as the seed resets nothing and tells
    the operator why."""
    import viser

    from console.server.ui.console import ConsoleUI

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ui = ConsoleUI(server, runner)
    ui._render_once()  # builds the controls for the scenario
    try:
        class Client:
            def __init__(self) -> None:
                self.notes: list[tuple[str, str]] = []

            def add_notification(self, title: str, body: str, **_: Any) -> None:
                self.notes.append((title, body))

        class Event:
            client = Client()

        runs = runner.run_id
        for typed in (1e300, float(2**64), 2**64, -3):
            ui.seed.value = typed
            ui._on_reset(Event())
        runner.call(lambda sim: None).result(10)  # anything submitted has been applied
        assert runner.run_id == runs and runner.sim.seed == 0
        assert len(Event.client.notes) == 4 and all("seed" in b for _, b in Event.client.notes)
        ui.seed.value = 42
        ui._on_reset(Event())
        runner.wait_for(lambda s: s["seed"] == 42, timeout=10)
    finally:
        server.stop()


# -- a property test of /api/commands ---------------------------------------------------

_texts = st.one_of(st.text(max_size=50), st.sampled_from(["\ud800", "a\x00b", "x" * 41]))
_numbers = st.one_of(st.integers(), st.floats(allow_nan=False, allow_infinity=False),
                     st.sampled_from([1e300, -1e300, 2**64, 2**63 - 1]))
_values = st.dictionaries(_texts, st.one_of(_numbers, _texts, st.booleans()), max_size=4)
_command = st.one_of(
    st.fixed_dictionaries({"kind": st.just("add_intruder")},
                          optional={"x": _numbers, "y": _numbers, "heading": _numbers,
                                    "speed": _numbers, "name": _texts}),
    st.fixed_dictionaries({"kind": st.just("signal")},
                          optional={"name": _texts, "agent": st.one_of(_numbers, _texts)}),
    st.fixed_dictionaries({"kind": st.sampled_from(["set_nod", "set_comms", "set_scenario"]),
                           "values": _values}),
    st.fixed_dictionaries({"kind": st.just("reset")},
                          optional={"seed": _numbers, "scenario": _texts}),
    st.fixed_dictionaries({"kind": st.just("warp"), "factor": _numbers}),
    st.fixed_dictionaries({"kind": st.sampled_from(["cut_comms", "restore_comms"]),
                           "agent": st.one_of(_numbers, _texts)}),
    st.fixed_dictionaries({"kind": _texts}),
)


@given(body=_command)
@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture,
                                 HealthCheck.too_slow])
def test_any_command_body_is_answered_200_or_422_and_state_stays_readable(
        client: TestClient, body: dict[str, Any]) -> None:
    r = _post_raw(client, "/api/commands", json.dumps(body))
    assert r.status_code in (200, 422, 429), (body, r.status_code, r.text)
    at_the_edge = r.status_code == 422 and "errors" in r.json()  # refused by the schema
    try:
        command_from_dict(body)
        model_accepts = True
    except CommandError:
        model_accepts = False
    # The same bounds at both edges: what the model refuses, the API refuses, and what
    # the API's typed models refuse, the model refuses too.
    assert model_accepts or r.status_code == 422, (body, r.text)
    assert not (at_the_edge and model_accepts), (body, r.text)
    _state_is_served(client)


def test_a_map_click_with_a_bad_ray_drops_nothing(runner: Runner) -> None:
    """A client's click ray is its own input: NaN or a point beyond the bounds is
    refused with a notification, not an exception in viser's thread."""
    import viser

    from console.server.ui.console import ConsoleUI

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ui = ConsoleUI(server, runner)
    ui._render_once()
    try:
        class Client:
            def __init__(self) -> None:
                self.notes: list[str] = []

            def add_notification(self, title: str, body: str, **_: Any) -> None:
                self.notes.append(body)

        class Click:
            def __init__(self, origin: tuple[float, ...], direction: tuple[float, ...]
                         ) -> None:
                self.ray_origin, self.ray_direction = origin, direction
                self.client = Client()

        far = Click((5e7, 0.0, 100.0), (0.0, 0.0, -1.0))  # 50 000 km east
        ui._on_map_click(far)
        ui._on_map_click(Click((0.0, 0.0, 100.0), (float("nan"), 0.0, -1.0)))
        runner.call(lambda sim: None).result(10)
        assert runner.sim.scenario.intruders == []
        assert far.client.notes and "x" in far.client.notes[0]
    finally:
        server.stop()
