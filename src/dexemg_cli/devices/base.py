"""The protocol every data source follows, so new devices plug in without touching consumers."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

StreamKind = Literal["emg", "keypoints", "wrist"]


@dataclass(frozen=True)
class Chunk:
    """A block of consecutive samples from one stream, stamped on the host clock.

    values: emg (n, channels) µV; keypoints (n, K, 3) m in the wrist frame; wrist (n, 7) as
    position xyz (m) then orientation quaternion xyzw.
    """

    kind: StreamKind
    t_ns: np.ndarray  # (n,) int64, host clock (UNIX epoch) of each sample
    values: np.ndarray
    rate_hz: float  # nominal rate; 0 for irregular streams
    seq: int  # increments by one per chunk; a jump means lost data
    valid: np.ndarray | None = None  # keypoints only: (n, K) bool


@dataclass(frozen=True)
class ClockOffset:
    """One clock measurement: add `offset_s` to a sender stamp for local time."""

    t_ns: int  # host UNIX time of the measurement
    offset_s: float


@runtime_checkable
class Source(Protocol):
    """A stream of timestamped chunks: start, read repeatedly, stop.

    Everything the recorder and the teleop loop use is declared here; a source that has nothing
    to say for a member returns the neutral value noted on it. Consumers read the members
    directly, so a new device implements this class's members and nothing else.
    """

    kind: StreamKind
    name: str  # what the panel and the session's `devices` metadata call the device

    @property
    def dropped_samples(self) -> int:
        """Samples the device or its transport reports lost so far; 0 when it cannot tell
        (the recorder then counts the gaps in `Chunk.seq`)."""
        ...

    @property
    def skeleton_name(self) -> str:
        """Keypoint layout of a keypoints source (`manus-25`, `mediapipe-21`); "" if unknown or
        for other kinds."""
        ...

    @property
    def full_scale_uV(self) -> float | None:
        """EMG amplitude at which the ADC clips (µV); None if unknown or for other kinds."""
        ...

    @property
    def offsets(self) -> Sequence[ClockOffset]:
        """Sender-to-host clock offsets measured so far; empty when stamps are host time."""
        ...

    @property
    def exhausted(self) -> bool:
        """True once a finite source (a replay) has delivered everything; live sources: False."""
        ...

    def info(self) -> dict[str, Any]:
        """The device's description for the session's `devices` metadata (JSON-able).

        An EMG source states `sample_rate_hz` and `channel_count` here: the session metadata
        is built from them."""
        ...

    def start(self) -> None: ...

    def read(self, timeout_s: float) -> list[Chunk]:
        """Chunks that arrived since the last call; waits at most `timeout_s` for the first."""
        ...

    def stop(self) -> None: ...
