"""Reading sessions: metadata, per-topic statistics and fast bulk access as numpy arrays."""

from __future__ import annotations

import functools
import json
import os
import struct
import zlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Schema
from mcap.summary import Summary

from dexemg_cli.errors import DexemgError, describe
from dexemg_cli.session import schemas
from dexemg_cli.session.chunks import (
    ChannelChunk,
    gather_u64,
    iter_channel_chunks,
    message_payloads,
)
from dexemg_cli.session.schemas import (
    FORMAT_VERSION,
    KNOWN_SCHEMAS,
    KNOWN_TOPICS,
    METADATA_NAME,
    TopicSchema,
)

T = TypeVar("T")
MCAP_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_BYTES = 1 + 8 + 8 + 8 + 4  # opcode, length, summary start, summary offset start, crc
_DATA_END_BYTES = 1 + 8 + 4  # opcode, length, data section crc
_OP_DATA_END = 0x0F
_CRC_BLOCK_BYTES = 8 * 1024 * 1024
_CORRUPTION = (ValueError, IndexError, KeyError, OverflowError, struct.error, UnicodeDecodeError,
               McapError, EOFError)


def _guarded(method: Callable[..., T]) -> Callable[..., T]:
    """Bytes damaged past the index surface as DexemgError, never as a numpy or struct error."""

    @functools.wraps(method)
    def wrapper(self: Session, *args: Any, **kwargs: Any) -> T:
        try:
            return method(self, *args, **kwargs)
        except DexemgError as exc:  # from the chunk layer, which knows no file names
            if str(self.path) in exc.message:
                raise
            raise DexemgError(f"{self.path}: {exc.message}") from exc
        except _CORRUPTION as exc:
            raise DexemgError(
                f"{self.path} is corrupt ({describe(exc)}); "
                f"`dexemg doctor --recover {self.path}` saves what is intact"
            ) from exc

    return wrapper


@dataclass(frozen=True)
class Segment:
    """A protocol annotation from /task/segment."""

    start_ns: int
    end_ns: int
    label: str
    object_category: str = ""
    trial: int = 0
    phase: str = ""


@dataclass(frozen=True)
class KeypointFrames:
    t_ns: np.ndarray  # (n,) int64
    positions_m: np.ndarray  # (n, K, 3) float32, wrist frame
    valid: np.ndarray  # (n, K) bool
    skeleton: str


@dataclass(frozen=True)
class JointPositions:
    t_ns: np.ndarray  # (n,)
    names: tuple[str, ...]
    positions_rad: np.ndarray  # (n, J)


@dataclass(frozen=True)
class JointTargets:
    t_ns: np.ndarray  # (n,)
    names: tuple[str, ...]
    positions_rad: np.ndarray  # (n, J)
    residual_m: np.ndarray  # (n,)
    in_collision: np.ndarray  # (n,) bool
    held: np.ndarray  # (n,) bool


@dataclass(frozen=True)
class EffortLabels:
    """/label/grip_effort: `t_ns (n,)`, `effort (n,)` in [0, 1] of the user's maximal grip,
    `force_n (n,)` summed fingertip force (NaN where not given, e.g. cued labels)."""

    t_ns: np.ndarray
    effort: np.ndarray
    force_n: np.ndarray


@dataclass(frozen=True)
class WristPoses:
    # position_m in m: /wrist/pose in the tracker's world, /teleop/hand_pose in the robot's
    t_ns: np.ndarray  # (n,)
    position_m: np.ndarray  # (n, 3)
    orientation_xyzw: np.ndarray  # (n, 4)


@dataclass(frozen=True)
class TopicStats:
    """What `dexemg info` shows per topic. rate_hz counts samples for EMG, messages otherwise."""

    topic: str
    schema: str
    message_count: int
    sample_count: int
    first_ns: int
    last_ns: int
    rate_hz: float
    duration_s: float
    gaps: int  # intervals longer than 2.5 nominal periods
    drops: int  # messages (or EMG chunks) missing according to their sequence numbers


@dataclass(frozen=True)
class EmgHeaders:
    """Per-message header fields of /emg/raw: (m,) arrays."""

    t0_ns: np.ndarray
    sample_rate_hz: np.ndarray
    channel_count: np.ndarray
    seq: np.ndarray
    n_samples: np.ndarray


EFFORT_TOPIC = "/label/grip_effort"


class Session:
    """An opened session file. Raises DexemgError for anything unreadable, never a traceback."""

    def __init__(self, path: str | os.PathLike[str], *, validate_crcs: bool = True) -> None:
        self.path = Path(path)
        self.validate_crcs = validate_crcs
        if not self.path.exists():
            raise DexemgError(f"{self.path}: no such file")
        if self.path.is_dir():
            raise DexemgError(f"{self.path} is a folder, not a session file")
        self._file = open(self.path, "rb")  # noqa: SIM115 - closed in close()/__del__
        if self._file.read(8) != MCAP_MAGIC:
            self.close()
            raise DexemgError(f"{self.path} is not an MCAP file")
        size = self.path.stat().st_size  # a finished MCAP file also ends with the magic
        if size >= 16:
            self._file.seek(size - 8)
        if size < 16 or self._file.read(8) != MCAP_MAGIC:
            self.close()
            raise DexemgError(f"{self.path} ends before its footer (truncated, or still being "
                              f"written); `dexemg doctor --recover {self.path}` saves what is "
                              "intact")
        self._file.seek(0)
        try:
            reader = make_reader(self._file)
            summary = reader.get_summary()
            metadata_records = list(reader.iter_metadata()) if summary is not None else []
        except (McapError, ValueError, KeyError, EOFError, UnicodeDecodeError, OSError) as exc:
            self.close()
            raise DexemgError(
                f"{self.path} is damaged ({describe(exc)}); try `dexemg doctor --recover`"
            ) from exc
        if summary is None:
            self.close()
            raise DexemgError(
                f"{self.path} has no index (truncated, e.g. by a crash); "
                f"run `dexemg doctor --recover {self.path}`"
            )
        self._summary: Summary = summary
        if validate_crcs:
            self._check_summary_crc()
        self.metadata = self._read_metadata(metadata_records)
        self.format_version = int(self.metadata.get("format_version", 0))
        if self.format_version > FORMAT_VERSION:
            self.close()
            raise DexemgError(
                f"{self.path} uses session format {self.format_version}, newer than this dexemg "
                f"reads ({FORMAT_VERSION}); upgrade dexemg"
            )
        self._check_schemas()

    # ------------------------------------------------------------------ CRCs
    def _footer(self) -> tuple[int, int, int]:
        """(file size, summary start, summary crc) from the footer record."""
        size = self._file.seek(0, os.SEEK_END)
        self._file.seek(size - len(MCAP_MAGIC) - _FOOTER_BYTES)
        footer = self._file.read(_FOOTER_BYTES)
        summary_start, _, summary_crc = struct.unpack_from("<QQI", footer, 9)
        return size, summary_start, summary_crc

    def _crc_of(self, start: int, end: int) -> int:
        """CRC-32 of the file's bytes [start, end), read in blocks."""
        crc = 0
        self._file.seek(start)
        left = end - start
        while left > 0:
            block = self._file.read(min(left, _CRC_BLOCK_BYTES))
            if not block:
                break
            crc = zlib.crc32(block, crc)
            left -= len(block)
        return crc

    def _check_summary_crc(self) -> None:
        """The summary (chunk and message indexes, schemas, statistics) is what every read
        trusts first: check it at open. A stored CRC of 0 means none was written."""
        size, summary_start, summary_crc = self._footer()
        if summary_crc == 0 or summary_start == 0:
            return
        # Summary bytes, then the footer's opcode, length and both offsets.
        end = size - len(MCAP_MAGIC) - 4
        if self._crc_of(summary_start, end) != summary_crc:
            self.close()
            raise DexemgError(f"{self.path}: summary CRC mismatch, the file is corrupt; "
                              f"`dexemg doctor --recover {self.path}` saves what is intact")

    def check_data_crc(self) -> None:
        """Check the CRC of the whole data section (every record before the summary).

        Reads the file once; whole-file reads (copies) call it, bulk reads of one topic rely
        on the summary CRC and the CRC of each chunk they decompress. Files written without a
        data CRC (0) pass.
        """
        size, summary_start, _ = self._footer()
        end = (summary_start or size - len(MCAP_MAGIC) - _FOOTER_BYTES) - _DATA_END_BYTES
        self._file.seek(end)
        record = self._file.read(_DATA_END_BYTES)
        if len(record) != _DATA_END_BYTES or record[0] != _OP_DATA_END:
            raise DexemgError(f"{self.path}: no data-end record where the footer points; the "
                              f"file is corrupt: `dexemg doctor --recover {self.path}`")
        (expected,) = struct.unpack_from("<I", record, 9)
        if expected != 0 and self._crc_of(0, end) != expected:
            raise DexemgError(f"{self.path}: data CRC mismatch, the file is corrupt; "
                              f"`dexemg doctor --recover {self.path}` saves what is intact")

    # ------------------------------------------------------------------ basics
    def _read_metadata(self, records: list[Any]) -> dict[str, Any]:
        for record in records:
            if record.name == METADATA_NAME:
                out: dict[str, Any] = {}
                for key, value in record.metadata.items():
                    try:
                        out[key] = json.loads(value)
                    except json.JSONDecodeError:
                        out[key] = value  # written by another tool: keep the raw string
                return out
        raise DexemgError(f"{self.path} has no `session` metadata record: not a dexemg session")

    def _check_schemas(self) -> None:
        for channel in self._summary.channels.values():
            schema = self._summary.schemas.get(channel.schema_id)
            name = schema.name if schema else ""
            if channel.message_encoding == "json":
                continue
            expected = KNOWN_TOPICS.get(channel.topic)
            if expected is not None and expected.schema_name != name:
                raise DexemgError(
                    f"{self.path}: topic {channel.topic} has schema {name!r}, "
                    f"expected {expected.schema_name!r}"
                )
            if name not in KNOWN_SCHEMAS:
                raise DexemgError(
                    f"{self.path}: topic {channel.topic} uses unknown schema {name!r} "
                    f"({channel.message_encoding}); this dexemg cannot decode it"
                )

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Session({str(self.path)!r})"

    def _channel(self, topic: str) -> Channel | None:
        for channel in self._summary.channels.values():
            if channel.topic == topic:
                return channel
        return None

    def _schema_of(self, channel: Channel) -> Schema | None:
        return self._summary.schemas.get(channel.schema_id)

    @property
    def topic_names(self) -> list[str]:
        return sorted(c.topic for c in self._summary.channels.values())

    def has_topic(self, topic: str) -> bool:
        channel = self._channel(topic)
        if channel is None:
            return False
        stats = self._summary.statistics
        return stats is None or stats.channel_message_counts.get(channel.id, 0) > 0

    @property
    def start_ns(self) -> int:
        return int(self._summary.statistics.message_start_time) if self._summary.statistics else 0

    @property
    def end_ns(self) -> int:
        return int(self._summary.statistics.message_end_time) if self._summary.statistics else 0

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    def _chunks(self, topic: str, start_ns: int | None = None,
                end_ns: int | None = None) -> Iterator[ChannelChunk]:
        channel = self._channel(topic)
        if channel is None:
            return iter(())
        return iter_channel_chunks(
            self._file, self._summary.chunk_indexes, channel.id,
            start_ns=start_ns, end_ns=end_ns, validate_crcs=self.validate_crcs,
        )

    def _payloads(self, topic: str, start_ns: int | None = None,
                  end_ns: int | None = None) -> Iterator[tuple[int, bytes]]:
        """(log_time_ns, payload bytes) of every message of a topic, in time order."""
        for chunk in self._chunks(topic, start_ns, end_ns):
            starts, lengths = message_payloads(chunk)
            raw = chunk.records.tobytes() if not chunk.records.flags.c_contiguous else chunk.records
            # numpy declares ndarray.__buffer__ only for Python >= 3.12; it is a buffer on 3.11 too.
            view = memoryview(raw)  # type: ignore[arg-type]
            for t, s, n in zip(chunk.log_times_ns.tolist(), starts.tolist(), lengths.tolist(),
                               strict=True):
                yield t, bytes(view[s : s + n])

    def _decoded(self, topic: str, start_ns: int | None = None,
                 end_ns: int | None = None) -> Iterator[tuple[int, Any]]:
        schema = KNOWN_TOPICS.get(topic) or schemas.joint_positions_schema(topic)
        cls = schema.message_class
        for t, payload in self._payloads(topic, start_ns, end_ns):
            msg = cls()
            try:
                msg.ParseFromString(payload)
            except Exception as exc:  # protobuf's DecodeError
                raise DexemgError(f"{self.path}: undecodable message on {topic}: {exc}") from exc
            yield t, msg

    # ------------------------------------------------------------------ EMG
    @cached_property
    def emg_rate_hz(self) -> float:
        rate = self.metadata.get("emg_sample_rate_hz")
        if rate:
            return float(rate)
        headers = self.emg_headers()
        return float(headers.sample_rate_hz[0]) if len(headers.t0_ns) else 0.0

    @cached_property
    def emg_channel_count(self) -> int:
        count = self.metadata.get("emg_channel_count")
        if count:
            return int(count)
        headers = self.emg_headers()
        return int(headers.channel_count[0]) if len(headers.t0_ns) else 0

    def _emg_blocks(self, start_ns: int | None, end_ns: int | None):
        """Per chunk: (headers arrays, samples (n, ch) float32)."""
        for chunk in self._chunks("/emg/raw", start_ns, end_ns):
            if len(chunk.offsets) == 0:
                continue
            yield _decode_emg_chunk(chunk, self.path)

    @_guarded
    def emg_headers(self) -> EmgHeaders:
        """Header fields of every /emg/raw message, without copying samples."""
        parts = [h for h, _ in self._emg_blocks(None, None)]
        if not parts:
            empty = np.zeros(0, np.int64)
            return EmgHeaders(empty, np.zeros(0), empty, empty, empty)
        return EmgHeaders(*(np.concatenate([getattr(p, f) for p in parts])
                            for f in ("t0_ns", "sample_rate_hz", "channel_count", "seq",
                                      "n_samples")))

    @_guarded
    def emg(self, start_ns: int | None = None,
            end_ns: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """All EMG samples: t_ns (n,) int64 per sample, samples_uV (n, channels) float32."""
        blocks = list(self._emg_blocks(start_ns, end_ns))
        channels = self.emg_channel_count
        if not blocks:
            return np.zeros(0, np.int64), np.zeros((0, channels), np.float32)
        # Blocks are (rows, ch) arrays or (messages, n, ch) strided views into the chunk:
        # either way each is copied exactly once, into the output.
        total = sum(int(np.prod(s.shape[:-1])) for _, s in blocks)
        samples = np.empty((total, blocks[0][1].shape[-1]), np.float32)
        t_ns = np.empty(total, np.int64)
        pos = 0
        for headers, block in blocks:
            n = int(np.prod(block.shape[:-1]))
            samples[pos : pos + n].reshape(block.shape)[...] = block
            t_ns[pos : pos + n] = _sample_times(headers)
            pos += n
        if start_ns is not None or end_ns is not None:
            keep = np.ones(total, bool)
            if start_ns is not None:
                keep &= t_ns >= start_ns
            if end_ns is not None:
                keep &= t_ns < end_ns
            return t_ns[keep], samples[keep]
        return t_ns, samples

    # ------------------------------------------------------------------ other topics
    @_guarded
    def keypoints(self, start_ns: int | None = None,
                  end_ns: int | None = None) -> KeypointFrames:
        t, pos, valid, skeleton = [], [], [], ""
        for t_ns, msg in self._decoded("/glove/keypoints", start_ns, end_ns):
            t.append(t_ns)
            pos.append(np.asarray(msg.positions_m, np.float32))
            valid.append(np.asarray(msg.valid, bool))
            skeleton = msg.skeleton
        if not t:
            return KeypointFrames(np.zeros(0, np.int64), np.zeros((0, 0, 3), np.float32),
                                  np.zeros((0, 0), bool), skeleton)
        k = len(valid[0])
        if any(len(v) != k for v in valid):
            raise DexemgError(f"{self.path}: keypoint count changes within /glove/keypoints")
        return KeypointFrames(np.asarray(t, np.int64), np.stack(pos).reshape(len(t), k, 3),
                              np.stack(valid), skeleton)

    @_guarded
    def joint_positions(self, topic: str, start_ns: int | None = None,
                        end_ns: int | None = None) -> JointPositions:
        t, values, names = [], [], ()
        for t_ns, msg in self._decoded(topic, start_ns, end_ns):
            if not names:
                names = tuple(msg.names)
            t.append(t_ns)
            values.append(np.asarray(msg.positions_rad, np.float64))
        if not t:
            return JointPositions(np.zeros(0, np.int64), (), np.zeros((0, 0)))
        return JointPositions(np.asarray(t, np.int64), names, np.stack(values))

    def joint_angles(self) -> JointPositions:
        return self.joint_positions("/glove/joint_angles")

    @_guarded
    def joint_targets(self, start_ns: int | None = None,
                      end_ns: int | None = None) -> JointTargets:
        t, q, res, col, held, names = [], [], [], [], [], ()
        for t_ns, msg in self._decoded("/robot/joint_targets", start_ns, end_ns):
            if not names:
                names = tuple(msg.names)
            t.append(t_ns)
            q.append(np.asarray(msg.positions_rad, np.float64))
            res.append(msg.residual_m)
            col.append(msg.in_collision)
            held.append(msg.held)
        if not t:
            raise DexemgError(
                f"{self.path} has no /robot/joint_targets; run `dexemg retarget {self.path}` first"
            )
        return JointTargets(np.asarray(t, np.int64), names, np.stack(q), np.asarray(res),
                            np.asarray(col, bool), np.asarray(held, bool))

    @_guarded
    def grip_effort(self) -> EffortLabels | None:
        """The grip-effort label, or None when the session has none (older recordings)."""
        if not self.has_topic(EFFORT_TOPIC):
            return None
        rows = self.json_messages(EFFORT_TOPIC)
        t = np.asarray([r[0] for r in rows], np.int64)
        effort = np.asarray([float(r[1].get("effort", np.nan)) for r in rows], np.float64)
        force = np.asarray([float(r[1].get("force_n", np.nan)) for r in rows], np.float64)
        return EffortLabels(t, effort, force)

    @_guarded
    def wrist_poses(self, start_ns: int | None = None, end_ns: int | None = None) -> WristPoses:
        return self._poses("/wrist/pose", start_ns, end_ns)

    @_guarded
    def hand_poses(self) -> WristPoses:
        """The hand base poses a teleop log sent (/teleop/hand_pose, robot world frame);
        empty for other files and for logs written before the topic existed."""
        return self._poses("/teleop/hand_pose", None, None)

    def _poses(self, topic: str, start_ns: int | None, end_ns: int | None) -> WristPoses:
        t, p, q = [], [], []
        for t_ns, msg in self._decoded(topic, start_ns, end_ns):
            t.append(t_ns)
            pp, oo = msg.pose.position, msg.pose.orientation
            p.append((pp.x, pp.y, pp.z))
            q.append((oo.x, oo.y, oo.z, oo.w))
        return WristPoses(np.asarray(t, np.int64), np.asarray(p, np.float64).reshape(-1, 3),
                          np.asarray(q, np.float64).reshape(-1, 4))

    @_guarded
    def segments(self) -> list[Segment]:
        out = [
            Segment(msg.start_ns, msg.end_ns, msg.label, msg.object_category, msg.trial, msg.phase)
            for _, msg in self._decoded("/task/segment")
        ]
        return sorted(out, key=lambda s: (s.start_ns, s.end_ns))

    @_guarded
    def json_messages(self, topic: str) -> list[tuple[int, dict[str, Any]]]:
        out = []
        for t, payload in self._payloads(topic):
            try:
                out.append((t, json.loads(payload)))
            except json.JSONDecodeError as exc:
                raise DexemgError(f"{self.path}: bad JSON on {topic}: {exc}") from exc
        return out

    def iter_raw(self, exclude_topics: Sequence[str] = ()) -> Iterator[tuple[TopicSchema, int, int,
                                                                              bytes]]:
        """Every message as (topic schema, log_time, publish_time, payload), for copying.

        Checks the data CRC before the first message and each chunk's CRC as it is read, so
        a copy never carries corrupt bytes into a file with fresh, valid CRCs.
        """
        if self.validate_crcs:
            self.check_data_crc()
        self._file.seek(0)
        reader = make_reader(self._file, validate_crcs=self.validate_crcs)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=True):
                if channel.topic in exclude_topics:
                    continue
                encoding = "json" if channel.message_encoding == "json" else "protobuf"
                topic_schema = TopicSchema(channel.topic, schema.name if schema else "", encoding)
                yield topic_schema, message.log_time, message.publish_time, message.data
        except (*_CORRUPTION, zstandard.ZstdError) as exc:
            raise DexemgError(
                f"{self.path} is corrupt ({describe(exc)}); "
                f"`dexemg doctor --recover {self.path}` saves what is intact"
            ) from exc

    # ------------------------------------------------------------------ statistics
    @cached_property
    @_guarded
    def topics(self) -> dict[str, TopicStats]:
        counts = self._summary.statistics.channel_message_counts if self._summary.statistics else {}
        out: dict[str, TopicStats] = {}
        for channel in sorted(self._summary.channels.values(), key=lambda c: c.topic):
            schema = self._schema_of(channel)
            if channel.topic == "/emg/raw":
                out[channel.topic] = self._emg_stats(schema.name if schema else "")
                continue
            times = np.concatenate(
                [c.log_times_ns for c in self._chunks(channel.topic)] or [np.zeros(0, np.int64)]
            )
            out[channel.topic] = _times_stats(
                channel.topic, schema.name if schema else "", times,
                int(counts.get(channel.id, len(times))), self._keypoint_drops()
                if channel.topic == "/glove/keypoints" else 0,
            )
        return out

    def _keypoint_drops(self) -> int:
        seqs = np.asarray([m.seq for _, m in self._decoded("/glove/keypoints")], np.int64)
        return int(np.clip(np.diff(seqs) - 1, 0, None).sum()) if len(seqs) > 1 else 0

    def _emg_stats(self, schema_name: str) -> TopicStats:
        h = self.emg_headers()
        m = len(h.t0_ns)
        if m == 0:
            return TopicStats("/emg/raw", schema_name, 0, 0, 0, 0, 0.0, 0.0, 0, 0)
        rate = float(h.sample_rate_hz[0])
        ends = h.t0_ns + np.round(h.n_samples * 1e9 / h.sample_rate_hz).astype(np.int64)
        total = int(h.n_samples.sum())
        duration_s = (int(ends[-1]) - int(h.t0_ns[0])) / 1e9
        period_ns = 1e9 / rate
        gaps = int(np.sum(h.t0_ns[1:] - ends[:-1] > 1.5 * period_ns)) if m > 1 else 0
        drops = int(np.clip(np.diff(h.seq.astype(np.int64)) - 1, 0, None).sum()) if m > 1 else 0
        measured = total / duration_s if duration_s > 0 else rate
        return TopicStats("/emg/raw", schema_name, m, total, int(h.t0_ns[0]), int(ends[-1]),
                          measured, duration_s, gaps, drops)


def _times_stats(topic: str, schema: str, times: np.ndarray, count: int, drops: int) -> TopicStats:
    if len(times) == 0:
        return TopicStats(topic, schema, count, 0, 0, 0, 0.0, 0.0, 0, 0)
    times = np.sort(times)
    duration_s = (int(times[-1]) - int(times[0])) / 1e9
    rate = (len(times) - 1) / duration_s if duration_s > 0 and len(times) > 1 else 0.0
    gaps = 0
    if len(times) > 2 and topic != "/task/segment":
        dt = np.diff(times)
        gaps = int(np.sum(dt > 2.5 * np.median(dt)))
    return TopicStats(topic, schema, count, len(times), int(times[0]), int(times[-1]), rate,
                      duration_s, gaps, drops)


def _sample_times(h: EmgHeaders) -> np.ndarray:
    """Time of every sample: t0 of its message plus its index over the sample rate."""
    n = h.n_samples.astype(np.int64)
    if len(n) and np.all(n == n[0]) and np.all(h.sample_rate_hz == h.sample_rate_hz[0]):
        step = np.round(np.arange(n[0]) * (1e9 / h.sample_rate_hz[0])).astype(np.int64)
        return (h.t0_ns[:, None] + step[None, :]).ravel()
    first = np.repeat(np.cumsum(n) - n, n)
    idx = np.arange(int(n.sum()), dtype=np.int64) - first
    period = np.repeat(1e9 / h.sample_rate_hz, n)
    return np.repeat(h.t0_ns, n) + np.round(idx * period).astype(np.int64)


def _decode_emg_chunk(chunk: ChannelChunk, path: Path) -> tuple[EmgHeaders, np.ndarray]:
    """Decode all /emg/raw messages of a chunk at once.

    Fast path: the writer's fixed header layout (see schemas.py) lets us read every header
    field by gathering bytes at fixed offsets, and when consecutive messages have equal size
    (the normal case after compaction) the samples form one strided array copied in one go.
    Files written by other tools fall back to protobuf decoding per message.
    """
    regular = _decode_emg_regular(chunk)
    if regular is not None:
        return regular
    buf = chunk.records
    starts, lengths = message_payloads(chunk)
    tags_ok = (
        np.all(lengths > 34)
        and np.all(buf[starts] == 0x09)
        and np.all(buf[starts + 9] == 0x11)
        and np.all(buf[starts + 18] == 0x1D)
        and np.all(buf[starts + 23] == 0x21)
        and np.all(buf[starts + 32] == 0x2A)
    )
    if not tags_ok:
        return _decode_emg_slow(chunk, path)
    t0 = gather_u64(buf, starts + 1).view(np.int64)
    rate = gather_u64(buf, starts + 10).view(np.float64)
    channels = buf[starts[:, None] + 19 + np.arange(4)].copy().view("<u4").ravel().astype(np.int64)
    seq = gather_u64(buf, starts + 24).astype(np.int64)
    # Packed-float length as a varint of up to 3 bytes (≤ 2 MiB per message).
    b0 = buf[starts + 33].astype(np.int64)
    b1 = buf[np.minimum(starts + 34, buf.size - 1)].astype(np.int64)
    b2 = buf[np.minimum(starts + 35, buf.size - 1)].astype(np.int64)
    one = b0 < 0x80
    two = ~one & (b1 < 0x80)
    three = ~one & ~two & (b2 < 0x80)
    if not np.all(one | two | three):
        return _decode_emg_slow(chunk, path)
    nbytes = np.where(one, b0, np.where(two, (b0 & 0x7F) | (b1 << 7),
                                        (b0 & 0x7F) | ((b1 & 0x7F) << 7) | (b2 << 14)))
    header = 34 + one * 0 + two * 1 + three * 2
    if np.any(header + nbytes != lengths) or np.any(channels == 0) or np.any(nbytes % 4):
        return _decode_emg_slow(chunk, path)
    if np.any(channels != channels[0]) or np.any((nbytes // 4) % channels):
        raise DexemgError(f"{path}: EMG channel count changes within the session")
    ch = int(channels[0])
    n_samples = nbytes // 4 // ch
    sample_starts = starts + header
    headers = EmgHeaders(t0, rate, channels, seq, n_samples)
    m = len(starts)
    if m > 1 and np.all(nbytes == nbytes[0]) and np.all(np.diff(sample_starts) ==
                                                         sample_starts[1] - sample_starts[0]):
        stride = int(sample_starts[1] - sample_starts[0])
        width = int(nbytes[0])
        view = np.lib.stride_tricks.as_strided(
            buf[int(sample_starts[0]):], shape=(m, width), strides=(stride, 1), writeable=False
        )
        samples = np.ascontiguousarray(view).view("<f4").reshape(-1, ch)
    else:
        samples = np.concatenate(
            [buf[s : s + n] for s, n in zip(sample_starts.tolist(), nbytes.tolist(), strict=True)]
        ).view("<f4").reshape(-1, ch)
    return headers, samples


def _emg_record_dtype(varint_bytes: int, n: int, channels: int) -> np.dtype:
    """One whole MCAP message record holding a writer-encoded EmgChunk, as a numpy record."""
    return np.dtype([
        ("opcode", "u1"), ("record_len", "<u8"), ("channel_id", "<u2"), ("sequence", "<u4"),
        ("log_time", "<u8"), ("publish_time", "<u8"),
        ("tag_t0", "u1"), ("t0_ns", "<i8"), ("tag_rate", "u1"), ("sample_rate_hz", "<f8"),
        ("tag_channels", "u1"), ("channel_count", "<u4"), ("tag_seq", "u1"), ("seq", "<u8"),
        ("tag_samples", "u1"), ("samples_len", "u1", (varint_bytes,)),
        ("samples", "<f4", (n, channels)),
    ])


def _decode_emg_regular(chunk: ChannelChunk) -> tuple[EmgHeaders, np.ndarray] | None:
    """The common case after a clean write: equal-size messages back to back in one chunk.

    The chunk is then an array of identical records, so a structured numpy view reads every
    header field and every sample in place, with no per-message work at all. Returns None
    when the chunk does not have that shape (the general path handles it).
    """
    buf, offsets = chunk.records, chunk.offsets
    m = len(offsets)
    if m < 2:
        return None
    stride = int(offsets[1] - offsets[0])
    first = int(offsets[0])
    if stride <= 0 or np.any(np.diff(offsets) != stride) or first + m * stride > buf.size:
        return None
    head = first + 31 + 33  # message header, then the EmgChunk fixed fields, then the varint
    if head + 3 > buf.size:
        return None
    nbytes, varint_bytes = 0, 0
    for i in range(3):
        byte = int(buf[head + i])
        nbytes |= (byte & 0x7F) << (7 * i)
        varint_bytes += 1
        if byte < 0x80:
            break
    channels = int(buf[first + 31 + 19 : first + 31 + 23].view("<u4")[0])
    if channels == 0 or nbytes % (4 * channels):
        return None
    n = nbytes // 4 // channels
    dtype = _emg_record_dtype(varint_bytes, n, channels)
    if dtype.itemsize != stride:
        return None
    rec = np.ndarray((m,), dtype=dtype, buffer=buf, offset=first, strides=(stride,))
    ok = (
        np.all(rec["opcode"] == 0x05) and np.all(rec["record_len"] == stride - 9)
        and np.all(rec["tag_t0"] == 0x09) and np.all(rec["tag_rate"] == 0x11)
        and np.all(rec["tag_channels"] == 0x1D) and np.all(rec["tag_seq"] == 0x21)
        and np.all(rec["tag_samples"] == 0x2A) and np.all(rec["channel_count"] == channels)
        and np.all(rec["samples_len"] == rec["samples_len"][0])
    )
    if not ok:
        return None
    headers = EmgHeaders(rec["t0_ns"].astype(np.int64), rec["sample_rate_hz"].astype(np.float64),
                         np.full(m, channels, np.int64), rec["seq"].astype(np.int64),
                         np.full(m, n, np.int64))
    return headers, rec["samples"]


def _decode_emg_slow(chunk: ChannelChunk, path: Path) -> tuple[EmgHeaders, np.ndarray]:
    cls = schemas.EMG.message_class
    starts, lengths = message_payloads(chunk)
    raw = chunk.records.tobytes()
    t0, rate, chans, seq, counts, blocks = [], [], [], [], [], []
    for s, n in zip(starts.tolist(), lengths.tolist(), strict=True):
        msg = cls()
        try:
            msg.ParseFromString(raw[s : s + n])
        except Exception as exc:
            raise DexemgError(f"{path}: undecodable /emg/raw message: {exc}") from exc
        ch = int(msg.channel_count)
        values = np.asarray(msg.samples, np.float32)
        if ch <= 0 or values.size % ch:
            raise DexemgError(f"{path}: /emg/raw message with {values.size} values, {ch} channels")
        t0.append(msg.t0_ns)
        rate.append(msg.sample_rate_hz)
        chans.append(ch)
        seq.append(msg.seq)
        counts.append(values.size // ch)
        blocks.append(values.reshape(-1, ch))
    if len(set(chans)) > 1:
        raise DexemgError(f"{path}: EMG channel count changes within the session")
    headers = EmgHeaders(np.asarray(t0, np.int64), np.asarray(rate, np.float64),
                         np.asarray(chans, np.int64), np.asarray(seq, np.int64),
                         np.asarray(counts, np.int64))
    return headers, np.concatenate(blocks)
