"""Walk an MCAP file record by record and keep every intact record, skipping damaged ones.

The stock stream reader stops at the first bad byte, so one flipped bit in the first chunk
loses the whole file. Here each chunk is checked on its own (framing, decompression, CRC of
its records); a damaged one is skipped and the walk resynchronises on the next chunk whose
framing and CRC are valid, found by its fixed header layout (or by the summary's chunk index,
when the summary is intact). The message index records the writer puts after each chunk, and
the summary's chunk index and statistics, say what a skipped chunk held: topic, message count
and time range. Nothing here trusts a record it has not checked.
"""

from __future__ import annotations

import io
import mmap
import struct
import zlib
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, ChunkIndex, Message, Metadata, Schema, Statistics
from mcap.stream_reader import breakup_chunk

from dexemg_cli.session.compact import SessionContents
from dexemg_cli.session.schemas import METADATA_NAME

_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
_OP_CHUNK, _OP_MESSAGE_INDEX, _OP_CHUNK_INDEX, _OP_STATISTICS = 0x06, 0x07, 0x08, 0x0B
_OP_METADATA, _OP_DATA_END = 0x0C, 0x0F
_KNOWN_OPCODES = frozenset(range(0x01, 0x10))
_HEAD = 9  # opcode (1) + record length (8)
_FOOTER_BYTES = _HEAD + 20
_MAGIC_BYTES = 8
_MAX_EXPANSION = 64  # zstd of session data never expands more; a larger claim is damage
_COMPRESSIONS = {b"\x04\x00\x00\x00zstd": "zstd", b"\x03\x00\x00\x00lz4": "lz4"}
_COMPRESSION_AT = _HEAD + 28  # start, end, uncompressed size, crc
_SESSION_NAME = struct.pack("<I", len(METADATA_NAME)) + METADATA_NAME.encode()


@dataclass
class Dropped:
    """One stretch of the file that was skipped, and what it held where that is known.

    messages: channel id → message count; empty when no intact index describes the stretch.
    """

    start_byte: int
    end_byte: int
    reason: str
    messages: dict[int, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None


@dataclass
class Walk:
    """Everything intact, what was skipped, and the summary's view where it was readable."""

    contents: SessionContents
    dropped: list[Dropped] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    complete: bool = False  # a valid footer and summary
    expected_counts: dict[int, int] = field(default_factory=dict)  # channel id → from statistics
    # messages whose channel definition was lost: channel id → (log, publish, seq, data)
    orphans: dict[int, list[tuple[int, int, int, bytes]]] = field(default_factory=dict)


def _u64(buf, pos: int) -> int:
    return struct.unpack_from("<Q", buf, pos)[0]


def _frame(buf, pos: int, end: int) -> tuple[int, int] | None:
    """(opcode, end of record) if a record header at `pos` is plausible within `end`."""
    if pos + _HEAD > end or buf[pos] not in _KNOWN_OPCODES:
        return None
    stop = pos + _HEAD + _u64(buf, pos + 1)
    return (buf[pos], stop) if stop <= end else None


def _stream(buf, start: int, stop: int) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(bytes(buf[start:stop])))


def _decode_chunk(buf, pos: int, stop: int, dctx: zstandard.ZstdDecompressor) -> list | None:
    """The records of the chunk at `pos`, or None when any check fails."""
    try:
        start_ns, end_ns, size, crc = struct.unpack_from("<QQQI", buf, pos + _HEAD)
        (name_len,) = struct.unpack_from("<I", buf, _COMPRESSION_AT + pos)
        if name_len > 8:
            return None
        name_at = pos + _COMPRESSION_AT + 4
        compression = bytes(buf[name_at:name_at + name_len]).decode()
        data_at = name_at + name_len + 8
        (data_len,) = struct.unpack_from("<Q", buf, data_at - 8)
        if data_at + data_len != stop or size > _MAX_EXPANSION * data_len + (1 << 20):
            return None
        data = bytes(buf[data_at:stop])
        if compression == "zstd":
            data = dctx.decompress(data, max_output_size=size)
        elif compression == "lz4":
            import lz4.frame  # optional, as in the mcap package

            data = lz4.frame.decompress(data)
        elif compression:
            return None
        if len(data) != size or (crc != 0 and zlib.crc32(data) != crc):
            return None
        return breakup_chunk(Chunk(compression="", data=data, message_start_time=start_ns,
                                   message_end_time=end_ns, uncompressed_crc=0,
                                   uncompressed_size=size))
    except Exception:  # any decoder error of corrupt bytes means: damaged
        return None


def _session_metadata(buf, pos: int, end: int) -> tuple[int, list] | None:
    """(end, [record]) if a `session` metadata record parses at `pos`."""
    framed = _frame(buf, pos, end) if buf[pos] == _OP_METADATA else None
    if framed is None:
        return None
    try:
        record = Metadata.read(_stream(buf, pos + _HEAD, framed[1]))
    except Exception:
        return None
    return (framed[1], [record]) if record.name == METADATA_NAME else None


def _next_chunk(buf, after: int, end: int, hints: list[int],
                dctx: zstandard.ZstdDecompressor) -> tuple[int, int, list] | None:
    """The first sound record after byte `after`, as (pos, end, records): a chunk whose
    framing and CRC hold, or the `session` metadata record (which sits before the first chunk,
    so a damaged file header must not cost it).

    Candidates are the summary's chunk offsets and every place the fixed chunk header layout
    (opcode, then the compression name at a fixed offset) or the metadata record's name
    appears, nearest first.
    """
    at = after + 1
    while at < end:
        found = [h for h in hints if h >= at][:1]
        for signature in _COMPRESSIONS:
            hit = buf.find(signature, at + _COMPRESSION_AT, end)
            if hit >= 0:
                found.append(hit - _COMPRESSION_AT)
        hit = buf.find(_SESSION_NAME, at + _HEAD, end)
        if hit >= 0:
            found.append(hit - _HEAD)
        if not found:
            return None
        pos = min(found)
        if buf[pos] == _OP_METADATA:
            meta = _session_metadata(buf, pos, end)
            if meta is not None:
                return pos, meta[0], meta[1]
        framed = _frame(buf, pos, end) if buf[pos] == _OP_CHUNK else None
        if framed is not None:
            records = _decode_chunk(buf, pos, framed[1], dctx)
            if records is not None:
                return pos, framed[1], records
        at = pos + 1
    return None


def _message_index(buf, pos: int, stop: int) -> tuple[int, int, int, int] | None:
    """(channel id, count, first ns, last ns) of a message index record, if it is sound."""
    try:
        channel_id, length = struct.unpack_from("<HI", buf, pos + _HEAD)
    except struct.error:
        return None
    first = pos + _HEAD + 6
    if length % 16 or first + length != stop:
        return None
    times = [_u64(buf, first + 16 * i) for i in range(length // 16)]
    if not times:
        return channel_id, 0, 0, 0
    return channel_id, len(times), min(times), max(times)


def _indexes_before(buf, start: int, end: int) -> list[tuple[int, int, int, int]]:
    """Message index records that end exactly at `end`, found walking backwards: each is
    15 + 16 n bytes, so every n is tried until one frames exactly."""
    found = []
    while end > start:
        for n in range((end - start - 15) // 16 + 1):
            at = end - 15 - 16 * n
            if buf[at] == _OP_MESSAGE_INDEX and _u64(buf, at + 1) == 6 + 16 * n:
                entry = _message_index(buf, at, end)
                if entry is not None and entry[1]:
                    found.append(entry)
                    end = at
                    break
        else:
            break
    return found


class _Walker:
    def __init__(self, buf, size: int) -> None:
        self.buf, self.size = buf, size
        self.walk = Walk(SessionContents())
        self.dctx = zstandard.ZstdDecompressor()
        self.index_by_offset: dict[int, ChunkIndex] = {}
        self.summary_schemas: dict[int, Schema] = {}
        self.summary_channels: dict[int, Channel] = {}
        self.data_end = size

    # ---------------------------------------------------------------- summary
    def read_summary(self) -> None:
        """Footer and summary, only if the summary CRC holds (else the data speaks alone)."""
        buf, size = self.buf, self.size
        footer = size - _MAGIC_BYTES - _FOOTER_BYTES
        if footer < _MAGIC_BYTES or buf[footer] != _OP_FOOTER:
            return
        summary_start, _, crc = struct.unpack_from("<QQI", buf, footer + _HEAD)
        if not _MAGIC_BYTES <= summary_start <= footer:
            return
        if summary_start == 0 or (crc and zlib.crc32(buf[summary_start:size - _MAGIC_BYTES - 4])
                                  != crc):
            return
        pos = summary_start
        while pos < footer:
            framed = _frame(buf, pos, footer)
            if framed is None:
                return
            opcode, stop = framed
            try:
                stream = _stream(buf, pos + _HEAD, stop)
                if opcode == _OP_SCHEMA:
                    s = Schema.read(stream)
                    self.summary_schemas[s.id] = s
                elif opcode == _OP_CHANNEL:
                    c = Channel.read(stream)
                    self.summary_channels[c.id] = c
                elif opcode == _OP_CHUNK_INDEX:
                    ci = ChunkIndex.read(stream)
                    self.index_by_offset[ci.chunk_start_offset] = ci
                elif opcode == _OP_STATISTICS:
                    self.walk.expected_counts = dict(Statistics.read(stream).channel_message_counts)
            except Exception:
                return
            pos = stop
        self.walk.complete = True
        self.data_end = summary_start

    # ---------------------------------------------------------------- data
    def take(self, records: list) -> None:
        c = self.walk.contents
        for r in records:
            if isinstance(r, Schema):
                c.schemas[r.id] = r
            elif isinstance(r, Channel):
                c.channels[r.id] = r
            elif isinstance(r, Metadata):
                c.metadata.append(r)
            elif isinstance(r, Message):
                c.messages[r.channel_id].append((r.log_time, r.publish_time, r.sequence, r.data))

    def plain_record(self, opcode: int, pos: int, stop: int) -> bool:
        """An unchunked record; False if it does not parse."""
        readers = {_OP_SCHEMA: Schema.read, _OP_CHANNEL: Channel.read,
                   _OP_METADATA: Metadata.read}
        try:
            stream = _stream(self.buf, pos + _HEAD, stop)
            if opcode in readers:
                self.take([readers[opcode](stream)])
            elif opcode == _OP_MESSAGE:
                self.take([Message.read(stream, stop - pos - _HEAD)])
        except Exception:
            return False
        return True

    def run(self) -> None:
        self.read_summary()
        buf, end = self.buf, self.data_end
        hints = sorted(self.index_by_offset)
        pos = _MAGIC_BYTES
        while pos < end:
            framed = _frame(buf, pos, end)
            if framed is not None:
                opcode, stop = framed
                if opcode == _OP_CHUNK:
                    records = _decode_chunk(buf, pos, stop, self.dctx)
                    if records is not None:
                        self.take(records)
                        pos = stop
                        continue
                elif opcode in (_OP_DATA_END, _OP_FOOTER):
                    self.check_data_crc(pos, stop, opcode)
                    break
                elif self.plain_record(opcode, pos, stop):
                    pos = stop
                    continue
            found = _next_chunk(buf, pos, end, hints, self.dctx)
            resume = found[0] if found else end
            self.walk.dropped.append(self.describe(pos, resume, framed))
            if found is None:
                break
            self.take(found[2])
            pos = found[1]
        self.settle()

    def check_data_crc(self, pos: int, stop: int, opcode: int) -> None:
        """The data section CRC also covers records outside chunks (metadata, indexes)."""
        if opcode != _OP_DATA_END or stop - pos < _HEAD + 4 or self.walk.dropped:
            return
        (crc,) = struct.unpack_from("<I", self.buf, pos + _HEAD)
        if crc and zlib.crc32(memoryview(self.buf)[:pos]) != crc:
            self.walk.problems.append("the data section CRC does not match although every "
                                      "chunk is intact: a record outside the chunks (metadata "
                                      "or an index) is damaged")

    def describe(self, pos: int, resume: int, framed: tuple[int, int] | None) -> Dropped:
        """What the skipped bytes [pos, resume) held, from the indexes that survive."""
        buf = self.buf
        truncated = resume >= self.data_end and not self.walk.complete
        if framed is None:
            reason = "file ends inside a record (truncated)" if truncated else "damaged record"
        elif framed[0] == _OP_CHUNK:
            reason = "damaged chunk (decompression or CRC failed)"
        else:
            reason = "damaged record"
        dropped = Dropped(pos, resume, reason)
        counts: dict[int, int] = defaultdict(int)
        times: list[int] = []
        # message indexes the writer put after the chunk, inside the skipped stretch
        at = framed[1] if framed is not None else resume
        while at < resume:
            nxt = _frame(buf, at, resume)
            if nxt is None or nxt[0] != _OP_MESSAGE_INDEX:
                break
            entry = _message_index(buf, at, nxt[1])
            if entry is None:
                break
            channel_id, count, first, last = entry
            if count:
                counts[channel_id] += count
                times += [first, last]
            at = nxt[1]
        if not counts:  # the chunk's own length was damaged: the indexes end where it resumes
            for channel_id, count, first, last in _indexes_before(buf, pos, resume):
                counts[channel_id] += count
                times += [first, last]
        if not counts:  # or the summary's chunk index, pointing at the same indexes
            index = self.index_by_offset.get(pos)
            for channel_id, offset in (index.message_index_offsets if index else {}).items():
                nxt = _frame(buf, offset, self.size)
                entry = _message_index(buf, offset, nxt[1]) if nxt else None
                if entry and entry[1]:
                    counts[channel_id] += entry[1]
                    times += [entry[2], entry[3]]
        if times:
            dropped.start_ns, dropped.end_ns = min(times), max(times)
        dropped.messages = dict(counts)
        return dropped

    def settle(self) -> None:
        """Definitions lost with a damaged chunk come from the summary; messages of channels
        defined nowhere cannot be kept and are counted as orphans."""
        c = self.walk.contents
        for sid, schema in self.summary_schemas.items():
            c.schemas.setdefault(sid, schema)
        for cid, channel in self.summary_channels.items():
            c.channels.setdefault(cid, channel)
        for cid in [cid for cid in c.messages if cid not in c.channels]:
            self.walk.orphans[cid] = c.messages.pop(cid)


def walk(path: Path) -> Walk:
    """Every intact record of `path`, and what could not be kept. Reads, never writes."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        if size == 0:
            return Walk(SessionContents())
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            walker = _Walker(buf, size)
            walker.run()
            return walker.walk
