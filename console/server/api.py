"""The REST API: the console's commands and state for scripts and other tools (FastAPI).

Every endpoint turns its (pydantic-validated) request into commands from
:mod:`console.commands` and hands them to :meth:`Runner.submit`, exactly as the viser
UI does; reads come from :meth:`Runner.latest_snapshot`. Invalid input — unknown
vehicle, NaN or inf, out-of-range values, wrong types, unknown keys — gets a 422 with a
message naming the parameter, and changes nothing. OpenAPI docs are at ``/docs``.

No endpoint reads or writes files.
"""

from __future__ import annotations

import concurrent.futures
import math
from typing import Annotated, Any, Literal

from fastapi import Body, FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictFloat, StrictInt, StrictStr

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
    command_from_dict,
)
from console.server.runner import Runner
from console.server.security import TOKEN_COOKIE, TOKEN_QUERY, presented_token, token_matches

COMMAND_TIMEOUT_S = 15.0
"""How long a request waits for the clock thread to apply its command."""

VehicleRef = StrictStr | StrictInt
"""A vehicle by name (``"abe"``) or by index (``0``)."""

Number = StrictFloat | StrictInt


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


# -- requests -----------------------------------------------------------------------------


class IntruderRequest(_Strict):
    """Drop an intruder at (x, y) m in the local frame (x east, y north)."""

    x: float = Field(description="east (m)", ge=-1e6, le=1e6)
    y: float = Field(description="north (m)", ge=-1e6, le=1e6)
    heading: float = Field(0.0, description="nautical degrees (0 = north, clockwise)",
                           ge=-360.0, le=720.0)
    speed: float = Field(1.0, description="m/s", ge=0.0, le=10.0)
    name: StrictStr | None = Field(None, max_length=40, description="optional label")


class SignalRequest(_Strict):
    """A scenario signal such as ``migrate``."""

    name: StrictStr = Field("migrate", max_length=40)
    agent: VehicleRef | None = Field(None, description="the vehicle that receives it")


class StepRequest(_Strict):
    """Advance a paused clock."""

    ticks: StrictInt = Field(1, ge=1, le=10_000)


class WarpRequest(_Strict):
    """Time warp, × real time."""

    factor: float = Field(ge=1.0, le=50.0)


class ResetRequest(_Strict):
    """Restart the run with a seed, optionally on another scenario."""

    seed: StrictInt = Field(0, ge=0, le=2**63 - 1)
    scenario: StrictStr | None = Field(None, max_length=40)


class HoldRequest(_Strict):
    """HOLD one vehicle or (agent omitted) the whole fleet, which needs ``confirm``."""

    agent: VehicleRef | None = None
    on: StrictBool = True
    confirm: StrictBool = Field(False, description="required for a fleet-wide hold")


class ParametersUpdate(_Strict):
    """Live parameter changes, applied together at the next tick (all or none).

    ``nod`` keys: d, u, alpha, beta, gamma, delta, tau_u, u_min, u_max, u_th, n_hill,
    threshold (numbers) and dynamic_attention (bool); ``agents`` limits them to some
    vehicles. ``scenario`` keys: the scenario's tunable Config fields. ``comms`` keys:
    comm_range, critical_range, drop_probability, staleness_s.
    """

    nod: dict[StrictStr, StrictBool | Number] | None = None
    agents: list[VehicleRef] | None = Field(None, min_length=1)
    scenario: dict[StrictStr, Any] | None = None
    comms: dict[StrictStr, Number] | None = None


# -- responses ----------------------------------------------------------------------------


class CommandResult(BaseModel):
    """A command was applied at this sim time."""

    ok: bool = True
    kind: str | list[str]
    t: float = Field(description="sim time (s) when applied")
    tick: int


class Health(BaseModel):
    """Liveness and a one-line state summary."""

    status: Literal["ok", "error"]
    version: str
    scenario: str
    t: float
    tick: int
    paused: bool
    warp: float
    vehicles: int
    error: str | None = None


class VehicleState(BaseModel):
    """One vehicle as the snapshot reports it."""

    model_config = ConfigDict(extra="allow")
    name: str
    index: int
    x: float
    y: float
    heading: float
    speed: float
    battery: float
    option: str
    undecided: bool
    z: list[float]
    u: float
    b: list[float]
    link_up: bool
    radio_cut: bool
    held: bool
    degree: int


class StateSnapshot(BaseModel):
    """Fleet, opinions, comm graph, census, world, metrics and clock."""

    model_config = ConfigDict(extra="allow")
    scenario: str
    seed: int
    t: float
    tick: int
    options: list[str]
    fleet: list[VehicleState]
    edges: list[list[int]]
    census: dict[str, int]
    connected: bool
    clock: dict[str, Any]
    metrics: dict[str, Any]
    events: list[dict[str, Any]]


def _check_finite(name: str, v: Any) -> None:
    """Refuse NaN/inf anywhere inside a free-form JSON value."""
    if isinstance(v, float) and not math.isfinite(v):
        raise CommandError(f"{name}: must be finite, got {v!r}")
    if isinstance(v, dict):
        for k, x in v.items():
            _check_finite(f"{name}.{k}", x)
    elif isinstance(v, list):
        for i, x in enumerate(v):
            _check_finite(f"{name}[{i}]", x)


def create_app(runner: Runner, token: str | None = None) -> FastAPI:
    """The FastAPI application over ``runner``.

    Args:
        runner: the clock owner every endpoint submits to.
        token: when set, every request must present it (see
            :mod:`console.server.security`); None on loopback by default.
    """
    app = FastAPI(
        title="cbpa-console API",
        version=__version__,
        description="Commands and state of a live CBPA fleet: the same commands the "
                    "operator console sends, applied at the next tick boundary.",
    )

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's default echoes the input, which cannot be JSON when it is NaN or inf;
        # a short message naming each field is clearer anyway.
        errors = [{"loc": [str(x) for x in e.get("loc", ())], "msg": e.get("msg", ""),
                   "type": e.get("type", "")} for e in exc.errors()]
        text = "; ".join(f"{'.'.join(e['loc'][1:]) or 'body'}: {e['msg']}" for e in errors)
        return JSONResponse({"detail": text, "errors": errors}, status_code=422)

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

    def run(*commands: Command) -> CommandResult:
        try:
            fut = runner.submit_all(list(commands))
            res = fut.result(timeout=COMMAND_TIMEOUT_S)
        except CommandError as exc:
            raise HTTPException(status_code=422, detail=str(exc)) from None
        except concurrent.futures.TimeoutError:
            raise HTTPException(status_code=503, detail="the clock thread is busy") from None
        return CommandResult(kind=res["kind"], t=res["t"], tick=res["tick"])

    def vehicle(ref: str | int) -> str | int:
        """A path segment as a name, or as an index when it is a number and not a name."""
        if isinstance(ref, str) and ref not in runner.sim.names and ref.isdigit():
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
        """Is the server alive, and where is the clock."""
        s = runner.latest_snapshot()
        return Health(status="error" if s.get("error") else "ok", version=__version__,
                      scenario=s["scenario"], t=s["t"], tick=s["tick"],
                      paused=s["clock"]["paused"], warp=s["clock"]["warp"],
                      vehicles=len(s["fleet"]), error=s.get("error"))

    @app.get("/api/state", response_model=StateSnapshot, tags=["state"])
    def state() -> dict[str, Any]:
        """The latest state snapshot: fleet, opinions, graph, census, world, metrics."""
        return runner.latest_snapshot()

    @app.get("/api/scenario", tags=["state"])
    def scenario() -> dict[str, Any]:
        """The current scenario: options, colours, actions, signals, parameter fields."""
        return runner.scenario_info()

    @app.get("/api/events", tags=["state"])
    def events() -> list[dict[str, Any]]:
        """The operator event log of this run (every command with its sim time)."""
        return list(runner.sim.events)

    @app.get("/api/vehicles/{ref}", tags=["state"])
    def vehicle_state(ref: str) -> dict[str, Any]:
        """One vehicle from the latest snapshot, with its neighbours."""
        snap = runner.latest_snapshot()
        v = vehicle(ref)
        for entry in snap["fleet"]:
            if entry["name"] == v or entry["index"] == v:
                i = entry["index"]
                nbrs = [b if a == i else a for a, b in snap["edges"] if i in (a, b)]
                return {**entry, "neighbors": [snap["fleet"][k]["name"] for k in nbrs]}
        raise HTTPException(status_code=422, detail=f"unknown vehicle {ref!r}; vehicles: "
                            f"{', '.join(runner.sim.names)}")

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
                _check_finite("scenario", update.scenario)
                cmds.append(SetScenario(values=dict(update.scenario)))
            if update.comms:
                cmds.append(SetComms(values=dict(update.comms)))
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
        return run(make(AddIntruder, x=req.x, y=req.y, heading=req.heading % 360.0,
                        speed=req.speed, name=req.name))

    @app.post("/api/signal", response_model=CommandResult, tags=["actions"])
    def signal(req: SignalRequest) -> CommandResult:
        """Send a scenario signal (e.g. the migration signal)."""
        agent = None if req.agent is None else vehicle(req.agent)
        if agent is not None:
            try:
                agent = runner.sim.index_of(agent)
            except CommandError as exc:
                raise HTTPException(status_code=422, detail=str(exc)) from None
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
        """Set the time warp (1 to 50 × real time)."""
        return run(make(Warp, factor=req.factor))

    @app.post("/api/clock/reset", response_model=CommandResult, tags=["clock"])
    def reset(req: Annotated[ResetRequest | None, Body()] = None) -> CommandResult:
        """Restart with a seed, optionally switching scenario."""
        req = req or ResetRequest()
        return run(make(Reset, seed=req.seed, scenario=req.scenario))

    @app.post("/api/vehicles/{ref}/comms/cut", response_model=CommandResult,
              tags=["actions"])
    def cut_comms(ref: str) -> CommandResult:
        """Cut one vehicle's radio: it neither sends nor receives."""
        return run(CutComms(agent=vehicle(ref)))  # type: ignore[arg-type]

    @app.post("/api/vehicles/{ref}/comms/restore", response_model=CommandResult,
              tags=["actions"])
    def restore_comms(ref: str) -> CommandResult:
        """Restore one vehicle's radio."""
        return run(RestoreComms(agent=vehicle(ref)))  # type: ignore[arg-type]

    @app.post("/api/hold", response_model=CommandResult, tags=["actions"])
    def hold(req: HoldRequest) -> CommandResult:
        """HOLD (stop in place) or release one vehicle, or the whole fleet with confirm."""
        if req.agent is None and not req.confirm:
            raise HTTPException(status_code=422,
                                detail="confirm: a fleet-wide hold needs \"confirm\": true")
        agent = None if req.agent is None else vehicle(req.agent)
        return run(Hold(agent=agent, on=req.on))  # type: ignore[arg-type]

    @app.post("/api/commands", response_model=CommandResult, tags=["actions"])
    def command(body: Annotated[dict[str, Any], Body(examples=[{"kind": "pause"}])]
                ) -> CommandResult:
        """Any command of :mod:`console.commands` as ``{"kind": ..., fields...}``."""
        try:
            _check_finite("command", body)
            cmd = command_from_dict(body)
        except CommandError as exc:
            raise HTTPException(status_code=422, detail=str(exc)) from None
        if isinstance(cmd, Hold) and cmd.agent is None:
            raise HTTPException(status_code=422,
                                detail="a fleet-wide hold goes through POST /api/hold "
                                       "with \"confirm\": true")
        return run(cmd)

    return app
