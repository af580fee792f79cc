"""One episode on a fixed frame grid: what a LeRobot dataset stores per frame.

Why a grid: a LeRobot dataset has one fps and `timestamp = frame_index / fps`; the teleop loop
ticks close to, not exactly at, its rate (a live clock jitters). Frame k stands for the time
t0 + k / fps, where t0 is the first command; every signal is the latest value at or before
that time (zero-order hold, what a position-controlled hand does between commands).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.export.source import ExportSource


@dataclass(frozen=True)
class EpisodeFrames:
    """Arrays of one episode, one row per frame.

    state_rad / action_rad: (n, J); emg_uV: (n, W, C), the W EMG samples up to each frame's
    time, oldest first (zeros before the recording starts); wrist: (n, 7) position xyz (m),
    orientation quaternion xyzw, or None without a wrist pose.
    """

    t_ns: np.ndarray
    timestamp_s: np.ndarray
    state_rad: np.ndarray
    action_rad: np.ndarray
    emg_uV: np.ndarray
    wrist: np.ndarray | None

    @property
    def n(self) -> int:
        return len(self.t_ns)


def emg_window(emg_rate_hz: float, fps: int) -> int:
    """EMG samples per frame: one frame period's worth (they tile the signal exactly when the
    rate is a multiple of fps)."""
    return max(1, int(round(emg_rate_hz / fps)))


def _held(times: np.ndarray, values: np.ndarray, t_ns: np.ndarray) -> np.ndarray:
    """values[i] of the latest time ≤ each t (the first value before the first time)."""
    idx = np.searchsorted(times, t_ns, side="right") - 1
    return values[np.clip(idx, 0, len(times) - 1)]


def episode_frames(src: ExportSource, fps: int, window: int) -> EpisodeFrames:
    """Resample `src` onto frames at `fps`, with `window` EMG samples per frame."""
    cmd = src.command
    assert cmd is not None
    if len(src.emg_t_ns) == 0:
        raise DexemgError(f"{src.path} has no EMG (/emg/raw); a LeRobot episode needs it")
    t0 = int(cmd.t_ns[0])
    t_end = int(cmd.t_ns[-1])
    if src.measured is not None:
        t_end = min(t_end, int(src.measured.t_ns[-1]))
    n = (t_end - t0) * fps // 1_000_000_000 + 1
    k = np.arange(n, dtype=np.int64)
    t_ns = t0 + (k * 1_000_000_000 + fps // 2) // fps
    action = _held(cmd.t_ns, cmd.positions_rad, t_ns).astype(np.float32)
    if src.measured is not None:
        state = _held(src.measured.t_ns, src.measured.positions_rad, t_ns).astype(np.float32)
    else:  # no joint sensor in a teleop log: the pose last commanded before this frame
        state = np.concatenate([action[:1], action[:-1]])
    ends = np.searchsorted(src.emg_t_ns, t_ns, side="right")  # samples at or before t
    channels = src.emg_uV.shape[1]
    padded = np.concatenate([np.zeros((window, channels), np.float32), src.emg_uV])
    emg = padded[ends[:, None] + np.arange(window)[None, :]]
    wrist = None
    w = src.wrist
    if len(w.t_ns):
        pose = np.concatenate([w.position_m, w.orientation_xyzw], axis=1)
        wrist = _held(w.t_ns, pose, t_ns).astype(np.float32)
    return EpisodeFrames(t_ns=t_ns, timestamp_s=(k / fps).astype(np.float32), state_rad=state,
                         action_rad=action, emg_uV=emg.astype(np.float32, copy=False),
                         wrist=wrist)
