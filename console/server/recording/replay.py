"""Read recorded runs (MCAP), re-run them deterministically, and serve them to the console.

* :func:`open_log` reads a whole run into a :class:`RunLog` (fleet arrays indexed by
  recorded tick, world/metrics/commands as lists). It reads the records in order and
  does not need the summary section: a file whose run was killed is read up to its last
  whole chunk, and a damaged file loses only the chunks that fail their CRC (the rest
  is recovered, and :class:`ReadReport` says how much). Only ticks whose per-tick
  topics all arrived are kept.
* :func:`iter_messages` yields decoded messages of chosen topics, with the same tolerance.
* :func:`verify_log` rebuilds the scenario from the log's ``/run/meta``, re-applies the
  recorded operator commands before the ticks they preceded, and compares opinions.
* :class:`ReplaySource` is a ``SnapshotSource`` for the console UI: snapshots of the log at
  a timeline position that plays, pauses, changes speed and seeks.
"""

from __future__ import annotations

import bisect
import concurrent.futures
import dataclasses
import io
import json
import math
import mmap
import os
import re
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, cast

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Statistics
from mcap.stream_reader import breakup_chunk

from console.commands import (
    Command,
    CommandError,
    Pause,
    Reset,
    Resume,
    Step,
    Warp,
    command_from_dict,
)
from console.messages import (
    EVENTS_IN_SNAPSHOT,
    ClockState,
    Event,
    PublishedSnapshot,
    RenderData,
    ReplayState,
    ScenarioInfo,
    Snapshot,
    VehicleRow,
    to_wire,
)
from console.runtime import MODEL_VERSION, SimulatedBackend, census_of
from console.server.recording.recorder import (
    TICK_TOPICS,
    TOPIC_COMMANDS,
    TOPIC_COMMS,
    TOPIC_HELM,
    TOPIC_META,
    TOPIC_METRICS,
    TOPIC_OPINIONS,
    TOPIC_POSES,
    TOPIC_WORLD,
    scenario_info,
)

try:  # msgspec (a viser dependency) decodes several times faster than json
    import msgspec

    _decode: Callable[[bytes], Any] = msgspec.json.decode
    _DECODE_ERRORS: tuple[type[BaseException], ...] = (ValueError, msgspec.DecodeError)
except ImportError:  # pragma: no cover - viser always brings msgspec
    _decode = json.loads
    _DECODE_ERRORS = (ValueError,)

#: Replay speeds the viewer accepts (× sim time per wall time).
SPEED_MIN, SPEED_MAX = 0.25, 20.0


class LogError(ValueError):
    """The file is not a cbpa run log (or holds no run header)."""


# -- low-level reading -----------------------------------------------------------------------

@dataclass(frozen=True)
class LogMessage:
    """One decoded message: topic, log time (ns, = sim time) and its JSON document."""

    topic: str
    log_time: int
    data: dict[str, Any]


MCAP_MAGIC = b"\x89MCAP0\r\n"
_OPCODES = frozenset(range(0x01, 0x11))
_CHUNK_FIXED = 8 + 8 + 8 + 4 + 4  # start, end, uncompressed size, crc, compression length
_MAX_CHUNK = 1 << 31
"""Largest uncompressed chunk the reader believes (bytes); the writer keeps them small."""


@dataclass
class ReadReport:
    """How much of a log file could be read, and what was wrong with the rest.

    Attributes:
        complete: the file is whole (footer present) and every record read back intact.
        truncated: the file ends before its footer (a run killed before the writer
            finished, or a live file): read up to its last whole chunk.
        damaged_regions: stretches of the file that did not read back (a chunk failing
            its CRC or decompression, a record whose header is not valid); each was
            skipped up to the next valid chunk.
        skipped_bytes: bytes in those stretches (bytes).
        chunks: chunks read intact; ``chunks_expected`` the file's own count, if its
            statistics could be read (else None).
        messages: messages recovered (read from intact chunks, on a known channel), every
            topic; ``messages_expected`` the file's own count, if its statistics could
            be read (else None).
        unknown_channel: messages dropped because their channel record was lost.
    """

    complete: bool = False
    truncated: bool = False
    damaged_regions: int = 0
    skipped_bytes: int = 0
    chunks: int = 0
    chunks_expected: int | None = None
    messages: int = 0
    messages_expected: int | None = None
    unknown_channel: int = 0

    @property
    def damaged(self) -> bool:
        """True if some part of the file could not be read (other than a cut-off end)."""
        return self.damaged_regions > 0 or self.unknown_channel > 0

    def note(self) -> str:
        """One line on what was lost, or "" for a complete file."""
        if self.complete:
            return ""
        if not self.damaged:
            return "cut short: no summary, read up to the last whole chunk"
        of = f" of {self.messages_expected:,}" if self.messages_expected is not None else ""
        parts = [f"damaged: recovered {self.messages:,}{of} messages",
                 f"{self.damaged_regions} unreadable stretch"
                 f"{'es' if self.damaged_regions != 1 else ''} "
                 f"({self.skipped_bytes:,} bytes) skipped"]
        if self.unknown_channel:
            parts.append(f"{self.unknown_channel:,} messages of lost channels dropped")
        if self.truncated:
            parts.append("and the file is cut short")
        return "; ".join(parts)


def _summary_hints(f: Any) -> tuple[dict[int, str], Any]:
    """Channel topics and statistics from the summary section, if it reads back.

    The summary repeats every channel record, so messages whose channel record (in the
    first chunk) was lost can still be placed. Returns ``({}, None)`` when it is missing
    or unreadable.
    """
    try:
        summary = make_reader(f).get_summary()
    except Exception:  # a damaged summary is only a missing hint
        return {}, None
    if summary is None:
        return {}, None
    topics = {cid: ch.topic for cid, ch in summary.channels.items()
              if isinstance(ch.topic, str)}
    return topics, summary.statistics


class _Scan:
    """The raw messages of a log in file order, read lazily, recovering what it can.

    A linear scan of the records, which does not trust the summary section: every chunk
    is checked against its CRC, and a chunk or record that does not read back is
    skipped up to the next chunk that does (found by its header and CRC), so a file with
    a few damaged bytes loses only the chunks they hit. A file cut short ends at its
    last whole chunk. ``report`` says how much was read once the scan is exhausted.
    """

    def __init__(self, path: Path, topics: set[str] | None = None) -> None:
        self.path = path
        self.topics = topics
        self.report = ReadReport()
        self.meta_json: str | None = None  # the ``cbpa.run`` metadata record, if read

    @property
    def complete(self) -> bool:
        """True once a whole, undamaged file has been read to its end."""
        return self.report.complete

    def __iter__(self) -> Iterator[tuple[str, int, bytes]]:
        self.report = rep = ReadReport()
        with open(self.path, "rb") as f:
            hints, stats = _summary_hints(f)
            if stats is not None:
                rep.messages_expected = int(stats.message_count)
                rep.chunks_expected = int(stats.chunk_count)
            size = os.fstat(f.fileno()).st_size
            if size <= len(MCAP_MAGIC):
                rep.truncated = True
                return
            buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
            try:
                yield from self._walk(buf, hints)
            finally:
                buf.close()

    def _walk(self, buf: Any, hints: dict[int, str]) -> Iterator[tuple[str, int, bytes]]:
        rep, want, n = self.report, self.topics, len(buf)
        footer_at = n - len(MCAP_MAGIC) - (9 + 20)
        whole = (footer_at > 0 and buf[n - len(MCAP_MAGIC):] == MCAP_MAGIC
                 and buf[footer_at] == 0x02
                 and int.from_bytes(buf[footer_at + 1:footer_at + 9], "little") == 20)
        verified: dict[int, str] = {}  # channel records read from CRC-checked chunks
        pos = len(MCAP_MAGIC) if buf[:len(MCAP_MAGIC)] == MCAP_MAGIC else 0
        end_of_records = footer_at + 29 if whole else n
        while pos < end_of_records:
            rec = _record_at(buf, pos, end_of_records)
            records: list[Any] | None = None
            if rec is not None:
                op, nxt = rec
                if op == 0x06:  # Chunk
                    records = _chunk_records(buf[pos + 9:nxt])
                    if records is None:
                        rec = None  # fails its CRC or decompression: damaged
                elif op == 0x0C:  # Metadata: the run header, kept in case /run/meta is lost
                    self._metadata(buf[pos + 9:nxt], hints)
                elif op == 0x04:  # a Channel outside chunks (the summary repeats them)
                    ch = _parse(Channel, buf[pos + 9:nxt])
                    if ch is not None:
                        hints.setdefault(ch.id, ch.topic)
                elif op == 0x0B and rep.messages_expected is None:  # Statistics
                    st = _parse(Statistics, buf[pos + 9:nxt])
                    if st is not None:
                        rep.messages_expected = int(st.message_count)
                        rep.chunks_expected = int(st.chunk_count)
            if rec is None:
                resume = _next_anchor(buf, pos + 1, end_of_records)
                if resume is None:  # nothing readable follows: cut short, or damaged
                    if whole or _looks_damaged(buf, pos, end_of_records):
                        rep.damaged_regions += 1
                        rep.skipped_bytes += end_of_records - pos
                    break
                rep.damaged_regions += 1
                rep.skipped_bytes += resume - pos
                pos = resume
                continue
            pos = nxt
            if records is None:
                continue
            rep.chunks += 1
            for r in records:
                if isinstance(r, Message):
                    topic = verified.get(r.channel_id) or hints.get(r.channel_id)
                    if topic is None:
                        rep.unknown_channel += 1
                        continue
                    rep.messages += 1
                    if want is None or topic in want:
                        yield topic, r.log_time, r.data
                elif isinstance(r, Channel):
                    verified[r.id] = r.topic
        rep.truncated = not whole
        rep.complete = whole and not rep.damaged

    def _metadata(self, payload: bytes, hints: dict[int, str]) -> None:
        """Keep the ``cbpa.run`` record: the run header, and the channel ids of its topics
        (a third copy of the channel map, beside the first chunk and the summary)."""
        md = _parse(Metadata, payload)
        if md is None or md.name != "cbpa.run" or self.meta_json is not None:
            return
        self.meta_json = md.metadata.get("meta")
        try:
            channels = _decode(md.metadata.get("channels", "{}").encode())
        except _DECODE_ERRORS:
            return
        if isinstance(channels, dict):
            for topic, cid in channels.items():
                if isinstance(cid, int) and isinstance(topic, str):
                    hints.setdefault(cid, topic)


def _record_at(buf: Any, pos: int, limit: int) -> tuple[int, int] | None:
    """``(opcode, end)`` of a plausible record header at ``pos`` that ends by ``limit``."""
    if pos + 9 > limit:
        return None
    op = buf[pos]
    length = int.from_bytes(buf[pos + 1:pos + 9], "little")
    end = pos + 9 + length
    if op not in _OPCODES or end > limit:
        return None
    return op, end


def _parse(kind: Any, payload: bytes) -> Any:
    """The record of type ``kind`` in ``payload``, or None if it does not parse."""
    try:
        return kind.read(ReadDataStream(io.BytesIO(payload)))
    except Exception:  # a damaged record is simply not there
        return None


def _chunk_records(payload: bytes) -> list[Any] | None:
    """The records of a chunk whose fields fill it exactly and whose CRC matches."""
    if len(payload) < _CHUNK_FIXED + 8:
        return None
    usize = int.from_bytes(payload[16:24], "little")
    crc = int.from_bytes(payload[24:28], "little")
    clen = int.from_bytes(payload[28:32], "little")
    if usize > _MAX_CHUNK or clen > 8 or len(payload) < _CHUNK_FIXED + clen + 8:
        return None
    comp = payload[32:32 + clen]
    dlen = int.from_bytes(payload[32 + clen:40 + clen], "little")
    if comp not in (b"", b"zstd", b"lz4") or _CHUNK_FIXED + clen + 8 + dlen != len(payload):
        return None
    if crc == 0:
        return None  # no CRC to trust: cannot tell intact data from damaged
    chunk = Chunk(compression=comp.decode(), data=payload[40 + clen:],
                  message_start_time=int.from_bytes(payload[0:8], "little"),
                  message_end_time=int.from_bytes(payload[8:16], "little"),
                  uncompressed_crc=crc, uncompressed_size=usize)
    try:
        return breakup_chunk(chunk, validate_crc=True)
    except Exception:  # CRC mismatch, bad compression, bad records
        return None


_ANCHOR = re.compile(rb"[\x06\x0f]")
"""Opcodes to resume at after damage: Chunk, and Data End (the summary follows it)."""


def _next_anchor(buf: Any, start: int, limit: int) -> int | None:
    """Offset of the next record to resume reading at after damage, or None.

    That is the next chunk that reads back intact (its header fills it exactly and its
    CRC matches), or the Data End record that closes the data section (four bytes long,
    with a valid record header after it).
    """
    for m in _ANCHOR.finditer(buf, start, limit):
        pos = m.start()
        rec = _record_at(buf, pos, limit)
        if rec is None:
            continue
        op, end = rec
        if op == 0x06:
            if _chunk_records(buf[pos + 9:end]) is not None:
                return pos
        elif end - pos == 9 + 4 and _record_at(buf, end, limit) is not None:
            return pos
    return None


def _looks_damaged(buf: Any, pos: int, limit: int) -> bool:
    """Whether an unreadable tail is damage rather than a record cut off by the end.

    A record cut off by a crash has a valid header whose length runs past the end of
    the file; anything else (an unknown opcode, a whole chunk that fails its CRC) is
    damage.
    """
    if pos + 9 > limit:
        return False  # too short to hold a header: cut off
    op = buf[pos]
    length = int.from_bytes(buf[pos + 1:pos + 9], "little")
    return op not in _OPCODES or pos + 9 + length <= limit


def iter_messages(path: str | Path, topics: Iterable[str] | str | None = None,
                  ) -> Iterator[LogMessage]:
    """Decoded messages of ``topics`` (all if None) in file order, tolerating truncation
    and damage (the messages of chunks that do not read back are skipped)."""
    p = Path(path)
    if not p.is_file():
        raise LogError(f"no such log file: {p}")
    want = {topics} if isinstance(topics, str) else (set(topics) if topics else None)
    for topic, t, data in _Scan(p, want):
        try:
            doc = _decode(data)
        except _DECODE_ERRORS:
            continue
        yield LogMessage(topic, t, doc)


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
        desired_heading, desired_speed: (T, N) helm output (deg, m/s).
        held, link_up, radio_cut: (T, N) bool; degree: (T, N) int; connected: (T,) bool.
        active: per tick, per vehicle, the active behavior names.
        edges: per tick, the undirected comm-graph edges as an (E, 2) int array, i < j.
        world: (t, render document) pairs in time order.
        metrics: ``/metrics`` documents in time order.
        commands: ``/operator/commands`` documents in file order.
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
        ) for i, name in enumerate(self.names)]
        km = bisect.bisect_right(self._metrics_t, tk + 1e-9) - 1
        metric = self.metrics[km] if km >= 0 else None
        return Snapshot(
            scenario=meta["scenario"], seed=meta["seed"], t=tk, tick=int(self.ticks[k]),
            dt=meta["dt"], options=list(opts),
            option_colors=list(meta.get("option_colors", [])), fleet=fleet,
            edges=self.edges[k].tolist(),
            census=census_of(self.option[k], self.undecided[k], opts),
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
                     *TICK_TOPICS})
    comms: dict[str, Any] | None = None  # the graph holds until the next message
    meta: dict[str, Any] | None = None
    rows = _Rows(_ROWS_BLOCK)
    pending: dict[int, dict[str, dict[str, Any]]] = {}
    world: list[tuple[float, dict[str, Any]]] = []
    metrics: list[dict[str, Any]] = []
    commands: list[dict[str, Any]] = []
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
    log = rows.build(p, meta, scan.complete, world, metrics, commands)
    log.report = scan.report
    return log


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
               "connected")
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
                  "connected": ()}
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
            desired_heading=helm[:, :, 0], desired_speed=helm[:, :, 1],
            held=flags[:, :, 1], link_up=flags[:, :, 2], radio_cut=flags[:, :, 3],
            degree=a["degree"], connected=a["connected"],
            active=[self.active[k] for k in order], edges=[edges[k] for k in order],
            world=world, metrics=metrics, commands=commands,
        )


def _num(v: Any) -> float:
    """A recorded number (null for a non-finite value) as a float."""
    return math.nan if v is None else float(v)


# -- deterministic re-run --------------------------------------------------------------------

@dataclass(frozen=True)
class VerifyResult:
    """The outcome of re-running a log.

    Attributes:
        ok: True when every compared tick matches within ``tolerance``.
        ticks_compared: recorded ticks compared.
        max_dz: largest |Δz| over all ticks, agents and options.
        max_du: largest |Δu|.
        max_dpos: largest |Δx|, |Δy| (m), informative.
        option_mismatches: (tick, agent) pairs whose option differed.
        first_bad_tick: the first tick beyond tolerance, or None.
        commands_applied: operator commands re-applied.
        tolerance: the tolerance used.
        reason: why verification could not run or failed, in words.
    """

    ok: bool
    ticks_compared: int
    max_dz: float
    max_du: float
    max_dpos: float
    option_mismatches: int
    first_bad_tick: int | None
    commands_applied: int
    tolerance: float
    reason: str = ""


def rebuild_scenario(meta: dict[str, Any]) -> Any:
    """A fresh scenario of the recorded name and config."""
    from console.scenarios import scenario_class
    from console.scenarios.config import build

    cls = scenario_class(meta["scenario"])
    return cls(build(cls.Config, meta["config"]))


def rebuild_simulation(meta: dict[str, Any]) -> Any:
    """A fresh simulation of the recorded scenario, config, seed, dt and substeps."""
    from console.runtime import Simulation

    return Simulation(rebuild_scenario(meta), seed=int(meta["seed"]), dt=float(meta["dt"]),
                      nod_substeps=int(meta.get("nod_substeps", 1)))


def verify_log(log: RunLog, *, tolerance: float = 1e-9,
               progress: Callable[[float], None] | None = None) -> VerifyResult:
    """Re-run ``log`` from its seed, config and commands; compare opinions per tick.

    Accepted non-clock commands are applied, in recorded order, just before the tick
    that followed them (``sim.tick_count`` equal to the recorded ``tick``).
    """
    if not (math.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance must be a non-negative number, got {tolerance}")
    meta = log.meta

    def fail(reason: str, **kw: Any) -> VerifyResult:
        base: dict[str, Any] = dict(
            ok=False, ticks_compared=0, max_dz=math.nan, max_du=math.nan, max_dpos=math.nan,
            option_mismatches=0, first_bad_tick=None, commands_applied=0,
            tolerance=tolerance, reason=reason)
        base.update(kw)
        return VerifyResult(**base)

    recorded_model = int(meta.get("model_version", 1))
    if recorded_model != MODEL_VERSION:
        return fail(f"recorded with model version {recorded_model} (cbpa "
                    f"{meta.get('version', '?')}); this build runs model version "
                    f"{MODEL_VERSION}, whose numerics differ: the log still replays and "
                    "exports, but cannot be re-run to the bit")
    simulated = SimulatedBackend.__name__  # run_meta records type(sim.backend).__name__
    if meta.get("backend", simulated) != simulated:
        return fail(f"the run used the {meta['backend']} backend; only simulated "
                    "fleets re-run deterministically")
    if int(meta.get("start_tick", 0)) != 0:
        return fail(f"recording started at tick {meta['start_tick']}, not at the start")
    if not len(log):
        return fail("the log holds no complete tick")
    sim = rebuild_simulation(meta)
    if sim.names != log.names:
        return fail(f"the rebuilt fleet {sim.names} differs from the log's {log.names}")
    pending: dict[int, list[Command]] = {}
    for c in log.commands:
        if c.get("error") or c.get("clock"):
            continue
        pending.setdefault(int(c["tick"]), []).append(command_from_dict(c["command"]))
    index = {int(tk): k for k, tk in enumerate(log.ticks)}
    end = int(log.ticks[-1])
    max_dz = max_du = max_dpos = 0.0
    mism, compared, applied = 0, 0, 0
    first_bad: int | None = None

    def compare() -> None:
        nonlocal max_dz, max_du, max_dpos, mism, compared, first_bad
        k = index.get(sim.tick_count)
        if k is None:
            return
        dz = float(np.max(np.abs(sim.Z - log.z[k]))) if sim.Z.size else 0.0
        du = float(np.max(np.abs(sim.u - log.u[k])))
        dp = float(max(np.max(np.abs(sim.state.x - log.x[k])),
                       np.max(np.abs(sim.state.y - log.y[k]))))
        bad_opt = int(np.sum(sim.option != log.option[k]))
        if not (dz <= tolerance and du <= tolerance and bad_opt == 0) and first_bad is None:
            first_bad = sim.tick_count
        max_dz, max_du, max_dpos = max(max_dz, dz), max(max_du, du), max(max_dpos, dp)
        mism += bad_opt
        compared += 1

    compare()
    while sim.tick_count < end:
        for cmd in pending.pop(sim.tick_count, []):
            try:
                sim.apply(cmd)
                applied += 1
            except CommandError as exc:
                return fail(f"recorded command {cmd.kind} at tick {sim.tick_count} was "
                            f"refused on re-run: {exc}", commands_applied=applied)
        sim.tick()
        compare()
        if progress is not None and sim.tick_count % 100 == 0:
            progress(sim.t)
    ok = first_bad is None and compared == len(log)
    reason = "" if ok else (
        f"tick {first_bad}: opinions differ beyond {tolerance:g}" if first_bad is not None
        else f"compared {compared} of {len(log)} recorded ticks")
    return VerifyResult(ok=ok, ticks_compared=compared, max_dz=max_dz, max_du=max_du,
                        max_dpos=max_dpos, option_mismatches=mism, first_bad_tick=first_bad,
                        commands_applied=applied, tolerance=tolerance, reason=reason)


# -- the viewer's data source ----------------------------------------------------------------

TUNING_KINDS = frozenset({"set_nod", "set_scenario", "set_comms", "reset_defaults"})
"""Recorded commands that change the tunable parameters (what the Tune tab shows)."""


class ReplaySource:
    """A ``SnapshotSource`` that plays a :class:`RunLog` on a timeline.

    The console UI asks for :meth:`latest_snapshot` as it would of a live run; the
    timeline position advances with wall time × :attr:`speed` while playing. Operator
    commands are refused except the clock ones, which drive the timeline (Pause, Resume,
    Step, Warp → speed, Reset → back to the start).

    Args:
        log: the run to play.
        speed: initial playback speed (× real time), 0.25 to 20.
        playing: start playing at once.
        clock: the wall clock (s), injectable for tests.
    """

    read_only = True
    """The console offers no model controls (seed, scenario, vehicle actions) and shows
    the tuning read-only."""

    def __init__(self, log: RunLog, *, speed: float = 1.0, playing: bool = False,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not len(log):
            raise LogError(f"{log.path} holds no complete tick to replay")
        self.log = log
        self._clock = clock
        self._lock = threading.Lock()
        self._pos = log.start
        self._anchor = clock()
        self._playing = bool(playing)
        self._speed = 1.0
        self.set_speed(speed)
        self._tuning = [c for c in log.commands
                        if c["command"].get("kind") in TUNING_KINDS and not c.get("error")]
        self._tuning_t = [float(c["t"]) for c in self._tuning]
        self._params: tuple[int, Any, dict[str, Any]] | None = None  # (applied, sim, doc)

    # -- timeline ------------------------------------------------------------------------------

    @property
    def start(self) -> float:
        """First sim time of the log (s)."""
        return self.log.start

    @property
    def end(self) -> float:
        """Last sim time of the log (s)."""
        return self.log.duration

    @property
    def speed(self) -> float:
        """Playback speed (× real time)."""
        return self._speed

    @property
    def playing(self) -> bool:
        """True while the timeline advances (it stops by itself at the end)."""
        with self._lock:
            self._advance()
            return self._playing

    def position(self) -> float:
        """The timeline position, sim time (s)."""
        with self._lock:
            self._advance()
            return self._pos

    def _advance(self) -> None:
        now = self._clock()
        if self._playing:
            self._pos = min(self.end, self._pos + (now - self._anchor) * self._speed)
            if self._pos >= self.end:
                self._playing = False
        self._anchor = now

    def play(self) -> None:
        """Start (or continue) playing; from the start if at the end."""
        with self._lock:
            self._advance()
            if self._pos >= self.end:
                self._pos = self.start
            self._playing = True

    def pause(self) -> None:
        """Stop the timeline where it is."""
        with self._lock:
            self._advance()
            self._playing = False

    def set_speed(self, speed: float) -> None:
        """Playback speed, 0.25 to 20 × real time."""
        if isinstance(speed, bool) or not isinstance(speed, int | float) or not (
                math.isfinite(speed) and SPEED_MIN <= speed <= SPEED_MAX):
            raise ValueError(f"speed must be within {SPEED_MIN}..{SPEED_MAX}, got {speed!r}")
        with self._lock:
            self._advance()
            self._speed = float(speed)

    def seek(self, t: float) -> None:
        """Jump to sim time t (s), clamped to the log."""
        if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t):
            raise ValueError(f"t must be a finite number of seconds, got {t!r}")
        with self._lock:
            self._advance()
            self._pos = min(max(float(t), self.start), self.end)

    def step(self, ticks: int = 1) -> None:
        """Pause and move by ``ticks`` recorded ticks (negative goes back)."""
        with self._lock:
            self._advance()
            self._playing = False
            k = min(max(self.log.index_at(self._pos) + int(ticks), 0), len(self.log) - 1)
            self._pos = float(self.log.t[k])

    # -- SnapshotSource ------------------------------------------------------------------------

    def latest_snapshot(self) -> dict[str, Any]:
        """The snapshot at the timeline position, with the live runner's extra fields.

        ``clock`` reads paused/warp/finished from the timeline, ``events`` holds the
        operator commands recorded up to the position, and ``replay`` the timeline
        itself (position, start, end, playing, speed, file).
        """
        with self._lock:
            self._advance()
            pos, playing, speed = self._pos, self._playing, self._speed
        model = self.log.snapshot_message(pos)
        done = self.log.commands_until(model.t)
        published = PublishedSnapshot(
            **{f.name: getattr(model, f.name) for f in dataclasses.fields(model)},
            clock=ClockState(paused=not playing, warp=speed,
                             finished=pos >= self.end and not playing),
            events=[_event(c) for c in done[-EVENTS_IN_SNAPSHOT:]],
            run=0, params_version=self._tuning_applied(pos),
            replay=ReplayState(position=pos, start=self.start, end=self.end,
                               playing=playing, speed=speed, file=str(self.log.path),
                               complete=self.log.complete, damaged=self.log.damaged,
                               note=self.log.report.note()))
        snap: dict[str, Any] = to_wire(published)
        return snap

    def _tuning_applied(self, t: float) -> int:
        """How many recorded (accepted) tuning commands came at or before sim time t."""
        return bisect.bisect_right(self._tuning_t, t + 1e-9)

    def parameters(self) -> dict[str, Any] | None:
        """The tunable parameters in force at the timeline position, as the live
        runner's ``parameters()`` gives them: the recorded run's config rebuilt, with
        every accepted tuning command up to the position applied. None when the run
        cannot be rebuilt (a scenario this install does not have, say).
        """
        k = self._tuning_applied(self.position())
        cached = self._params
        if cached is not None and cached[0] == k:
            return cached[2]
        from console.server.runner import parameters_of

        try:
            if cached is None or cached[0] > k:  # backwards: start again from the config
                sim, applied = rebuild_simulation(self.log.meta), 0
            else:
                sim, applied = cached[1], cached[0]
            for c in self._tuning[applied:k]:
                sim.apply(command_from_dict(c["command"]))
        except (KeyError, TypeError, ValueError):
            return None
        doc = parameters_of(sim)
        self._params = (k, sim, doc)
        return doc

    def submit(self, cmd: Command) -> concurrent.futures.Future:
        """Clock commands drive the timeline; anything else is refused (read-only).

        Returns a finished future, as the live runner's ``submit`` does: its result is
        ``{"t", "kind"}``, or it holds the :class:`CommandError` of a refusal.
        """
        fut: concurrent.futures.Future = concurrent.futures.Future()
        try:
            if isinstance(cmd, Pause):
                self.pause()
            elif isinstance(cmd, Resume):
                self.play()
            elif isinstance(cmd, Step):
                self.step(cmd.ticks)
            elif isinstance(cmd, Warp):
                self.set_speed(min(SPEED_MAX, cmd.factor))
            elif isinstance(cmd, Reset):
                self.seek(self.start)
            else:
                raise CommandError(f"{cmd.kind}: a replay is read-only")
        except ValueError as exc:
            fut.set_exception(exc if isinstance(exc, CommandError) else CommandError(str(exc)))
            return fut
        fut.set_result({"t": self.position(), "kind": cmd.kind})
        return fut

    def scenario_info(self) -> ScenarioInfo:
        """What the UI needs to lay out its panels, from the log's header
        (:func:`~console.server.recording.scenario_info` of a replay: no actions,
        signals or tunable fields, as a replay accepts no model commands)."""
        world = self.log.world[0][1] if self.log.world else {}
        return scenario_info(self.log.meta, bounds=world.get("bounds"), run=0,
                             timeline=(self.start, self.end))



def _event(recorded: dict[str, Any]) -> Event:
    """A recorded operator command as a snapshot's event (with its refusal, if any)."""
    event = Event(t=recorded["t"], tick=recorded["tick"], command=recorded["command"])
    if recorded.get("error"):
        event["error"] = recorded["error"]
    return event

__all__ = [
    "SPEED_MAX",
    "SPEED_MIN",
    "LogError",
    "LogMessage",
    "ReadReport",
    "ReplaySource",
    "RunLog",
    "VerifyResult",
    "iter_messages",
    "open_log",
    "rebuild_simulation",
    "verify_log",
]
