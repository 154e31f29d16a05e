"""Reading MCAP run logs record by record, tolerant of damage: a file whose run was killed
is read up to its last whole chunk, and a damaged file loses only the chunks that fail
their CRC (:class:`ReadReport` says how much). :func:`iter_messages` yields the decoded
messages of chosen topics."""

from __future__ import annotations

import io
import json
import mmap
import os
import re
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Statistics
from mcap.stream_reader import breakup_chunk

try:  # msgspec (a viser dependency) decodes several times faster than json
    import msgspec

    _decode: Callable[[bytes], Any] = msgspec.json.decode
    _DECODE_ERRORS: tuple[type[BaseException], ...] = (ValueError, msgspec.DecodeError)
except ImportError:  # pragma: no cover - viser always brings msgspec
    _decode = json.loads
    _DECODE_ERRORS = (ValueError,)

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
