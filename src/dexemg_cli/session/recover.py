"""Validate a session file record by record, and rebuild an indexed file from a damaged one.

A recording killed with `kill -9` leaves `NAME.mcap.partial`: valid records up to the last
flushed chunk, then possibly half a chunk and no summary. A damaged file (a flipped bit, a bad
sector) may have one bad chunk among good ones. The salvage walk checks every chunk on its own,
keeps every intact one before and after a damaged one, and says what each skipped stretch held.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from google.protobuf import unknown_fields
from mcap.records import Channel, Schema

from dexemg_cli.errors import DexemgError, describe
from dexemg_cli.io_utils import check_output_path
from dexemg_cli.session.compact import SessionContents, write_contents
from dexemg_cli.session.reader import MCAP_MAGIC, Session
from dexemg_cli.session.salvage import Dropped, walk
from dexemg_cli.session.schemas import FORMAT_VERSION, KNOWN_SCHEMAS, KNOWN_TOPICS, METADATA_NAME


@dataclass
class ScanResult:
    """What a record-by-record pass over a file found."""

    contents: SessionContents
    problems: list[str] = field(default_factory=list)
    complete: bool = False  # reached a valid footer and summary
    bytes_total: int = 0
    dropped: list[Dropped] = field(default_factory=list)
    orphans: dict[int, int] = field(default_factory=dict)  # channel id → messages not kept
    lost_counts: dict[str, int] = field(default_factory=dict)  # topic → per the statistics

    @property
    def ok(self) -> bool:
        return self.complete and not self.problems


def _check_magic(path: Path) -> None:
    if not path.exists():
        raise DexemgError(f"{path}: no such file")
    if path.is_dir():
        raise DexemgError(f"{path} is a folder, not a session file")
    with open(path, "rb") as f:
        if f.read(8) != MCAP_MAGIC:
            raise DexemgError(f"{path} is not an MCAP file")


def describe_dropped(d: Dropped, t0_ns: int | None, channels: dict[int, Channel]) -> str:
    """One line: where, why, and what the skipped bytes held (topic, count, time range)."""
    topics = {(channels[cid].topic if cid in channels else f"channel {cid}"): n
              for cid, n in d.messages.items()}
    held = ", ".join(f"{topic} {n:,} messages" for topic, n in sorted(topics.items()))
    when = ""
    if d.start_ns is not None and d.end_ns is not None:
        base = t0_ns if t0_ns is not None else d.start_ns
        when = f" at {(d.start_ns - base) / 1e9:.2f}–{(d.end_ns - base) / 1e9:.2f} s"
    what = f"dropped {held}{when}" if held else "its contents are not indexed anywhere intact"
    return f"bytes {d.start_byte:,}–{d.end_byte:,}: {d.reason}; {what}"


def _strict_parse(message_class: type, data: bytes) -> bool:
    """Whether `data` parses as `message_class` with no field it does not know."""
    msg = message_class()
    try:
        msg.ParseFromString(data)
    except Exception:
        return False
    return len(unknown_fields.UnknownFieldSet(msg)) == 0 and bool(msg.ListFields())


def _glove_names(contents: SessionContents, data: bytes) -> bool:
    """Joint positions named exactly as the session metadata's human joint names: the glove's
    angles, not a robot's predictions or commands."""
    names = _format_field(contents, "human_joint_names")
    if not names:
        return False
    msg = KNOWN_TOPICS["/glove/joint_angles"].message_class()
    try:
        msg.ParseFromString(data)
    except Exception:
        return False
    return list(msg.names) == list(names)


def _format_field(contents: SessionContents, key: str):
    for record in contents.metadata:
        if record.name == METADATA_NAME and key in record.metadata:
            try:
                return json.loads(record.metadata[key])
            except ValueError:
                return None
    return None


def _reidentify(contents: SessionContents, channel_id: int,
                messages: list[tuple[int, int, int, bytes]]) -> str | None:
    """Give messages whose channel record was lost back their topic, when exactly one known
    topic missing from the file decodes every sampled message strictly; else None."""
    present = {c.topic for c in contents.channels.values()}
    sample = [m[3] for m in messages[:: max(1, len(messages) // 20)]]
    matches = [t for t in KNOWN_TOPICS.values() if t.topic not in present
               and t.encoding == "protobuf"
               and all(_strict_parse(t.message_class, data) for data in sample)]
    if len(matches) > 1 and _glove_names(contents, messages[0][3]):
        matches = [t for t in matches if t.topic == "/glove/joint_angles"]
    if len(matches) != 1:
        return None
    topic = matches[0]
    schema_id = next((sid for sid, s in contents.schemas.items()
                      if s.name == topic.schema_name), None)
    if schema_id is None:
        schema_id = max(contents.schemas, default=0) + 1
        contents.schemas[schema_id] = Schema(id=schema_id, name=topic.schema_name,
                                             encoding="protobuf", data=topic.schema_data)
    contents.channels[channel_id] = Channel(id=channel_id, topic=topic.topic,
                                            message_encoding="protobuf", schema_id=schema_id,
                                            metadata={})
    contents.messages[channel_id] = messages
    return topic.topic


def scan(path: Path) -> ScanResult:
    """Read every record with CRC checks; skip damaged chunks and keep everything else."""
    _check_magic(path)
    try:
        w = walk(path)
    except OSError as exc:
        raise DexemgError(f"cannot read {path}: {describe(exc)}") from None
    contents = w.contents
    result = ScanResult(contents, list(w.problems), w.complete, path.stat().st_size, w.dropped)
    for channel_id, messages in w.orphans.items():
        topic = _reidentify(contents, channel_id, messages)
        if topic is None:
            result.orphans[channel_id] = len(messages)
        else:
            result.problems.append(f"channel {channel_id}: its definition was in a damaged "
                                   f"chunk; its messages decode only as {topic}, kept as such")
    t0 = min((m[0][0] for m in contents.messages.values() if m), default=None)
    for d in w.dropped:
        result.problems.append(describe_dropped(d, t0, contents.channels))
    for channel_id, count in result.orphans.items():
        result.problems.append(f"channel {channel_id}: {count:,} messages not kept, their "
                               "channel definition was in a damaged chunk")
    for channel_id, expected in w.expected_counts.items():
        kept = len(contents.messages.get(channel_id, ()))
        if kept < expected and channel_id in contents.channels:
            result.lost_counts[contents.channels[channel_id].topic] = expected - kept
    if not w.complete and not w.dropped:
        result.problems.append("file ends before its footer (truncated)")
    result.problems += _content_problems(contents)
    return result


def _content_problems(contents: SessionContents) -> list[str]:
    """What is wrong with the records that were kept: log times going backwards, unknown or
    unexpected schemas, a missing or too new format version."""
    problems = []
    for channel_id, messages in contents.messages.items():
        backwards = sum(b[0] < a[0] for a, b in zip(messages, messages[1:], strict=False))
        if backwards:
            topic = contents.channels[channel_id].topic
            problems.append(f"{topic}: {backwards} messages with log times going backwards")
    for channel in contents.channels.values():
        schema = contents.schemas.get(channel.schema_id)
        name = schema.name if schema else ""
        known = KNOWN_TOPICS.get(channel.topic)
        if channel.message_encoding != "json" and name not in KNOWN_SCHEMAS:
            problems.append(f"{channel.topic}: unknown schema {name!r}")
        elif known is not None and known.schema_name != name:
            problems.append(f"{channel.topic}: schema {name!r}, expected "
                            f"{known.schema_name!r}")
    version = _format_version(contents)
    if version is None:
        problems.append("no `session` metadata record")
    elif version > FORMAT_VERSION:
        problems.append(f"format version {version} is newer than this reader "
                        f"({FORMAT_VERSION})")
    return problems


def _format_version(contents: SessionContents) -> int | None:
    for record in contents.metadata:
        if record.name == METADATA_NAME:
            try:
                return int(json.loads(record.metadata.get("format_version", "0")))
            except (ValueError, TypeError):
                return 0
    return None


@dataclass(frozen=True)
class Validation:
    path: Path
    problems: list[str]
    message_count: int
    topics: dict[str, int]

    @property
    def ok(self) -> bool:
        return not self.problems


def validate(path: Path) -> Validation:
    """Full check: records and CRCs, then the index and the typed reader on top."""
    result = scan(path)
    problems = list(result.problems)
    if result.complete and not problems:
        try:
            with Session(path) as session:
                _ = session.topics  # decodes EMG headers and every index entry
        except DexemgError as exc:
            problems.append(str(exc))
    topics = {
        c.topic: len(result.contents.messages.get(cid, []))
        for cid, c in result.contents.channels.items()
    }
    return Validation(path, problems, result.contents.message_count, topics)


@dataclass(frozen=True)
class Recovery:
    source: Path
    output: Path
    messages: int
    topics: dict[str, int]
    span_s: float  # first to last recovered message
    bytes_read: int
    dropped: tuple[str, ...] = ()  # one line per skipped stretch: where, why, what it held
    lost_counts: dict[str, int] = field(default_factory=dict)  # topic → messages not kept,
    # by the file's own statistics (only when its summary is intact)


def default_recovered_path(path: Path) -> Path:
    name = path.name.removesuffix(".partial").removesuffix(".mcap")
    return path.with_name(f"{name}.recovered.mcap")


def recover(path: Path, output: Path | None = None, force: bool = False) -> Recovery:
    """Rebuild a valid, indexed session from whatever `path` holds intact. Never modifies it."""
    output = output or default_recovered_path(path)
    if output.resolve() == path.resolve():
        raise DexemgError("the recovered file must not replace its source; choose another -o")
    check_output_path(output, force)  # before reading: fail fast, write nothing
    result = scan(path)
    contents = result.contents
    if contents.message_count == 0:
        raise DexemgError(f"{path}: no intact messages to recover")
    if _format_version(contents) is None:
        raise DexemgError(f"{path}: no `session` metadata record, so not a dexemg session")
    write_contents(contents, output, force=force)
    times = [m[0] for msgs in contents.messages.values() for m in (msgs[0], msgs[-1]) if msgs]
    topics = {c.topic: len(contents.messages.get(cid, [])) for cid, c in contents.channels.items()}
    t0 = min(times)
    dropped = tuple(describe_dropped(d, t0, contents.channels) for d in result.dropped)
    dropped += tuple(f"channel {cid}: {n:,} messages not kept, their channel definition was in "
                     "a damaged chunk" for cid, n in result.orphans.items())
    return Recovery(path, output, contents.message_count, topics,
                    (max(times) - t0) / 1e9, result.bytes_total, dropped, result.lost_counts)
