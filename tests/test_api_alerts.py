"""REST alerts: ``GET /api/alerts`` (filters, schema, guard) and the server-sent-event
stream ``GET /api/alerts/stream`` on a real uvicorn server."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from console.commands import Hold, SetNOD
from console.server.api import create_app
from console.server.app import _UvicornThread, free_port
from console.server.runner import Runner
from console.server.security import OriginPolicy
from tests.conftest import poll_until

API = "http://127.0.0.1:8000"


@pytest.fixture
def guarded(runner: Runner) -> Iterator[TestClient]:
    policy = OriginPolicy.for_server("127.0.0.1", (8080, 8000))
    with TestClient(create_app(runner, policy=policy), base_url=API) as c:
        yield c


def _refuse(runner: Runner) -> None:
    with pytest.raises(Exception, match="d"):
        runner.submit(SetNOD(values={"d": -1.0})).result(10)


def test_alerts_list_filters_and_matches_its_schema(guarded: TestClient, runner: Runner
                                                    ) -> None:
    assert guarded.get("/api/alerts").json() == []
    _refuse(runner)
    runner.submit(Hold(agent=1, on=True)).result(10)
    every = guarded.get("/api/alerts").json()
    assert [(a["id"], a["kind"], a["active"]) for a in every] == [
        (1, "command_refused", False), (2, "hold", True)]
    assert every[1]["vehicle"] == "ben" and every[1]["severity"] == "warning"
    assert set(every[0]) == {"id", "kind", "severity", "vehicle", "message", "t_sim",
                             "wall_time", "run", "active", "cleared_t_sim",
                             "cleared_wall_time"}
    assert [a["id"] for a in guarded.get("/api/alerts?active=true").json()] == [2]
    assert [a["id"] for a in guarded.get("/api/alerts?since=1").json()] == [2]
    assert guarded.get("/api/alerts?since=-1").status_code == 422
    assert guarded.get("/api/alerts?active=maybe").status_code == 422
    spec = guarded.get("/openapi.json").json()
    assert "/api/alerts" in spec["paths"] and "/api/alerts/stream" in spec["paths"]


def test_alerts_are_behind_the_guard(guarded: TestClient) -> None:
    for path in ("/api/alerts", "/api/alerts/stream"):
        assert guarded.get(path, headers={"origin": "http://evil.example"}).status_code == 403
        assert guarded.get(path, headers={"host": "evil.example:8000"}).status_code == 403


def _events(lines: Iterator[str], n: int) -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    event = None
    for line in lines:
        if line.startswith("event: "):
            event = line[7:]
        elif line.startswith("data: "):
            out.append((str(event), json.loads(line[6:])))
            if len(out) == n:
                return out
    raise AssertionError(f"the stream ended after {len(out)} of {n} events")


def test_the_stream_sends_the_backlog_then_each_change_and_needs_the_token(runner: Runner
                                                                          ) -> None:
    port = free_port()
    policy = OriginPolicy.for_server("127.0.0.1", (port,))
    server = _UvicornThread(create_app(runner, token="s3cret", policy=policy), "127.0.0.1",
                            port)
    server.start()
    url = f"http://127.0.0.1:{port}/api/alerts/stream"
    try:
        assert httpx.get(url, timeout=10).status_code == 401  # no token
        assert httpx.get(url, headers={"authorization": "Bearer s3cret",
                                       "origin": "http://evil.example"},
                         timeout=10).status_code == 403
        _refuse(runner)
        with httpx.stream("GET", url, params={"since": 0}, timeout=30,
                          headers={"authorization": "Bearer s3cret"}) as r:
            assert r.status_code == 200
            assert r.headers["content-type"].startswith("text/event-stream")
            lines = r.iter_lines()
            [(event, first)] = _events(lines, 1)  # the backlog
            assert event == "alert" and first["kind"] == "command_refused"
            runner.submit(Hold(agent=0, on=True)).result(10)
            runner.submit(Hold(agent=0, on=False)).result(10)
            got = _events(lines, 2)
            assert [(e, d["kind"], d["active"]) for e, d in got] == [
                ("alert", "hold", True), ("alert", "hold", False)]
            assert got[0][1]["id"] == got[1][1]["id"] == 2
        # the closed stream lets go of its subscription
        poll_until(lambda: runner.alerts.subscribers == 0, "unsubscribed", timeout=30)
    finally:
        server.stop()
