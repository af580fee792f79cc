"""`replay:SESSION.mcap` — a recorded session played back as a live source.

The embedded default for trying `teleop` without hardware, and the way tests drive the
control loop: chunks become available when the clock passes their (re-based) sample times, so
with a `SystemClock` playback is real time and with a `SimulatedClock` it runs exactly as fast
as the consumer advances time. Sample times are re-stamped onto the clock, as a live device's
would be.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import overload

import numpy as np

from dexemg_cli.clock import Clock, SystemClock
from dexemg_cli.devices.base import Chunk, ClockOffset, StreamKind
from dexemg_cli.errors import DexemgError

# Live devices deliver EMG in packets of ~20 ms; replay re-chunks on the same grid.
CHUNK_S = 0.02


@dataclass(frozen=True)
class Recording:
    """One stream of a session, in memory: per-sample times and values.

    t_ns: (n,) int64 session clock; values: emg (n, C) µV, wrist (n, 7) xyz m + quaternion xyzw,
    keypoints (n, K, 3) m; valid: keypoints (n, K) bool else None.
    """

    kind: StreamKind
    t_ns: np.ndarray
    values: np.ndarray
    rate_hz: float
    valid: np.ndarray | None = None
    skeleton: str = ""  # keypoints: the session's skeleton name


def load_recording(path: str | Path, kind: StreamKind) -> Recording:
    """Read one stream of a session file; a file without it is a clear error."""
    from dexemg_cli.session import Session

    if not str(path):
        raise DexemgError("replay needs a session file: replay:PATH.mcap")
    path = Path(path)
    if not path.exists():
        raise DexemgError(f"replay file {path} does not exist")
    session = Session(path)
    topic = {"emg": "/emg/raw", "wrist": "/wrist/pose", "keypoints": "/glove/keypoints"}[kind]
    stats = session.topics.get(topic)
    if stats is None or stats.message_count == 0:
        raise DexemgError(f"{path} has no {topic} messages to replay as a {kind} source")
    if kind == "emg":
        t_ns, samples_uV = session.emg()
        return Recording(kind, np.asarray(t_ns, np.int64), np.asarray(samples_uV, np.float32),
                         float(session.emg_rate_hz))
    if kind == "wrist":
        poses = session.wrist_poses()
        values = np.concatenate([poses.position_m, poses.orientation_xyzw], axis=1)
        return Recording(kind, np.asarray(poses.t_ns, np.int64), values.astype(np.float64),
                         float(stats.rate_hz or 0.0))
    frames = session.keypoints()
    return Recording(kind, np.asarray(frames.t_ns, np.int64), frames.positions_m,
                     float(stats.rate_hz or 0.0), valid=frames.valid, skeleton=frames.skeleton)


class ReplaySource:
    """Plays a `Recording` against a clock, in chunks on a 20 ms grid.

    speed: playback rate (2 = twice real time); loop: start over at the end instead of
    finishing. `exhausted` turns true once every chunk has been delivered (never when looping).
    """

    def __init__(
        self,
        recording: Recording,
        clock: Clock | None = None,
        speed: float = 1.0,
        loop: bool = False,
        name: str = "replay",
    ) -> None:
        if speed <= 0:
            raise DexemgError(f"replay speed must be positive, got {speed}")
        if len(recording.t_ns) == 0:
            raise DexemgError(f"{name}: the recording has no samples")
        self.kind: StreamKind = recording.kind
        self.name = name
        self.rate_hz = recording.rate_hz
        self._rec = recording
        self._clock = clock or SystemClock()
        self._speed = float(speed)
        self._loop = loop
        rel_ns = recording.t_ns - recording.t_ns[0]
        self._rel_ns = rel_ns
        self._span_ns = int(rel_ns[-1]) + int(1e9 / recording.rate_hz if recording.rate_hz else 0)
        # Chunk boundaries: sample index where each 20 ms bin starts (non-empty bins only).
        bins = rel_ns // int(CHUNK_S * 1e9)
        starts = np.flatnonzero(np.r_[True, bins[1:] != bins[:-1]])
        self._starts = starts
        self._ends = np.r_[starts[1:], len(rel_ns)]
        # A chunk is due when its last sample has been "acquired".
        self._due_rel_ns = rel_ns[self._ends - 1]
        self._next = 0
        self._pass = 0
        self._seq = 0
        self._t0_ns: int | None = None

    @property
    def exhausted(self) -> bool:
        return not self._loop and self._next >= len(self._starts)

    @property
    def skeleton_name(self) -> str:
        return self._rec.skeleton

    @property
    def dropped_samples(self) -> int:
        return 0  # what the recording lost shows as gaps in its stamps

    @property
    def full_scale_uV(self) -> float | None:
        return None

    @property
    def offsets(self) -> tuple[ClockOffset, ...]:
        return ()  # replayed on this host's clock

    def info(self) -> dict:
        out: dict = {"driver": "replay", "speed": self._speed, "loop": self._loop}
        if self.kind == "emg":
            out.update(sample_rate_hz=self.rate_hz, channel_count=int(self._rec.values.shape[1]))
        return out

    def start(self) -> None:
        self._t0_ns = self._clock.now_ns()

    def stop(self) -> None:
        self._t0_ns = None

    @overload
    def _host_ns(self, rel_ns: np.ndarray, pass_index: int) -> np.ndarray: ...
    @overload
    def _host_ns(self, rel_ns: int, pass_index: int) -> int: ...

    def _host_ns(self, rel_ns: np.ndarray | int, pass_index: int) -> np.ndarray | int:
        """Session-relative times → clock times (integer ns; exact at speed 1)."""
        assert self._t0_ns is not None
        offset = np.asarray(rel_ns, np.int64) + pass_index * self._span_ns
        if self._speed != 1.0:
            offset = np.round(offset / self._speed).astype(np.int64)
        out = self._t0_ns + offset
        return int(out) if out.ndim == 0 else out

    def read(self, timeout_s: float) -> list[Chunk]:
        """Chunks whose samples the clock has passed; waits up to `timeout_s` for the next one."""
        if self._t0_ns is None:
            raise DexemgError(f"{self.name}: read() before start()")
        out = self._collect()
        if not out and timeout_s > 0 and not self.exhausted:
            due_ns = int(self._host_ns(int(self._due_rel_ns[self._next]), self._pass))
            self._clock.sleep_until_ns(min(due_ns, self._clock.now_ns() + int(timeout_s * 1e9)))
            out = self._collect()
        return out

    def _collect(self) -> list[Chunk]:
        now_ns = self._clock.now_ns()
        out: list[Chunk] = []
        rec = self._rec
        while self._next < len(self._starts):
            due_ns = self._host_ns(int(self._due_rel_ns[self._next]), self._pass)
            if due_ns > now_ns:
                break
            a, b = int(self._starts[self._next]), int(self._ends[self._next])
            t_ns = self._host_ns(self._rel_ns[a:b], self._pass)
            valid = None if rec.valid is None else rec.valid[a:b]
            out.append(Chunk(self.kind, t_ns, rec.values[a:b], rec.rate_hz, self._seq, valid))
            self._seq += 1
            self._next += 1
            if self._next == len(self._starts) and self._loop:
                self._next = 0
                self._pass += 1
        return out


def open_replay(argument: str, kind: StreamKind, **options: object) -> ReplaySource:
    """Registry entry point: `replay:PATH.mcap` with options clock, speed, loop."""
    if kind not in ("emg", "wrist", "keypoints"):
        raise DexemgError(f"replay cannot provide a {kind!r} stream")
    unknown = set(options) - {"clock", "speed", "loop"}
    if unknown:
        raise DexemgError(f"unknown replay source options {sorted(unknown)}")
    recording = load_recording(argument, kind)
    clock = options.get("clock")
    speed = float(options.get("speed", 1.0))  # type: ignore[arg-type]
    loop = bool(options.get("loop", False))
    return ReplaySource(recording, clock=clock, speed=speed, loop=loop,  # type: ignore[arg-type]
                        name=f"replay:{argument}")
