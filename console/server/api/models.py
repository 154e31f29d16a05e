"""The REST API's request and response models (pydantic), with the bounds of
:mod:`console.commands`; the state and scenario answers are the wire messages of
:mod:`console.messages`."""

from __future__ import annotations

from typing import Annotated, Any, Literal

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

from console.commands import (
    AGENTS_MAX,
    COMMS_LIMITS,
    COORD_MAX_M,
    HEADING_MAX_DEG,
    HEADING_MIN_DEG,
    INTRUDER_HEADING_DEG,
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
    Command,
    CommandError,
    SetComms,
    check_value,
    command_from_dict,
    text_problem,
)
from console.messages import PublishedSnapshot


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
    heading: Number = Field(INTRUDER_HEADING_DEG,
                            description="nautical degrees (0 = north, clockwise)",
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
    heading: Number = Field(INTRUDER_HEADING_DEG, ge=HEADING_MIN_DEG, le=HEADING_MAX_DEG,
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
