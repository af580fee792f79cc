"""Writing sessions: typed topic writers over an indexed, zstd-chunked MCAP file.

Crash safety: data goes to `NAME.mcap.partial`, and a chunk is flushed to the OS at least every
`flush_interval_s` (0.5 s by default), so `kill -9` loses at most that much; `dexemg doctor
--recover` rebuilds an indexed file from the partial. On a clean close (including Ctrl-C or
SIGTERM inside the `with` block) the partial is finished and, when it holds many small chunks
(a live recording), compacted: messages are regrouped into large chunks, one topic per chunk,
which makes bulk reads of `/emg/raw` run near memory speed.

One writer per path: the partial is created exclusively (O_EXCL) and locked while written, so
a second writer on the same output refuses. A partial left by a crash is never deleted: the
writer refuses to start, naming `dexemg doctor NAME.mcap.partial --recover`; with `force` it
sets the old partial aside under a new name (`NAME.1.mcap.partial`) and starts afresh.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from dexemg_cli import __version__
from dexemg_cli.errors import DexemgError
from dexemg_cli.interrupts import finalise_on_signals
from dexemg_cli.io_utils import (
    PARTIAL_SUFFIX,
    check_output_path,
    create_exclusive,
    is_locked,
    lock_exclusive,
    os_error,
    publish_file,
)
from dexemg_cli.session import encode, schemas
from dexemg_cli.session.encode import encode_emg_chunk
from dexemg_cli.session.schemas import FORMAT_VERSION, METADATA_NAME, TopicSchema

PROFILE = "dexemg"
CHUNK_BYTES = 4 * 1024 * 1024  # target chunk size: big enough for fast bulk reads
log = logging.getLogger(__name__)


def encode_metadata(metadata: dict[str, Any]) -> dict[str, str]:
    """MCAP metadata values are strings: store each value as JSON so types survive."""
    record = {"format_version": json.dumps(FORMAT_VERSION)}
    record["software_version"] = json.dumps(f"dexemg {__version__}")
    for key, value in metadata.items():
        try:
            record[key] = json.dumps(value)
        except TypeError as exc:
            raise DexemgError(f"session metadata {key!r} is not JSON-serialisable: {exc}") from exc
    return record


class SessionWriter:
    """Write one session file; use as a context manager.

    metadata: JSON-able dict stored as the MCAP metadata record "session" (see docs/format.md).
    derived: False for a recording, where Ctrl-C ends the session normally and a failure keeps
    the partial for `doctor --recover`; True for a file computed from others (a retargeted
    copy, an import), which can be written again: a failure or Ctrl-C deletes its partial.
    set_aside_path: where `force` moved a crash's partial, if it did.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        metadata: dict[str, Any] | None = None,
        *,
        force: bool = False,
        flush_interval_s: float | None = 0.5,
        compact: bool = True,
        derived: bool = False,
    ) -> None:
        self.path = Path(path)
        if self.path.suffix != ".mcap":
            raise DexemgError(f"session files end in .mcap, got {self.path}")
        check_output_path(self.path, force)
        self.partial_path = self.path.with_name(self.path.name + PARTIAL_SUFFIX)
        self.metadata = dict(metadata or {})
        self._flush_interval_s = flush_interval_s
        self._compact = compact
        self._derived = derived
        self._force = force
        self.set_aside_path: Path | None = None
        encoded_metadata = encode_metadata(self.metadata)  # fail before creating any file
        self._file = self._open_partial(force)
        try:
            self._writer = Writer(self._file, chunk_size=CHUNK_BYTES,
                                  compression=CompressionType.ZSTD, enable_data_crcs=True)
            self._writer.start(profile=PROFILE, library=f"dexemg {__version__}")
            self._writer.add_metadata(METADATA_NAME, encoded_metadata)
        except OSError as exc:  # not even the header fits: nothing recorded, nothing kept
            self._file.close()
            self.partial_path.unlink(missing_ok=True)
            raise os_error(exc, self.path) from None
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._emg_channels: int | None = self.metadata.get("emg_channel_count")
        self._emg_next_t_ns: int | None = None
        self._emg_seq = 0
        self._keypoint_seq = 0
        self._last_t_ns: dict[str, int] = {}
        self._last_flush = time.monotonic()
        self._pending: dict[int, list[tuple[int, int, bytes]]] = defaultdict(list)
        self._pending_bytes: dict[int, int] = defaultdict(int)
        self._chunk_bytes: dict[int, list[int]] = defaultdict(list)
        self._encoded_names: dict[tuple[str, ...], bytes] = {}
        self._closed = False
        self._signals: Any = None
        self._writer.flush()

    def _open_partial(self, force: bool) -> Any:
        """Create the partial exclusively and lock it; deal with one that is already there."""
        partial = self.partial_path
        try:
            f = create_exclusive(partial)
        except FileExistsError:
            check_session_output(self.path, force)
            self.set_aside_path = _set_aside(partial)
            log.warning("moved the interrupted %s to %s", partial, self.set_aside_path)
            try:
                f = create_exclusive(partial)
            except FileExistsError:
                raise DexemgError(f"another process started writing {self.path}; "
                                  "one writer per file") from None
        if not lock_exclusive(f):  # someone locked the file between our create and now
            f.close()
            raise DexemgError(f"another process is writing {self.path}; one writer per file")
        return f

    # ------------------------------------------------------------------ plumbing
    def __enter__(self) -> SessionWriter:
        # Ctrl-C and SIGTERM finalise: the with-block unwinds and close() runs, even when the
        # process inherited SIGINT as ignored.
        self._signals = finalise_on_signals()
        self._signals.__enter__()
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        try:
            stopped = exc_type is not None and issubclass(exc_type, KeyboardInterrupt)
            if exc_type is None or (stopped and not self._derived):
                self.close()
                return
            # A failure mid-write: never publish the file. A recording keeps its partial
            # (recoverable); a derived file removes it.
            self._abort_quietly()
            if isinstance(exc, OSError) and (exc.filename is None
                                             or str(exc.filename) == str(self.partial_path)):
                raise self.write_failed(exc) from None
        finally:
            if self._signals is not None:
                self._signals.__exit__(None, None, None)
                self._signals = None

    def write_failed(self, exc: OSError) -> DexemgError:
        """One line for a write that the operating system refused (disk full, say): the
        reason, and where a recording's data so far is kept."""
        err = os_error(exc, self.path)
        if self._derived or not self.partial_path.exists():
            return err
        return DexemgError(f"{err}; the recording so far is in {self.partial_path} "
                           f"(save it with `dexemg doctor {self.partial_path} --recover`)")

    def _abort_quietly(self) -> None:
        """`abort`, where the disk that just failed may fail again: a recording's partial
        keeps what reached it; a derived file's partial is removed."""
        try:
            self.abort()
        except OSError:
            with contextlib.suppress(OSError):
                self._file.close()
        if self._derived:
            self.partial_path.unlink(missing_ok=True)

    def _channel(self, schema: TopicSchema) -> int:
        channel_id = self._channels.get(schema.topic)
        if channel_id is not None:
            return channel_id
        schema_id = self._schemas.get(schema.schema_name)
        if schema_id is None:
            schema_encoding = "jsonschema" if schema.encoding == "json" else "protobuf"
            schema_id = self._writer.register_schema(
                schema.schema_name, schema_encoding, schema.schema_data
            )
            self._schemas[schema.schema_name] = schema_id
        channel_id = self._writer.register_channel(schema.topic, schema.encoding, schema_id)
        self._channels[schema.topic] = channel_id
        self._sequence[channel_id] = 0
        return channel_id

    def _add(self, schema: TopicSchema, log_time_ns: int, data: bytes,
             publish_time_ns: int | None = None) -> None:
        if self._closed:
            raise DexemgError(f"session {self.path} is already closed")
        channel_id = self._channel(schema)
        log_time_ns = int(log_time_ns)
        self._pending[channel_id].append(
            (log_time_ns, log_time_ns if publish_time_ns is None else int(publish_time_ns), data)
        )
        self._pending_bytes[channel_id] += len(data)
        if self._pending_bytes[channel_id] >= CHUNK_BYTES:
            self._flush_channel(channel_id)
        if (self._flush_interval_s is not None
                and time.monotonic() - self._last_flush >= self._flush_interval_s):
            self.flush()

    def _flush_channel(self, channel_id: int) -> None:
        messages = self._pending[channel_id]
        if not messages:
            return
        seq = self._sequence[channel_id]
        add = self._writer.add_message
        for log_time, publish_time, data in messages:
            add(channel_id, log_time=log_time, data=data, publish_time=publish_time,
                sequence=seq & 0xFFFFFFFF)
            seq += 1
        self._sequence[channel_id] = seq
        self._writer.flush()  # ends the chunk: one topic per chunk
        self._chunk_bytes[channel_id].append(self._pending_bytes[channel_id])
        self._pending_bytes[channel_id] = 0
        messages.clear()

    def flush(self) -> None:
        """Write everything buffered, one chunk per topic, and hand it to the OS.

        Buffering per topic keeps each chunk to one topic, which bulk reads rely on; a topic
        is also flushed on its own once it fills a chunk. The time bound (flush_interval_s)
        is what limits data lost in a crash; `flush_interval_s=None` (offline writers, e.g. the
        synthetic operator) ends chunks by size only, so the file's bytes depend on its data
        alone, never on how fast it was produced.
        """
        for channel_id in self._pending:
            self._flush_channel(channel_id)
        self._last_flush = time.monotonic()

    def _check_times(self, topic: str, t_ns: np.ndarray) -> None:
        if len(t_ns) == 0:
            return
        last = self._last_t_ns.get(topic)
        if np.any(np.diff(t_ns) < 0) or (last is not None and int(t_ns[0]) < last):
            raise DexemgError(f"non-monotonic timestamps on {topic}: timestamps must not go "
                              "backwards")
        self._last_t_ns[topic] = int(t_ns[-1])

    def _check_time(self, topic: str, t_ns: int) -> int:
        t_ns = int(t_ns)
        last = self._last_t_ns.get(topic)
        if last is not None and t_ns < last:
            raise DexemgError(
                f"non-monotonic timestamp on {topic}: {t_ns} ns after {last} ns; "
                "timestamps must not go backwards"
            )
        self._last_t_ns[topic] = t_ns
        return t_ns

    # ------------------------------------------------------------------ topics
    def write_emg(self, t0_ns: int, samples_uV: np.ndarray, sample_rate_hz: float,
                  *, seq: int | None = None, publish_time_ns: int | None = None) -> None:
        """One block of consecutive EMG samples, (n, channels) in µV; t0_ns = first sample.

        seq: the device's packet counter, when it has one, so packets the device lost show as
        drops; by default messages are numbered consecutively.
        """
        samples = np.asarray(samples_uV, dtype=np.float32)
        if samples.ndim != 2 or samples.shape[0] == 0:
            raise DexemgError(f"EMG samples must be (n, channels) with n > 0, got {samples.shape}")
        if self._emg_channels is None:
            self._emg_channels = samples.shape[1]
        elif samples.shape[1] != self._emg_channels:
            raise DexemgError(
                f"EMG chunk has {samples.shape[1]} channels but this session has "
                f"{self._emg_channels}"
            )
        if not np.isfinite(samples).all():
            raise DexemgError("EMG samples contain NaN or infinite values")
        if not sample_rate_hz > 0:
            raise DexemgError(f"EMG sample rate must be positive, got {sample_rate_hz}")
        t0_ns = self._check_time("/emg/raw", t0_ns)
        if seq is not None:
            if seq < self._emg_seq:
                raise DexemgError(f"EMG seq {seq} after {self._emg_seq - 1}: must increase")
            self._emg_seq = int(seq)
        data = encode_emg_chunk(t0_ns, float(sample_rate_hz), samples, self._emg_seq)
        self._emg_seq += 1
        self._add(schemas.EMG, t0_ns, data, publish_time_ns)

    def write_keypoints(self, t_ns: int, positions_m: np.ndarray, valid: np.ndarray | None = None,
                        skeleton: str = "manus-25") -> None:
        """Glove keypoints (K, 3) in the wrist frame, metres; valid (K,) marks tracked points."""
        positions = np.asarray(positions_m, dtype=np.float32)
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise DexemgError(f"keypoints must be (K, 3), got {positions.shape}")
        self.write_keypoints_batch(np.asarray([t_ns], np.int64), positions[None],
                                   None if valid is None else np.asarray(valid)[None], skeleton)

    def write_keypoints_batch(self, t_ns: np.ndarray, positions_m: np.ndarray,
                              valid: np.ndarray | None, skeleton: str = "manus-25") -> None:
        """(n,) times, (n, K, 3) positions, (n, K) valid."""
        positions = np.asarray(positions_m, dtype="<f4")
        times = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        if positions.ndim != 3 or positions.shape[2] != 3 or len(positions) != len(times):
            raise DexemgError(f"keypoint batch must be (n, K, 3) with n = {len(times)} times, "
                              f"got {positions.shape}")
        n, k = positions.shape[:2]
        valid_arr = np.ones((n, k), bool) if valid is None else np.asarray(valid, dtype=bool)
        if valid_arr.shape != (n, k):
            raise DexemgError(f"keypoint valid mask must be ({n}, {k}), got {valid_arr.shape}")
        self._check_times("/glove/keypoints", times)
        skeleton_field = encode.length_delimited(0x12, skeleton.encode())
        pos_bytes = positions.tobytes()
        valid_bytes = valid_arr.astype(np.uint8).tobytes()
        pw, vw = k * 12, k
        for i, t in enumerate(times.tolist()):
            data = encode.encode_keypoints(t, skeleton_field, pos_bytes[i * pw:(i + 1) * pw],
                                           valid_bytes[i * vw:(i + 1) * vw], self._keypoint_seq)
            self._keypoint_seq += 1
            self._add(schemas.KEYPOINTS, t, data)

    def write_joint_positions(self, topic: str, t_ns: int, names: Sequence[str],
                              positions_rad: np.ndarray) -> None:
        """Named joint angles on any topic (/glove/joint_angles, /model/prediction, …)."""
        self.write_joint_positions_batch(topic, np.asarray([t_ns], np.int64), names,
                                         np.asarray(positions_rad, np.float64)[None])

    def write_joint_positions_batch(self, topic: str, t_ns: np.ndarray, names: Sequence[str],
                                    positions_rad: np.ndarray) -> None:
        """(n,) times, (n, J) positions for J named joints."""
        positions, times = self._joint_batch(topic, t_ns, names, positions_rad)
        schema = schemas.joint_positions_schema(topic)
        names_bytes = self._names_field(names)
        width = len(names) * 8
        raw = positions.tobytes()
        for i, t in enumerate(times.tolist()):
            self._add(schema, t, encode.encode_joint_positions(
                t, names_bytes, raw[i * width:(i + 1) * width]))

    def _joint_batch(self, topic: str, t_ns: np.ndarray, names: Sequence[str],
                     positions_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        positions = np.asarray(positions_rad, dtype="<f8")
        times = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        if positions.shape != (len(times), len(names)):
            raise DexemgError(f"{topic}: {len(times)} times and {len(names)} names need positions "
                              f"of shape ({len(times)}, {len(names)}), got {positions.shape}")
        if not np.isfinite(positions).all():
            raise DexemgError(f"{topic}: joint positions contain NaN or infinite values")
        self._check_times(topic, times)
        return positions, times

    def _names_field(self, names: Sequence[str]) -> bytes:
        key = tuple(names)
        cached = self._encoded_names.get(key)
        if cached is None:
            cached = self._encoded_names[key] = encode.names_field(0x12, key)
        return cached

    def write_joint_angles(self, t_ns: int, names: Sequence[str], angles_rad: np.ndarray) -> None:
        self.write_joint_positions("/glove/joint_angles", t_ns, names, angles_rad)

    def write_joint_angles_batch(self, t_ns: np.ndarray, names: Sequence[str],
                                 angles_rad: np.ndarray) -> None:
        self.write_joint_positions_batch("/glove/joint_angles", t_ns, names, angles_rad)

    def write_wrist_pose(self, t_ns: int, position_m: np.ndarray, orientation_xyzw: np.ndarray,
                         frame_id: str = "world") -> None:
        """Wrist pose in the tracker's world frame, as foxglove.PoseInFrame."""
        self.write_wrist_pose_batch(np.asarray([t_ns], np.int64),
                                    np.asarray(position_m, np.float64)[None],
                                    np.asarray(orientation_xyzw, np.float64)[None], frame_id)

    def write_wrist_pose_batch(self, t_ns: np.ndarray, position_m: np.ndarray,
                               orientation_xyzw: np.ndarray, frame_id: str = "world") -> None:
        """(n,) times, (n, 3) positions in metres, (n, 4) quaternions xyzw."""
        self._write_poses(schemas.WRIST_POSE, t_ns, position_m, orientation_xyzw, frame_id)

    def write_hand_pose_batch(self, t_ns: np.ndarray, position_m: np.ndarray,
                              orientation_xyzw: np.ndarray, frame_id: str = "world") -> None:
        """The hand base poses teleop sent (robot world frame), on /teleop/hand_pose; the same
        shapes as `write_wrist_pose_batch`."""
        self._write_poses(schemas.HAND_POSE, t_ns, position_m, orientation_xyzw, frame_id)

    def _write_poses(self, schema: TopicSchema, t_ns: np.ndarray, position_m: np.ndarray,
                     orientation_xyzw: np.ndarray, frame_id: str) -> None:
        p = np.asarray(position_m, dtype=np.float64)
        q = np.asarray(orientation_xyzw, dtype=np.float64)
        times = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        n = len(times)
        finite = np.isfinite(p).all() and np.isfinite(q).all()
        if p.shape != (n, 3) or q.shape != (n, 4) or not finite:
            raise DexemgError(f"{schema.topic} poses need finite positions (n, 3), quaternions "
                              "xyzw (n, 4)")
        self._check_times(schema.topic, times)
        frame_field = encode.length_delimited(0x12, frame_id.encode())
        for t, pi, qi in zip(times.tolist(), p.tolist(), q.tolist(), strict=True):
            self._add(schema, t, encode.encode_pose_in_frame(t, frame_field, pi, qi))

    def write_segment(self, start_ns: int, end_ns: int, label: str, object_category: str = "",
                      trial: int = 0, phase: str = "") -> None:
        """A protocol annotation; logged at its start time."""
        if int(end_ns) < int(start_ns):
            raise DexemgError(f"segment {label!r} ends ({end_ns}) before it starts ({start_ns})")
        msg = schemas.SEGMENT.message_class(
            start_ns=int(start_ns), end_ns=int(end_ns), label=label,
            object_category=object_category, trial=int(trial), phase=phase,
        )
        self._add(schemas.SEGMENT, int(start_ns), msg.SerializeToString())

    def write_joint_targets(self, t_ns: int, names: Sequence[str], positions_rad: np.ndarray,
                            residual_m: float, in_collision: bool, held: bool = False) -> None:
        self.write_joint_targets_batch(np.asarray([t_ns], np.int64), names,
                                       np.asarray(positions_rad, np.float64)[None],
                                       np.asarray([residual_m]), np.asarray([in_collision]),
                                       np.asarray([held]))

    def write_joint_targets_batch(self, t_ns: np.ndarray, names: Sequence[str],
                                  positions_rad: np.ndarray, residual_m: np.ndarray,
                                  in_collision: np.ndarray, held: np.ndarray | None = None) -> None:
        """(n,) times, (n, J) positions, (n,) residuals in metres and flags."""
        topic = "/robot/joint_targets"
        positions, times = self._joint_batch(topic, t_ns, names, positions_rad)
        n = len(times)
        residual = np.asarray(residual_m, np.float64).reshape(-1)
        collision = np.asarray(in_collision, bool).reshape(-1)
        held_arr = np.zeros(n, bool) if held is None else np.asarray(held, bool).reshape(-1)
        if not (len(residual) == len(collision) == len(held_arr) == n):
            raise DexemgError(f"{topic}: residual and flags need one value per frame ({n})")
        names_bytes = self._names_field(names)
        width = len(names) * 8
        raw = positions.tobytes()
        for i, t in enumerate(times.tolist()):
            self._add(schemas.JOINT_TARGETS, t, encode.encode_joint_targets(
                t, names_bytes, raw[i * width:(i + 1) * width], float(residual[i]),
                bool(collision[i]), bool(held_arr[i])))

    def write_grip_effort_batch(self, t_ns: np.ndarray, effort: np.ndarray,
                                force_n: np.ndarray | None = None,
                                cue: Sequence[str] | None = None) -> None:
        """(n,) times, (n,) grip effort in [0, 1] of the user's maximal grip, optionally the
        summed fingertip force (N) and the cue shown, on /label/grip_effort."""
        topic = "/label/grip_effort"
        times = np.asarray(t_ns, np.int64).reshape(-1)
        e = np.asarray(effort, np.float64).reshape(-1)
        f = None if force_n is None else np.asarray(force_n, np.float64).reshape(-1)
        if len(e) != len(times) or (f is not None and len(f) != len(times)) or (
                cue is not None and len(cue) != len(times)):
            raise DexemgError(f"{topic}: need one effort (and force, cue) per time")
        if not np.all(np.isfinite(e)) or e.size and (e.min() < 0.0 or e.max() > 1.0):
            raise DexemgError(f"{topic}: effort must be finite and within [0, 1]")
        if f is not None and not np.all(np.isfinite(f) & (f >= 0.0)):
            raise DexemgError(f"{topic}: grip force must be finite and ≥ 0 N")
        self._check_times(topic, times)
        schema = schemas.json_schema(topic)
        # formatted directly (finite floats print as JSON numbers): json.dumps per row costs
        # as much as the rest of the synthetic session's glove messages
        efforts = np.round(e, 6).tolist()
        forces = np.round(f, 4).tolist() if f is not None else None
        cues = [json.dumps(str(c)) for c in cue] if cue is not None else None
        for i, t in enumerate(times.tolist()):
            row = f'{{"effort": {efforts[i]!r}'
            if forces is not None:
                row += f', "force_n": {forces[i]!r}'
            if cues is not None:
                row += f', "cue": {cues[i]}'
            self._add(schema, t, (row + "}").encode())

    def write_json(self, topic: str, t_ns: int, payload: dict[str, Any]) -> None:
        """Small structured records (e.g. /teleop/stats) as JSON messages."""
        t_ns = self._check_time(topic, t_ns)
        self._add(schemas.json_schema(topic), t_ns, json.dumps(payload).encode())

    def copy_from(self, session: Any, exclude_topics: Sequence[str] = ()) -> int:
        """Copy every message of another Session (raw bytes, original times). Returns the count."""
        count = 0
        for schema, log_time, publish_time, data in session.iter_raw(exclude_topics):
            self._add(schema, log_time, data, publish_time)
            count += 1
        return count

    # ------------------------------------------------------------------ finishing
    def close(self) -> Path:
        """Finish the file, compact it, and move it into place. Idempotent.

        The lock on the partial is held until the file is in place, so no second writer takes
        over the partial while it is being published; without `force` the publishing rename
        never replaces a file that appeared meanwhile."""
        if self._closed:
            return self.path
        try:
            self.flush()
            self._closed = True
            self._writer.finish()
            self._file.flush()
            if self._compact and self._needs_compaction():
                from dexemg_cli.session.compact import compact

                compact(self.partial_path, self.path, self._force)
                self.partial_path.unlink()
            else:
                publish_file(self.partial_path, self.path, self._force)
        except BaseException as exc:
            self._closed = True  # never finish the file twice: that would append a second end
            with contextlib.suppress(OSError):
                self._file.close()
            if self._derived:
                self.partial_path.unlink(missing_ok=True)
            if isinstance(exc, OSError):
                raise self.write_failed(exc) from None
            raise
        finally:
            with contextlib.suppress(OSError):
                self._file.close()
        return self.path

    def _needs_compaction(self) -> bool:
        """Live recordings flush small chunks twice a second; regroup those into big ones.

        Offline writers (synthetic generation, retargeting) fill big chunks and a few tails per
        topic, which cost bulk reads nothing, so they skip the extra pass.
        """
        chunks = sum(len(sizes) for sizes in self._chunk_bytes.values())
        total = sum(sum(sizes) for sizes in self._chunk_bytes.values())
        return chunks > 8 * len(self._chunk_bytes) + total / (CHUNK_BYTES / 4)

    def abort(self) -> None:
        """Stop writing after an error; the partial file stays for `doctor --recover`."""
        if self._closed:
            return
        try:
            self.flush()
        finally:
            self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()


def check_session_output(path: str | os.PathLike[str], force: bool) -> None:
    """Whether a SessionWriter could start on `path` now: the output rules of
    `check_output_path`, no live writer on it, and no crash's partial (unless `force`, which
    sets the partial aside). Commands call it before connecting devices."""
    path = Path(path)
    check_output_path(path, force)
    partial = path.with_name(path.name + PARTIAL_SUFFIX)
    if partial.is_dir():
        raise DexemgError(f"{partial} is a folder; remove it or choose another output")
    if not partial.exists():
        return
    if is_locked(partial):
        raise DexemgError(f"another process is writing {path} (its {partial.name} is locked); "
                          "one writer per file: wait for it or choose another output")
    if not force:
        raise DexemgError(f"{partial} is left from an interrupted recording; save it with "
                          f"`dexemg doctor {partial} --recover`, or pass --force to set it "
                          "aside and start afresh")


def _set_aside(partial: Path) -> Path:
    """Rename a crash's `NAME.mcap.partial` to the first free `NAME.N.mcap.partial`."""
    stem = partial.name.removesuffix(".mcap" + PARTIAL_SUFFIX)
    for n in range(1, 10_000):
        target = partial.with_name(f"{stem}.{n}.mcap{PARTIAL_SUFFIX}")
        if not target.exists():
            try:
                os.rename(partial, target)
            except OSError as exc:
                raise os_error(exc, partial, "move aside") from None
            return target
    raise DexemgError(f"too many interrupted recordings beside {partial}; recover or remove them")
