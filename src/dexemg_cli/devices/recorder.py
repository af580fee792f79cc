"""The recorder: every live stream into one session file, with health figures for a live panel.

One reader thread per source (so a stalled or failed device never blocks the others) feeds a
queue; the calling thread owns the SessionWriter, writes each chunk as it arrives, tracks
per-stream rate, drops and stalls, computes EMG quality over the last second, and advances the
optional protocol cues. Stalls, resumptions and failures are logged and written to
`/recorder/events`; clock offsets of LSL streams go to `/devices/clock`.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, Protocol, get_args

import numpy as np
from annotated_types import Interval, MinLen

from dexemg_cli.devices.base import Chunk, Source
from dexemg_cli.devices.quality import EmgQuality, StreamChecker, emg_quality
from dexemg_cli.errors import DexemgError
from dexemg_cli.toml_config import load, read_toml

log = logging.getLogger(__name__)

CueLabel = Literal["grasp", "rotate", "free", "rest", "place"]
CuePhase = Literal["", "reach", "grasp", "lift", "transport", "place", "release"]
ObjectCategory = Literal["", "tiny", "cylinder", "sphere", "irregular", "deformable"]
CUE_LABELS: tuple[str, ...] = get_args(CueLabel)
CUE_PHASES: tuple[str, ...] = get_args(CuePhase)
OBJECT_CATEGORIES: tuple[str, ...] = get_args(ObjectCategory)
PENDING_S = 0.1  # longest an EMG tail waits for more samples before it is written
EMG_GRID_TOLERANCE_S = 0.005  # stamp deviation from the nominal grid that starts a new message


# ---------------------------------------------------------------------------------- cues
@dataclass(frozen=True)
class Cue:
    """One prompt of a recording protocol and the /task/segment it becomes."""

    prompt: Annotated[str, MinLen(1)]  # shown to the subject (surrounding blanks dropped)
    label: CueLabel
    object_category: ObjectCategory = ""
    trial: Annotated[int, Interval(ge=0, le=1_000_000)] = 0
    phase: CuePhase = ""
    # > 0: the cue ends by itself after this long (a timed protocol); 0: Space/Enter ends it
    duration_s: Annotated[float, Interval(ge=0.0, le=3600.0)] = 0.0
    # a grip-effort cue: the share of the subject's maximal grip asked for (0 = rest),
    # written as /label/grip_effort over the cue's steady part
    effort: Annotated[float, Interval(ge=0.0, le=1.0)] | None = None

    def __post_init__(self) -> None:
        if not self.prompt.strip():
            raise DexemgError("cue prompt must not be blank")
        object.__setattr__(self, "prompt", self.prompt.strip())


@dataclass(frozen=True)
class CueFile:
    """A protocol file: `[[cue]]` tables, shown in order."""

    cue: Annotated[tuple[Cue, ...], MinLen(1)]


def load_cues(path: str | Path) -> list[Cue]:
    """Read `[[cue]]` tables (prompt, label, object_category, trial, phase) from a TOML file."""
    data = read_toml(path, "cue file")
    if "cue" not in data:
        raise DexemgError(f"cue file {path} has no [[cue]] entries")
    return list(load(CueFile, data, f"cue file {path}").cue)


@dataclass
class CueRunner:
    """Shows cues one by one; each advance closes the current cue as a segment."""

    cues: list[Cue]
    index: int = 0
    started_ns: int | None = None
    done: list[tuple[int, int, Cue]] = field(default_factory=list)

    @property
    def current(self) -> Cue | None:
        return self.cues[self.index] if self.index < len(self.cues) else None

    @property
    def next(self) -> Cue | None:
        return self.cues[self.index + 1] if self.index + 1 < len(self.cues) else None

    def begin(self, t_ns: int) -> None:
        self.started_ns = t_ns

    def advance(self, t_ns: int) -> tuple[int, int, Cue] | None:
        """Close the current cue at `t_ns` (returned as start, end, cue) and show the next."""
        cue = self.current
        if cue is None or self.started_ns is None:
            return None
        segment = (self.started_ns, max(t_ns, self.started_ns), cue)
        self.done.append(segment)
        self.index += 1
        self.started_ns = t_ns
        return segment


# ------------------------------------------------------------------------------- status
@dataclass
class StreamStatus:
    """What the live panel shows for one stream."""

    name: str
    kind: str
    device: str
    samples: int = 0
    chunks: int = 0
    rate_hz: float = 0.0  # measured over the last ~2 s
    nominal_rate_hz: float = 0.0
    dropped_samples: int = 0
    seq_gaps: int = 0  # chunks missing according to the source's sequence numbers
    stalled: bool = False
    failed: str = ""
    nonfinite_samples: int = 0  # EMG samples that arrived as NaN/inf (stored as 0)
    quality: EmgQuality | None = None


@dataclass
class RecorderStatus:
    elapsed_s: float
    duration_s: float | None
    streams: list[StreamStatus]
    cue: Cue | None
    next_cue: Cue | None
    cue_index: int
    cue_count: int
    events: list[str]


class RecordingWriter(Protocol):
    """What the recorder writes into: the calls it makes on the open session (SessionWriter
    is the one in the package). The recorder neither opens nor closes it."""

    def write_emg(self, t0_ns: int, samples_uV: np.ndarray, sample_rate_hz: float) -> None: ...

    def write_keypoints_batch(self, t_ns: np.ndarray, positions_m: np.ndarray,
                              valid: np.ndarray | None, skeleton: str = ...) -> None: ...

    def write_wrist_pose_batch(self, t_ns: np.ndarray, position_m: np.ndarray,
                               orientation_xyzw: np.ndarray) -> None: ...

    def write_segment(self, start_ns: int, end_ns: int, label: str, object_category: str = ...,
                      trial: int = ..., phase: str = ...) -> None: ...

    def write_json(self, topic: str, t_ns: int, payload: dict[str, Any]) -> None: ...

    def write_grip_effort_batch(self, t_ns: np.ndarray, effort: np.ndarray,
                                force_n: np.ndarray | None = None,
                                cue: Sequence[str] | None = None) -> None: ...


@dataclass
class _Stream:
    name: str
    source: Source
    status: StreamStatus
    last_seq: int | None = None
    last_t_ns: int = -1
    last_arrival: float = 0.0
    recent: deque = field(default_factory=lambda: deque(maxlen=256))  # (monotonic, n)
    window: np.ndarray | None = None  # EMG ring buffer (rate, C)
    window_fill: int = 0
    window_pos: int = 0
    pending_t: np.ndarray | None = None  # EMG samples waiting to fill a ~20 ms message
    pending_v: np.ndarray | None = None
    pending_since: float = 0.0
    pending_rate: float = 0.0
    checker: StreamChecker | None = None  # EMG: measured vs declared rate, flat/stuck channels


class Recorder:
    """Runs the sources into an open SessionWriter until the duration, a stop, or Ctrl-C.

    sources: stream name ("emg", "glove", "wrist") → started Source. The writer is not closed
    here; the caller's `with SessionWriter(...)` does that, so Ctrl-C still finalises the file.
    """

    def __init__(
        self,
        sources: Mapping[str, Source],
        writer: RecordingWriter,
        duration_s: float | None = None,
        cues: list[Cue] | None = None,
        stall_s: float = 1.0,
        quality_window_s: float = 1.0,
        read_timeout_s: float = 0.05,
    ) -> None:
        self.writer = writer
        self.duration_s = duration_s
        self.cues = CueRunner(list(cues or []))
        self.stall_s = stall_s
        self.quality_window_s = quality_window_s
        self.read_timeout_s = read_timeout_s
        self.events: list[str] = []
        self._streams: dict[str, _Stream] = {}
        for name, src in sources.items():
            device = src.name or name
            self._streams[name] = _Stream(name, src, StreamStatus(name, src.kind, device))
        self._queue: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._advance_requests = 0
        self._lock = threading.Lock()
        self._t0 = 0.0
        self._offsets_written: dict[str, int] = {}
        self._json_last_ns: dict[str, int] = {}

    # -------------------------------------------------------------- control from outside
    def request_stop(self) -> None:
        """Finish at the next loop turn (thread-safe)."""
        self._stop.set()

    def advance_cue(self) -> None:
        """Close the current cue and show the next (thread-safe; Space/Enter call this)."""
        with self._lock:
            self._advance_requests += 1

    # ------------------------------------------------------------------- the loop
    def _reader(self, stream: _Stream) -> None:
        """Pull one source until stopped; errors end only this stream."""
        while not self._stop.is_set():
            try:
                chunks = stream.source.read(self.read_timeout_s)
            except Exception as exc:  # report and end this stream only
                self._queue.put((stream.name, exc))
                return
            for chunk in chunks:
                self._queue.put((stream.name, chunk))

    def run(
        self,
        on_status: Callable[[RecorderStatus], None] | None = None,
        status_interval_s: float = 0.25,
    ) -> RecorderStatus:
        """Record until done; returns the final status. Ctrl-C ends the recording cleanly."""
        self._t0 = time.monotonic()
        now_ns = time.time_ns()
        self.cues.begin(now_ns)
        for stream in self._streams.values():
            stream.last_arrival = self._t0
        threads = [
            threading.Thread(target=self._reader, args=(s,), name=f"read-{s.name}", daemon=True)
            for s in self._streams.values()
        ]
        for t in threads:
            t.start()
        next_status = self._t0
        try:
            while not self._stop.is_set():
                self._drain(timeout_s=0.02)
                self._flush_pending()
                now = time.monotonic()
                self._check_stalls(now)
                self._apply_cue_advances()
                self._write_clock_offsets()
                if self.duration_s is not None and now - self._t0 >= self.duration_s:
                    break
                if self.cues.cues and self.cues.current is None:
                    break  # protocol finished
                if on_status is not None and now >= next_status:
                    on_status(self.status())
                    next_status = now + status_interval_s
        except KeyboardInterrupt:
            self._note("recording stopped by an interrupt (Ctrl-C or SIGTERM)")
        finally:
            self._stop.set()
            for t in threads:
                t.join(timeout=2.0)
            self._drain(timeout_s=0.0)
            self._flush_pending(force=True)
            self._finish()
        final = self.status()
        if on_status is not None:
            on_status(final)
        return final

    def _drain(self, timeout_s: float) -> None:
        """Write everything queued; wait up to `timeout_s` for the first item."""
        try:
            item = self._queue.get(timeout=timeout_s) if timeout_s > 0 else self._queue.get_nowait()
        except queue.Empty:
            return
        while True:
            self._handle_safely(*item)
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return

    def _handle_safely(self, name: str, item: Chunk | BaseException) -> None:
        """A chunk the session rejects ends that stream only; the others keep recording."""
        if self._streams[name].status.failed:
            return
        try:
            self._handle(name, item)
        except DexemgError as exc:
            self._handle(name, exc)

    def _handle(self, name: str, item: Chunk | BaseException) -> None:
        stream = self._streams[name]
        st = stream.status
        if isinstance(item, BaseException):
            st.failed = str(item)
            st.stalled = True
            self._note(f"{name} failed: {item}", stream=name, event="failed")
            return
        chunk = item
        n = len(chunk.t_ns)
        if stream.last_seq is not None and chunk.seq > stream.last_seq + 1:
            st.seq_gaps += chunk.seq - stream.last_seq - 1
        stream.last_seq = chunk.seq
        st.dropped_samples = int(stream.source.dropped_samples) or st.seq_gaps
        if n == 0:
            return
        now = time.monotonic()
        stream.last_arrival = now
        if st.stalled and not st.failed:
            st.stalled = False
            self._note(f"{name} resumed", stream=name, event="resumed")
        stream.recent.append((now, n))
        st.samples += n
        st.chunks += 1
        st.nominal_rate_hz = chunk.rate_hz
        t_ns = self._monotonic_times(stream, chunk.t_ns)
        if chunk.kind == "emg":
            bad = ~np.isfinite(chunk.values).all(axis=1)
            if bad.any():  # some amplifiers send NaN while an electrode is off
                if not st.nonfinite_samples:
                    self._note(f"{name}: non-finite EMG samples stored as 0", stream=name,
                               event="nonfinite")
                st.nonfinite_samples += int(bad.sum())
                chunk = Chunk(chunk.kind, chunk.t_ns,
                              np.where(np.isfinite(chunk.values), chunk.values,
                                       0.0).astype(np.float32),
                              chunk.rate_hz, chunk.seq)
            self._write_emg(stream, t_ns, chunk)  # refuses a chunk of the wrong shape
            self._check_signal(stream, chunk)
        elif chunk.kind == "keypoints":
            valid = chunk.valid
            if valid is None:
                valid = np.ones(chunk.values.shape[:2], bool)
            skeleton = stream.source.skeleton_name or "manus-25"
            self.writer.write_keypoints_batch(t_ns, chunk.values, valid, skeleton)
        elif chunk.kind == "wrist":
            self.writer.write_wrist_pose_batch(t_ns, chunk.values[:, :3], chunk.values[:, 3:7])
        else:
            raise DexemgError(f"source {name} produced unknown chunk kind {chunk.kind!r}")

    def _check_signal(self, stream: _Stream, chunk: Chunk) -> None:
        """Rate and flat/stuck checks on the stamps and values as received; one line each."""
        if stream.checker is None and chunk.rate_hz > 0 and chunk.values.ndim == 2:
            stream.checker = StreamChecker(chunk.rate_hz, chunk.values.shape[1])
        if stream.checker is not None:
            for message in stream.checker.push(chunk.t_ns, chunk.values):
                self._note(f"{stream.name}: {message}", stream=stream.name, event="signal")

    @staticmethod
    def _monotonic_times(stream: _Stream, t_ns: np.ndarray) -> np.ndarray:
        """Clock-offset updates can step times back by microseconds; never write backwards."""
        t = np.maximum.accumulate(np.asarray(t_ns, dtype=np.int64))
        t = np.maximum(t, stream.last_t_ns + 1)
        stream.last_t_ns = int(t[-1])
        return t

    def _write_emg(self, stream: _Stream, t_ns: np.ndarray, chunk: Chunk) -> None:
        """Buffer EMG and write it as messages of ~20 ms of consecutive samples.

        Devices and LSL pulls deliver blocks of any size; a short tail waits for the next
        block (at most `PENDING_S`) so messages stay near the 20 ms of the session contract.
        """
        rate = chunk.rate_hz
        if rate <= 0:
            raise DexemgError(f"EMG stream {stream.name} has no nominal sample rate")
        values = np.asarray(chunk.values, dtype=np.float32)
        self._update_window(stream, values, rate)
        if stream.pending_t is not None:
            t_ns = np.concatenate([stream.pending_t, t_ns])
            values = np.concatenate([stream.pending_v, values])
        else:
            stream.pending_since = time.monotonic()
        stream.pending_rate = rate
        self._emit_emg(stream, t_ns, values, rate, flush=False)

    def _emit_emg(self, stream: _Stream, t_ns: np.ndarray, values: np.ndarray, rate: float,
                  flush: bool) -> None:
        """Write whole messages; keep the tail pending unless `flush`.

        A message stores its first stamp and the nominal rate, so it is cut early where the
        stamps leave that grid by more than `EMG_GRID_TOLERANCE_S` (lost samples); smaller
        deviations are sender jitter and are not worth a new message.
        """
        per_msg = max(1, int(round(0.02 * rate)))
        period_ns = 1e9 / rate
        tol_ns = max(3 * period_ns, EMG_GRID_TOLERANCE_S * 1e9)
        n, pos, wrote = len(t_ns), 0, False
        while n - pos >= per_msg or (flush and pos < n):
            seg = t_ns[pos:pos + per_msg]
            drift = np.abs(seg - seg[0] - np.arange(len(seg)) * period_ns)
            off_grid = np.flatnonzero(drift > tol_ns)
            k = int(off_grid[0]) if len(off_grid) else len(seg)
            self.writer.write_emg(int(seg[0]), values[pos:pos + k], rate)
            pos += k
            wrote = True
        if pos == n:
            stream.pending_t = stream.pending_v = None
            return
        if wrote:  # a new tail: its wait starts now
            stream.pending_since = time.monotonic()
        stream.pending_t, stream.pending_v = t_ns[pos:], values[pos:]

    def _flush_pending(self, force: bool = False) -> None:
        """Write EMG tails that waited too long (or all of them at the end)."""
        now = time.monotonic()
        for stream in self._streams.values():
            if stream.pending_t is None or stream.pending_v is None:
                continue
            if force or now - stream.pending_since > PENDING_S:
                self._emit_emg(stream, stream.pending_t, stream.pending_v,
                               stream.pending_rate, flush=True)

    def _update_window(self, stream: _Stream, values: np.ndarray, rate: float) -> None:
        size = max(8, int(round(self.quality_window_s * rate)))
        if stream.window is None or stream.window.shape[1] != values.shape[1]:
            stream.window = np.zeros((size, values.shape[1]), np.float32)
            stream.window_fill = stream.window_pos = 0
        tail = values[-size:]
        k = len(tail)
        end = stream.window_pos + k
        if end <= size:
            stream.window[stream.window_pos:end] = tail
        else:
            first = size - stream.window_pos
            stream.window[stream.window_pos:] = tail[:first]
            stream.window[: k - first] = tail[first:]
        stream.window_pos = end % size
        stream.window_fill = min(size, stream.window_fill + k)

    def _check_stalls(self, now: float) -> None:
        for stream in self._streams.values():
            st = stream.status
            limit = max(self.stall_s, 5.0 / st.nominal_rate_hz if st.nominal_rate_hz else 0.0)
            if not st.stalled and now - stream.last_arrival > limit:
                st.stalled = True
                self._note(
                    f"{stream.name} stalled: no data for {now - stream.last_arrival:.1f} s",
                    stream=stream.name, event="stalled",
                )

    def _apply_cue_advances(self) -> None:
        with self._lock:
            count, self._advance_requests = self._advance_requests, 0
        for _ in range(count):
            segment = self.cues.advance(time.time_ns())
            if segment is not None:
                self._write_segment(segment)
        cue, started = self.cues.current, self.cues.started_ns
        if cue is not None and cue.duration_s > 0 and started is not None:
            end = started + int(cue.duration_s * 1e9)
            if time.time_ns() >= end:  # a timed cue ends exactly on time
                self._write_segment(self.cues.advance(end))  # type: ignore[arg-type]

    def _write_segment(self, segment: tuple[int, int, Cue]) -> None:
        start, end, cue = segment
        self.writer.write_segment(start, end, cue.label, cue.object_category, cue.trial, cue.phase)
        if cue.effort is not None:
            from dexemg_cli.devices.effort_cues import effort_cue_name, label_grid_ns
            from dexemg_cli.session.labels import cue_label_times

            t = cue_label_times(start, end, label_grid_ns(start, end, self._label_rate_hz()))
            if len(t):
                self.writer.write_grip_effort_batch(t, np.full(len(t), cue.effort),
                                                    cue=[effort_cue_name(cue.effort)] * len(t))

    def _label_rate_hz(self) -> float:
        """Cued effort labels tick at the glove's nominal rate (the pose labels'), else 100 Hz."""
        glove = self._streams.get("glove")
        rate = glove.status.nominal_rate_hz if glove is not None else 0.0
        return float(rate) if rate > 0 else 100.0

    def _write_clock_offsets(self) -> None:
        for stream in self._streams.values():
            offsets = stream.source.offsets
            if not offsets:
                continue
            done = self._offsets_written.get(stream.name, 0)
            for off in offsets[done:]:
                self._json("/devices/clock", off.t_ns,
                           {"stream": stream.name, "offset_s": off.offset_s})
            self._offsets_written[stream.name] = len(offsets)

    def _json(self, topic: str, t_ns: int, payload: dict) -> None:
        """A JSON record whose time never goes backwards on its topic."""
        t_ns = max(int(t_ns), self._json_last_ns.get(topic, -1) + 1)
        self._json_last_ns[topic] = t_ns
        self.writer.write_json(topic, t_ns, payload)

    def _note(self, message: str, stream: str = "", event: str = "note") -> None:
        """Log an event, keep it for the panel, and store it in the session."""
        log.warning("%s", message)
        self.events.append(message)
        self._json("/recorder/events", time.time_ns(),
                   {"stream": stream, "event": event, "message": message})

    def _finish(self) -> None:
        """Close the open cue and write a per-stream summary."""
        now_ns = time.time_ns()
        if self.cues.current is not None and self.cues.started_ns is not None:
            self._write_segment(self.cues.advance(now_ns))  # type: ignore[arg-type]
        self._write_clock_offsets()
        summary = {
            s.name: {
                "device": s.status.device, "kind": s.status.kind, "samples": s.status.samples,
                "chunks": s.status.chunks, "dropped_samples": s.status.dropped_samples,
                "seq_gaps": s.status.seq_gaps, "failed": s.status.failed,
                "nonfinite_samples": s.status.nonfinite_samples,
                # the device's own description at the end (e.g. final LSL clock offsets)
                "info": s.source.info(),
                **({"signal": s.checker.findings().as_dict()} if s.checker else {}),
            }
            for s in self._streams.values()
        }
        self._json("/recorder/summary", now_ns, {
            "elapsed_s": time.monotonic() - self._t0, "streams": summary,
        })

    def status(self) -> RecorderStatus:
        """A snapshot for the live panel (cheap: quality is computed on the 1 s window)."""
        now = time.monotonic()
        out = []
        for stream in self._streams.values():
            st = stream.status
            while stream.recent and now - stream.recent[0][0] > 2.0:
                stream.recent.popleft()
            if len(stream.recent) >= 2:
                span = now - stream.recent[0][0]
                n = sum(k for _, k in stream.recent) - stream.recent[0][1]
                st.rate_hz = n / span if span > 0 else 0.0
            else:
                st.rate_hz = 0.0
            if stream.window is not None and stream.window_fill >= 64:
                window = np.roll(stream.window, -stream.window_pos, axis=0)[-stream.window_fill:]
                st.quality = emg_quality(
                    window, st.nominal_rate_hz, stream.source.full_scale_uV
                )
            out.append(st)
        return RecorderStatus(
            elapsed_s=now - self._t0 if self._t0 else 0.0, duration_s=self.duration_s,
            streams=out, cue=self.cues.current, next_cue=self.cues.next,
            cue_index=self.cues.index, cue_count=len(self.cues.cues),
            events=list(self.events[-5:]),
        )


# ------------------------------------------------------------------- whole recordings
STREAM_KINDS = {"emg": "emg", "glove": "keypoints", "wrist": "wrist"}


def open_sources(specs: Mapping[str, str | None], **options: object) -> dict[str, Source]:
    """Open and start the named streams ({"emg": "lsl:type=EMG", ...}); on any failure stop
    the ones already started so no device is left connected."""
    from dexemg_cli.devices.registry import open_source

    started: dict[str, Source] = {}
    try:
        for name, spec in specs.items():
            if not spec:
                continue
            if name not in STREAM_KINDS:
                raise DexemgError(f"unknown stream {name!r}; use one of {', '.join(STREAM_KINDS)}")
            extra = options.get(name) or {}
            source = open_source(spec, STREAM_KINDS[name], **extra)  # type: ignore[arg-type]
            source.start()
            started[name] = source
    except BaseException:
        stop_sources(started)
        raise
    if not started:
        raise DexemgError("no device given; name at least one of --emg, --glove, --wrist")
    return started


def stop_sources(sources: Mapping[str, Source]) -> None:
    """Stop every source, logging (not raising) failures so the rest still stop."""
    for name, source in sources.items():
        try:
            source.stop()
        except Exception as exc:  # one bad device must not keep others connected
            log.warning("stopping %s failed: %s", name, exc)


def device_metadata(
    specs: Mapping[str, str | None], sources: Mapping[str, Source], subject_id: str,
    session_id: str, hand_side: str = "right",
) -> dict:
    """The `session` metadata record of a device recording (see the session contract)."""
    devices = {}
    for name, source in sources.items():
        info = source.info()
        devices[name] = dict(info, spec=specs[name], kind=source.kind)
    meta: dict = {
        "session_id": session_id, "subject_id": subject_id, "hand_side": hand_side,
        "devices": devices, "recorded_at_ns": time.time_ns(),
    }
    emg = sources.get("emg")
    first = specs.get("emg") or next(s for s in specs.values() if s)
    meta["source"] = str(first).partition(":")[0]
    if emg is not None:
        info = devices["emg"]
        rate = info.get("sample_rate_hz") or info.get("nominal_srate_hz")
        channels = info.get("channel_count") or bin(int(info.get("channel_mask", 0))).count("1")
        if not rate:
            raise DexemgError("the EMG stream declares no sample rate; an EMG stream needs one")
        meta.update(emg_sample_rate_hz=float(rate), emg_channel_count=int(channels),
                    emg_units="uV")
    return meta


def record_session(
    path: str | Path,
    sources: Mapping[str, Source],
    metadata: dict,
    duration_s: float | None = None,
    cues: list[Cue] | None = None,
    force: bool = False,
    on_status: Callable[[RecorderStatus], None] | None = None,
    on_recorder: Callable[[Recorder], None] | None = None,
    stall_s: float = 1.0,
) -> RecorderStatus:
    """Record started sources into `path` until the duration, the last cue, or Ctrl-C.

    The sources are stopped and the file finalised in every case; `on_recorder` receives the
    Recorder before it runs (to wire keys to `advance_cue` or a signal to `request_stop`).
    """
    from dexemg_cli.session import SessionWriter

    try:
        with SessionWriter(path, metadata=metadata, force=force) as writer:
            recorder = Recorder(sources, writer, duration_s=duration_s, cues=cues,
                                stall_s=stall_s)
            if on_recorder is not None:
                on_recorder(recorder)
            return recorder.run(on_status)
    finally:
        stop_sources(sources)
