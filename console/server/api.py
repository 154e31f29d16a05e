"""The REST API: the console's commands and state for scripts and other tools (FastAPI).

Every endpoint turns its (pydantic-validated) request into commands from
:mod:`console.commands` and hands them to :meth:`Runner.submit`, exactly as the viser
UI does; reads come from :meth:`Runner.latest_snapshot`. Invalid input — unknown
vehicle, NaN or inf, out-of-range values, invalid text, wrong types, unknown keys — gets
a 422 with a message naming the parameter, and changes nothing; the request models use
the bounds of :mod:`console.commands`, which checks them again. Every error answer is an
:class:`ErrorBody`, as the OpenAPI spec (``/docs``) declares. :class:`RequestGuard` runs
before anything else: Host/Origin (403), JSON-only bodies (415), the body cap (413).

No endpoint reads or writes files.
"""

from __future__ import annotations

import concurrent.futures
import math
from collections.abc import Callable
from typing import Annotated, Any, Literal

from fastapi import Body, FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.routing import APIRoute
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    StrictFloat,
    StrictInt,
    StrictStr,
    model_validator,
)
from starlette.exceptions import HTTPException as StarletteHTTPException

from console import __version__
from console.commands import (
    AGENTS_MAX,
    COMMS_LIMITS,
    COORD_MAX_M,
    HEADING_MAX_DEG,
    HEADING_MIN_DEG,
    KEY_MAX,
    NAME_MAX,
    NUMBER_MAX,
    SEED_MAX,
    SPEED_MAX_MPS,
    STEP_TICKS_MAX,
    VALUES_MAX,
    VEHICLE_INDEX_MAX,
    WARP_MAX,
    WARP_MIN,
    AddIntruder,
    Command,
    CommandError,
    CutComms,
    Hold,
    Pause,
    RateLimitError,
    Reset,
    ResetDefaults,
    RestoreComms,
    Resume,
    SetComms,
    SetNOD,
    SetScenario,
    Signal,
    Step,
    Warp,
    check_value,
    command_from_dict,
    show,
    text_problem,
)
from console.messages import PublishedSnapshot, ScenarioInfo
from console.runtime import Simulation
from console.server.runner import BusyError, Runner
from console.server.security import (
    TOKEN_COOKIE,
    TOKEN_QUERY,
    OriginPolicy,
    presented_token,
    token_matches,
)
from console.server.static import DOCS_ASSETS_URL, ICON_URL, STATIC_DIR, STATIC_URL

COMMAND_TIMEOUT_S = 15.0
"""How long a request waits for the clock thread to apply its command (s)."""
MAX_BODY_BYTES = 1 << 20
"""Largest request body (bytes, 1 MiB): a larger one is answered 413 unread."""
STATE_CHANGING = frozenset({"POST", "PUT", "PATCH", "DELETE"})


def _valid_text(max_len: int) -> AfterValidator:
    def check(v: str) -> str:
        problem = text_problem(v, max_len)
        if problem is not None:
            raise ValueError(problem)
        return v
    return AfterValidator(check)


Name = Annotated[StrictStr, Field(max_length=NAME_MAX), _valid_text(NAME_MAX)]
"""A name: valid text (no lone surrogates, no control characters), ≤ NAME_MAX chars."""
Key = Annotated[StrictStr, Field(max_length=KEY_MAX), _valid_text(KEY_MAX)]
"""A parameter key."""
VehicleIndex = Annotated[StrictInt, Field(ge=0, le=VEHICLE_INDEX_MAX)]
VehicleRef = VehicleIndex | Name
"""A vehicle by name (``"abe"``) or by index (``0``)."""
Number = StrictFloat | StrictInt
Seed = Annotated[StrictInt, Field(ge=0, le=SEED_MAX, description="0..2^63 − 1")]


def _bounded_json(v: Any) -> Any:
    try:
        check_value("value", v, depth=1)
    except CommandError as exc:
        raise ValueError(str(exc)) from None
    return v


JsonValue = Annotated[Any, AfterValidator(_bounded_json)]
"""Bounded JSON data: finite numbers, valid text, short lists (see check_value)."""
NODNumber = Annotated[Number, Field(ge=-NUMBER_MAX, le=NUMBER_MAX)]
NODValues = Annotated[dict[Key, StrictBool | NODNumber],
                      Field(min_length=1, max_length=VALUES_MAX)]
ScenarioValues = Annotated[dict[Key, JsonValue], Field(min_length=1, max_length=VALUES_MAX)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


class CommsValues(_Strict):
    """Live comms parameters (each optional, at least one; bounds as
    ``console.commands.COMMS_LIMITS``)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True,
                              json_schema_extra={"minProperties": 1})

    comm_range: Number | None = Field(None, ge=COMMS_LIMITS["comm_range"][0],
                                      le=COMMS_LIMITS["comm_range"][1], description="m")
    critical_range: Number | None = Field(None, ge=COMMS_LIMITS["critical_range"][0],
                                          le=COMMS_LIMITS["critical_range"][1],
                                          description="m")
    drop_probability: Number | None = Field(None, ge=COMMS_LIMITS["drop_probability"][0],
                                            le=COMMS_LIMITS["drop_probability"][1])
    staleness_s: Number | None = Field(None, ge=COMMS_LIMITS["staleness_s"][0],
                                       le=COMMS_LIMITS["staleness_s"][1], description="s")
    latency_ticks: StrictInt | None = Field(None, ge=int(COMMS_LIMITS["latency_ticks"][0]),
                                            le=int(COMMS_LIMITS["latency_ticks"][1]))

    def values(self) -> dict[str, Any]:
        """The parameters given, as SetComms values."""
        return self.model_dump(exclude_none=True)

    @model_validator(mode="after")
    def _at_least_one(self) -> CommsValues:
        if not self.values():
            raise ValueError("give at least one comms parameter")
        return self


# -- requests -----------------------------------------------------------------------------


class IntruderRequest(_Strict):
    """Drop an intruder at (x, y) m in the local frame (x east, y north)."""

    x: Number = Field(description="east (m)", ge=-COORD_MAX_M, le=COORD_MAX_M)
    y: Number = Field(description="north (m)", ge=-COORD_MAX_M, le=COORD_MAX_M)
    heading: Number = Field(0.0, description="nautical degrees (0 = north, clockwise)",
                            ge=HEADING_MIN_DEG, le=HEADING_MAX_DEG)
    speed: Number = Field(1.0, description="m/s", ge=0.0, le=SPEED_MAX_MPS)
    name: Name | None = Field(None, description="optional label")


class SignalRequest(_Strict):
    """A scenario signal such as ``migrate``."""

    name: Name = "migrate"
    agent: VehicleRef | None = Field(None, description="the vehicle that receives it")


class StepRequest(_Strict):
    """Advance a paused clock."""

    ticks: StrictInt = Field(1, ge=1, le=STEP_TICKS_MAX)


class WarpRequest(_Strict):
    """Time warp, × real time."""

    factor: Number = Field(ge=WARP_MIN, le=WARP_MAX)


class ResetRequest(_Strict):
    """Restart the run with a seed, optionally on another scenario."""

    seed: Seed = 0
    scenario: Name | None = None


class HoldRequest(_Strict):
    """HOLD one vehicle or (agent omitted) the whole fleet, which needs ``confirm``."""

    agent: VehicleRef | None = None
    on: StrictBool = True
    confirm: StrictBool = Field(False, description="required for a fleet-wide hold")


class ParametersUpdate(_Strict):
    """Live parameter changes, applied together at the next tick (all or none).

    ``nod`` keys: d, u, alpha, beta, gamma, delta, tau_u, u_min, u_max, u_th, n_hill,
    threshold (numbers) and dynamic_attention (bool); ``agents`` limits them to some
    vehicles. ``scenario`` keys: the scenario's tunable Config fields. ``comms``:
    comm_range, critical_range (m), drop_probability, staleness_s (s), latency_ticks.
    """

    nod: NODValues | None = None
    agents: list[VehicleRef] | None = Field(None, min_length=1, max_length=AGENTS_MAX)
    scenario: ScenarioValues | None = None
    comms: CommsValues | None = None


# -- /api/commands: one model per command kind, the same bounds ---------------------------


class _CommandModel(_Strict):
    def to_command(self) -> Command:
        """The :mod:`console.commands` command (which validates once more)."""
        return command_from_dict(self.model_dump())


class AddIntruderCommand(_CommandModel):
    """``add_intruder``: as ``POST /api/intruders``."""

    kind: Literal["add_intruder"]
    x: Number = Field(0.0, ge=-COORD_MAX_M, le=COORD_MAX_M, description="east (m)")
    y: Number = Field(0.0, ge=-COORD_MAX_M, le=COORD_MAX_M, description="north (m)")
    heading: Number = Field(0.0, ge=HEADING_MIN_DEG, le=HEADING_MAX_DEG,
                            description="nautical degrees")
    speed: Number = Field(1.0, ge=0.0, le=SPEED_MAX_MPS, description="m/s")
    name: Name | None = None


class SignalCommand(_CommandModel):
    """``signal``: as ``POST /api/signal``."""

    kind: Literal["signal"]
    name: Name = "migrate"
    agent: VehicleRef | None = None


class SetNODCommand(_CommandModel):
    """``set_nod``: NOD parameters for some vehicles (all when ``agents`` is omitted)."""

    kind: Literal["set_nod"]
    values: NODValues
    agents: list[VehicleRef] | None = Field(None, min_length=1, max_length=AGENTS_MAX)


class SetScenarioCommand(_CommandModel):
    """``set_scenario``: tunable scenario parameters."""

    kind: Literal["set_scenario"]
    values: ScenarioValues


class SetCommsCommand(_CommandModel):
    """``set_comms``: live comms parameters."""

    kind: Literal["set_comms"]
    values: CommsValues

    def to_command(self) -> Command:
        return SetComms(values=self.values.values())


class ShowLayerCommand(_CommandModel):
    """``show_layer``: one of the scenario's render layers (``GET /api/scenario``'s
    ``layers``) on or off."""

    kind: Literal["show_layer"]
    name: Name
    on: StrictBool = True


class ResetDefaultsCommand(_CommandModel):
    """``reset_defaults``: every tunable parameter back to its default."""

    kind: Literal["reset_defaults"]


class CutCommsCommand(_CommandModel):
    """``cut_comms``: cut one vehicle's radio."""

    kind: Literal["cut_comms"]
    agent: VehicleRef = 0


class RestoreCommsCommand(_CommandModel):
    """``restore_comms``: restore one vehicle's radio."""

    kind: Literal["restore_comms"]
    agent: VehicleRef = 0


class HoldCommand(_CommandModel):
    """``hold``: one vehicle (a fleet-wide hold goes through ``POST /api/hold``)."""

    kind: Literal["hold"]
    agent: VehicleRef | None = None
    on: StrictBool = True


class PauseCommand(_CommandModel):
    """``pause``: stop the clock."""

    kind: Literal["pause"]


class ResumeCommand(_CommandModel):
    """``resume``: start the clock again."""

    kind: Literal["resume"]


class StepCommand(_CommandModel):
    """``step``: advance a paused clock by ``ticks`` ticks."""

    kind: Literal["step"]
    ticks: StrictInt = Field(1, ge=1, le=STEP_TICKS_MAX)


class WarpCommand(_CommandModel):
    """``warp``: time warp (× real time)."""

    kind: Literal["warp"]
    factor: Number = Field(1.0, ge=WARP_MIN, le=WARP_MAX)


class ResetCommand(_CommandModel):
    """``reset``: restart with a seed, optionally on another scenario."""

    kind: Literal["reset"]
    seed: Seed = 0
    scenario: Name | None = None


AnyCommand = Annotated[
    AddIntruderCommand | SignalCommand | SetNODCommand | SetScenarioCommand
    | SetCommsCommand | ShowLayerCommand | ResetDefaultsCommand | CutCommsCommand
    | RestoreCommsCommand | HoldCommand | PauseCommand | ResumeCommand | StepCommand
    | WarpCommand | ResetCommand,
    Field(discriminator="kind"),
]
"""Any command of :mod:`console.commands`, by its ``kind``."""


# -- responses ----------------------------------------------------------------------------


class CommandResult(BaseModel):
    """A command was applied at this sim time (200), or is still being carried out (202:
    a long step under way; pause to stop it)."""

    ok: bool = True
    kind: str | list[str]
    t: float = Field(description="sim time (s) when applied (202: now)")
    tick: int
    done: bool = Field(True, description="false while a step is still under way (202)")
    detail: str | None = None


class FieldError(BaseModel):
    """One refused field of a request."""

    loc: list[str] = Field(description="where: body, then the path to the field")
    msg: str
    type: str


class ErrorBody(BaseModel):
    """Every 4xx/5xx answer: a one-line reason, and per-field errors for a 422."""

    detail: str
    errors: list[FieldError] | None = None


ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    code: {"model": ErrorBody, "description": text} for code, text in (
        (400, "the body is not JSON"),
        (401, "missing or wrong token"),
        (403, "the request's Origin or Host is not this console's"),
        (413, "the request body is too large"),
        (415, "a state-changing request must send application/json"),
        (422, "invalid input: nothing was changed"),
        (429, "too many of this command (e.g. resets) in the last minute: not applied"),
        (503, "the clock thread is busy: the command was NOT applied (it was cancelled)"),
    )
}
"""The error answers every endpoint may give, all with an :class:`ErrorBody`."""
RESPONSES: dict[int | str, dict[str, Any]] = {
    202: {"model": CommandResult,
          "description": "accepted and still being carried out (a long step)"},
    **ERROR_RESPONSES,
}


class Health(BaseModel):
    """Liveness and a one-line state summary."""

    status: Literal["ok", "stalled", "error"] = Field(
        description="stalled: the clock thread has not come round, or (running) has not "
                    "ticked, for a few seconds")
    version: str
    scenario: str
    t: float
    tick: int
    paused: bool
    warp: float
    vehicles: int
    error: str | None = None
    stalled_s: float | None = Field(None, description="how long the clock has stalled (s)")
    recording_error: str | None = Field(
        None, description="the last recording failure of this server (any run), if any")


StateSnapshot = PublishedSnapshot
"""``GET /api/state``: the :class:`console.messages.PublishedSnapshot` the UI is sent."""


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


def _safe(text: str, limit: int = 300) -> str:
    """``text`` as valid UTF-8, cut to ``limit`` characters (it may quote the input)."""
    if text_problem(text, limit) is not None:
        text = text.encode("utf-8", "backslashreplace").decode("utf-8")
        text = "".join(ch if ch.isprintable() else ascii(ch)[1:-1] for ch in text)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _is_index(ref: str) -> bool:
    """True for a vehicle index in a path: 1–6 ASCII digits (``"٣"`` is not one)."""
    return ref.isascii() and ref.isdigit() and len(ref) <= 6


def create_app(runner: Runner, token: str | None = None, *,
               policy: OriginPolicy | None = None, max_body: int = MAX_BODY_BYTES,
               command_timeout_s: float | None = None) -> FastAPI:
    """The FastAPI application over ``runner``.

    Args:
        runner: the clock owner every endpoint submits to.
        token: when set, every request must present it (see
            :mod:`console.server.security`); None on loopback by default.
        policy: accepted Host and Origin headers (:class:`RequestGuard`); by default any
            Host, and a browser Origin only when it is the page's own (``http://`` +
            Host). The console server passes its own addresses.
        max_body: largest request body (bytes).
        command_timeout_s: how long a request waits for its command (s; default
            COMMAND_TIMEOUT_S); a command not applied by then is cancelled and the answer
            is 503; one being applied (a long step) is answered 202.
    """
    timeout_s = COMMAND_TIMEOUT_S if command_timeout_s is None else float(command_timeout_s)
    # FastAPIOffline: /docs (Swagger UI) and /redoc load their scripts from this server
    # (/static/docs), not from a CDN, so they work on a field laptop with no internet.
    app = FastAPIOffline(
        title="cbpa-console API",
        version=__version__,
        description="Commands and state of a live CBPA fleet: the same commands the "
                    "operator console sends, applied at the next tick boundary.",
        responses=RESPONSES,
        static_url=DOCS_ASSETS_URL,
        favicon_url=ICON_URL,
    )
    app.mount(STATIC_URL, StaticFiles(directory=STATIC_DIR), name="static")

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's default echoes the input, which cannot be JSON when it is NaN, inf or
        # a lone surrogate; a short message naming each field is clearer anyway.
        errors = [{"loc": [_safe(str(x), 80) for x in e.get("loc", ())],
                   "msg": _safe(str(e.get("msg", ""))), "type": _safe(str(e.get("type", "")))}
                  for e in exc.errors()[:20]]
        text = "; ".join(f"{'.'.join(e['loc'][1:]) or 'body'}: {e['msg']}" for e in errors)
        return JSONResponse({"detail": text or "invalid request", "errors": errors},
                            status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        headers = dict(exc.headers or {})
        if exc.status_code == 405:  # name every method of the path, not the first route's
            path = request.url.path
            methods = sorted({m for r in app.routes if isinstance(r, APIRoute)
                              and r.path_regex.match(path) for m in r.methods or ()})
            headers["Allow"] = ", ".join(methods)
        return JSONResponse({"detail": _safe(str(exc.detail))}, status_code=exc.status_code,
                            headers=headers)

    if token is not None:
        @app.middleware("http")
        async def require_token(request: Request, call_next: Any) -> Response:
            given = presented_token(request.headers, request.query_params, request.cookies)
            if not token_matches(token, given):
                return JSONResponse({"detail": "missing or wrong token"}, status_code=401,
                                    headers={"WWW-Authenticate": "Bearer"})
            response = await call_next(request)
            if request.query_params.get(TOKEN_QUERY):
                # Lets the /docs page fetch /openapi.json after one ?token= visit.
                response.set_cookie(TOKEN_COOKIE, token, httponly=True, samesite="strict")
            return response

    # Added last, so it is the outermost layer: nothing runs before it.
    app.add_middleware(RequestGuard, policy=policy or OriginPolicy(), max_body=max_body)

    def refused(exc: CommandError) -> HTTPException:
        if isinstance(exc, BusyError):
            return HTTPException(status_code=503, detail=str(exc))
        if isinstance(exc, RateLimitError):
            return HTTPException(status_code=429, detail=str(exc), headers={
                "Retry-After": str(max(1, math.ceil(exc.retry_after_s)))})
        return HTTPException(status_code=422, detail=str(exc))

    def run(*commands: Command) -> Any:
        fut = runner.submit_all(list(commands))
        try:
            res = fut.result(timeout=timeout_s)
        except CommandError as exc:
            raise refused(exc) from None
        except concurrent.futures.TimeoutError:
            if fut.cancel():  # never started: it never will be, so 503 means not done
                raise HTTPException(
                    status_code=503, detail="the clock thread is busy: the command was not "
                    "applied and has been cancelled; try again") from None
            try:  # started: a step under way is answered now, anything else shortly
                res = fut.result(timeout=0.0 if runner.step_progress() else timeout_s)
            except CommandError as exc:
                raise refused(exc) from None
            except concurrent.futures.TimeoutError:
                snap = runner.latest_snapshot()
                left = runner.step_progress()
                detail = (f"stepping: {left[0]} of {left[1]} ticks still to go; pause to "
                          "stop" if left else "still being applied")
                body = CommandResult(kind=[c.kind for c in commands] if len(commands) > 1
                                     else commands[0].kind, t=snap["t"], tick=snap["tick"],
                                     done=False, detail=detail)
                return JSONResponse(body.model_dump(), status_code=202)
        return CommandResult(kind=res["kind"], t=res["t"], tick=res["tick"])

    def query(fn: Callable[[Simulation], Any]) -> Any:
        """``fn(sim)`` on the clock thread, between ticks (503 if it is too busy)."""
        fut = runner.call(fn)
        try:
            return fut.result(timeout=timeout_s)
        except concurrent.futures.TimeoutError:
            fut.cancel()
            raise HTTPException(status_code=503,
                                detail="the clock thread is busy; try again") from None

    def vehicle(ref: str | int) -> str | int:
        """A path segment as a name, or as an index when it is ASCII digits and not a name."""
        if isinstance(ref, str):
            problem = text_problem(ref, NAME_MAX)
            if problem is not None:
                raise HTTPException(status_code=422, detail=f"vehicle: {problem}")
            if ref not in runner.scenario_info().vehicles and _is_index(ref):
                return int(ref)
        return ref

    def make(cls: type[Command], **kw: Any) -> Command:
        try:
            return cls(**kw)
        except CommandError as exc:
            raise HTTPException(status_code=422, detail=str(exc)) from None

    # -- reads ---------------------------------------------------------------------------

    @app.get("/api/health", response_model=Health, tags=["state"])
    def health() -> Health:
        """Is the server alive, and is the clock coming round (``stalled`` if not)."""
        s = runner.latest_snapshot()
        clock = runner.clock_health()
        status: Literal["ok", "stalled", "error"] = (
            "error" if s.get("error") else clock["status"])
        return Health(status=status, version=__version__,
                      scenario=s["scenario"], t=s["t"], tick=s["tick"],
                      paused=s["clock"]["paused"], warp=s["clock"]["warp"],
                      vehicles=len(s["fleet"]), error=s.get("error") or clock["detail"],
                      stalled_s=clock["stalled_s"], recording_error=s.get("recording_error"))

    vehicle_links = {  # for clients (and stateful tests): a vehicle named in the state
        op: {"operationId": op, "parameters": {"ref": "$response.body#/fleet/1/name"},
             "description": "a vehicle of the fleet, by the name the state gives it"}
        for op in ("vehicle_state", "cut_comms", "restore_comms")}

    @app.get("/api/state", response_model=StateSnapshot, tags=["state"],
             operation_id="state", responses={200: {"links": vehicle_links}})
    def state() -> dict[str, Any]:
        """The latest state snapshot: fleet, opinions, graph, census, world, metrics."""
        return runner.latest_snapshot()

    @app.get("/api/scenario", response_model=ScenarioInfo, tags=["state"])
    def scenario() -> ScenarioInfo:
        """The current scenario: options, colours, actions, signals, parameter fields."""
        return runner.scenario_info()

    @app.get("/api/events", tags=["state"])
    def events() -> list[dict[str, Any]]:
        """The operator event log of this run (every command with its sim time)."""
        events: list[dict[str, Any]] = query(lambda sim: list(sim.events))
        return events

    @app.get("/api/vehicles/{ref}", tags=["state"], operation_id="vehicle_state")
    def vehicle_state(ref: str) -> dict[str, Any]:
        """One vehicle from the latest snapshot, with its neighbours."""
        snap = runner.latest_snapshot()
        v = vehicle(ref)
        for entry in snap["fleet"]:
            if entry["name"] == v or entry["index"] == v:
                i = entry["index"]
                nbrs = [b if a == i else a for a, b in snap["edges"] if i in (a, b)]
                return {**entry, "neighbors": [snap["fleet"][k]["name"] for k in nbrs]}
        raise HTTPException(status_code=422, detail=f"unknown vehicle {show(ref)}; vehicles: "
                            f"{', '.join(runner.scenario_info().vehicles)}")

    @app.get("/api/parameters", tags=["parameters"])
    def get_parameters() -> dict[str, Any]:
        """Live tunable parameters: NOD (fleet-wide and per vehicle), scenario, comms."""
        return runner.parameters()

    # -- writes --------------------------------------------------------------------------

    @app.put("/api/parameters", response_model=CommandResult, tags=["parameters"])
    def put_parameters(update: ParametersUpdate) -> CommandResult:
        """Change parameters at the next tick, all together or (on any error) none."""
        cmds: list[Command] = []
        try:
            if update.nod:
                agents = (None if update.agents is None
                          else tuple(vehicle(a) for a in update.agents))
                cmds.append(SetNOD(values=dict(update.nod), agents=agents))
            elif update.agents is not None:
                raise CommandError("agents: only applies together with nod values")
            if update.scenario:
                cmds.append(SetScenario(values=dict(update.scenario)))
            comms = update.comms.values() if update.comms is not None else {}
            if comms:
                cmds.append(SetComms(values=comms))
        except CommandError as exc:
            raise HTTPException(status_code=422, detail=str(exc)) from None
        if not cmds:
            raise HTTPException(status_code=422,
                                detail="nothing to change: give nod, scenario or comms values")
        return run(*cmds)

    @app.post("/api/parameters/reset", response_model=CommandResult, tags=["parameters"])
    def reset_parameters() -> CommandResult:
        """Put every tunable parameter back to its default."""
        return run(ResetDefaults())

    @app.post("/api/intruders", response_model=CommandResult, tags=["actions"])
    def add_intruder(req: IntruderRequest) -> CommandResult:
        """Drop an intruder (scenarios with the ``add_intruder`` action)."""
        return run(make(AddIntruder, x=req.x, y=req.y, heading=req.heading,
                        speed=req.speed, name=req.name))

    @app.post("/api/signal", response_model=CommandResult, tags=["actions"])
    def signal(req: SignalRequest) -> CommandResult:
        """Send a scenario signal (e.g. the migration signal)."""
        agent = None if req.agent is None else vehicle(req.agent)
        if agent is not None:  # by index, as the recording has it
            names = runner.scenario_info().vehicles
            if isinstance(agent, str) and agent in names:
                agent = names.index(agent)
            elif not (isinstance(agent, int) and 0 <= agent < len(names)):
                raise HTTPException(status_code=422, detail=f"unknown vehicle {agent!r}; "
                                    f"vehicles: {', '.join(names)}")
        return run(make(Signal, name=req.name, agent=agent))

    @app.post("/api/clock/pause", response_model=CommandResult, tags=["clock"])
    def pause() -> CommandResult:
        """Stop the clock."""
        return run(Pause())

    @app.post("/api/clock/resume", response_model=CommandResult, tags=["clock"])
    def resume() -> CommandResult:
        """Start the clock again."""
        return run(Resume())

    @app.post("/api/clock/step", response_model=CommandResult, tags=["clock"])
    def step(req: Annotated[StepRequest | None, Body()] = None) -> CommandResult:
        """Pause and advance by ``ticks`` ticks."""
        return run(make(Step, ticks=(req or StepRequest()).ticks))

    @app.post("/api/clock/warp", response_model=CommandResult, tags=["clock"])
    def warp(req: WarpRequest) -> CommandResult:
        """Set the time warp (``WarpRequest``: WARP_MIN to WARP_MAX × real time)."""
        return run(make(Warp, factor=req.factor))

    @app.post("/api/clock/reset", response_model=CommandResult, tags=["clock"])
    def reset(req: Annotated[ResetRequest | None, Body()] = None) -> CommandResult:
        """Restart with a seed, optionally switching scenario."""
        req = req or ResetRequest()
        return run(make(Reset, seed=req.seed, scenario=req.scenario))

    @app.post("/api/vehicles/{ref}/comms/cut", response_model=CommandResult,
              tags=["actions"], operation_id="cut_comms")
    def cut_comms(ref: str) -> CommandResult:
        """Cut one vehicle's radio: it neither sends nor receives."""
        return run(make(CutComms, agent=vehicle(ref)))

    @app.post("/api/vehicles/{ref}/comms/restore", response_model=CommandResult,
              tags=["actions"], operation_id="restore_comms")
    def restore_comms(ref: str) -> CommandResult:
        """Restore one vehicle's radio."""
        return run(make(RestoreComms, agent=vehicle(ref)))

    @app.post("/api/hold", response_model=CommandResult, tags=["actions"])
    def hold(req: HoldRequest) -> CommandResult:
        """HOLD (stop in place) or release one vehicle, or the whole fleet with confirm."""
        if req.agent is None and not req.confirm:
            raise HTTPException(status_code=422,
                                detail="confirm: a fleet-wide hold needs \"confirm\": true")
        agent = None if req.agent is None else vehicle(req.agent)
        return run(make(Hold, agent=agent, on=req.on))

    @app.post("/api/commands", response_model=CommandResult, tags=["actions"])
    def command(body: Annotated[AnyCommand, Body(examples=[{"kind": "pause"}])]
                ) -> CommandResult:
        """Any command of :mod:`console.commands` as ``{"kind": ..., fields...}``, with
        the same bounds as the typed endpoints."""
        try:
            cmd = body.to_command()
        except CommandError as exc:
            raise HTTPException(status_code=422, detail=str(exc)) from None
        if isinstance(cmd, Hold) and cmd.agent is None:
            raise HTTPException(status_code=422,
                                detail="a fleet-wide hold goes through POST /api/hold "
                                       "with \"confirm\": true")
        return run(cmd)

    return app
