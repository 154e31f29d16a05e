"""Record a run to an MCAP file that Foxglove opens and ``cbpa replay`` replays.

One file per run. Every channel carries JSON messages with a JSON schema
(``encoding="jsonschema"``, message encoding ``json``) so Foxglove shows typed fields.
Log time and publish time are both sim time in nanoseconds, so Foxglove's timeline is sim
time. The topics, fields and units are documented in ``docs/recording.md``.

Crash safety: the MCAP writer only writes whole chunks, so :class:`Recorder` closes the
chunk in progress and flushes the file at least every ``chunk_seconds`` of wall time
(and a chunk never grows past ``chunk_bytes``). A run killed with SIGKILL therefore loses
at most the last ``chunk_seconds`` of wall time; :func:`console.server.recording.log.open_log`
reads such a file without its summary section.

Typical use::

    rec = Recorder.for_simulation(sim, "runs/demo.mcap")
    sim.observers.append(rec.on_tick)   # for_simulation does this unless attach=False
    ...
    sim.apply(cmd); rec.on_command(sim, cmd)
    rec.close()
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.writer import CompressionType, Writer
from pydantic import TypeAdapter

from console import __version__
from console.agents.geodesy import scenario_origin
from console.commands import COMMANDS, Command, command_to_dict
from console.messages import (
    Alert,
    RecordingStatus,
    RenderData,
    ScenarioInfo,
    Snapshot,
    VehicleRow,
    json_safe,
    to_wire,
)
from console.runtime import MODEL_VERSION, comm_edges
from console.scenarios import available, scenario_class
from console.scenarios.config import describe, to_dict

log = logging.getLogger(__name__)

#: Bumped when a topic's fields change incompatibly.
FORMAT_VERSION = 1
PROFILE = "cbpa"

TOPIC_META = "/run/meta"
TOPIC_POSES = "/fleet/poses"
TOPIC_OPINIONS = "/fleet/opinions"
TOPIC_HELM = "/fleet/helm"
TOPIC_COMMS = "/comms/graph"
TOPIC_WORLD = "/world"
TOPIC_METRICS = "/metrics"
TOPIC_COMMANDS = "/operator/commands"
TOPIC_RESET = "/run/reset"
TOPIC_ALERTS = "/operator/alerts"
TOPIC_SCENE = "/foxglove/scene"

#: Topics written at every tick, for every recorded tick.
TICK_TOPICS = (TOPIC_POSES, TOPIC_OPINIONS, TOPIC_HELM)


# -- JSON schemas ----------------------------------------------------------------------------

def _num(desc: str) -> dict[str, Any]:
    return {"type": "number", "description": desc}


def _inline(schema: Any, defs: dict[str, Any]) -> Any:
    """``schema`` with every ``$ref`` to ``defs`` replaced by its target and the titles
    pydantic adds dropped: one self-contained schema per channel."""
    if isinstance(schema, list):
        return [_inline(x, defs) for x in schema]
    if not isinstance(schema, dict):
        return schema
    ref = schema.get("$ref")
    if isinstance(ref, str):
        return _inline(defs[ref.rsplit("/", 1)[-1]], defs)
    return {k: _inline(v, defs) for k, v in schema.items() if k not in ("title", "$defs")}


def _message_schema(message: Any) -> dict[str, Any]:
    """The JSON schema of a :mod:`console.messages` type, self-contained."""
    schema = TypeAdapter(message).json_schema()
    inlined: dict[str, Any] = _inline(schema, schema.get("$defs", {}))
    return inlined


_ROW = _message_schema(VehicleRow)["properties"]
"""The JSON schema of each field of a snapshot's vehicle row."""


def _tick_schema(title: str, desc: str, props: dict[str, Any],
                 vehicle_fields: tuple[str, ...] | None = None) -> dict[str, Any]:
    """A per-tick message: ``tick``, ``t`` and (optionally) one object per vehicle with
    the named fields of :class:`console.messages.VehicleRow`."""
    p: dict[str, Any] = {
        "tick": {"type": "integer", "description": "tick number (sim time = tick·dt)"},
        "t": _num("sim time (s)"),
        **props,
    }
    if vehicle_fields is not None:
        p["vehicles"] = {
            "type": "array", "description": "one entry per vehicle, in fleet order",
            "items": {"type": "object", "properties": {
                "name": _ROW["name"], **{k: _ROW[k] for k in vehicle_fields}}},
        }
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
            "description": desc, "type": "object", "properties": p}


_ANY_OBJ = {"type": "object"}
_NUM_LIST = {"type": "array", "items": {"type": "number"}}
_SNAPSHOT = _message_schema(Snapshot)["properties"]

SCHEMAS: dict[str, dict[str, Any]] = {
    TOPIC_META: {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "cbpa.RunMeta", "type": "object",
        "description": "How the run was made: enough to re-run it (cbpa replay --verify).",
        "properties": {
            "format_version": {"type": "integer"},
            "model_version": {"type": "integer",
                              "description": "the tick's numerics (console.runtime)"},
            "scenario": {"type": "string"}, "title": {"type": "string"},
            "config": {**_ANY_OBJ, "description": "scenario config (to_dict)"},
            "seed": {"type": "integer"}, "dt": _num("tick length (s)"),
            "nod_substeps": {"type": "integer"},
            "start_tick": {"type": "integer"}, "run_index": {"type": "integer"},
            "origin": {**_NUM_LIST, "description": "geodetic origin of the local frame: "
                       "[latitude, longitude] (degrees)"},
            "legend": {"type": "array", "description": "[label, colour] of each kind of "
                       "map object", "items": {"type": "array", "items": {"type": "string"}}},
            "vehicles": {"type": "array", "items": {"type": "object", "properties": {
                "name": {"type": "string"}, "model": {"type": "string"}}}},
            "options": {"type": "array", "items": {"type": "string"}},
            "option_colors": {"type": "array", "items": {"type": "string"}},
            "behaviors": {"type": "array", "items": {"type": "string"}},
            "actions": {"type": "array", "items": {"type": "string"}},
            "signals": {"type": "array", "items": {"type": "string"}},
            "unread_fields": {"type": "array", "items": {"type": "string"},
                              "description": "tunable fields this config does not read"},
            "backend": {"type": "string"}, "version": {"type": "string"},
            "start_utc": {"type": "string", "description": "ISO 8601 wall time"},
        },
    },
    TOPIC_POSES: _tick_schema(
        "cbpa.FleetPoses", "True vehicle state after the tick.", {},
        ("x", "y", "heading", "speed", "battery")),
    TOPIC_OPINIONS: _tick_schema(
        "cbpa.FleetOpinions", "NOD state after the tick, with each vehicle's own census "
        "(the paper's: what it counts of the opinions in its inbox; absent in files "
        "recorded before it was).", {},
        ("z", "u", "b", "option", "option_index", "undecided", "census", "census_count")),
    TOPIC_HELM: _tick_schema(
        "cbpa.FleetHelm", "Helm decision and operator state after the tick.", {},
        ("desired_heading", "desired_speed", "active_behaviors", "held", "link_up",
         "radio_cut")),
    TOPIC_COMMS: _tick_schema(
        "cbpa.CommsGraph", "Fresh-contact graph after the tick (undirected pairs); written "
        "when it changed and at least once a second: it holds until the next message.", {
            "edges": _SNAPSHOT["edges"],
            "degree": {"type": "array", "items": {"type": "integer"},
                       "description": "fresh reports held, per vehicle"},
            "connected": _SNAPSHOT["connected"],
        }),
    TOPIC_WORLD: _tick_schema(
        "cbpa.World", "Scenario render data (written when it changed).",
        _message_schema(RenderData)["properties"]),
    TOPIC_METRICS: _tick_schema(
        "cbpa.Metrics", "Fleet count, faults and the scenario's metrics (1 Hz sim time).", {
            "census": {**_ANY_OBJ, "description": (
                "the operator's fleet count (Simulation.fleet_count): agents per "
                "option, undecided and stale; not the paper's per-agent census, which "
                "is /fleet/opinions' census")},
            "faults": _ANY_OBJ,
            "metrics": {**_ANY_OBJ, "description": (
                "the scenario's metrics, less the list- and dict-valued ones that are "
                "equal to their last recorded value (named in `unchanged`)")},
            "unchanged": {"type": "array", "items": {"type": "string"}, "description": (
                "metric keys left out of `metrics` because they equal the value in the "
                "last /metrics message that carried them: a reader carries them forward")},
        }),
    TOPIC_COMMANDS: _tick_schema(
        "cbpa.OperatorCommand",
        "An operator command, applied before tick `tick` + 1 (refused if error is set).", {
            "kind": {"type": "string"},
            "command": {**_ANY_OBJ, "description": "command_to_dict(command)"},
            "error": {"type": ["string", "null"]},
            "clock": {"type": "boolean", "description": "carried out by the clock owner"},
        }),
    TOPIC_RESET: _tick_schema(
        "cbpa.RunReset", "The simulation was reset; the run continues in `next_file`.", {
            "next_file": {"type": "string"},
        }),
    TOPIC_ALERTS: {
        "$schema": "https://json-schema.org/draft/2020-12/schema", "title": "cbpa.Alert",
        **_message_schema(Alert),
        "description": "An operator alert raised or cleared (console.messages.Alert): each "
                       "change is one message, the latest with an id is its state.",
    },
}

_XYZ = {"type": "object", "properties": {q: {"type": "number"} for q in "xyz"}}
_RGBA = {"type": "object", "properties": {q: {"type": "number"} for q in "rgba"}}
_POSE = {"type": "object", "properties": {
    "position": _XYZ,
    "orientation": {"type": "object", "properties": {q: {"type": "number"} for q in "xyzw"}}}}
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"},
                                          "nsec": {"type": "integer"}}}

# Foxglove's well-known 3D-scene type (its panels recognise it by this schema name); only
# the fields written here are described.
SCHEMAS[TOPIC_SCENE] = {
    "title": "foxglove.SceneUpdate", "type": "object",
    "description": "Boats (arrows by option colour), names, comm links and the world, for "
                   "Foxglove's 3D panel; frame 'map' is the local ENU frame (m).",
    "properties": {
        "deletions": {"type": "array", "items": _ANY_OBJ},
        "entities": {"type": "array", "items": {"type": "object", "properties": {
            "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
            "lifetime": _TIME, "frame_locked": {"type": "boolean"},
            "metadata": {"type": "array", "items": _ANY_OBJ},
            "arrows": {"type": "array", "items": {"type": "object", "properties": {
                "pose": _POSE, "shaft_length": {"type": "number"},
                "shaft_diameter": {"type": "number"}, "head_length": {"type": "number"},
                "head_diameter": {"type": "number"}, "color": _RGBA}}},
            "cubes": {"type": "array", "items": {"type": "object", "properties": {
                "pose": _POSE, "size": _XYZ, "color": _RGBA}}},
            "lines": {"type": "array", "items": {"type": "object", "properties": {
                "type": {"type": "integer", "description": "0 strip, 1 loop, 2 list"},
                "pose": _POSE, "thickness": {"type": "number"},
                "scale_invariant": {"type": "boolean"},
                "points": {"type": "array", "items": _XYZ}, "color": _RGBA,
                "colors": {"type": "array", "items": _RGBA},
                "indices": {"type": "array", "items": {"type": "integer"}}}}},
            "texts": {"type": "array", "items": {"type": "object", "properties": {
                "pose": _POSE, "billboard": {"type": "boolean"},
                "font_size": {"type": "number"}, "scale_invariant": {"type": "boolean"},
                "color": _RGBA, "text": {"type": "string"}}}},
        }}},
    },
}


# -- helpers ---------------------------------------------------------------------------------

def _encode_std(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


try:  # msgspec (a viser dependency) encodes ~10× faster than json, with the same floats
    import msgspec

    _fast = msgspec.json.Encoder().encode
    _ENCODE_ERRORS: tuple[type[BaseException], ...] = (TypeError, ValueError,
                                                        msgspec.EncodeError)
except ImportError:  # pragma: no cover - viser always brings msgspec
    _fast = _encode_std
    _ENCODE_ERRORS = (TypeError, ValueError)


def encode(obj: Any) -> bytes:
    """Compact JSON bytes; floats round-trip exactly (shortest repr), NaN/inf become null."""
    try:
        return _fast(obj)
    except _ENCODE_ERRORS:
        return _encode_std(json_safe(obj))


def sim_time_ns(sim: Any) -> int:
    """The sim time of ``sim`` as integer nanoseconds (exact for the tick grid)."""
    return round(sim.tick_count * sim.dt * 1e9)


def edges_of(sim: Any) -> list[list[int]]:
    """Undirected comm-graph edges [i, j], i < j, sorted (as ``Simulation.snapshot``)."""
    return comm_edges(sim.comms_state)


def run_meta(sim: Any, *, run_index: int = 0) -> dict[str, Any]:
    """The ``/run/meta`` document of ``sim`` as it is now."""
    sc = sim.scenario
    o = scenario_origin(sc)
    return {
        "format_version": FORMAT_VERSION,
        "model_version": MODEL_VERSION,
        "scenario": sc.name, "title": getattr(sc, "title", ""),
        "config": to_dict(sc.config), "seed": int(sim.seed), "dt": float(sim.dt),
        "nod_substeps": int(getattr(sim, "nod_substeps", 1)),
        "start_tick": int(sim.tick_count), "run_index": run_index,
        "origin": [float(o.lat_deg), float(o.lon_deg)],
        "legend": [[str(label), str(color)] for label, color in
                   getattr(sc, "legend_markers", ())],
        "vehicles": [{"name": n, "model": m.name}
                     for n, m in zip(sim.names, sim.models, strict=True)],
        "options": list(sc.options),
        "option_colors": list(sc.option_colors[: len(sc.options)]),
        "behaviors": [b.name for b in sim.behaviors],
        "actions": list(getattr(sc, "actions", ())),
        "signals": list(getattr(sc, "signals", ())),
        "unread_fields": sorted(sc.unread_fields()),
        "backend": type(sim.backend).__name__,
        "version": __version__,
        "start_utc": datetime.now(UTC).isoformat(timespec="milliseconds"),
    }


def scenario_info(meta: dict[str, Any], *, bounds: list[float] | None, run: int,
                  timeline: tuple[float, float] | None = None) -> ScenarioInfo:
    """What a client needs to lay out its controls, from a run's ``/run/meta`` document
    (:func:`run_meta` of a live simulation, or a recording's header).

    Args:
        meta: the run's meta document.
        bounds: the area of interest from the latest render data (m), if any.
        run: which run of the server this is.
        timeline: (start, end) sim times (s) of a replay; None for a live run. A replay
            accepts no model commands: no actions, signals or tunable fields, and no
            other scenario to switch to.
    """
    name = meta["scenario"]
    live = timeline is None
    fields = describe(scenario_class(name).Config) if live else []
    return ScenarioInfo(
        name=name, title=meta.get("title") or name, options=list(meta["options"]),
        option_colors=list(meta.get("option_colors", [])),
        actions=list(meta.get("actions", ())) if live else [],
        signals=list(meta.get("signals", ())) if live else [],
        layers=list(scenario_class(name).layers) if live else [],
        coupling_fields=list(scenario_class(name).coupling_fields) if live else [],
        unread_fields=list(meta.get("unread_fields", ())) if live else [],
        vehicles=[v["name"] for v in meta["vehicles"]],
        available=available() if live else [name], dt=float(meta["dt"]), bounds=bounds,
        run=run, fields=fields, config=dict(meta.get("config", {})), seed=int(meta["seed"]),
        origin=list(meta["origin"]) if meta.get("origin") else None,
        legend=[list(m) for m in meta.get("legend", ())],
        replay=not live, start=timeline[0] if timeline else None,
        end=timeline[1] if timeline else None)


def default_run_path(scenario: str, seed: int, folder: str | Path = "runs", *,
                     now: datetime | None = None) -> Path:
    """``<folder>/<scenario>-seed<seed>-<UTC time to the ms>.mcap`` (no colons), for
    ``cbpa run`` and every run a server records (a reset within the same second gets its
    own file). ``now``: the wall time to stamp (default: now)."""
    stamp = (now or datetime.now(UTC)).strftime("%Y%m%dT%H%M%S-%fZ")
    stamp = stamp[:-4] + "Z"  # microseconds -> milliseconds
    return Path(folder) / f"{scenario}-seed{seed}-{stamp}.mcap"


def _open_new(path: Path, limit: int = 10_000) -> tuple[Path, BinaryIO]:
    """Create ``path`` for writing, or ``<stem>-2<suffix>``, ``-3``, … if it exists.

    The file is created exclusively (``O_EXCL``), so two runs never share one, even when
    their names are made within the same millisecond.
    """
    for k in range(1, limit + 1):
        p = path if k == 1 else path.with_name(f"{path.stem}-{k}{path.suffix}")
        try:
            return p, open(p, "xb")  # the recorder owns and closes it
        except FileExistsError:
            continue
    raise FileExistsError(f"{path} and {limit - 1} numbered variants all exist")


# -- Foxglove 3D scene -----------------------------------------------------------------------

_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
_GREY = {"r": 0.6, "g": 0.6, "b": 0.6, "a": 1.0}


def rgba(color: Any, alpha: float = 1.0) -> dict[str, float]:
    """A CSS ``#rrggbb`` colour as a Foxglove Color (grey if it cannot be read)."""
    if isinstance(color, str) and len(color) == 7 and color.startswith("#"):
        try:
            r, g, b = (int(color[k:k + 2], 16) / 255.0 for k in (1, 3, 5))
            return {"r": r, "g": g, "b": b, "a": alpha}
        except ValueError:
            pass
    return {**_GREY, "a": alpha}


def heading_quaternion(heading_deg: float) -> dict[str, float]:
    """Orientation in the ENU frame of a nautical heading (0 = north, clockwise)."""
    yaw = math.radians(90.0 - heading_deg)  # ENU yaw: counter-clockwise from east
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def _entity(entity_id: str, ns: int, **prims: Any) -> dict[str, Any]:
    stamp = {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
    return {"timestamp": stamp, "frame_id": "map", "id": entity_id,
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": [],
            "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [],
            "triangles": [], "texts": [], "models": [], **prims}


def _p(x: float, y: float, z: float = 0.0) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": z}


def scene_fleet(sim: Any, ns: int) -> list[dict[str, Any]]:
    """Entities for the fleet (arrows coloured by option, names) and the comm links."""
    colors = sim.scenario.option_colors
    st = sim.state
    x, y, hd = st.x.tolist(), st.y.tolist(), st.heading.tolist()
    opt, und = sim.option.tolist(), sim.undecided.tolist()
    arrows, texts = [], []
    for i, name in enumerate(sim.names):
        c = _GREY if und[i] else rgba(colors[opt[i] % len(colors)])
        arrows.append({"pose": {"position": _p(x[i], y[i]),
                                "orientation": heading_quaternion(hd[i])},
                       "shaft_length": 4.0, "shaft_diameter": 1.2, "head_length": 2.5,
                       "head_diameter": 3.0, "color": c})
        texts.append({"pose": {"position": _p(x[i], y[i], 4.0), "orientation": _IDENTITY},
                      "billboard": True, "font_size": 12.0, "scale_invariant": True,
                      "color": {"r": 0.1, "g": 0.1, "b": 0.1, "a": 1.0}, "text": name})
    pts = [_p(x[k], y[k]) for e in edges_of(sim) for k in e]
    links = [{"type": 2, "pose": {"position": _p(0, 0), "orientation": _IDENTITY},
              "thickness": 1.5, "scale_invariant": True, "points": pts,
              "color": {"r": 0.4, "g": 0.5, "b": 0.6, "a": 0.6}, "colors": [],
              "indices": []}] if pts else []
    return [_entity("fleet", ns, arrows=arrows, texts=texts), _entity("comms", ns,
                                                                      lines=links)]


def scene_world(world: dict[str, Any], ns: int) -> dict[str, Any]:
    """An entity for the scenario's render data: regions, lines, objects (with names)."""
    ident = {"position": _p(0, 0), "orientation": _IDENTITY}
    lines, cubes, texts = [], [], []
    for kind, items in ((1, world.get("regions") or []), (0, world.get("lines") or [])):
        for r in items:
            pts = [_p(px, py) for px, py in r.get("points") or []]
            if len(pts) >= 2:
                lines.append({"type": kind, "pose": ident, "thickness": 2.0,
                              "scale_invariant": True, "points": pts,
                              "color": rgba(r.get("color")), "colors": [], "indices": []})
    for o in world.get("objects") or []:
        ox, oy = o.get("x"), o.get("y")
        if not (isinstance(ox, int | float) and isinstance(oy, int | float)):
            continue
        h = o.get("heading") if isinstance(o.get("heading"), int | float) else 0.0
        cubes.append({"pose": {"position": _p(ox, oy), "orientation": heading_quaternion(h)},
                      "size": {"x": 5.0, "y": 3.0, "z": 1.5}, "color": rgba(o.get("color"))})
        texts.append({"pose": {"position": _p(ox, oy, 4.0), "orientation": _IDENTITY},
                      "billboard": True, "font_size": 12.0, "scale_invariant": True,
                      "color": rgba(o.get("color")), "text": str(o.get("name", ""))})
    return _entity("world", ns, lines=lines, cubes=cubes, texts=texts)


# -- the recorder ----------------------------------------------------------------------------

class Recorder:
    """Writes one run of a :class:`~console.runtime.Simulation` to an MCAP file.

    Build it with :meth:`for_simulation`; it then records every tick through the
    simulation's observer list. Operator commands are picked up from ``sim.events``
    (every command :meth:`Simulation.apply` accepted); call :meth:`on_command` as well to
    record refused commands with their error. If the simulation is reset, the recorder
    closes this file (with a ``/run/reset`` message naming the next one) and continues
    in ``<stem>-r<k>.mcap``, so every run gets its own file.

    Args:
        stream: the open binary file to write (the recorder closes it).
        path: its path (for messages and rotation), if it has one.
        chunk_seconds: the longest wall time (s) between chunk closes + file flushes.
        chunk_bytes: the largest uncompressed chunk (bytes).
        world_period: how often the scenario's render data is checked (sim s).
        metrics_period: how often metrics are written (sim s).
        scene_period: how often the Foxglove 3D scene is written (sim s).
        comms_period: the longest gap between ``/comms/graph`` messages (sim s); the
            graph is also written at every tick where it changed.
        clock: the wall clock used for flushing (s), injectable for tests.
        on_error: called once, as ``on_error(recorder, message)``, when recording fails.
        exclusive: never overwrite a file: a run (or a rotation after a reset) whose
            file name is taken gets ``<stem>-2.mcap``, ``-3``, … instead.

    Failure: a recording that cannot be written (disk full, file too large, the folder
    gone, …) never raises into the simulation. The recorder stops writing, closes the
    file (which keeps everything flushed before) and keeps the reason in :attr:`error`;
    :meth:`status` gives it with the file names for an operator alert, and ``on_error``
    is called once.
    """

    def __init__(
        self,
        stream: BinaryIO,
        *,
        path: Path | None = None,
        chunk_seconds: float = 1.0,
        chunk_bytes: int = 512 * 1024,
        world_period: float = 1.0,
        metrics_period: float = 1.0,
        scene_period: float = 0.5,
        comms_period: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        on_error: Callable[[Recorder, str], None] | None = None,
        exclusive: bool = False,
    ) -> None:
        if not (math.isfinite(chunk_seconds) and 0 < chunk_seconds <= 60):
            raise ValueError(f"chunk_seconds must be within (0, 60] s, got {chunk_seconds}")
        if int(chunk_bytes) != chunk_bytes or chunk_bytes < 1024:
            raise ValueError(f"chunk_bytes must be an integer ≥ 1024, got {chunk_bytes}")
        for name, v in (("world_period", world_period), ("metrics_period", metrics_period),
                        ("scene_period", scene_period), ("comms_period", comms_period)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {v}")
        self.path = path
        self._base_path = path
        self.chunk_seconds = float(chunk_seconds)
        self.chunk_bytes = int(chunk_bytes)
        self.world_period = float(world_period)
        self.metrics_period = float(metrics_period)
        self.scene_period = float(scene_period)
        self.comms_period = float(comms_period)
        self._clock = clock
        self._stream = stream
        self.closed = False
        self.on_error = on_error
        self.exclusive = bool(exclusive)
        self.error: str | None = None
        """Why recording stopped (one line), or None while it works."""
        self.error_t: float | None = None
        """Sim time (s) at which recording failed, or None."""
        self.run_index = 0
        self.files: list[Path] = [path] if path is not None else []
        self._sim: Any = None
        self._open_writer(stream)

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def for_simulation(
        cls,
        sim: Any,
        path: str | Path,
        *,
        chunk_seconds: float = 1.0,
        attach: bool = True,
        **options: Any,
    ) -> Recorder:
        """Start recording ``sim`` to ``path`` (folders are created).

        Writes ``/run/meta`` and, if the run has not started, the state at t = 0; with
        ``attach`` the recorder adds its :meth:`on_tick` to ``sim.observers``.

        Args:
            sim: the simulation to record.
            path: the ``.mcap`` file to create (overwritten if present).
            chunk_seconds: the longest wall time between flushes (s).
            attach: add :meth:`on_tick` to ``sim.observers``.
            **options: further :class:`Recorder` options (``chunk_bytes``, …).
        """
        p = Path(path)
        if p.exists() and p.is_dir():
            raise ValueError(f"path: {p} is a folder, expected a .mcap file name")
        p.parent.mkdir(parents=True, exist_ok=True)
        exclusive = bool(options.get("exclusive", False))
        p, stream = _open_new(p) if exclusive else (p, open(p, "wb"))  # noqa: SIM115
        try:
            rec = cls(stream, path=p, chunk_seconds=chunk_seconds, **options)
            rec._start(sim)
        except BaseException:
            stream.close()
            raise
        if attach:
            sim.observers.append(rec.on_tick)
        return rec

    def _open_writer(self, stream: BinaryIO) -> None:
        self._stream = stream
        self._writer = Writer(stream, chunk_size=self.chunk_bytes,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=f"cbpa-console/{__version__}")
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        for topic, schema in SCHEMAS.items():
            sid = self._writer.register_schema(
                name=schema["title"], encoding="jsonschema", data=encode(schema))
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=sid)
            self._seq[topic] = 0
        self._last_flush = self._clock()
        self._last_world: bytes | None = None
        self._next_world_t = 0.0
        self._next_metrics_t = 0.0
        self._last_metrics: dict[str, Any] = {}
        self._next_scene_t = 0.0
        self._next_comms_t = 0.0
        self._comms_key: tuple[Any, ...] | None = None
        self._world_doc: dict[str, Any] = {}
        self._world_dirty = True
        self.bytes_written = 0

    def start(self, sim: Any) -> None:
        """Write the header of a run of ``sim`` (and its t = 0 state if it has not started).

        Raises:
            OSError: the header could not be written (the recorder is then failed).
        """
        try:
            self._start(sim)
        except Exception as exc:
            self._fail(exc, sim)
            raise

    def _start(self, sim: Any) -> None:
        self._sim = sim
        self._events = sim.events
        self._events_seen = 0
        self._last_tick = sim.tick_count
        meta = run_meta(sim, run_index=self.run_index)
        self.meta = meta
        # the channel map as well: a reader can still place the messages when both the
        # first chunk (which holds the channel records) and the summary are damaged
        self._writer.add_metadata("cbpa.run", {"meta": encode(meta).decode(),
                                               "channels": encode(self._channels).decode()})
        self._write(TOPIC_META, 0 if sim.tick_count == 0 else sim_time_ns(sim), meta)
        self._drain_events(sim)
        self._write_tick(sim)
        self.flush()

    # -- observer API -------------------------------------------------------------------------

    def on_tick(self, sim: Any) -> None:
        """Record the tick ``sim`` just finished (a simulation observer)."""
        if self.closed:
            return
        same_run = sim is self._sim and sim.events is self._events
        if same_run and sim.tick_count == self._last_tick:
            return  # already recorded (called both as observer and as a runner hook)
        try:
            if not same_run or sim.tick_count < self._last_tick:
                self._rotate(sim)  # writes the new run's header and this tick
                return
            self._drain_events(sim)
            self._write_tick(sim)
            self._last_tick = sim.tick_count
            if self._clock() - self._last_flush >= self.chunk_seconds:
                self._writer.flush()
                self._last_flush = self._clock()
        except Exception as exc:
            self._fail(exc, sim)

    def on_command(self, sim: Any, command: Command, error: str | BaseException | None = None,
                   ) -> None:
        """Record an operator command just applied to ``sim`` (or refused, with ``error``).

        Call it right after ``sim.apply(command)`` returned or raised. Accepted commands
        are also picked up from ``sim.events`` if this is never called. The file is
        flushed at once: commands are rare, and a paused clock means no tick would
        flush them soon.
        """
        if self.closed:
            return
        if sim.events is not self._events:
            return  # a reset is pending; the new run's events are read at its first tick
        try:
            if error is None:
                self._drain_events(sim)  # the accepted command is the last event
            else:
                self._write_command(sim.tick_count, sim.t, command_to_dict(command),
                                    command.clock, str(error))
            self._writer.flush()
            self._last_flush = self._clock()
        except Exception as exc:
            self._fail(exc, sim)

    def on_alert(self, sim: Any, alert: Alert) -> None:
        """Record an operator alert raised or cleared during this run (at its sim time)."""
        if self.closed or sim is not self._sim:
            return
        try:
            t = alert.t_sim if alert.active else (alert.cleared_t_sim or alert.t_sim)
            self._write(TOPIC_ALERTS, max(0, round(t * 1e9)), to_wire(alert))
        except Exception as exc:
            self._fail(exc, sim)

    def flush(self) -> None:
        """Close the chunk in progress and flush the file to the operating system."""
        if self.closed:
            return
        try:
            self._writer.flush()
            self._last_flush = self._clock()
        except Exception as exc:
            self._fail(exc, self._sim)

    def close(self) -> None:
        """Record pending commands, write the summary and close the file (idempotent).

        Never raises for a failed write: :attr:`error` says what went wrong.
        """
        if self.closed:
            self._detach()
            return
        try:
            if self._sim is not None and self._sim.events is self._events:
                self._drain_events(self._sim)
            self._writer.finish()
            self._stream.close()
        except Exception as exc:
            self._fail(exc, self._sim)
            return
        self.closed = True
        self._detach()

    @property
    def failed(self) -> bool:
        """True once recording has failed (see :attr:`error`)."""
        return self.error is not None

    def status(self) -> RecordingStatus:
        """The recording's state for the console and the API.

        Returns:
            ``{"recording": bool, "path": str | None, "files": [str], "error": str |
            None, "error_t": float | None (sim s), "bytes": int}``; ``recording`` is
            True while messages are being written.
        """
        return {"recording": not self.closed and self.error is None,
                "path": str(self.path) if self.path is not None else None,
                "files": [str(f) for f in self.files], "error": self.error,
                "error_t": self.error_t, "bytes": self.bytes_written}

    def _detach(self) -> None:
        if self._sim is not None and self.on_tick in self._sim.observers:
            self._sim.observers.remove(self.on_tick)

    def _fail(self, exc: BaseException, sim: Any) -> None:
        """Stop recording after ``exc``: keep the reason, close the file, tell on_error."""
        first = self.error is None
        if first:
            target = getattr(exc, "filename", None) or self.path  # a rotation's next file
            where = f"{target} " if target is not None else ""
            what = (f"{exc.strerror} (errno {exc.errno})"
                    if isinstance(exc, OSError) and exc.strerror else
                    f"{type(exc).__name__}: {exc}")
            t = getattr(sim, "t", None)
            self.error_t = float(t) if isinstance(t, int | float) else None
            at = f" at t = {self.error_t:.1f} s" if self.error_t is not None else ""
            self.error = f"recording to {where}failed{at}: {what}"
        self.closed = True
        with contextlib.suppress(Exception):  # the stream is already broken
            self._stream.close()  # whatever was flushed before stays readable
        # not detached here: this may run inside the simulation's observer loop, and
        # on_tick returns at once now that the recorder is closed (close() detaches)
        if first and not isinstance(exc, OSError):  # not the disk: a bug, keep its trace
            log.warning("recording failed", exc_info=exc)
        if first and self.on_error is not None:
            try:
                self.on_error(self, self.error or "")
            except Exception:
                log.exception("the recorder's on_error callback failed")

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------------

    def _write(self, topic: str, log_time: int, doc: dict[str, Any]) -> None:
        data = encode(doc)
        self.bytes_written += len(data)
        seq = self._seq[topic]
        self._seq[topic] = seq + 1
        self._writer.add_message(self._channels[topic], log_time=log_time, data=data,
                                 publish_time=log_time, sequence=seq)

    def _write_command(self, tick: int, t: float, cmd: dict[str, Any], clock: bool,
                       error: str | None) -> None:
        self._write(TOPIC_COMMANDS, round(t * 1e9), {
            "tick": int(tick), "t": float(t), "kind": cmd.get("kind", "?"),
            "command": cmd, "error": error, "clock": bool(clock)})

    def _drain_events(self, sim: Any) -> None:
        events = sim.events
        if len(events) == self._events_seen:
            return
        # a refused batch may have removed events already seen (the runner rolls back)
        self._events_seen = min(self._events_seen, len(events))
        for ev in events[self._events_seen:]:
            cmd = ev.get("command", {})
            cls = COMMANDS.get(cmd.get("kind"))
            self._write_command(ev.get("tick", sim.tick_count), ev.get("t", sim.t), cmd,
                                bool(cls is not None and cls.clock), None)
        self._events_seen = len(events)

    def _rotate(self, sim: Any) -> None:
        """The simulation was reset: finish this file and start the next run's."""
        nxt: Path | None = None
        if self._base_path is not None:
            b = self._base_path
            nxt = b.with_name(f"{b.stem}-r{self.run_index + 1}{b.suffix}")
        last_t = float(self._last_tick * self._sim.dt) if self._sim is not None else 0.0
        self._write(TOPIC_RESET, round(last_t * 1e9),
                    {"tick": int(self._last_tick), "t": last_t,
                     "next_file": str(nxt) if nxt else ""})
        self._writer.finish()
        self._stream.close()
        if nxt is None:
            self.closed = True
            return
        self.run_index += 1
        nxt, stream = _open_new(nxt) if self.exclusive else (nxt, open(nxt, "wb"))  # noqa: SIM115
        self.path = nxt
        self.files.append(nxt)
        self._open_writer(stream)
        self._start(sim)

    def _write_comms(self, sim: Any, tick: int, t: float, ns: int) -> None:
        """``/comms/graph`` when the graph changed, else at ``comms_period`` (keep-alive).

        Written before the tick's other topics, so a reader that carries the last graph
        forward has it when the tick's poses, opinions and helm arrive.
        """
        cs, contacts = sim.comms_state, sim.contacts
        connected = bool(cs.connected) if cs is not None else False
        if cs is not None:
            A = cs.adjacency()
            key: tuple[Any, ...] = (A.indptr.tobytes(), A.indices.tobytes(), connected,
                                    contacts.owner.tobytes() if contacts is not None
                                    else b"")
        else:
            key = (None, connected)
        if key == self._comms_key and t < self._next_comms_t - 1e-9:
            return
        self._comms_key = key
        self._next_comms_t = t + self.comms_period
        deg = (contacts.degree() if contacts is not None
               else np.zeros(len(sim.names), dtype=int))
        self._write(TOPIC_COMMS, ns, {
            "tick": tick, "t": t, "edges": edges_of(sim),
            "degree": np.asarray(deg, dtype=int).tolist(), "connected": connected})

    def _write_tick(self, sim: Any) -> None:
        tick, t = int(sim.tick_count), float(sim.t)
        ns = sim_time_ns(sim)
        names = sim.names
        self._write_comms(sim, tick, t, ns)
        st = sim.state
        x, y = st.x.tolist(), st.y.tolist()
        hd, sp, bat = st.heading.tolist(), st.speed.tolist(), st.battery.tolist()
        self._write(TOPIC_POSES, ns, {"tick": tick, "t": t, "vehicles": [
            {"name": n, "x": x[i], "y": y[i], "heading": hd[i], "speed": sp[i],
             "battery": bat[i]} for i, n in enumerate(names)]})

        opts = sim.scenario.options
        Z, u, b = sim.Z.tolist(), sim.u.tolist(), sim.b.tolist()
        opt, und = sim.option.tolist(), sim.undecided.tolist()
        heard = sim.agent_census()
        c_sum, c_count = heard.opinion_sum.tolist(), heard.option_count.tolist()
        self._write(TOPIC_OPINIONS, ns, {"tick": tick, "t": t, "vehicles": [
            {"name": n, "z": Z[i], "u": u[i], "b": b[i], "option": opts[opt[i]],
             "option_index": opt[i], "undecided": und[i], "census": c_sum[i],
             "census_count": c_count[i]} for i, n in enumerate(names)]})

        res = sim.helm_result
        if res is not None:
            bnames = [bh.name for bh in sim.behaviors]
            active = [[bn for bn, on in zip(bnames, row, strict=True) if on]
                      for row in np.asarray(res.active, dtype=bool).tolist()]
        else:
            active = [[] for _ in names]
        dh, ds = sim.desired_heading.tolist(), sim.desired_speed.tolist()
        held, up, cut = sim.held.tolist(), sim.link_up.tolist(), sim.radio_cut.tolist()
        self._write(TOPIC_HELM, ns, {"tick": tick, "t": t, "vehicles": [
            {"name": n, "desired_heading": dh[i], "desired_speed": ds[i],
             "active_behaviors": active[i], "held": held[i], "link_up": up[i],
             "radio_cut": cut[i]} for i, n in enumerate(names)]})


        if t >= self._next_world_t - 1e-9:
            self._next_world_t = t + self.world_period
            world = sim.scenario.render(sim) or {}
            data = encode(world)
            if data != self._last_world:
                self._last_world = data
                self._world_doc, self._world_dirty = world, True
                self._write(TOPIC_WORLD, ns, {"tick": tick, "t": t, **world})
        if t >= self._next_scene_t - 1e-9:
            self._next_scene_t = t + self.scene_period
            entities = scene_fleet(sim, ns)
            if self._world_dirty:
                entities.append(scene_world(self._world_doc, ns))
                self._world_dirty = False
            self._write(TOPIC_SCENE, ns, {"deletions": [], "entities": entities})
        if t >= self._next_metrics_t - 1e-9:
            self._next_metrics_t = t + self.metrics_period
            metrics = sim.scenario.metrics(sim)
            changed, unchanged = split_unchanged(metrics, self._last_metrics)
            self._last_metrics = metrics
            self._write(TOPIC_METRICS, ns, {
                "tick": tick, "t": t, "census": sim.fleet_count(), "faults": dict(sim.faults),
                "metrics": changed, "unchanged": unchanged})


def split_unchanged(metrics: dict[str, Any], last: dict[str, Any]
                    ) -> tuple[dict[str, Any], list[str]]:
    """Split a scenario's metrics into what a /metrics message must carry and what it
    can name as unchanged.

    A scenario's lists and tables (HVU's decided intrusions, its battery-variance record)
    grow over a run and are mostly the same from one second to the next; writing them
    whole every second made the metrics channel grow with the square of the run's length.
    A list- or dict-valued metric equal to (an earlier copy of) its value in ``last``
    (the metrics last written) is left out and its key listed instead; scalars are
    always written.

    Returns:
        (the metrics to write, the keys left out, sorted).
    """
    changed: dict[str, Any] = {}
    unchanged: list[str] = []
    for key, value in metrics.items():
        previous = last.get(key)
        # The same object again may have been changed in place: only an equal copy counts.
        if (isinstance(value, (list, dict)) and previous is not value
                and previous == value):
            unchanged.append(key)
        else:
            changed[key] = value
    return changed, sorted(unchanged)


class FailedRecording:
    """Stands in for a :class:`Recorder` that could not be opened for a run.

    It records nothing, and exposes the same failure state as a recorder that failed
    mid-run (:attr:`error`, :attr:`failed`, :meth:`status`), so that the console can
    alert the operator instead of running unrecorded in silence.

    Args:
        intended: the file the run should have been recorded to.
        error: why it could not be (one line).
    """

    closed = True
    path: Path | None = None
    """None: nothing is being written (``intended`` is the file that was not made)."""

    def __init__(self, intended: Path, error: str) -> None:
        self.intended = intended
        self.files: list[Path] = []
        self.error: str | None = error
        self.error_t: float | None = 0.0
        self.bytes_written = 0

    @property
    def failed(self) -> bool:
        """Always True."""
        return True

    def on_tick(self, sim: Any) -> None:
        """Nothing is recorded."""

    def on_command(self, sim: Any, command: Command, error: str | BaseException | None = None,
                   ) -> None:
        """Nothing is recorded."""

    def on_alert(self, sim: Any, alert: Alert) -> None:
        """Nothing is recorded."""

    def flush(self) -> None:
        """Nothing to flush."""

    def close(self) -> None:
        """Nothing to close."""

    def status(self) -> RecordingStatus:
        """As :meth:`Recorder.status`: not recording, with the error."""
        return {"recording": False, "path": None, "files": [], "error": self.error,
                "error_t": self.error_t, "bytes": 0}


__all__ = [
    "FORMAT_VERSION",
    "SCHEMAS",
    "TICK_TOPICS",
    "TOPIC_ALERTS",
    "TOPIC_COMMANDS",
    "TOPIC_COMMS",
    "TOPIC_HELM",
    "TOPIC_META",
    "TOPIC_METRICS",
    "TOPIC_OPINIONS",
    "TOPIC_POSES",
    "TOPIC_RESET",
    "TOPIC_SCENE",
    "TOPIC_WORLD",
    "FailedRecording",
    "Recorder",
    "default_run_path",
    "edges_of",
    "encode",
    "heading_quaternion",
    "rgba",
    "run_meta",
    "scenario_info",
    "sim_time_ns",
    "split_unchanged",
]
