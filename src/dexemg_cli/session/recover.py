"""Validate a session file record by record, and rebuild an indexed file from a damaged one.

A recording killed with `kill -9` leaves `NAME.mcap.partial`: valid records up to the last
flushed chunk, then possibly half a chunk and no summary. The stream reader walks it from the
start, checking CRCs, and everything before the first bad or missing byte is kept.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from dexemg_cli.errors import DexemgError, describe
from dexemg_cli.io_utils import check_output_path
from dexemg_cli.session.compact import SessionContents, write_contents
from dexemg_cli.session.reader import MCAP_MAGIC, Session
from dexemg_cli.session.schemas import FORMAT_VERSION, KNOWN_SCHEMAS, KNOWN_TOPICS
from dexemg_cli.session.writer import METADATA_NAME


@dataclass
class ScanResult:
    """What a record-by-record pass over a file found."""

    contents: SessionContents
    problems: list[str] = field(default_factory=list)
    complete: bool = False  # reached the footer
    bytes_total: int = 0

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


def scan(path: Path) -> ScanResult:
    """Read every record with CRC checks; stop at the first damaged or missing byte."""
    _check_magic(path)
    contents = SessionContents()
    result = ScanResult(contents, bytes_total=path.stat().st_size)
    last_time: dict[int, int] = {}
    backwards: dict[int, int] = {}
    with open(path, "rb") as f:
        reader = StreamReader(f, validate_crcs=True)
        try:
            for record in reader.records:
                if isinstance(record, Chunk):
                    records = breakup_chunk(record, validate_crc=True)
                else:
                    records = [record]
                for r in records:
                    if isinstance(r, Schema):
                        contents.schemas[r.id] = r
                    elif isinstance(r, Channel):
                        contents.channels[r.id] = r
                    elif isinstance(r, Metadata):
                        contents.metadata.append(r)
                    elif isinstance(r, Message):
                        if r.log_time < last_time.get(r.channel_id, r.log_time):
                            backwards[r.channel_id] = backwards.get(r.channel_id, 0) + 1
                        last_time[r.channel_id] = r.log_time
                        contents.messages[r.channel_id].append(
                            (r.log_time, r.publish_time, r.sequence, r.data)
                        )
                    elif isinstance(r, Footer):
                        result.complete = True
        except (McapError, ValueError, EOFError, KeyError, UnicodeDecodeError) as exc:
            result.problems.append(
                f"stopped at a damaged or truncated record ({describe(exc)})"
            )
        except Exception as exc:  # zstd errors and other decoder failures of corrupt bytes
            result.problems.append(f"stopped at undecodable data ({describe(exc)})")
    if not result.complete and not result.problems:
        result.problems.append("file ends before its footer (truncated)")
    for channel_id, count in backwards.items():
        topic = contents.channels[channel_id].topic if channel_id in contents.channels else "?"
        result.problems.append(f"{topic}: {count} messages with log times going backwards")
    for channel in contents.channels.values():
        schema = contents.schemas.get(channel.schema_id)
        name = schema.name if schema else ""
        expected = KNOWN_TOPICS.get(channel.topic)
        if channel.message_encoding != "json" and name not in KNOWN_SCHEMAS:
            result.problems.append(f"{channel.topic}: unknown schema {name!r}")
        elif expected is not None and expected.schema_name != name:
            result.problems.append(f"{channel.topic}: schema {name!r}, expected "
                                   f"{expected.schema_name!r}")
    version = _format_version(contents)
    if version is None:
        result.problems.append("no `session` metadata record")
    elif version > FORMAT_VERSION:
        result.problems.append(f"format version {version} is newer than this reader "
                               f"({FORMAT_VERSION})")
    return result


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
    return Recovery(path, output, contents.message_count, topics,
                    (max(times) - min(times)) / 1e9, result.bytes_total)
