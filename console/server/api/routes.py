"""The FastAPI application: its error answers, the token, the guard, and the endpoints
(reads from published snapshots, writes as commands through the runner's queue)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import Body, FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.routing import APIRoute
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from starlette.exceptions import HTTPException as StarletteHTTPException

from console import __version__
from console.commands import (
    AddIntruder,
    Command,
    CommandError,
    CutComms,
    Hold,
    Pause,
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
    show,
    text_problem,
)
from console.messages import ScenarioInfo
from console.server.api.alert_routes import add_alert_routes
from console.server.api.gateway import Gateway
from console.server.api.guard import MAX_BODY_BYTES, RequestGuard
from console.server.api.models import (
    RESPONSES,
    AnyCommand,
    CommandResult,
    Health,
    HoldRequest,
    IntruderRequest,
    ParametersUpdate,
    ResetRequest,
    SignalRequest,
    StateSnapshot,
    StepRequest,
    WarpRequest,
)
from console.server.api.rounding import RoundedJSONResponse
from console.server.runner import Runner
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


def _safe(text: str, limit: int = 300) -> str:
    """``text`` as valid UTF-8, cut to ``limit`` characters (it may quote the input)."""
    if text_problem(text, limit) is not None:
        text = text.encode("utf-8", "backslashreplace").decode("utf-8")
        text = "".join(ch if ch.isprintable() else ascii(ch)[1:-1] for ch in text)
    return text if len(text) <= limit else text[: limit - 1] + "…"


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
        default_response_class=RoundedJSONResponse,
    )
    app.mount(STATIC_URL, StaticFiles(directory=STATIC_DIR), name="static")

    _error_handlers(app)
    if token is not None:
        _require_token(app, token)
    # Added last, so it is the outermost layer: nothing runs before it.
    app.add_middleware(RequestGuard, policy=policy or OriginPolicy(), max_body=max_body)
    gw = Gateway(runner, timeout_s)
    _read_routes(app, runner, gw)
    add_alert_routes(app, runner.alerts)
    _write_routes(app, runner, gw)
    return app


def _error_handlers(app: FastAPI) -> None:
    """Every error answer as an ErrorBody, quoting no input that JSON cannot hold."""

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


def _require_token(app: FastAPI, token: str) -> None:
    """401 for a request without ``token``; a ``?token=`` visit sets the cookie."""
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


def _read_routes(app: FastAPI, runner: Runner, gw: Gateway) -> None:
    """GET: health, state, scenario, events, one vehicle, parameters."""

    @app.get("/api", tags=["state"])
    def index() -> dict[str, Any]:
        """What this API offers: its documentation pages and every endpoint (the link
        ``cbpa serve`` prints)."""
        paths = sorted(p for p in app.openapi()["paths"] if p.startswith("/api/"))
        return {"name": app.title, "version": __version__, "docs": "/docs",
                "redoc": "/redoc", "openapi": "/openapi.json", "endpoints": paths}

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
        events: list[dict[str, Any]] = gw.query(lambda sim: list(sim.events))
        return events

    @app.get("/api/vehicles/{ref}", tags=["state"], operation_id="vehicle_state")
    def vehicle_state(ref: str) -> dict[str, Any]:
        """One vehicle from the latest snapshot, with its neighbours."""
        snap = runner.latest_snapshot()
        v = gw.vehicle(ref)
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



def _write_routes(app: FastAPI, runner: Runner, gw: Gateway) -> None:
    """PUT/POST: parameters, actions, the clock, vehicles' radios and holds, any command."""

    @app.put("/api/parameters", response_model=CommandResult, tags=["parameters"])
    def put_parameters(update: ParametersUpdate) -> CommandResult:
        """Change parameters at the next tick, all together or (on any error) none."""
        cmds: list[Command] = []
        try:
            if update.nod:
                agents = (None if update.agents is None
                          else tuple(gw.vehicle(a) for a in update.agents))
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
        return gw.run(*cmds)

    @app.post("/api/parameters/reset", response_model=CommandResult, tags=["parameters"])
    def reset_parameters() -> CommandResult:
        """Put every tunable parameter back to its default."""
        return gw.run(ResetDefaults())

    @app.post("/api/intruders", response_model=CommandResult, tags=["actions"])
    def add_intruder(req: IntruderRequest) -> CommandResult:
        """Drop an intruder (scenarios with the ``add_intruder`` action)."""
        return gw.run(gw.make(AddIntruder, x=req.x, y=req.y, heading=req.heading,
                        speed=req.speed, name=req.name))

    @app.post("/api/signal", response_model=CommandResult, tags=["actions"])
    def signal(req: SignalRequest) -> CommandResult:
        """Send a scenario signal (e.g. the migration signal)."""
        agent = None if req.agent is None else gw.vehicle(req.agent)
        if agent is not None:  # by index, as the recording has it
            names = runner.scenario_info().vehicles
            if isinstance(agent, str) and agent in names:
                agent = names.index(agent)
            elif not (isinstance(agent, int) and 0 <= agent < len(names)):
                raise HTTPException(status_code=422, detail=f"unknown vehicle {agent!r}; "
                                    f"vehicles: {', '.join(names)}")
        return gw.run(gw.make(Signal, name=req.name, agent=agent))

    @app.post("/api/clock/pause", response_model=CommandResult, tags=["clock"])
    def pause() -> CommandResult:
        """Stop the clock."""
        return gw.run(Pause())

    @app.post("/api/clock/resume", response_model=CommandResult, tags=["clock"])
    def resume() -> CommandResult:
        """Start the clock again."""
        return gw.run(Resume())

    @app.post("/api/clock/step", response_model=CommandResult, tags=["clock"])
    def step(req: Annotated[StepRequest | None, Body()] = None) -> CommandResult:
        """Pause and advance by ``ticks`` ticks."""
        return gw.run(gw.make(Step, ticks=(req or StepRequest()).ticks))

    @app.post("/api/clock/warp", response_model=CommandResult, tags=["clock"])
    def warp(req: WarpRequest) -> CommandResult:
        """Set the time warp (``WarpRequest``: WARP_MIN to WARP_MAX × real time)."""
        return gw.run(gw.make(Warp, factor=req.factor))

    @app.post("/api/clock/reset", response_model=CommandResult, tags=["clock"])
    def reset(req: Annotated[ResetRequest | None, Body()] = None) -> CommandResult:
        """Restart with a seed, optionally switching scenario."""
        req = req or ResetRequest()
        return gw.run(gw.make(Reset, seed=req.seed, scenario=req.scenario))

    @app.post("/api/vehicles/{ref}/comms/cut", response_model=CommandResult,
              tags=["actions"], operation_id="cut_comms")
    def cut_comms(ref: str) -> CommandResult:
        """Cut one vehicle's radio: it neither sends nor receives."""
        return gw.run(gw.make(CutComms, agent=gw.vehicle(ref)))

    @app.post("/api/vehicles/{ref}/comms/restore", response_model=CommandResult,
              tags=["actions"], operation_id="restore_comms")
    def restore_comms(ref: str) -> CommandResult:
        """Restore one vehicle's radio."""
        return gw.run(gw.make(RestoreComms, agent=gw.vehicle(ref)))

    @app.post("/api/hold", response_model=CommandResult, tags=["actions"])
    def hold(req: HoldRequest) -> CommandResult:
        """HOLD (stop in place) or release one vehicle, or the whole fleet with confirm."""
        if req.agent is None and not req.confirm:
            raise HTTPException(status_code=422,
                                detail="confirm: a fleet-wide hold needs \"confirm\": true")
        agent = None if req.agent is None else gw.vehicle(req.agent)
        return gw.run(gw.make(Hold, agent=agent, on=req.on))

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
        return gw.run(cmd)
