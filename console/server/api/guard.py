"""The ASGI guard in front of the whole API: Host/Origin, JSON-only bodies, the body cap."""

from __future__ import annotations

from typing import Any

from console.server.security import (
    OriginPolicy,
)

MAX_BODY_BYTES = 1 << 20
"""Largest request body (bytes, 1 MiB): a larger one is answered 413 unread."""
STATE_CHANGING = frozenset({"POST", "PUT", "PATCH", "DELETE"})


class RequestGuard:
    """ASGI middleware in front of the whole API, before any body is read.

    - ``Host`` and ``Origin`` must pass the :class:`OriginPolicy` (403): a page from
      another origin, or one reached through DNS rebinding, can do nothing; nor can a
      state-changing request without Origin whose ``Sec-Fetch-Site`` says another site.
    - A state-changing request (POST, PUT, PATCH, DELETE) with a body must send it as
      ``application/json`` (415): no HTML form or ``no-cors`` simple request gets in.
    - A body over ``max_body`` bytes is refused with 413: at once when Content-Length
      says so, otherwise as soon as that many bytes have arrived (the rest is not read).

    Args:
        app: the ASGI app behind the guard.
        policy: accepted Host and Origin headers.
        max_body: largest body (bytes).
    """

    def __init__(self, app: Any, policy: OriginPolicy, max_body: int = MAX_BODY_BYTES) -> None:
        self.app, self.policy, self.max_body = app, policy, int(max_body)

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1")
                   for k, v in scope.get("headers", ())}
        reason = self.policy.refusal(headers)
        if reason is not None:
            if scope["type"] == "websocket":
                await send({"type": "websocket.close", "code": 1008})
            else:
                await _answer(send, 403, reason)
            return
        if scope["type"] == "websocket":
            await self.app(scope, receive, send)
            return
        if (scope["method"] in STATE_CHANGING and "origin" not in headers
                and headers.get("sec-fetch-site") in ("cross-site", "same-site")):
            # A browser that withheld Origin still says where the request came from.
            await _answer(send, 403, "a state-changing request from another site")
            return
        length = headers.get("content-length")
        chunked = "chunked" in headers.get("transfer-encoding", "").lower()
        if length is not None:
            if not (length.isascii() and length.isdigit()):
                await _answer(send, 400, "bad Content-Length")
                return
            if int(length) > self.max_body:
                await _answer(send, 413, f"the request body is over {self.max_body} bytes")
                return
        has_body = chunked or (length is not None and int(length) > 0)
        if scope["method"] in STATE_CHANGING and has_body:
            media = headers.get("content-type", "").split(";")[0].strip().lower()
            if media != "application/json":
                await _answer(send, 415, "a state-changing request must send its body as "
                                         "application/json")
                return
        if not has_body:
            await self.app(scope, receive, send)
            return
        # Read the body here, at most max_body bytes, then hand it on in one piece.
        body = bytearray()
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body += message.get("body", b"")
            if len(body) > self.max_body:
                await _answer(send, 413, f"the request body is over {self.max_body} bytes")
                return
            if not message.get("more_body", False):
                break
        sent = False

        async def replay() -> dict[str, Any]:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": bytes(body), "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


async def _answer(send: Any, status: int, detail: str) -> None:
    """A JSON ErrorBody answer sent straight from the ASGI layer."""
    import json

    payload = json.dumps({"detail": detail}).encode("utf-8")
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(payload)).encode()),
                            (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": payload})
