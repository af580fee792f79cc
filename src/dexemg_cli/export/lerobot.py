"""`dexemg export lerobot`: episodes as a LeRobot dataset, format v3.0, written with pyarrow.

Why not through `lerobot`: it needs Python >= 3.12 and a torch of its own choosing. The layout
is plain files (LeRobot's v3.0 dataset format), so the export writes them directly:

    meta/info.json                         format version, fps, features (dtype, shape, names)
    meta/tasks.parquet                     task text → task_index
    meta/episodes/chunk-000/file-000.parquet  one row per episode: length, tasks, frame range,
                                           data file, success (where judged), source file
    meta/stats.json                        min, max, mean, std, count per numeric feature
    data/chunk-000/file-000.parquet        one row per frame, all episodes
    videos/observation.images.CAMERA/chunk-000/file-000.mp4
                                           simulated episodes' camera video (export.video)

A new data file starts when one passes ~100 MB (LeRobot's default), 1000 files per chunk.
The dataset is built in a sibling folder and renamed into place, so a failed export leaves
nothing behind.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.export.frames import EpisodeFrames, emg_window, episode_frames
from dexemg_cli.export.source import ExportSource, check_same_hand, expand_inputs, load_source
from dexemg_cli.export.video import (
    VIDEO_FILE_MB,
    VIDEO_PATH,
    FrameSource,
    VideoFiles,
    VideoOptions,
    check_options,
    choose_video,
    pick_encoder,
    video_feature,
)
from dexemg_cli.io_utils import PARTIAL_SUFFIX, check_output_dir, os_error

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_FILE_MB = 100
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
WRIST_NAMES = ["x", "y", "z", "qx", "qy", "qz", "qw"]
DEFAULT_TASK = "teleoperate the hand from forearm EMG"

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class LeRobotResult:
    path: Path
    episodes: int
    frames: int
    fps: int
    duration_s: float  # of all episodes together
    features: dict[str, dict]
    video: str | None = None  # the video feature's key, where camera video was written


def _arrow():
    try:
        import pandas as pd
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise DexemgError("the LeRobot export needs the `export` extra: "
                          "pip install 'dexemg-cli[export]'") from None
    return pa, pq, pd


def _features(src: ExportSource, window: int, wrist: bool, judged: bool,
              video: dict[str, Any] | None = None,
              video_key: str = "") -> dict[str, dict]:
    j = len(src.joint_names)
    names = list(src.joint_names)
    features: dict[str, dict[str, Any]] = {
        "observation.state": {"dtype": "float32", "shape": [j], "names": names},
        "action": {"dtype": "float32", "shape": [j], "names": names},
        "observation.emg": {"dtype": "float32", "shape": [window, src.emg_uV.shape[1]],
                            "names": ["samples", "channels"]},
    }
    if wrist:
        features["observation.wrist_pose"] = {"dtype": "float32", "shape": [7],
                                              "names": WRIST_NAMES}
    if video is not None:
        features[video_key] = video
    features["next.done"] = {"dtype": "bool", "shape": [1], "names": None}
    if judged:
        features["next.success"] = {"dtype": "bool", "shape": [1], "names": None}
    for name in ("timestamp",):
        features[name] = {"dtype": "float32", "shape": [1], "names": None}
    for name in ("frame_index", "episode_index", "index", "task_index"):
        features[name] = {"dtype": "int64", "shape": [1], "names": None}
    return features


def _fixed_list(pa, values: np.ndarray):
    """(n, d) → fixed-size lists; (n, a, b) → lists of fixed-size lists (LeRobot's 2-D)."""
    flat = pa.array(np.ascontiguousarray(values, np.float32).ravel())
    if values.ndim == 2:
        return pa.FixedSizeListArray.from_arrays(flat, values.shape[1])
    inner = pa.FixedSizeListArray.from_arrays(flat, values.shape[2])
    return pa.FixedSizeListArray.from_arrays(inner, values.shape[1])


def _table(pa, f: EpisodeFrames, episode: int, first_index: int, task_index: int,
           success: bool | None):
    n = f.n
    done = np.zeros(n, bool)
    done[-1] = True
    cols: dict[str, Any] = {
        "observation.state": _fixed_list(pa, f.state_rad),
        "action": _fixed_list(pa, f.action_rad),
        "observation.emg": _fixed_list(pa, f.emg_uV),
    }
    if f.wrist is not None:
        cols["observation.wrist_pose"] = _fixed_list(pa, f.wrist)
    cols["next.done"] = pa.array(done)
    if success is not None:
        cols["next.success"] = pa.array(done & success)
    cols["timestamp"] = pa.array(f.timestamp_s)
    cols["frame_index"] = pa.array(np.arange(n, dtype=np.int64))
    cols["episode_index"] = pa.array(np.full(n, episode, np.int64))
    cols["index"] = pa.array(first_index + np.arange(n, dtype=np.int64))
    cols["task_index"] = pa.array(np.full(n, task_index, np.int64))
    return pa.table(cols)


class _Stats:
    """Running min, max, sum and sum of squares per feature (over frames, and over EMG
    samples within a frame: per channel)."""

    def __init__(self) -> None:
        self.acc: dict[str, list[Any]] = {}

    def add(self, name: str, values: np.ndarray) -> None:
        v = np.asarray(values, np.float64)
        v = v.reshape(-1, v.shape[-1]) if v.ndim > 1 else v.reshape(-1, 1)
        row = [v.min(0), v.max(0), v.sum(0), (v * v).sum(0), len(v)]
        old = self.acc.get(name)
        if old is None:
            self.acc[name] = row
            return
        self.acc[name] = [np.minimum(old[0], row[0]), np.maximum(old[1], row[1]),
                          old[2] + row[2], old[3] + row[3], old[4] + row[4]]

    def as_json(self, frames: int) -> dict[str, dict[str, list[float]]]:
        out = {}
        for name, (lo, hi, s, s2, count) in self.acc.items():
            mean = s / count
            std = np.sqrt(np.maximum(s2 / count - mean * mean, 0.0))
            out[name] = {"min": lo.tolist(), "max": hi.tolist(), "mean": mean.tolist(),
                         "std": std.tolist(), "count": [frames]}
        return out


def _robot_type(side: str, fingerprint: dict | None) -> str:
    """The hand's own name and side from its fingerprint (e.g. `wave22_right`); `<side>_hand`
    for files older than the fingerprint."""
    name = fingerprint.get("name") if fingerprint else None
    return f"{name}_{side}" if name else f"{side}_hand"


def _check_consistent(sources: Sequence[ExportSource], window: int) -> tuple[bool, bool]:
    """(every episode has a wrist pose, every episode has a judge's verdict); refuses EMG of
    different shapes, and a wrist pose or verdict some episodes have and others lack."""
    check_same_hand(sources)
    first = sources[0]
    for s in sources:
        if s.emg_uV.shape[1] != first.emg_uV.shape[1] or s.emg_rate_hz != first.emg_rate_hz:
            raise DexemgError(f"{s.path} has {s.emg_uV.shape[1]} EMG channels at "
                              f"{s.emg_rate_hz:g} Hz, {first.path} {first.emg_uV.shape[1]} at "
                              f"{first.emg_rate_hz:g} Hz; one dataset needs one EMG layout")
    wrist = [len(s.wrist.t_ns) > 0 for s in sources]
    if any(wrist) and not all(wrist):
        missing = sources[wrist.index(False)].path
        raise DexemgError(f"{missing} has no wrist pose but other episodes do; export the "
                          "episodes with and without one to separate datasets")
    judged = [s.success is not None for s in sources]
    return all(wrist), all(judged)


def _choose_fps(sources: Sequence[ExportSource], fps: int | None) -> int:
    if fps is not None:
        return int(fps)
    rates = {s.rate_hz for s in sources}
    if len(rates) == 1 and None not in rates:
        rate = rates.pop()
        assert rate is not None
        if float(rate).is_integer():
            return int(rate)
    # No (or a fractional, or differing) command rate on file: the median command interval.
    dt = np.concatenate([np.diff(s.command.t_ns) for s in sources if s.command is not None
                         and len(s.command.t_ns) > 1] or [np.zeros(0)])
    if not len(dt):
        raise DexemgError("cannot tell the episodes' frame rate (fewer than two commands); "
                          "pass --fps")
    return max(1, int(round(1e9 / float(np.median(dt)))))


def _check_output(out: Path, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise DexemgError(f"{out} is a file; give a folder (new, or with --force an older "
                          "dataset) for the dataset")
    if out.exists() and not force:
        raise DexemgError(f"{out} already exists; pass --force to replace it")
    if out.exists() and any(out.iterdir()) and not (out / "meta" / "info.json").is_file():
        raise DexemgError(f"{out} is a folder that is not a LeRobot dataset; --force replaces "
                          "only a dataset, choose a new folder")
    check_output_dir(out, parents=True)


def export_lerobot(inputs: Sequence[str | os.PathLike[str]], out: str | os.PathLike[str],
                   fps: int | None = None, task: str | None = None,
                   repo_id: str = "dexemg/teleop", force: bool = False,
                   progress: Progress | None = None, video: bool | None = None,
                   video_options: VideoOptions | None = None,
                   frame_source: FrameSource | None = None) -> LeRobotResult:
    """Write the episodes in `inputs` (files or folders of .mcap) as one LeRobot dataset at
    `out`; task text: `task`, else each episode's own, else a generic one. Camera video of
    simulated episodes, made by `frame_source` (the CLI's: sim.episode.SCENE_FRAMES): with
    video None, where every episode can be replayed and a frame source is given."""
    pa, pq, pd = _arrow()
    out = Path(out)
    video_options = video_options or VideoOptions()
    check_options(video_options)
    _check_output(out, force)
    paths = expand_inputs(inputs)
    total = len(paths)
    sources = []
    for i, p in enumerate(paths):
        sources.append(load_source(p))
        if progress is not None:
            progress(i, 2 * total)
    fps = _choose_fps(sources, fps)
    window = emg_window(sources[0].emg_rate_hz, fps) if len(sources[0].emg_t_ns) else 1
    wrist, judged = _check_consistent(sources, window)
    encoder = None
    if video is None and frame_source is None:
        video = False
    if choose_video(sources, video):
        if frame_source is None:
            raise DexemgError("camera video needs a frame source (the CLI passes the "
                              "simulator's, sim.episode.SCENE_FRAMES); or pass video=False")
        frame_source.check()
        encoder = pick_encoder()
    features = _features(sources[0], window, wrist, judged,
                         None if encoder is None else video_feature(video_options, fps, encoder),
                         video_options.key)
    tmp = out.with_name(out.name + PARTIAL_SUFFIX)
    shutil.rmtree(tmp, ignore_errors=True)  # left by a crashed export
    try:
        videos = None if encoder is None or frame_source is None \
            else VideoFiles(tmp, video_options, fps, encoder, CHUNKS_SIZE, frame_source)
        frames, duration_s = _write(pa, pq, pd, tmp, sources, features, fps, window, task,
                                    repo_id, progress, total, videos)
        _put_in_place(tmp, out)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise os_error(exc, out) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if progress is not None:
        progress(2 * total, 2 * total)
    return LeRobotResult(out, len(sources), frames, fps, duration_s, features,
                         None if encoder is None else video_options.key)


def _put_in_place(tmp: Path, out: Path) -> None:
    """Rename the finished dataset onto `out`; an older one there (--force) is moved aside
    first and deleted only once the new one is in place."""
    old = out.with_name(out.name + ".replaced")
    if out.exists():
        shutil.rmtree(old, ignore_errors=True)
        os.replace(out, old)
    try:
        os.replace(tmp, out)
    except OSError:
        if old.exists() and not out.exists():
            os.replace(old, out)  # put the older dataset back
        raise
    shutil.rmtree(old, ignore_errors=True)


def _write(pa, pq, pd, root: Path, sources: Sequence[ExportSource], features: dict, fps: int,
           window: int, task: str | None, repo_id: str, progress: Progress | None,
           total: int, videos: VideoFiles | None = None) -> tuple[int, float]:
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    tasks: dict[str, int] = {}
    stats = _Stats()
    episodes: list[dict[str, Any]] = []
    writer = None
    file_index = 0
    file_bytes = 0
    index = 0
    duration_s = 0.0
    numeric = [k for k, v in features.items() if v["dtype"] not in ("bool", "video")]
    try:
        for e, src in enumerate(sources):
            text = task or src.task or DEFAULT_TASK
            task_index = tasks.setdefault(text, len(tasks))
            frames = episode_frames(src, fps, window)
            table = _table(pa, frames, e, index, task_index, src.success)
            if writer is not None and file_bytes + table.nbytes > DATA_FILE_MB * 2**20:
                writer.close()
                writer, file_index, file_bytes = None, file_index + 1, 0
            chunk, file = divmod(file_index, CHUNKS_SIZE)
            if writer is None:
                path = root / DATA_PATH.format(chunk_index=chunk, file_index=file)
                path.parent.mkdir(parents=True, exist_ok=True)
                writer = pq.ParquetWriter(path, table.schema, compression="snappy")
            writer.write_table(table)
            file_bytes += table.nbytes
            for name in numeric:
                stats.add(name, _column_values(frames, name, table))
            row = {"episode_index": e, "tasks": [text], "length": frames.n,
                   "data/chunk_index": chunk, "data/file_index": file,
                   "dataset_from_index": index, "dataset_to_index": index + frames.n,
                   "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
                   "success": src.success, "source": src.path.name, "source_kind": src.kind,
                   "start_time_ns": int(frames.t_ns[0])}
            if videos is not None:
                row.update(videos.add_episode(videos.source.frames(src, frames.t_ns,
                                                                   videos.options)))
            episodes.append(row)
            index += frames.n
            duration_s += frames.n / fps
            if progress is not None:
                progress(total + e + 1, 2 * total)
    finally:
        if writer is not None:
            writer.close()
        if videos is not None:
            videos.close()
    _write_episodes(pa, pq, root, episodes)
    task_frame = pd.DataFrame({"task_index": list(tasks.values())}, index=list(tasks))
    task_frame.to_parquet(root / "meta" / "tasks.parquet")
    stats_json = stats.as_json(index)
    if videos is not None:
        stats_json[videos.options.key] = videos.stats.as_json(index)
    (root / "meta" / "stats.json").write_text(json.dumps(stats_json, indent=2))
    hand = sources[0]
    # one hand per dataset (`check_same_hand`): the first fingerprint any episode records
    fingerprint = next((s.hand for s in sources if s.hand), None)
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": _robot_type(hand.hand_side, fingerprint),
        "total_episodes": len(sources), "total_frames": index, "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE, "data_files_size_in_mb": DATA_FILE_MB,
        "video_files_size_in_mb": VIDEO_FILE_MB, "fps": fps,
        "splits": {"train": f"0:{len(sources)}"}, "data_path": DATA_PATH,
        "video_path": None if videos is None else VIDEO_PATH,
        "features": features,
        "dexemg": {"repo_id": repo_id, "emg_rate_hz": hand.emg_rate_hz,
                   "hand_fingerprint": fingerprint,
                   "emg_units": "uV", "wrist_frame": "world",
                   "state_source": "measured" if hand.measured is not None
                   else "previous command",
                   **({} if videos is None else {"video_source": "rendered offscreen from "
                                                 "the recorded scene state (/sim/qpos)"})},
    }
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    return index, duration_s


def _column_values(frames: EpisodeFrames, name: str, table) -> np.ndarray:
    """A feature's values for the statistics: (n, d); EMG as (n·W, C), i.e. per channel."""
    arrays = {"observation.state": frames.state_rad, "action": frames.action_rad,
              "observation.emg": frames.emg_uV, "observation.wrist_pose": frames.wrist}
    if name in arrays:
        values = arrays[name]
        assert values is not None  # the wrist pose is a feature only where the episode has one
        return values
    return table.column(name).to_numpy()


def _write_episodes(pa, pq, root: Path, episodes: list[dict[str, Any]]) -> None:
    cols = {k: [row[k] for row in episodes] for k in episodes[0]}
    table = pa.table({k: (pa.array(v, pa.list_(pa.string())) if k == "tasks"
                          else pa.array(v, pa.bool_()) if k == "success" else pa.array(v))
                      for k, v in cols.items()})
    pq.write_table(table, root / EPISODES_PATH)
