"""``cbpa serve``: viser UI + FastAPI REST API + the runner, in one process.

Threads: the runner's clock thread; viser's own websocket server (page and socket on
one port, its own event loop); uvicorn serving the FastAPI app on the API port; the
console's render thread. On loopback the browser talks to viser directly. Bound to any
other address a token is required: viser itself then listens on 127.0.0.1 only and the
public UI port is a small relay that checks the token (``?token=`` once, then a cookie)
and forwards the page and the websocket to it.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import uvicorn
import viser
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse, Response
from starlette.routing import Route, WebSocketRoute
from starlette.websockets import WebSocket, WebSocketDisconnect

from console.server.api import create_app
from console.server.runner import Runner
from console.server.security import (
    TOKEN_COOKIE,
    TOKEN_QUERY,
    is_loopback,
    presented_token,
    token_matches,
)
from console.server.ui import ConsoleUI

log = logging.getLogger(__name__)


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free right now on ``host``."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


@dataclass(frozen=True)
class URLs:
    """Where the console is reachable."""

    ui: str
    api: str
    docs: str


class _UvicornThread:
    """A uvicorn server in a background thread, stoppable."""

    def __init__(self, app: Any, host: str, port: int) -> None:
        config = uvicorn.Config(app, host=host, port=port, log_level="warning",
                                access_log=False, lifespan="off", ws="websockets-sansio")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True,
                                       name=f"uvicorn-{port}")

    def start(self, timeout: float = 10.0) -> None:
        self.thread.start()
        deadline = time.monotonic() + timeout
        while not self.server.started:
            if not self.thread.is_alive():
                raise RuntimeError("the HTTP server failed to start (is the port taken?)")
            if time.monotonic() > deadline:
                raise RuntimeError("the HTTP server did not start in time")
            time.sleep(0.02)

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=5.0)


def relay_app(upstream_port: int, token: str) -> Starlette:
    """The token-checking relay in front of viser (page over HTTP, state over websocket)."""
    import httpx
    import websockets.asyncio.client

    base = f"http://127.0.0.1:{upstream_port}"

    def allowed(conn: Request | WebSocket) -> bool:
        given = presented_token(conn.headers, conn.query_params, conn.cookies)
        return token_matches(token, given)

    async def page(request: Request) -> Response:
        if not allowed(request):
            return JSONResponse({"detail": "missing or wrong token: open the URL printed "
                                           "by cbpa serve (it ends in ?token=…)"}, 401)
        async with httpx.AsyncClient() as client, client.stream(
                "GET", base + request.url.path, headers={"accept-encoding": "gzip"}) as up:
            # Raw bytes: forwarded with viser's own Content-Encoding, not decoded here.
            body = b"".join([chunk async for chunk in up.aiter_raw()])
        headers = {k: v for k, v in up.headers.items()
                   if k.lower() in ("content-type", "content-encoding", "cache-control")}
        resp = Response(body, status_code=up.status_code, headers=headers)
        if request.query_params.get(TOKEN_QUERY):
            resp.set_cookie(TOKEN_COOKIE, token, httponly=True, samesite="strict")
        return resp

    async def socket_(ws: WebSocket) -> None:
        if not allowed(ws):
            await ws.close(code=4401)
            return
        protocols = [p.strip() for p in ws.headers.get("sec-websocket-protocol", "").split(",")
                     if p.strip()]
        async with websockets.asyncio.client.connect(
                f"ws://127.0.0.1:{upstream_port}/", subprotocols=protocols or None,
                max_size=50 * 1024 * 1024, compression=None) as up:
            await ws.accept(subprotocol=up.subprotocol)

            async def down() -> None:
                async for msg in up:
                    if isinstance(msg, bytes):
                        await ws.send_bytes(msg)
                    else:
                        await ws.send_text(msg)

            async def upward() -> None:
                while True:
                    msg = await ws.receive()
                    if msg["type"] == "websocket.disconnect":
                        return
                    data = msg.get("bytes")
                    await up.send(data if data is not None else msg.get("text", ""))

            tasks = [asyncio.create_task(down()), asyncio.create_task(upward())]
            with contextlib.suppress(WebSocketDisconnect):
                await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for t in tasks:
                t.cancel()

    return Starlette(routes=[WebSocketRoute("/", socket_),
                             Route("/{path:path}", page, methods=["GET"])])


class ConsoleServer:
    """The whole console around a runner: viser UI, REST API, optional token relay.

    Args:
        runner: the clock owner (started by :meth:`start` if it is not running).
        host: address to bind; anything but loopback requires ``token``.
        port: UI port (viser, or the relay when a token is set); 0 picks a free one.
        api_port: REST API port; 0 picks a free one.
        token: required on every UI and API request when set.
        map_hz: map redraws per second.
    """

    def __init__(self, runner: Runner, *, host: str = "127.0.0.1", port: int = 8080,
                 api_port: int = 8000, token: str | None = None,
                 map_hz: float = 10.0) -> None:
        if token is None and not is_loopback(host):
            raise ValueError("host: a token is required to bind a non-loopback address")
        self.runner = runner
        self.host, self.token, self.map_hz = host, token, map_hz
        self.port = port or free_port()
        self.api_port = api_port or free_port()
        self.viser: viser.ViserServer | None = None
        self.ui: ConsoleUI | None = None
        self._http: list[_UvicornThread] = []

    def start(self) -> ConsoleServer:
        """Start everything; returns once the UI and API accept connections."""
        if not self.runner.running:
            self.runner.start()
        if self.token is None:
            self.viser = viser.ViserServer(host=self.host, port=self.port, verbose=False)
            self.port = self.viser.get_port()  # viser moves on if the port is taken
        else:
            self.viser = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
            relay = _UvicornThread(relay_app(self.viser.get_port(), self.token), self.host,
                                   self.port)
            relay.start()
            self._http.append(relay)
        self.ui = ConsoleUI(self.viser, self.runner, map_hz=self.map_hz).start()
        api = _UvicornThread(create_app(self.runner, token=self.token), self.host,
                             self.api_port)
        api.start()
        self._http.append(api)
        return self

    @property
    def urls(self) -> URLs:
        """The URLs to print (with the token when one is required)."""
        shown = "localhost" if is_loopback(self.host) else self.host
        q = f"?token={self.token}" if self.token else ""
        api = f"http://{shown}:{self.api_port}"
        return URLs(ui=f"http://{shown}:{self.port}/{q}", api=f"{api}/api",
                    docs=f"{api}/docs{q}")

    def stop(self) -> None:
        """Stop the UI, the HTTP servers, viser and the runner (closing the recording)."""
        if self.ui is not None:
            self.ui.stop()
        for h in self._http:
            h.stop()
        self._http = []
        if self.viser is not None:
            self.viser.stop()
        self.runner.stop()

    def __enter__(self) -> ConsoleServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def serve(runner: Runner, *, host: str = "127.0.0.1", port: int = 8080,
          api_port: int = 8000, token: str | None = None,
          announce: Callable[[str], None] = print,
          stop_event: threading.Event | None = None) -> None:
    """Run the console until Ctrl-C (or ``stop_event``), then stop everything cleanly."""
    server = ConsoleServer(runner, host=host, port=port, api_port=api_port, token=token)
    server.start()
    urls = server.urls
    sim = runner.sim
    announce(f"cbpa console: {sim.scenario.name} ({sim.n_agents} vehicles), seed {sim.seed}")
    announce(f"  UI        {urls.ui}")
    announce(f"  REST API  {urls.api}   (OpenAPI docs: {urls.docs})")
    if runner.recording:
        announce(f"  recording {runner.recording}")
    announce("Ctrl-C to stop.")
    stop = stop_event or threading.Event()
    if threading.current_thread() is threading.main_thread():
        # `kill` (SIGTERM) stops as cleanly as Ctrl-C: the recording is closed either way.
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        announce("stopping…")
    finally:
        server.stop()
