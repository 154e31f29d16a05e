"""Browser-origin safety and bounded requests (issue 16, defects 2 and 6).

Every REST request and every request to viser's port (page and websocket) must name one
of the console's own addresses in Host and, when a browser sends one, one of its own
(or an allowed) origins; state-changing bodies must be JSON; bodies are capped. The
token rule: any host but 127.0.0.1 and ::1 gets one, and the printed URL works.
"""

from __future__ import annotations

import asyncio
import base64
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import make_action_sim
from fastapi.testclient import TestClient

from console.server.api import MAX_BODY_BYTES, create_app
from console.server.app import ConsoleServer, free_port
from console.server.runner import Runner
from console.server.security import OriginPolicy, needs_token, resolve_token

API = "http://127.0.0.1:8000"


def test_policy_accepts_only_the_consoles_own_host_and_origins() -> None:
    p = OriginPolicy.for_server("127.0.0.1", (8080, 8000), ["http://127.0.0.1:3000"])
    ok = [{"host": "127.0.0.1:8000"},
          {"host": "localhost:8080", "origin": "http://localhost:8080"},
          {"host": "127.0.0.1:8000", "origin": "http://127.0.0.1:8080"},
          {"host": "[::1]:8000", "origin": "http://[::1]:8000"},
          {"host": "127.0.0.1:8000", "origin": "http://127.0.0.1:3000"}]
    bad = [{"host": "evil.example:8000"}, {"host": "127.0.0.1:9999"}, {},
           {"host": "127.0.0.1:8000", "origin": "http://evil.example"},
           {"host": "127.0.0.1:8000", "origin": "null"},
           {"host": "127.0.0.1:8000", "origin": "http://127.0.0.1:8001"},
           {"host": "127.0.0.1:8000", "origin": "https://127.0.0.1:8000"}]
    assert [p.refusal(h) for h in ok] == [None] * len(ok)
    assert all(p.refusal(h) for h in bad)


def test_token_rule_for_every_host_but_127_0_0_1_and_ipv6_loopback() -> None:
    assert not needs_token("127.0.0.1") and not needs_token("::1")
    for host in ("127.0.0.2", "localhost", "0.0.0.0", "::", "192.0.2.1"):
        assert needs_token(host), host
        assert resolve_token(host, None) is not None, host
        with pytest.raises(ValueError, match="token"):
            ConsoleServer(Runner(make_action_sim()), host=host)


@pytest.fixture
def guarded(runner: Runner) -> Iterator[TestClient]:
    policy = OriginPolicy.for_server("127.0.0.1", (8080, 8000))
    with TestClient(create_app(runner, policy=policy), base_url=API) as c:
        yield c


def test_a_foreign_origin_cannot_command_over_rest(guarded: TestClient,
                                                   runner: Runner) -> None:
    for origin in ("http://evil.example", "null", "http://127.0.0.1:5555"):
        h = {"origin": origin}
        assert guarded.post("/api/vehicles/ben/comms/cut", headers=h).status_code == 403
        assert guarded.post("/api/clock/step", headers=h).status_code == 403
        assert guarded.post("/api/commands", json={"kind": "step"}, headers=h
                            ).status_code == 403
    h = {"sec-fetch-site": "cross-site", "sec-fetch-mode": "no-cors"}  # Origin withheld
    assert guarded.post("/api/clock/step", headers=h).status_code == 403
    assert not runner.sim.radio_cut.any() and runner.sim.tick_count == 0
    # The console's own pages (the /docs page, the UI) and scripts (no Origin) may.
    assert guarded.post("/api/clock/step", headers={"origin": API}).status_code == 200
    assert guarded.post("/api/clock/step").status_code == 200
    assert runner.sim.tick_count == 2


def test_dns_rebinding_host_is_refused(guarded: TestClient, runner: Runner) -> None:
    h = {"host": "attacker.example:8000"}
    assert guarded.get("/api/state", headers=h).status_code == 403
    assert guarded.post("/api/clock/step", headers=h).status_code == 403
    assert runner.sim.tick_count == 0


@pytest.mark.parametrize("ctype", ["text/plain", "application/x-www-form-urlencoded",
                                   "multipart/form-data; boundary=x", None])
def test_state_changing_bodies_must_be_json(guarded: TestClient, runner: Runner,
                                            ctype: str | None) -> None:
    headers = {"content-type": ctype} if ctype else {}
    r = guarded.post("/api/commands", content=b'{"kind": "step", "ticks": 2}',
                     headers=headers)
    assert r.status_code == 415, r.text
    r = guarded.put("/api/parameters", content=b'{"nod": {"u": 1.0}}', headers=headers)
    assert r.status_code == 415
    assert runner.sim.tick_count == 0 and runner.sim.events == []


def test_a_body_over_the_limit_is_refused(guarded: TestClient, runner: Runner) -> None:
    big = {"kind": "add_intruder", "x": 0, "y": 0, "name": "n" * MAX_BODY_BYTES}
    r = guarded.post("/api/commands", json=big)
    assert r.status_code == 413 and r.json()["detail"]
    assert runner.sim.scenario.intruders == []


@pytest.fixture
def live() -> Iterator[ConsoleServer]:
    server = ConsoleServer(Runner(make_action_sim(), paused=True), port=0, api_port=0)
    server.start()
    try:
        yield server
    finally:
        server.stop()


def _raw(port: int, request: bytes, *, host: str = "127.0.0.1", timeout: float = 10.0
         ) -> bytes:
    """Send raw bytes and read what comes back until the server closes or pauses."""
    with socket.create_connection((host, port), timeout=timeout) as s:
        s.sendall(request)
        out = b""
        try:
            while chunk := s.recv(65536):
                out += chunk
                if b"\r\n\r\n" in out and len(out) > 4096:
                    break
        except TimeoutError:
            pass
        return out


def test_an_announced_huge_body_is_refused_before_it_is_sent(live: ConsoleServer) -> None:
    """100 MB announced: the answer is 413 at once, while no byte of the body is sent."""
    t0 = time.monotonic()
    reply = _raw(live.api_port, (
        f"POST /api/commands HTTP/1.1\r\nHost: 127.0.0.1:{live.api_port}\r\n"
        "Content-Type: application/json\r\nContent-Length: 100000000\r\n\r\n").encode(),
        timeout=5.0)
    assert reply.startswith(b"HTTP/1.1 413"), reply[:200]
    assert time.monotonic() - t0 < 5.0


def test_a_chunked_body_stops_being_read_at_the_limit(live: ConsoleServer) -> None:
    import httpx

    sent = 0

    def chunks() -> Iterator[bytes]:
        nonlocal sent
        yield b'{"kind": "add_intruder", "x": 0, "y": 0, "name": "'
        for _ in range(100):  # up to 100 × 256 KiB = 25 MiB
            sent += 1
            yield b"n" * (256 * 1024)
        yield b'"}'

    try:
        r = httpx.post(f"http://127.0.0.1:{live.api_port}/api/commands", content=chunks(),
                       headers={"content-type": "application/json"}, timeout=30)
        assert r.status_code == 413
    except httpx.HTTPError:
        pass  # the server answered and closed mid-upload: refused either way
    assert sent < 100, "the whole body was read"
    assert live.runner.sim.scenario.intruders == []


def _ws_upgrade(port: int, host_header: str, origin: str | None) -> bytes:
    import viser

    key = base64.b64encode(os.urandom(16)).decode()
    lines = ["GET / HTTP/1.1", f"Host: {host_header}", "Upgrade: websocket",
             "Connection: Upgrade", f"Sec-WebSocket-Key: {key}", "Sec-WebSocket-Version: 13",
             f"Sec-WebSocket-Protocol: viser-v{viser.__version__}"]
    if origin is not None:
        lines.append(f"Origin: {origin}")
    head = _raw(port, ("\r\n".join(lines) + "\r\n\r\n").encode(), timeout=3.0)
    return head.split(b"\r\n", 1)[0]


def test_viser_websocket_and_page_check_origin_and_host(live: ConsoleServer) -> None:
    port = live.port
    own = f"127.0.0.1:{port}"
    assert b"101" in _ws_upgrade(port, own, f"http://{own}")
    assert b"101" in _ws_upgrade(port, f"localhost:{port}", f"http://localhost:{port}")
    assert b"403" in _ws_upgrade(port, own, "http://evil.example")
    assert b"403" in _ws_upgrade(port, own, f"http://127.0.0.1:{port + 1}")
    assert b"403" in _ws_upgrade(port, f"rebind.example:{port}", f"http://rebind.example:{port}")
    page = _raw(port, f"GET / HTTP/1.1\r\nHost: rebind.example:{port}\r\n\r\n".encode(),
                timeout=3.0)
    assert page.startswith(b"HTTP/1.1 403"), page[:100]
    page = _raw(port, f"GET / HTTP/1.1\r\nHost: {own}\r\n\r\n".encode(), timeout=3.0)
    assert page.startswith(b"HTTP/1.1 200"), page[:100]


def test_a_client_cannot_open_a_public_share_tunnel(live: ConsoleServer,
                                                    caplog: pytest.LogCaptureFixture) -> None:
    """viser opens a tunnel through an outside server when a client sends
    ShareUrlRequest; the console refuses it (and nothing leaves the machine)."""
    import msgspec
    import viser
    import websockets.asyncio.client as wsc

    # Checked before anything is sent: viser's own method would reach for the internet.
    share = live.viser.request_share_url
    assert getattr(share, "__func__", None) is not viser.ViserServer.request_share_url
    assert share() is None

    async def ask() -> None:
        async with wsc.connect(f"ws://127.0.0.1:{live.port}/",
                               subprotocols=[f"viser-v{viser.__version__}"],
                               origin=f"http://127.0.0.1:{live.port}", max_size=None) as ws:
            await ws.send(msgspec.msgpack.encode({"type": "ShareUrlRequest"}))
            deadline = time.monotonic() + 20
            while not any("share URL" in r.getMessage() for r in caplog.records):
                assert time.monotonic() < deadline, "the request never reached the server"
                await asyncio.sleep(0.05)

    caplog.clear()
    asyncio.run(ask())
    assert live.viser._share_tunnel is None


def test_token_mode_guards_visers_own_port_and_the_relay() -> None:
    import httpx

    token = "token-mode-secret-1"
    server = ConsoleServer(Runner(make_action_sim(), paused=True), host="127.0.0.2",
                           port=0, api_port=0, token=token).start()
    try:
        upstream = server.viser.get_port()
        own = f"127.0.0.1:{upstream}"
        # A local user on viser's loopback port, without the token: refused.
        assert b"403" in _ws_upgrade(upstream, own, None)
        page = _raw(upstream, f"GET / HTTP/1.1\r\nHost: {own}\r\n\r\n".encode(), timeout=3.0)
        assert page.startswith(b"HTTP/1.1 403"), page[:100]
        # The printed URL is the reachable one, on the host bound, with the token.
        assert server.urls.ui.startswith(f"http://127.0.0.2:{server.port}/?token=")
        ok = httpx.get(server.urls.ui, timeout=10)
        assert ok.status_code == 200 and "<html" in ok.text.lower()
        docs = httpx.get(server.urls.docs, timeout=10)
        assert docs.status_code == 200
        # The relay refuses a foreign origin even with the token.
        bad = httpx.get(server.urls.ui, headers={"origin": "http://evil.example"}, timeout=10)
        assert bad.status_code == 403

        async def relayed() -> int:
            import viser
            import websockets.asyncio.client as wsc

            async with wsc.connect(f"ws://127.0.0.2:{server.port}/",
                                   subprotocols=[f"viser-v{viser.__version__}"],
                                   additional_headers={"Cookie": f"cbpa_token={token}"},
                                   max_size=None) as ws:
                return len(await asyncio.wait_for(ws.recv(), 10))

        assert asyncio.run(relayed()) > 0  # the relay presents the token upstream
    finally:
        server.stop()


def test_loopback_urls_name_the_address_bound(live: ConsoleServer) -> None:
    assert live.urls.ui == f"http://127.0.0.1:{live.port}/"
    assert live.urls.api == f"http://127.0.0.1:{live.api_port}/api"


# -- a real browser on a page from another origin --------------------------------------

ATTACK = """<!doctype html><html><body><script>
const api = "http://127.0.0.1:{api}", ui = "ws://127.0.0.1:{ui}/";
window.result = {{opened: false, closed: false, posts: 0}};
const posts = [
  [api + "/api/vehicles/ben/comms/cut", {{}}],
  [api + "/api/clock/resume", {{}}],
  [api + "/api/hold", {{headers: {{"content-type": "text/plain"}},
                         body: JSON.stringify({{agent: "abe", on: true}})}}],
  [api + "/api/commands", {{headers: {{"content-type": "text/plain"}},
                             body: JSON.stringify({{kind: "step", ticks: 5}})}}],
];
Promise.allSettled(posts.map(([u, o]) => fetch(u, Object.assign({{method: "POST",
    mode: "no-cors"}}, o)).then(() => window.result.posts++))).then(() => {{
  const ws = new WebSocket(ui, ["viser-v{version}"]);
  ws.onopen = () => {{ window.result.opened = true; }};
  ws.onclose = () => {{ window.result.closed = true; }};
}});
</script>
<form id="f" method="POST" action="http://127.0.0.1:{api}/api/clock/step"
      enctype="text/plain" target="sink"><input name='{{"ticks":' value='3}}'></form>
<iframe name="sink"></iframe>
</body></html>"""


@pytest.mark.browser
def test_a_page_from_another_origin_can_do_nothing(live: ConsoleServer) -> None:
    import http.server
    import tempfile
    import threading

    import viser

    chromium = "/usr/bin/chromium"
    if not os.path.exists(chromium):
        pytest.skip(f"{chromium} is not installed")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed")
    from test_browser import FLAGS

    html = ATTACK.format(api=live.api_port, ui=live.port, version=viser.__version__)

    class Page(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            body = html.encode()
            self.send_response(200)
            self.send_header("content-type", "text/html")
            self.send_header("content-length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *_: Any) -> None:
            pass

    evil = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Page)
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    runner = live.runner
    before = (runner.sim.tick_count, runner.paused, runner.sim.radio_cut.tolist(),
              runner.sim.held.tolist(), len(runner.sim.events))
    try:
        with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(
                profile, executable_path=chromium, args=FLAGS, headless=True)
            try:
                pg = ctx.new_page()
                pg.goto(f"http://127.0.0.1:{evil.server_address[1]}/")
                pg.wait_for_function("window.result && (window.result.closed || "
                                     "window.result.opened)", timeout=120_000)
                pg.evaluate("document.getElementById('f').submit()")
                result = pg.evaluate("window.result")
                # The form navigates the iframe: wait until its answer has arrived.
                pg.wait_for_function(
                    "(() => { try { return frames[0].location.href !== 'about:blank'; } "
                    "catch (e) { return true; } })()", timeout=120_000)
            finally:
                ctx.close()
    finally:
        evil.shutdown()
    assert result["posts"] == 4  # the no-cors requests went out (their answers are opaque)
    assert result["opened"] is False and result["closed"] is True
    s = live.runner
    after = (s.sim.tick_count, s.paused, s.sim.radio_cut.tolist(), s.sim.held.tolist(),
             len(s.sim.events))
    assert after == before
    health = __import__("httpx").get(f"http://127.0.0.1:{live.api_port}/api/health").json()
    assert health["tick"] == before[0] and health["paused"] is True
    assert live.viser.get_clients() == {}


def test_the_replay_viewer_checks_origin_and_host(tmp_path: Path) -> None:
    """``cbpa replay``'s own viser server has the console's guards too."""
    from console.runtime import Simulation
    from console.scenarios import make_scenario
    from console.server.recording.log import open_log
    from console.server.recording.recorder import Recorder
    from console.server.recording.replay import ReplaySource
    from console.server.ui.replay import start_replay_viewer

    sim = Simulation(make_scenario("demo"), seed=0)
    path = tmp_path / "run.mcap"
    rec = Recorder.for_simulation(sim, path)
    for _ in range(5):
        sim.tick()
    rec.close()
    server, console = start_replay_viewer(ReplaySource(open_log(path)), port=free_port())
    try:
        port = server.get_port()
        own = f"127.0.0.1:{port}"
        assert b"101" in _ws_upgrade(port, own, f"http://{own}")
        assert b"403" in _ws_upgrade(port, own, "http://evil.example")
        assert b"403" in _ws_upgrade(port, f"rebind.example:{port}", f"http://rebind.example:{port}")
    finally:
        console.stop()
        server.stop()
