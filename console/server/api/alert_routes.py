"""The alert endpoints: the history (``GET /api/alerts``) and a server-sent-event stream
(``GET /api/alerts/stream``) of every alert raised or cleared.

Both sit behind the same guard, token and Origin/Host checks as every other endpoint
(:func:`console.server.api.create_app` adds them to the one application). A stream
client gets a bounded :class:`~console.server.alerts.Subscription`: one that reads too
slowly to keep up is sent a ``dropped`` event and closed, and the server never waits
for it.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import FastAPI, Query, Request
from fastapi.responses import StreamingResponse

from console.messages import Alert, to_wire
from console.server.alerts import AlertBook

STREAM_POLL_S = 0.2
"""How often a stream looks for new alerts (s): the most an alert waits to be sent."""
KEEPALIVE_S = 15.0
"""A comment line this often on a quiet stream (s), so proxies keep it open."""

Since = Annotated[int, Query(ge=0, le=2**62, description="only alerts with a larger id")]


def sse(event: str, data: object) -> str:
    """One server-sent event: ``event: <event>`` and its JSON ``data`` line."""
    return f"event: {event}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n"


def add_alert_routes(app: FastAPI, book: AlertBook) -> None:
    """``GET /api/alerts`` and ``GET /api/alerts/stream`` over ``book``."""

    @app.get("/api/alerts", response_model=list[Alert], tags=["alerts"])
    def alerts(active: Annotated[bool | None, Query(
                   description="only active (true) or only cleared (false) alerts")] = None,
               since: Since = 0) -> list[Alert]:
        """The operator alerts of this server (every run), oldest first, each in its
        latest state."""
        return book.alerts(active=active, since=since)

    @app.get("/api/alerts/stream", tags=["alerts"], response_class=StreamingResponse,
             responses={200: {"content": {"text/event-stream": {}},
                              "description": "``event: alert`` per alert raised or "
                                             "cleared (JSON ``data``, an Alert)"}})
    async def alerts_stream(request: Request, since: Since = 0) -> StreamingResponse:
        """Server-sent events: the alerts after ``since`` at once, then each alert raised
        or cleared as it happens; ``event: dropped`` and the end of the stream for a
        client that falls behind."""
        sub = book.subscribe()
        backlog = book.alerts(since=since)

        async def events() -> AsyncIterator[str]:
            sent = {(a.id, a.active) for a in backlog}
            try:
                for a in backlog:
                    yield sse("alert", to_wire(a))
                quiet = 0.0
                while not await request.is_disconnected():
                    items = [a for a in sub.drain() if (a.id, a.active) not in sent]
                    sent.clear()  # only the backlog can repeat what the queue holds
                    if sub.dropped:
                        yield sse("dropped", {"reason": "the client fell "
                                              f"{sub.maxsize} alerts behind"})
                        return
                    for a in items:
                        yield sse("alert", to_wire(a))
                    if items:
                        quiet = 0.0
                        continue
                    await asyncio.sleep(STREAM_POLL_S)
                    quiet += STREAM_POLL_S
                    if quiet >= KEEPALIVE_S:
                        quiet = 0.0
                        yield ": keep-alive\n\n"
            finally:
                book.unsubscribe(sub)

        return StreamingResponse(events(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-store"})
