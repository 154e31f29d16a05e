"""The console's wire messages: one typed declaration of everything a client is sent.

As viser's ``_messages.py`` does, each message is a dataclass (or, for the scenario's
render data, a ``TypedDict``) with its units in the field docstrings. The simulation
(:meth:`console.runtime.Simulation.snapshot_message`) and a replay
(:meth:`console.server.recording.log.RunLog.snapshot_message`) build the same
:class:`Snapshot`; the server's run loop wraps it in a :class:`PublishedSnapshot`. The
JSON a client receives is :func:`to_wire` of a message; the REST API's response models
(``GET /api/state``, ``GET /api/scenario``) and the MCAP channel schemas are derived from
these declarations (``pydantic.TypeAdapter(...).json_schema()``), so a field added here
appears everywhere, and a producer that forgets one fails at once.

This module has no I/O and imports nothing of the server.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal, NotRequired, TypeVar, dataclass_transform

import numpy as np
from typing_extensions import TypedDict  # pydantic needs it for TypedDicts before 3.12

from console.scenarios.config import FieldInfo

EVENTS_IN_SNAPSHOT = 40
"""How many of the latest operator events a published snapshot carries (the UI's feed)."""

_DOCSTRINGS = {"use_attribute_docstrings": True}
"""Pydantic reads each field's docstring as its JSON-schema description."""

_T = TypeVar("_T")


@dataclass_transform(frozen_default=True, kw_only_default=True)
def message(cls: type[_T]) -> type[_T]:
    """Declare a wire message: a frozen, keyword-only, slotted dataclass whose field
    docstrings pydantic reads as its JSON-schema descriptions."""
    cls.__pydantic_config__ = _DOCSTRINGS  # type: ignore[attr-defined]  # as pydantic.with_config
    return dataclasses.dataclass(frozen=True, kw_only=True, slots=True)(cls)


# -- render data (what a scenario draws besides the fleet) --------------------------------


class Region(TypedDict):
    """A polygon on the map."""

    name: str
    """Unique within the render data; the map text unless ``label`` is given."""
    points: list[list[float]]
    """Vertices [[x, y], …] in the local frame (m)."""
    color: str
    """CSS hex colour."""
    fill: NotRequired[bool]
    """Filled (True) or outline only (False, the default)."""
    label: NotRequired[str | None]
    """Map text when it is not the name ('' for none)."""


class MapObject(TypedDict):
    """A point object: kinds ``boat``, ``intruder`` and ``hvu`` are drawn as hulls, any
    other kind (``flag``, ``sample``, ``storm``) as a marker."""

    name: str
    """Unique within the render data; the map text unless ``label`` is given."""
    kind: str
    """``boat``, ``intruder``, ``hvu``, ``flag``, ``sample``, ``storm``, …"""
    x: float
    """East (m)."""
    y: float
    """North (m)."""
    heading: float
    """Nautical degrees (0 = north, clockwise)."""
    color: str
    """CSS hex colour."""
    label: NotRequired[str | None]
    """Map text when it is not the name ('' or None for none)."""
    speed: NotRequired[float]
    """m/s (moving objects)."""
    radius: NotRequired[float]
    """m (a flag's grab zone, a storm)."""
    known: NotRequired[bool]
    """Seen by the fleet (intruders, sample points)."""
    interrogated: NotRequired[bool]
    """An intruder the fleet has identified."""
    sampled: NotRequired[bool]
    """A sample point already taken."""
    team: NotRequired[str]
    """``blue`` or ``red`` (capture the flag)."""
    tagged: NotRequired[bool]
    """A tagged boat (capture the flag)."""
    has_flag: NotRequired[bool]
    """A boat carrying the flag (capture the flag)."""
    tag_ready: NotRequired[bool]
    """A boat whose tag cooldown has run out (capture the flag)."""
    home: NotRequired[bool]
    """A flag at its home spot (capture the flag)."""
    carried_by: NotRequired[str | None]
    """The boat carrying a flag (capture the flag)."""


class Line(TypedDict):
    """A polyline on the map."""

    name: str
    """Unique within the render data."""
    points: list[list[float]]
    """Vertices [[x, y], …] in the local frame (m)."""
    color: str
    """CSS hex colour."""


class RenderData(TypedDict, total=False):
    """What :meth:`console.scenarios.base.Scenario.render` returns: every key optional."""

    regions: list[Region]
    """Polygons (zones, halves, blooms)."""
    objects: list[MapObject]
    """Point objects (the HVU, intruders, flags, sample points)."""
    lines: list[Line]
    """Polylines (paths, boundaries, sampler lines)."""
    bounds: list[float]
    """[xmin, ymin, xmax, ymax] of the area of interest (m)."""
    vehicle_notes: dict[str, str]
    """{vehicle name: short text shown after its map label}."""
    hud: dict[str, Any]
    """Heads-up values: scalars, lists, or dicts of scalars."""
    belief: dict[str, Any]
    """A scenario's belief grid, when asked for (seek and sample's ``render_belief``)."""


# -- the state snapshot ---------------------------------------------------------------------


@message
class VehicleRow:
    """One vehicle in a snapshot."""

    name: str
    """Display name (``abe``, ``ben``, …)."""
    index: int
    """Position in the fleet arrays."""
    model: str
    """Dynamics model name (``heron``, ``sr_surveyor``, ``wamv``)."""
    x: float
    """East (m)."""
    y: float
    """North (m)."""
    heading: float
    """Nautical degrees, 0 = north, clockwise."""
    speed: float
    """m/s."""
    battery: float
    """Fraction remaining 0..1."""
    option: str
    """The strongest option's name."""
    option_index: int
    """The strongest option's index."""
    undecided: bool
    """Strongest opinion below the decision threshold (the option is kept)."""
    z: list[float]
    """Opinion per option (sums to 0)."""
    u: float
    """Attention (1/s)."""
    b: list[float]
    """Input per option (1/s)."""
    desired_heading: float
    """The helm's course, nautical degrees."""
    desired_speed: float
    """The helm's speed (m/s)."""
    link_up: bool
    """The vehicle's link (MAVLink heartbeat, or always for a simulated boat)."""
    radio_cut: bool
    """The operator cut its radio."""
    held: bool
    """HOLD: stopped in place by the operator."""
    degree: int
    """Fresh contact reports held."""
    active_behaviors: list[str]
    """The helm behaviors that ran this tick."""
    census: list[float] | None
    """The paper's census of this vehicle (§IV): its weighted count of the opinions it
    heard, Σ_k a_ik z_kj per option over the fresh reports in its own inbox
    (``console.agents.census``; dimensionless, as z). Not the operator's fleet count
    (``Snapshot.census``). None in a recording made before it was recorded."""
    census_count: list[float] | None
    """Of the reports this vehicle holds, how many (weighted by a_ik) hold each option;
    they sum to ``degree``. None in a recording made before it was recorded."""
    source: str = "sim"
    """``sim`` (simulated in the console) or ``mavlink`` (a real or SITL boat)."""
    autopilot_mode: str | None = None
    """The autopilot's mode in its last HEARTBEAT (``GUIDED``, ``HOLD``, ``RTL``, …);
    None for a simulated boat or one never heard."""
    override: bool = False
    """Someone else took the boat (an autopilot failsafe, an RC switch, another ground
    station): the console has stopped driving it."""
    last_heard: float | None = None
    """Wall seconds since the boat's last HEARTBEAT; None for a simulated boat (always
    heard) or one never heard."""


@message
class Snapshot:
    """The state of a run at one tick, as the simulation or a replay reports it."""

    scenario: str
    """Scenario registry name."""
    seed: int
    """Seed of the run."""
    t: float
    """Sim time (s)."""
    tick: int
    """Ticks since the start (sim time = tick · dt)."""
    dt: float
    """Tick length (s)."""
    options: list[str]
    """Option names, in the order of the opinion vector."""
    option_colors: list[str]
    """One CSS hex colour per option."""
    fleet: list[VehicleRow]
    """One row per vehicle, in fleet order."""
    edges: list[list[int]]
    """Undirected comm-graph edges [i, j], i < j, sorted."""
    census: dict[str, int]
    """The operator's fleet count (``Simulation.fleet_count``): agents per option, and
    ``undecided`` (and ``stale``, vehicles whose link is lost, when some are). The key
    keeps its old name for clients and recordings; it is not the paper's census, which
    is each vehicle's own (:attr:`VehicleRow.census`)."""
    connected: bool
    """The comm graph is connected."""
    world: RenderData
    """The scenario's render data."""
    faults: dict[str, Any]
    """Fault counters (e.g. non-finite helm outputs replaced)."""
    metrics: dict[str, Any] = dataclasses.field(default_factory=dict)
    """The scenario's metrics (JSON-able)."""


class Event(TypedDict):
    """One operator command in the run's event log."""

    t: float
    """Sim time it was applied (s)."""
    tick: int
    """Tick count when applied."""
    command: dict[str, Any]
    """``console.commands.command_to_dict`` of the command."""
    error: NotRequired[str]
    """Why it was refused (replays of recorded refusals only)."""


class RecordingStatus(TypedDict):
    """The current run's recording (``Recorder.status``)."""

    recording: bool
    """Messages are being written."""
    path: str | None
    """The file being written."""
    files: list[str]
    """Every file of this run (a long run rotates)."""
    error: str | None
    """Why recording stopped, if it did."""
    error_t: float | None
    """Sim time of the failure (s)."""
    bytes: int
    """Bytes written so far."""


@message
class ClockState:
    """The clock that drives the run (the live run loop, or a replay's timeline)."""

    paused: bool
    """The clock is stopped."""
    warp: float
    """× real time (a replay: its playback speed)."""
    finished: bool
    """The mission is over (a game's clock ran out; a replay at its end)."""
    real_time_factor: float | None = None
    """Sim seconds per wall second over the last second (None when idle or a replay)."""


@message
class ReplayState:
    """A replay's timeline."""

    position: float
    """Sim time shown (s)."""
    start: float
    """First recorded sim time (s)."""
    end: float
    """Last recorded sim time (s)."""
    playing: bool
    """The timeline is moving."""
    speed: float
    """× real time."""
    file: str
    """The recording."""
    complete: bool
    """The file was closed properly."""
    damaged: bool
    """Some of it could not be read."""
    note: str
    """What was read and what was not, in words."""


@message
class PublishedSnapshot(Snapshot):
    """A :class:`Snapshot` as the server publishes it to the UI and ``GET /api/state``:
    with the clock, the latest events and the run's status."""

    clock: ClockState
    """The clock."""
    events: list[Event]
    """The latest EVENTS_IN_SNAPSHOT operator events."""
    run: int
    """Which run of this server (a reset starts the next one)."""
    params_version: int
    """Counts accepted commands: a client refreshes its parameters when it changes."""
    error: str | None = None
    """The last tick's failure (the clock paused), if any."""
    recording: str | None = None
    """The file this run is recorded to."""
    recording_status: RecordingStatus | None = None
    """This run's recording (None: not recorded, by choice)."""
    recording_error: str | None = None
    """The last recording failure of this server (any run)."""
    replay: ReplayState | None = None
    """The timeline, when this is a replay."""


# -- the scenario as a client lays out its controls ------------------------------------------


@message
class ScenarioInfo:
    """What a client needs to build its controls for the scenario being shown."""

    name: str
    """Registry name."""
    title: str
    """Human title."""
    options: list[str]
    """Option names."""
    option_colors: list[str]
    """One CSS hex colour per option."""
    actions: list[str]
    """Operator actions accepted, by command kind (none in a replay)."""
    signals: list[str]
    """Signal names accepted (none in a replay)."""
    layers: list[str]
    """Render layers ``show_layer`` may switch on (none in a replay)."""
    vehicles: list[str]
    """Vehicle names, in fleet order."""
    available: list[str]
    """Scenarios a reset may switch to."""
    dt: float
    """Tick length (s)."""
    bounds: list[float] | None
    """[xmin, ymin, xmax, ymax] of the area of interest (m)."""
    run: int
    """Which run of this server."""
    fields: list[FieldInfo]
    """The scenario's parameters, for its tuning controls (none in a replay)."""
    config: dict[str, Any]
    """The run's scenario configuration."""
    seed: int
    """Seed of the run."""
    origin: list[float] | None = None
    """Geodetic origin of the local frame, [latitude, longitude] (degrees); None in a
    recording made before it was recorded (the map then assumes
    ``console.agents.geodesy.DEFAULT_ORIGIN``)."""
    legend: list[list[str]] = dataclasses.field(default_factory=list)
    """[label, CSS hex colour] of each kind of map object the legend explains."""
    coupling_fields: list[str] = dataclasses.field(default_factory=list)
    """Scenario fields that set its option-pair coupling matrices (``set_scenario``), when
    it integrates those instead of the homogeneous α…δ (none in a replay)."""
    unread_fields: list[str] = dataclasses.field(default_factory=list)
    """Tunable fields this run's config does not read (``Scenario.unread_fields``): a
    ``set_scenario`` of one is refused, and the console shows no control for it."""
    replay: bool = False
    """A recorded run, read-only."""
    start: float | None = None
    """A replay's first sim time (s)."""
    end: float | None = None
    """A replay's last sim time (s)."""


AlertSeverity = Literal["info", "warning", "critical"]
"""How much an alert asks of the operator: ``info`` (for the record), ``warning`` (look
at it), ``critical`` (act now)."""


@message
class Alert:
    """One operator alert (``console.server.alerts.AlertBook``): raised when a condition
    starts, cleared (a new version, same ``id``, ``active`` False) when it ends. Events
    with no duration (a refused command, a run reset, a link regained) are born cleared."""

    id: int
    """Increasing from 1 over the server's life (survives resets)."""
    kind: str
    """``link_lost``, ``link_regained``, ``battery_low``, ``hold``, ``failsafe``,
    ``intrusion``, ``undecided``, ``recording_error``, ``command_refused``, ``run_reset``."""
    severity: AlertSeverity
    """``info``, ``warning`` or ``critical``."""
    vehicle: str | None
    """The vehicle it is about, if any."""
    message: str
    """What happened, in words, for the operator."""
    t_sim: float
    """Sim time it was raised (s, of run ``run``)."""
    wall_time: float
    """Unix time it was raised (s)."""
    run: int
    """Which run of the server it was raised in."""
    active: bool
    """The condition still holds."""
    cleared_t_sim: float | None = None
    """Sim time the condition ended (s), if it has."""
    cleared_wall_time: float | None = None
    """Unix time the condition ended (s), if it has."""


for _typed_dict in (Region, MapObject, Line, RenderData, Event, RecordingStatus):
    # as pydantic.with_config does, without importing pydantic here
    setattr(_typed_dict, "__pydantic_config__", _DOCSTRINGS)  # noqa: B010


# -- to the wire ------------------------------------------------------------------------------


_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def to_wire(message: Any) -> Any:
    """A message as plain JSON-able data: dataclasses become dicts (field order), lists,
    dicts and everything else are shared, not copied (treat the result as read-only)."""
    cls = type(message)
    names = _FIELD_NAMES.get(cls)
    if names is None:
        if not dataclasses.is_dataclass(message):
            return message
        names = _FIELD_NAMES[cls] = tuple(f.name for f in dataclasses.fields(message))
    out = {}
    for name in names:
        v = getattr(message, name)
        if isinstance(v, list) and v and dataclasses.is_dataclass(v[0]):
            v = [to_wire(x) for x in v]
        elif dataclasses.is_dataclass(v):
            v = to_wire(v)
        out[name] = v
    return out


def json_safe(v: Any) -> Any:
    """A JSON-able copy of ``v``: tuples and arrays → lists, numpy scalars → Python,
    dict keys → text, NaN and ±inf → None (JSON has no NaN)."""
    if isinstance(v, dict):
        return {str(k): json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [json_safe(x) for x in v]
    if isinstance(v, np.ndarray):
        return json_safe(v.tolist())
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


__all__ = [
    "EVENTS_IN_SNAPSHOT",
    "Alert",
    "AlertSeverity",
    "ClockState",
    "Event",
    "Line",
    "MapObject",
    "PublishedSnapshot",
    "RecordingStatus",
    "Region",
    "RenderData",
    "ReplayState",
    "ScenarioInfo",
    "Snapshot",
    "VehicleRow",
    "json_safe",
    "to_wire",
]
