"""Camera video of simulated episodes for the LeRobot export, rendered offscreen by replaying
each episode's recorded scene state, and written as LeRobot v3.0 video files with PyAV.

The rendering itself lives with the simulator (`sim.episode.SCENE_FRAMES`, a FrameSource the
command passes in): the export sits below the simulator and imports nothing of it.

Why replay rather than record frames during the trial: a simulated episode holds the whole
scene's qpos after every command and the world it was built from (`sim.episode`), which fixes
every body's pose, so the frames can be rendered afterwards at the size and camera the dataset
asks for, and `sim bench` pays nothing for video. Frame k shows the scene state held at the
frame's time (the same zero-order hold as `observation.state`).

Files (LeRobot's layout): `videos/observation.images.CAMERA/chunk-000/file-000.mp4` holds the
episodes one after another; each episode's `from_timestamp` / `to_timestamp` in that file go to
meta/episodes. H.264 (libx264, yuv420p, a keyframe every 2 frames as LeRobot encodes, so that
a frame decodes without a long run of others), else MPEG-4 part 2 where no H.264 encoder is
built in.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.export.source import ExportSource

CAMERAS = ("overview", "side")
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
VIDEO_FILE_MB = 200  # LeRobot's default: a new file once one passes this
PIX_FMT = "yuv420p"
# Encoder → its options (CRF 18: near-lossless at these sizes; g 2: LeRobot's keyframe spacing).
_ENCODERS: dict[str, dict[str, str]] = {
    "libx264": {"crf": "18", "g": "2", "preset": "veryfast"},
    "mpeg4": {"qscale": "2", "g": "2"},
}


@dataclass(frozen=True)
class FrameSource:
    """How camera frames are made: check() raises DexemgError where they cannot be (before
    anything is written); frames(src, t_ns, options) yields (height, width, 3) uint8 frames
    of one episode at the times t_ns (n,)."""

    check: Callable[[], None]
    frames: Callable[[ExportSource, np.ndarray, VideoOptions], Iterator[np.ndarray]]


@dataclass(frozen=True)
class VideoOptions:
    """Which camera, at what size (pixels; even, at least 16)."""

    camera: str = "overview"
    width: int = 128
    height: int = 128

    @property
    def key(self) -> str:
        return f"observation.images.{self.camera}"


def check_options(options: VideoOptions) -> None:
    if options.camera not in CAMERAS:
        raise DexemgError(f"unknown camera {options.camera!r}; the scene has "
                          f"{', '.join(CAMERAS)}")
    w, h = options.width, options.height
    if w < 16 or h < 16 or w % 2 or h % 2 or w > 1920 or h > 1920:
        raise DexemgError(f"--camera-size {w}x{h}: width and height must be even, 16 to 1920 "
                          "pixels")


def parse_size(text: str) -> tuple[int, int]:
    """'128' (square) or '224x160' (width x height) → (width, height)."""
    parts = text.lower().split("x")
    try:
        if len(parts) == 1:
            return int(parts[0]), int(parts[0])
        if len(parts) == 2:
            return int(parts[0]), int(parts[1])
    except ValueError:
        pass
    raise DexemgError(f"--camera-size {text!r}: give N (square) or WIDTHxHEIGHT, e.g. 128 or "
                      "224x224")


def replayable(src: ExportSource) -> bool:
    """Whether the episode holds what its video is rendered from (scene state and world)."""
    return src.scene_state is not None and isinstance(src.episode.get("scene"), dict)


def choose_video(sources: Sequence[ExportSource], video: bool | None) -> bool:
    """video None: video when every episode can be replayed; True: refuse one that cannot."""
    can = [replayable(s) for s in sources]
    if video is None:
        return all(can)
    if video and not all(can):
        s = sources[can.index(False)]
        why = ("a teleop log has no scene to render" if s.kind != "simulated episode"
               else "it was saved without the scene state (/sim/qpos) by an older dexemg")
        raise DexemgError(f"{s.path}: no camera video can be rendered ({why}); export with "
                          "--no-video, or save the episodes again with `sim bench --loop "
                          "--episodes`")
    return video


def _av():
    try:
        import av
    except ImportError:
        raise DexemgError("camera video needs the `export` extra (PyAV): "
                          "pip install 'dexemg-cli[export]'; or pass --no-video") from None
    return av


def pick_encoder() -> str:
    """The first of libx264, mpeg4 that this PyAV can encode with."""
    av = _av()
    for name in _ENCODERS:
        try:
            av.codec.Codec(name, "w")
        except Exception:  # not built into this FFmpeg
            continue
        return name
    raise DexemgError("PyAV has neither the libx264 nor the mpeg4 encoder; install a PyAV "
                      "wheel from PyPI, or pass --no-video")


def video_feature(options: VideoOptions, fps: int, encoder: str) -> dict[str, Any]:
    """The feature's entry in meta/info.json, with LeRobot's `info` block."""
    codec = "h264" if encoder == "libx264" else encoder
    return {
        "dtype": "video", "shape": [options.height, options.width, 3],
        "names": ["height", "width", "channels"],
        "info": {"video.height": options.height, "video.width": options.width,
                 "video.codec": codec, "video.pix_fmt": PIX_FMT, "video.is_depth_map": False,
                 "video.fps": fps, "video.channels": 3, "has_audio": False},
    }


class PixelStats:
    """Per-channel min, max, mean, std of pixel values scaled to [0, 1] (LeRobot's image
    statistics, shaped (3, 1, 1))."""

    def __init__(self) -> None:
        self.lo = np.full(3, np.inf)
        self.hi = np.full(3, -np.inf)
        self.s = np.zeros(3)
        self.s2 = np.zeros(3)
        self.n = 0

    def add(self, frame: np.ndarray) -> None:
        v = frame.reshape(-1, 3).astype(np.float64) / 255.0
        self.lo = np.minimum(self.lo, v.min(0))
        self.hi = np.maximum(self.hi, v.max(0))
        self.s += v.sum(0)
        self.s2 += (v * v).sum(0)
        self.n += len(v)

    def as_json(self, frames: int) -> dict[str, list]:
        mean = self.s / max(self.n, 1)
        std = np.sqrt(np.maximum(self.s2 / max(self.n, 1) - mean * mean, 0.0))

        def shaped(a: np.ndarray) -> list:
            return a.reshape(3, 1, 1).tolist()

        return {"min": shaped(self.lo), "max": shaped(self.hi), "mean": shaped(mean),
                "std": shaped(std), "count": [frames]}


class VideoFiles:
    """The MP4 files of one video feature: episodes appended one after another, a new file
    once one passes VIDEO_FILE_MB."""

    def __init__(self, root: Path, options: VideoOptions, fps: int, encoder: str,
                 chunks_size: int, source: FrameSource) -> None:
        self.root, self.options, self.fps, self.encoder = root, options, fps, encoder
        self.source = source
        self.chunks_size = chunks_size
        self.file_index = 0
        self.container: Any = None
        self.stream: Any = None
        self.frames_in_file = 0
        self.bytes_in_file = 0
        self.stats = PixelStats()

    def _open(self) -> None:
        av = _av()
        chunk, file = divmod(self.file_index, self.chunks_size)
        path = self.root / VIDEO_PATH.format(video_key=self.options.key, chunk_index=chunk,
                                             file_index=file)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.container = av.open(str(path), mode="w", format="mp4")
        stream = self.container.add_stream(self.encoder, rate=self.fps,
                                           options=dict(_ENCODERS[self.encoder]))
        stream.width, stream.height = self.options.width, self.options.height
        stream.pix_fmt = PIX_FMT
        self.stream = stream
        self.frames_in_file = self.bytes_in_file = 0

    def _mux(self, packets) -> None:
        for packet in packets:
            self.bytes_in_file += packet.size
            self.container.mux(packet)

    def add_episode(self, frames: Iterator[np.ndarray]) -> dict[str, Any]:
        """Encode one episode's frames; returns its meta/episodes columns (file, and its
        from / to timestamps in that file, s)."""
        av = _av()
        if self.container is not None and self.bytes_in_file > VIDEO_FILE_MB * 2**20:
            self._close()
            self.file_index += 1
        if self.container is None:
            self._open()
        first = self.frames_in_file
        time_base = Fraction(1, self.fps)
        for rgb in frames:
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
            frame.pts = self.frames_in_file
            frame.time_base = time_base
            self._mux(self.stream.encode(frame))
            self.stats.add(rgb)
            self.frames_in_file += 1
        chunk, file = divmod(self.file_index, self.chunks_size)
        key = self.options.key
        return {f"videos/{key}/chunk_index": chunk, f"videos/{key}/file_index": file,
                f"videos/{key}/from_timestamp": first / self.fps,
                f"videos/{key}/to_timestamp": self.frames_in_file / self.fps}

    def _close(self) -> None:
        if self.container is None:
            return
        try:
            self._mux(self.stream.encode(None))  # flush the encoder
        finally:
            self.container.close()
            self.container = self.stream = None

    def close(self) -> None:
        self._close()
