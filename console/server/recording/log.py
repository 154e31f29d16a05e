"""A whole recorded run in memory: :func:`open_log` reads a file into a :class:`RunLog`
(fleet arrays indexed by recorded tick, world/metrics/commands as lists, snapshots at any
sim time). Only ticks whose per-tick topics all arrived are kept."""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, cast

import numpy as np

from console.messages import (
    RenderData,
    Snapshot,
    VehicleRow,
    to_wire,
)
from console.runtime import fleet_count_of
from console.server.recording.recorder import (
    TICK_TOPICS,
    TOPIC_ALERTS,
    TOPIC_COMMANDS,
    TOPIC_COMMS,
    TOPIC_HELM,
    TOPIC_META,
    TOPIC_METRICS,
    TOPIC_OPINIONS,
    TOPIC_POSES,
    TOPIC_WORLD,
)
from console.server.recording.scan import (
    _DECODE_ERRORS,
    LogError,
    LogMessage,
    ReadReport,
    _decode,
    _Scan,
    iter_messages,
)

# -- the run log -----------------------------------------------------------------------------

@dataclass
class RunLog:
    """A recorded run, with the per-tick fleet state as arrays.

    Attributes:
        path: the file read.
        meta: the ``/run/meta`` document (scenario, config, seed, dt, vehicles, …).
        complete: True if the file was closed properly (summary and footer present).
        ticks: recorded tick numbers (T,), increasing; ``t`` their sim times (s).
        x, y, heading, speed, battery: (T, N) pose arrays (m, m, deg, m/s, fraction).
        z, b: (T, N, N_o) opinions and inputs (1/s); u: (T, N) attention (1/s).
        option: (T, N) option index; undecided: (T, N) bool.
        census, census_count: (T, N, N_o) each vehicle's own census (the paper's: Σ_k
            a_ik z_kj and the reports per option in its inbox); NaN at ticks recorded
            without it (files made before it was recorded).
        desired_heading, desired_speed: (T, N) helm output (deg, m/s).
        held, link_up, radio_cut: (T, N) bool; degree: (T, N) int; connected: (T,) bool.
        active: per tick, per vehicle, the active behavior names.
        edges: per tick, the undirected comm-graph edges as an (E, 2) int array, i < j.
        world: (t, render document) pairs in time order.
        metrics: ``/metrics`` documents in time order.
        commands: ``/operator/commands`` documents in file order.
        alerts: ``/operator/alerts`` documents (:class:`~console.messages.Alert`, each
            raise and each clear) in file order.
        report: how much of the file read back (:class:`ReadReport`): whether it was
            cut short or damaged, and how many messages were recovered.
    """

    path: Path
    meta: dict[str, Any]
    complete: bool
    ticks: np.ndarray
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    battery: np.ndarray
    z: np.ndarray
    u: np.ndarray
    b: np.ndarray
    option: np.ndarray
    undecided: np.ndarray
    census: np.ndarray
    census_count: np.ndarray
    desired_heading: np.ndarray
    desired_speed: np.ndarray
    held: np.ndarray
    link_up: np.ndarray
    radio_cut: np.ndarray
    degree: np.ndarray
    connected: np.ndarray
    active: list[list[tuple[str, ...]]]
    edges: list[np.ndarray]
    world: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    metrics: list[dict[str, Any]] = field(default_factory=list)
    commands: list[dict[str, Any]] = field(default_factory=list)
    alerts: list[dict[str, Any]] = field(default_factory=list)
    report: ReadReport = field(default_factory=ReadReport)

    @property
    def damaged(self) -> bool:
        """True if parts of the file did not read back (see :attr:`report`)."""
        return self.report.damaged

    def __post_init__(self) -> None:
        # lookup keys for snapshot_at, which the viewer calls at its frame rate
        self._world_t = [w[0] for w in self.world]
        self._metrics_t = [m.get("t", 0.0) for m in self.metrics]
        self._commands_t = [c.get("t", 0.0) for c in self.commands]

    def alerts_until(self, t: float) -> list[dict[str, Any]]:
        """The operator alerts as they stood at sim time t (s): each alert raised by
        then, in its latest recorded state (cleared only if it was cleared by then),
        oldest first."""
        state: dict[int, dict[str, Any]] = {}
        for a in self.alerts:
            at = a.get("t_sim", 0.0) if a.get("active") else a.get("cleared_t_sim") or 0.0
            if a.get("t_sim", 0.0) > t + 1e-9:
                continue
            if at > t + 1e-9:  # cleared later: as it was before the clear
                a = {**a, "active": True, "cleared_t_sim": None, "cleared_wall_time": None}
            state[int(a.get("id", 0))] = a
        return [state[k] for k in sorted(state)]

    def commands_until(self, t: float) -> list[dict[str, Any]]:
        """The recorded commands applied at or before sim time t (s), in order."""
        return self.commands[: bisect.bisect_right(self._commands_t, t + 1e-9)]

    @property
    def names(self) -> list[str]:
        """Vehicle names in fleet order."""
        return [v["name"] for v in self.meta["vehicles"]]

    @property
    def options(self) -> list[str]:
        """Option names in opinion-vector order."""
        return list(self.meta["options"])

    @property
    def duration(self) -> float:
        """Sim time of the last recorded tick (s)."""
        return float(self.t[-1]) if len(self.t) else 0.0

    @property
    def start(self) -> float:
        """Sim time of the first recorded tick (s)."""
        return float(self.t[0]) if len(self.t) else 0.0

    def __len__(self) -> int:
        return len(self.ticks)

    def messages(self, topic: str) -> Iterator[LogMessage]:
        """The decoded messages of one topic, read again from the file."""
        return iter_messages(self.path, topic)

    def index_at(self, t: float) -> int:
        """Index of the last recorded tick at or before sim time t (clamped to the log)."""
        if not len(self.t):
            raise LogError(f"{self.path} holds no complete tick")
        k = int(np.searchsorted(self.t, t + 1e-9, side="right")) - 1
        return min(max(k, 0), len(self.t) - 1)

    def snapshot_message(self, t: float) -> Snapshot:
        """The console snapshot (as ``Simulation.snapshot_message``) at sim time t (s)."""
        k = self.index_at(t)
        tk = float(self.t[k])
        opts, meta = self.options, self.meta
        fleet = [VehicleRow(
            name=name, index=i, model=meta["vehicles"][i].get("model", ""),
            x=float(self.x[k, i]), y=float(self.y[k, i]),
            heading=float(self.heading[k, i]), speed=float(self.speed[k, i]),
            battery=float(self.battery[k, i]),
            option=opts[int(self.option[k, i])], option_index=int(self.option[k, i]),
            undecided=bool(self.undecided[k, i]),
            z=self.z[k, i].tolist(), u=float(self.u[k, i]), b=self.b[k, i].tolist(),
            desired_heading=float(self.desired_heading[k, i]),
            desired_speed=float(self.desired_speed[k, i]),
            link_up=bool(self.link_up[k, i]), radio_cut=bool(self.radio_cut[k, i]),
            held=bool(self.held[k, i]), degree=int(self.degree[k, i]),
            active_behaviors=list(self.active[k][i]),
            census=_recorded(self.census[k, i]),
            census_count=_recorded(self.census_count[k, i]),
        ) for i, name in enumerate(self.names)]
        km = bisect.bisect_right(self._metrics_t, tk + 1e-9) - 1
        metric = self.metrics[km] if km >= 0 else None
        return Snapshot(
            scenario=meta["scenario"], seed=meta["seed"], t=tk, tick=int(self.ticks[k]),
            dt=meta["dt"], options=list(opts),
            option_colors=list(meta.get("option_colors", [])), fleet=fleet,
            edges=self.edges[k].tolist(),
            census=fleet_count_of(self.option[k], self.undecided[k], opts,
                             counted=self.link_up[k]),
            connected=bool(self.connected[k]), world=self._world_at(tk),
            faults=dict(metric.get("faults", {})) if metric else {},
            metrics=dict(metric.get("metrics", {})) if metric else {},
        )

    def snapshot_at(self, t: float) -> dict[str, Any]:
        """:meth:`snapshot_message` at sim time t (s) as plain JSON-able data."""
        wire: dict[str, Any] = to_wire(self.snapshot_message(t))
        return wire

    def _world_at(self, t: float) -> RenderData:
        """Render data at t: the last record, objects moved linearly toward the next one.

        The world is recorded about once a second (rendering costs more than a tick), so
        moving objects (intruders, the HVU) are interpolated by name for a smooth replay.
        The recorded JSON is taken to be what ``Scenario.render`` wrote (the recorder's
        /world schema).
        """
        return cast(RenderData, self._world_dict_at(t))

    def _world_dict_at(self, t: float) -> dict[str, Any]:
        if not self.world:
            return {}
        k = bisect.bisect_right(self._world_t, t + 1e-9) - 1
        if k < 0:
            return dict(self.world[0][1])
        t0, w0 = self.world[k]
        out = dict(w0)
        if k + 1 >= len(self.world) or t <= t0:
            return out
        t1, w1 = self.world[k + 1]
        nxt = {o.get("name"): o for o in w1.get("objects", []) if isinstance(o, dict)}
        a = (t - t0) / (t1 - t0)
        objects = []
        for o in w0.get("objects", []):
            o2 = nxt.get(o.get("name")) if isinstance(o, dict) else None
            if o2 is None or not all(isinstance(o.get(q), int | float) and
                                     isinstance(o2.get(q), int | float) for q in ("x", "y")):
                objects.append(o)
                continue
            moved = dict(o)
            moved["x"] = o["x"] + a * (o2["x"] - o["x"])
            moved["y"] = o["y"] + a * (o2["y"] - o["y"])
            h0, h1 = o.get("heading"), o2.get("heading")
            if isinstance(h0, int | float) and isinstance(h1, int | float):
                moved["heading"] = (h0 + a * ((h1 - h0 + 180.0) % 360.0 - 180.0)) % 360.0
            objects.append(moved)
        out["objects"] = objects
        return out


_WORLD_SKIP = ("tick", "t")


def open_log(path: str | Path) -> RunLog:
    """Read a recorded run (complete or cut short by a crash) into a :class:`RunLog`.

    Streams the file once, turning each tick into array rows as soon as all its per-tick
    topics have arrived, so memory stays near the size of the arrays (a 30-minute,
    7-vehicle run is a few tens of MB). Ticks missing a topic (cut off by a crash) are
    dropped.

    Raises:
        LogError: the file does not exist, is not MCAP, or has no ``/run/meta``.
    """
    p = Path(path)
    if not p.is_file():
        raise LogError(f"no such log file: {p}")
    with open(p, "rb") as f:
        magic = f.read(8)
    if magic != b"\x89MCAP0\r\n":
        raise LogError(f"{p} is not an MCAP file")
    scan = _Scan(p, {TOPIC_META, TOPIC_WORLD, TOPIC_METRICS, TOPIC_COMMANDS, TOPIC_COMMS,
                     TOPIC_ALERTS, *TICK_TOPICS})
    comms: dict[str, Any] | None = None  # the graph holds until the next message
    meta: dict[str, Any] | None = None
    rows = _Rows(_ROWS_BLOCK)
    pending: dict[int, dict[str, dict[str, Any]]] = {}
    world: list[tuple[float, dict[str, Any]]] = []
    metrics: list[dict[str, Any]] = []
    commands: list[dict[str, Any]] = []
    alerts: list[dict[str, Any]] = []
    n_tick_topics = len(TICK_TOPICS)
    for topic, _t, data in scan:
        try:
            doc = _decode(data)
        except _DECODE_ERRORS:
            continue
        if topic in TICK_TOPICS:
            tick = int(doc["tick"])
            got = pending.setdefault(tick, {})
            got[topic] = doc
            if len(got) == n_tick_topics:
                rows.add(tick, pending.pop(tick), comms)
        elif topic == TOPIC_COMMS:
            comms = doc
        elif topic == TOPIC_META and meta is None:
            meta = doc
        elif topic == TOPIC_WORLD:
            world.append((float(doc["t"]),
                          {k: v for k, v in doc.items() if k not in _WORLD_SKIP}))
        elif topic == TOPIC_METRICS:
            metrics.append(doc)
        elif topic == TOPIC_COMMANDS:
            commands.append(doc)
        elif topic == TOPIC_ALERTS:
            alerts.append(doc)
    if meta is None and scan.meta_json is not None:  # the message was lost, the header not
        try:
            meta = _decode(scan.meta_json.encode())
        except _DECODE_ERRORS:
            meta = None
    if not isinstance(meta, dict) or not _meta_ok(meta):
        rep = scan.report
        if rep.damaged:
            raise LogError(f"{p} is damaged beyond use: its run header ({TOPIC_META}) did "
                           f"not survive ({rep.note()})")
        raise LogError(f"{p} has no {TOPIC_META} message: not a cbpa run log")
    world.sort(key=lambda w: w[0])
    metrics.sort(key=lambda m: m.get("t", 0.0))
    carry_forward(metrics)
    log = rows.build(p, meta, scan.complete, world, metrics, commands)
    log.alerts = alerts
    log.report = scan.report
    return log


def carry_forward(metrics: list[dict[str, Any]]) -> None:
    """Put back, in time order, the metric values a /metrics message names as unchanged.

    The recorder leaves out list- and dict-valued metrics equal to their last recorded
    value (see :func:`console.server.recording.recorder.split_unchanged`); each such key
    takes the value of the latest earlier message that carried it (shared, not copied).
    In a damaged log whose earlier message was lost the key stays absent. Logs written
    before this carry no ``unchanged`` list and pass through as they are.
    """
    last: dict[str, Any] = {}
    for doc in metrics:
        values = doc.get("metrics")
        if not isinstance(values, dict):
            continue
        keys = doc.pop("unchanged", None)
        if isinstance(keys, list):
            for key in keys:
                if isinstance(key, str) and key in last and key not in values:
                    values[key] = last[key]
        last.update(values)


def _meta_ok(meta: dict[str, Any]) -> bool:
    """Whether a run header has what reading the ticks needs (vehicles, options)."""
    vehicles, options = meta.get("vehicles"), meta.get("options")
    return (isinstance(vehicles, list) and isinstance(options, list)
            and all(isinstance(v, dict) and "name" in v for v in vehicles))


#: Ticks per packed block while reading (bounds the Python-object peak of open_log).
_ROWS_BLOCK = 1024


class _Rows:
    """Per-tick rows accumulated while a log streams past, packed into arrays in blocks.

    Python lists of floats cost ~4× the memory of arrays, so every ``block`` ticks the
    rows become arrays; edges go to one flat list and become per-tick views at the end.
    """

    _FIELDS = ("t", "poses", "z", "b", "u", "option", "flags", "helm", "degree",
               "connected", "census")
    _DTYPES: ClassVar[dict[str, Any]] = {"option": np.int64, "flags": bool,
                                         "degree": np.int64, "connected": bool}

    def __init__(self, block: int = 1024) -> None:
        self.block = block
        self.ticks: list[int] = []
        self.rows: dict[str, list[Any]] = {f: [] for f in self._FIELDS}
        self.blocks: dict[str, list[np.ndarray]] = {f: [] for f in self._FIELDS}
        self.active: list[list[tuple[str, ...]]] = []
        self.edges_flat: list[int] = []
        self.edge_counts: list[int] = []
        self._shared: dict[tuple[str, ...], tuple[str, ...]] = {}  # one per behavior set

    def add(self, tick: int, docs: dict[str, dict[str, Any]],
            comms: dict[str, Any] | None) -> None:
        pz, op, hm = docs[TOPIC_POSES], docs[TOPIC_OPINIONS], docs[TOPIC_HELM]
        cm: dict[str, Any] = comms if comms is not None else {
            "edges": [], "degree": [0] * len(pz["vehicles"]), "connected": False}
        num, rows = _num, self.rows
        ov, hv = op["vehicles"], hm["vehicles"]
        self.ticks.append(tick)
        rows["t"].append(float(pz["t"]))
        rows["poses"].append([[num(v["x"]), num(v["y"]), num(v["heading"]),
                               num(v["speed"]), num(v["battery"])] for v in pz["vehicles"]])
        rows["z"].append([v["z"] for v in ov])
        rows["b"].append([v["b"] for v in ov])
        rows["u"].append([v["u"] for v in ov])
        rows["option"].append([v["option_index"] for v in ov])
        rows["census"].append([_census_row(v, len(v["z"])) for v in ov])
        rows["flags"].append([[o["undecided"], h["held"], h["link_up"], h["radio_cut"]]
                              for o, h in zip(ov, hv, strict=True)])
        rows["helm"].append([[num(h["desired_heading"]), num(h["desired_speed"])]
                             for h in hv])
        rows["degree"].append(cm["degree"])
        rows["connected"].append(bool(cm["connected"]))
        shared = self._shared
        self.active.append([shared.setdefault(a, a) for a in
                            (tuple(h["active_behaviors"]) for h in hv)])
        edges = cm["edges"]
        self.edge_counts.append(len(edges))
        for e in edges:
            self.edges_flat.extend(e)
        if len(rows["t"]) >= self.block:
            self._pack()

    def _pack(self) -> None:
        for f in self._FIELDS:
            if self.rows[f]:
                self.blocks[f].append(np.asarray(self.rows[f],
                                                 dtype=self._DTYPES.get(f, float)))
                self.rows[f] = []

    def build(self, p: Path, meta: dict[str, Any], complete: bool,
              world: list[tuple[float, dict[str, Any]]], metrics: list[dict[str, Any]],
              commands: list[dict[str, Any]]) -> RunLog:
        self._pack()
        n, no, T = len(meta["vehicles"]), len(meta["options"]), len(self.ticks)
        shapes = {"t": (), "poses": (n, 5), "z": (n, no), "b": (n, no), "u": (n,),
                  "option": (n,), "flags": (n, 4), "helm": (n, 2), "degree": (n,),
                  "connected": (), "census": (n, 2, no)}
        ticks = np.asarray(self.ticks, dtype=np.int64)
        order = np.argsort(ticks, kind="stable")
        a: dict[str, np.ndarray] = {}
        for f, shape in shapes.items():
            dtype = self._DTYPES.get(f, float)
            parts = [b.reshape((len(b), *shape)) for b in self.blocks[f]]
            a[f] = (np.concatenate(parts) if parts else np.zeros((0, *shape), dtype))[order]
        flat = np.asarray(self.edges_flat, dtype=np.int32).reshape(-1, 2)
        starts = np.concatenate([[0], np.cumsum(self.edge_counts, dtype=np.int64)])
        edges = [flat[starts[k]:starts[k + 1]] for k in range(T)]
        poses, flags, helm = a["poses"], a["flags"], a["helm"]
        return RunLog(
            path=p, meta=meta, complete=complete, ticks=ticks[order], t=a["t"],
            x=poses[:, :, 0], y=poses[:, :, 1], heading=poses[:, :, 2],
            speed=poses[:, :, 3], battery=poses[:, :, 4], z=a["z"], u=a["u"], b=a["b"],
            option=a["option"], undecided=flags[:, :, 0],
            census=a["census"][:, :, 0], census_count=a["census"][:, :, 1],
            desired_heading=helm[:, :, 0], desired_speed=helm[:, :, 1],
            held=flags[:, :, 1], link_up=flags[:, :, 2], radio_cut=flags[:, :, 3],
            degree=a["degree"], connected=a["connected"],
            active=[self.active[k] for k in order], edges=[edges[k] for k in order],
            world=world, metrics=metrics, commands=commands,
        )


def _census_row(v: dict[str, Any], n_options: int) -> list[list[float]]:
    """A recorded vehicle's [census, census_count], NaN when the file has none (made
    before the census was recorded) or it does not fit the options."""
    c, k = v.get("census"), v.get("census_count")
    if (isinstance(c, list) and isinstance(k, list) and len(c) == len(k) == n_options
            and all(isinstance(x, int | float) for x in (*c, *k))):
        return [c, k]
    return [[math.nan] * n_options] * 2


def _recorded(row: np.ndarray) -> list[float] | None:
    """A census row as the snapshot carries it: None where it was not recorded."""
    return None if np.isnan(row).any() else row.tolist()


def _num(v: Any) -> float:
    """A recorded number (null for a non-finite value) as a float."""
    return math.nan if v is None else float(v)
