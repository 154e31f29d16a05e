"""``cbpa serve``: viser UI + FastAPI REST API + the runner, in one process.

Threads: the runner's clock thread; viser's own websocket server (page and socket on
one port, its own event loop); uvicorn serving the FastAPI app on the API port; the
console's render thread. On 127.0.0.1 or ::1 the browser talks to viser directly. Bound
to any other address a token is required: viser itself then listens on 127.0.0.1 only
and the public UI port is a small relay that checks the token (``?token=`` once, then a
cookie) and forwards the page and the websocket to it.

Every HTTP request and websocket handshake, on every port, passes the console's
:class:`~console.server.security.OriginPolicy` (its own Host, its own or an allowed
Origin). viser has no hook for that, so :func:`guard_viser_port` wraps the opening
handshake of the websockets server viser runs on: a refused request gets a 403 before
any viser state exists for it. In token mode viser's own (loopback) port also requires
the token, which only the relay presents.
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

from console.server import viser_events
from console.server.api import create_app
from console.server.runner import Runner
from console.server.security import (
    TOKEN_COOKIE,
    TOKEN_HEADER,
    TOKEN_QUERY,
    OriginPolicy,
    is_loopback,
    needs_token,
    presented_token,
    token_matches,
    url_host,
)
from console.server.ui.background import Background
from console.server.ui.console import ConsoleUI

log = logging.getLogger(__name__)


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free right now on ``host`` when it is a loopback address, else
    on the loopback address of its family (nothing else is ever probed)."""
    h = host.strip("[]")
    literal = is_loopback(h) and h.lower() != "localhost"  # an address, not a name
    probe = h if literal else ("::1" if ":" in h else "127.0.0.1")
    family = socket.AF_INET6 if ":" in probe else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.bind((probe, 0))
        return int(s.getsockname()[1])



class PortInUseError(OSError):
    """A port the console was told to use is taken (by another program or console)."""


def check_port_free(host: str, port: int, what: str) -> None:
    """Bind ``port`` on ``host`` for a moment, as the server is about to.

    Raises:
        PortInUseError: it cannot be bound (the message names the port and ``what`` it is for).
    """
    if port == 0:
        return
    h = host.strip("[]")
    infos = socket.getaddrinfo(h or None, port, type=socket.SOCK_STREAM,
                               flags=socket.AI_PASSIVE)
    for family, kind, proto, _, addr in infos:
        with socket.socket(family, kind, proto) as s:
            # as asyncio's and uvicorn's servers do, so a port in TIME_WAIT counts as free
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(addr)
            except OSError as exc:
                raise PortInUseError(f"{what} port {port} on {host} is taken "
                                f"({exc.strerror}); stop what uses it or choose another "
                                "port") from None


ViserGuard = Callable[[Any], "str | None"]
"""Given a websockets ``Request`` (path and headers), why it is refused, or None."""

_viser_guards: dict[int, ViserGuard] = {}
_guard_lock = threading.Lock()
_handshake_wrapped = False


def guard_viser_port(port: int, guard: ViserGuard | None) -> None:
    """Check every request to the websockets server on local ``port`` with ``guard``
    (None removes the check).

    viser serves its page and its websocket through one ``websockets`` server whose
    handshake it gives no hook for; this wraps :meth:`ServerConnection.handshake` once
    per process so that, for connections to a guarded port, ``guard`` runs first and a
    refusal is a plain 403 response: no websocket is opened, viser never sees it.
    """
    global _handshake_wrapped
    from http import HTTPStatus

    from websockets.asyncio.server import ServerConnection

    with _guard_lock:
        if guard is None:
            _viser_guards.pop(port, None)
            return
        _viser_guards[port] = guard
        if _handshake_wrapped:
            return
        original = ServerConnection.handshake

        async def handshake(self: ServerConnection, process_request: Any = None,
                            *args: Any, **kwargs: Any) -> None:
            sock = self.transport.get_extra_info("sockname") if self.transport else None
            check = _viser_guards.get(sock[1]) if sock else None
            if check is not None:
                inner = process_request

                def guarded(conn: ServerConnection, request: Any) -> Any:
                    reason = check(request)
                    if reason is not None:
                        return conn.respond(HTTPStatus.FORBIDDEN, reason + "\n")
                    return inner(conn, request) if inner is not None else None

                process_request = guarded
            await original(self, process_request, *args, **kwargs)

        ServerConnection.handshake = handshake  # type: ignore[method-assign]
        _handshake_wrapped = True


def _headers_of(request: Any) -> dict[str, str]:
    return {k.lower(): v for k, v in request.headers.raw_items()}


def viser_guard(policy: OriginPolicy, token: str | None) -> ViserGuard:
    """The check for viser's port: the policy, and the token when one is set."""
    from urllib.parse import parse_qsl, urlsplit

    def check(request: Any) -> str | None:
        headers = _headers_of(request)
        reason = policy.refusal(headers)
        if reason is not None or token is None:
            return reason
        query = dict(parse_qsl(urlsplit(request.path).query))
        cookies: dict[str, str] = {}
        for part in headers.get("cookie", "").split(";"):
            k, _, v = part.strip().partition("=")
            cookies[k] = v
        if not token_matches(token, presented_token(headers, query, cookies)):
            return "missing or wrong token"
        return None

    return check


def _no_share_url(verbose: bool = True) -> None:
    """Stands in for ``ViserServer.request_share_url``: the console is never shared
    through viser's outside tunnel server (nothing leaves this machine)."""
    log.warning("a UI client asked for a public share URL: refused (the console is only "
                "served where cbpa serve binds it)")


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


def relay_app(upstream_port: int, token: str, policy: OriginPolicy | None = None
              ) -> Starlette:
    """The token-checking relay in front of viser (page over HTTP, state over websocket).

    Args:
        upstream_port: viser's loopback port.
        token: required of every browser request, and presented to viser.
        policy: accepted Host and Origin headers on the relay's (public) port.
    """
    import httpx
    import websockets.asyncio.client
    from websockets.typing import Subprotocol

    base = f"http://127.0.0.1:{upstream_port}"
    policy = policy or OriginPolicy()
    upstream_headers = {TOKEN_HEADER: token}

    def refusal(conn: Request | WebSocket) -> tuple[int, str] | None:
        reason = policy.refusal({k.lower(): v for k, v in conn.headers.items()})
        if reason is not None:
            return 403, reason
        given = presented_token(conn.headers, conn.query_params, conn.cookies)
        if not token_matches(token, given):
            return 401, ("missing or wrong token: open the URL printed by cbpa serve "
                         "(it ends in ?token=…)")
        return None

    async def page(request: Request) -> Response:
        refused = refusal(request)
        if refused is not None:
            return JSONResponse({"detail": refused[1]}, refused[0])
        async with httpx.AsyncClient() as client, client.stream(
                "GET", base + request.url.path,
                headers={"accept-encoding": "gzip", **upstream_headers}) as up:
            # Raw bytes: forwarded with viser's own Content-Encoding, not decoded here.
            body = b"".join([chunk async for chunk in up.aiter_raw()])
        headers = {k: v for k, v in up.headers.items()
                   if k.lower() in ("content-type", "content-encoding", "cache-control")}
        resp = Response(body, status_code=up.status_code, headers=headers)
        if request.query_params.get(TOKEN_QUERY):
            resp.set_cookie(TOKEN_COOKIE, token, httponly=True, samesite="strict")
        return resp

    async def socket_(ws: WebSocket) -> None:
        refused = refusal(ws)
        if refused is not None:
            await ws.close(code=4403 if refused[0] == 403 else 4401)
            return
        protocols = [Subprotocol(p.strip())
                     for p in ws.headers.get("sec-websocket-protocol", "").split(",")
                     if p.strip()]
        async with websockets.asyncio.client.connect(
                f"ws://127.0.0.1:{upstream_port}/", subprotocols=protocols or None,
                additional_headers=upstream_headers, max_size=50 * 1024 * 1024,
                compression=None) as up:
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
        host: address to bind; anything but 127.0.0.1 and ::1 requires ``token``.
        port: UI port (viser, or the relay when a token is set); 0 picks a free one.
        api_port: REST API port; 0 picks a free one.
        token: required on every UI and API request when set.
        map_hz: map redraws per second.
        allow_origins: browser origins allowed besides the console's own (e.g. a
            dashboard at ``http://127.0.0.1:3000``).
        background: a georeferenced image to lay under the map
            (:func:`~console.server.ui.background.load_background`), or None.
    """

    def __init__(self, runner: Runner, *, host: str = "127.0.0.1", port: int = 8080,
                 api_port: int = 8000, token: str | None = None,
                 map_hz: float = 10.0, allow_origins: tuple[str, ...] = (),
                 background: Background | None = None) -> None:
        if token is None and needs_token(host):
            raise ValueError(f"host: a token is required to bind {host!r} (only 127.0.0.1 "
                             "and ::1 are served without one)")
        self.runner = runner
        self.host, self.token, self.map_hz = host, token, map_hz
        self.allow_origins = tuple(allow_origins)
        self.background = background
        self.port = port or free_port(host)
        self.api_port = api_port or free_port(host)
        self.viser: viser.ViserServer | None = None
        self.ui: ConsoleUI | None = None
        self._http: list[_UvicornThread] = []
        self._guarded_port = -1  # viser's port once its handshakes are guarded

    def start(self) -> ConsoleServer:
        """Start everything; returns once the UI and API accept connections.

        Raises:
            PortInUseError: the UI or API port is taken; nothing is left running.
        """
        check_port_free(self.host, self.port, "--port (UI)")
        check_port_free(self.host, self.api_port, "--api-port (REST API)")
        try:
            return self._start()
        except BaseException:
            self.stop()
            raise

    def _start(self) -> ConsoleServer:
        if not self.runner.running:
            self.runner.start()
        ports = (self.port, self.api_port)
        policy = OriginPolicy.for_server(self.host, ports, self.allow_origins)
        viser_events.install()  # before viser makes its message buffers
        if self.token is None:
            # The guard is in place before viser binds: no request ever goes unchecked.
            guard_viser_port(self.port, viser_guard(policy, None))
            self.viser = viser.ViserServer(host=self.host, port=self.port, verbose=False)
            if self.viser.get_port() != self.port:
                # viser silently moves on when the port is taken (it was free a moment ago)
                raise PortInUseError(f"--port (UI) port {self.port} on {self.host} is taken "
                                f"(viser moved to {self.viser.get_port()}); stop what uses "
                                "it or choose another port")
        else:
            upstream = free_port()
            inner = OriginPolicy.for_server("127.0.0.1", (upstream,))
            guard_viser_port(upstream, viser_guard(inner, self.token))
            self.viser = viser.ViserServer(host="127.0.0.1", port=upstream, verbose=False)
            if self.viser.get_port() != upstream:
                guard_viser_port(self.viser.get_port(), viser_guard(
                    OriginPolicy.for_server("127.0.0.1", (self.viser.get_port(),)),
                    self.token))
                guard_viser_port(upstream, None)
            relay = _UvicornThread(relay_app(self.viser.get_port(), self.token, policy),
                                   self.host, self.port)
            relay.start()
            self._http.append(relay)
        self._guarded_port = self.viser.get_port()
        # viser answers a client's "share URL" message by opening a public tunnel through
        # an outside server: any client could expose the console that way. Never.
        self.viser.request_share_url = _no_share_url  # type: ignore[method-assign]
        self.ui = ConsoleUI(self.viser, self.runner, map_hz=self.map_hz).start()
        if self.background is not None:
            self.background.draw(self.viser.scene)  # stays for every run of this server
        api = _UvicornThread(create_app(self.runner, token=self.token, policy=policy),
                             self.host, self.api_port)
        api.start()
        self._http.append(api)
        return self

    @property
    def urls(self) -> URLs:
        """The URLs to print: the address bound (a wildcard as this machine's loopback),
        with the token when one is required."""
        shown = url_host(self.host)
        q = f"?token={self.token}" if self.token else ""
        api = f"http://{shown}:{self.api_port}"
        return URLs(ui=f"http://{shown}:{self.port}/{q}", api=f"{api}/api{q}",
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
            guard_viser_port(self._guarded_port, None)
            guard_viser_port(self.port, None)
            self.viser = None
        self.runner.stop()

    def __enter__(self) -> ConsoleServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def serve(runner: Runner, *, host: str = "127.0.0.1", port: int = 8080,
          api_port: int = 8000, token: str | None = None,
          announce: Callable[[str], None] = print,
          stop_event: threading.Event | None = None,
          allow_origins: tuple[str, ...] = (), background: Background | None = None
          ) -> None:
    """Run the console until Ctrl-C (or ``stop_event``), then stop everything cleanly."""
    server = ConsoleServer(runner, host=host, port=port, api_port=api_port, token=token,
                           allow_origins=allow_origins, background=background)
    server.start()
    urls = server.urls
    sim = runner.sim
    announce(f"cbpa console: {sim.scenario.name} ({sim.n_agents} vehicles), seed {sim.seed}")
    announce(f"  UI        {urls.ui}")
    announce(f"  REST API  {urls.api}   (OpenAPI docs: {urls.docs})")
    if runner.recording:
        announce(f"  recording {runner.recording}")
    if background is not None:
        x0, y0, x1, y1 = background.extent
        announce(f"  background {background.source}: {x1 - x0:.0f} × {y1 - y0:.0f} m at "
                 f"x {x0:.0f}..{x1:.0f}, y {y0:.0f}..{y1:.0f} m")

    def reset_announced(sim: Any) -> None:
        # each reset starts a new recording: say where it goes (clock thread, so brief)
        if runner.recording:
            announce(f"  reset: {sim.scenario.name}, seed {sim.seed}; recording "
                     f"{runner.recording}")

    runner.on_reset.append(reset_announced)
    announce("Ctrl-C to stop.")
    stop = stop_event or threading.Event()
    if threading.current_thread() is threading.main_thread():
        # Ctrl-C (SIGINT) and `kill` (SIGTERM) both stop cleanly, closing the recording.
        # SIGINT gets its handler explicitly: a process started in the background by a
        # shell inherits SIGINT ignored, and Python then never raises KeyboardInterrupt
        # (a soak's server, started so, ran on through SIGINT until it was killed).
        previous = {signum: signal.signal(signum, lambda *_: stop.set())
                    for signum in (signal.SIGINT, signal.SIGTERM)}
    else:
        previous = {}
    try:
        while not stop.wait(0.5):
            pass
        announce("stopping…")
    finally:
        server.stop()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
