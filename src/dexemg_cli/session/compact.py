"""Rewrite a session with one topic per chunk and large chunks.

Recording flushes small chunks often (crash safety); reading wants big single-topic chunks so a
topic's messages sit contiguously and `/emg/raw` can be sliced out in a few array operations.
Used when a writer closes and when `doctor --recover` rebuilds a truncated file.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from mcap.reader import make_reader
from mcap.records import Channel, Metadata, Schema

from dexemg_cli import __version__
from dexemg_cli.errors import DexemgError
from dexemg_cli.io_utils import atomic_output

COMPACT_CHUNK_BYTES = 4 * 1024 * 1024


@dataclass
class SessionContents:
    """Everything a session file holds, as raw records (messages keep their encoded bytes)."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    # channel id → list of (log_time, publish_time, sequence, data)
    messages: dict[int, list[tuple[int, int, int, bytes]]] = field(
        default_factory=lambda: defaultdict(list)
    )

    @property
    def message_count(self) -> int:
        return sum(len(v) for v in self.messages.values())


def read_contents(path: Path) -> SessionContents:
    """Load an indexed file's records (the writer's own finished partial)."""
    contents = SessionContents()
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        if summary is None:
            raise DexemgError(f"{path} has no summary; run `dexemg doctor --recover {path}`")
        contents.schemas = dict(summary.schemas)
        contents.channels = dict(summary.channels)
        contents.metadata = list(reader.iter_metadata())
        for _, channel, message in reader.iter_messages(log_time_order=False):
            contents.messages[channel.id].append(
                (message.log_time, message.publish_time, message.sequence, message.data)
            )
    return contents


def write_contents(contents: SessionContents, dst: Path, force: bool = True) -> None:
    """Write records topic by topic into big zstd chunks; atomic via a temporary file.

    The temporary name is not `.partial`: a writer compacts its own partial onto `dst`.
    """
    from mcap.writer import CompressionType, Writer  # only here: plain `doctor` never writes

    with atomic_output(dst, force, suffix=".compacting") as tmp:
        with open(tmp, "wb") as f:
            writer = Writer(f, chunk_size=COMPACT_CHUNK_BYTES, compression=CompressionType.ZSTD,
                            enable_data_crcs=True)
            writer.start(profile="dexemg", library=f"dexemg {__version__}")
            for record in contents.metadata:
                writer.add_metadata(record.name, record.metadata)
            schema_ids: dict[int, int] = {}
            for old_id, schema in sorted(contents.schemas.items()):
                schema_ids[old_id] = writer.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            for old_id, channel in sorted(contents.channels.items()):
                new_channel = writer.register_channel(
                    channel.topic, channel.message_encoding, schema_ids.get(channel.schema_id, 0),
                    channel.metadata,
                )
                for log_time, publish_time, sequence, data in contents.messages.get(old_id, []):
                    writer.add_message(new_channel, log_time, data, publish_time, sequence)
                writer.flush()  # end the chunk: the next topic starts a fresh one
            writer.finish()


def compact(src: Path, dst: Path, force: bool = True) -> None:
    write_contents(read_contents(src), dst, force)
