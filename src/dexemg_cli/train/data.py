"""Sessions → labelled arrays at the pose rate, decoded once and cached as .npy files.

Each session becomes EMG `(n, C)` µV plus, per pose frame j (emitted after sample (j+1)·p − 1,
the grid every predictor uses), the joint targets at that sample's time `(m, J)`, a validity
mask `(m,)` and a task code `(m,)`, aligned by `dexemg_cli.session.labels` (the rule evaluation
and the simulator use too). Sessions with a grip-effort label (/label/grip_effort) also give
the effort at each frame `(m,)` and its own mask (frames outside the label, or whole sessions
without one, are masked, so the effort loss trains only where the label exists).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.io_utils import atomic_output_dir
from dexemg_cli.model.finite import zero_nonfinite_emg
from dexemg_cli.model.info import SplitRange, SplitSummary
from dexemg_cli.session import Session
from dexemg_cli.session.labels import align_labels, label_validity, pose_frame_times
from dexemg_cli.train.config import DataConfig

TASKS = ("", "grasp", "rotate", "free", "rest")
SPLITS = ("train", "val", "test")
CACHE_VERSION = 4  # 2: labels of masked frames are 0 (shared alignment); 3: NaN EMG masked;
# 4: grip effort


@dataclass
class SessionArrays:
    """One session's training arrays (numpy, possibly memory-mapped)."""

    path: Path
    session_id: str
    subject_id: str
    emg_rate_hz: float
    joint_names: tuple[str, ...]
    emg_uV: np.ndarray  # (n, C) float32
    labels_rad: np.ndarray  # (m, J) float32
    mask: np.ndarray  # (m,) bool
    task: np.ndarray  # (m,) int8 index into TASKS
    split: str | None = None  # from a manifest, else decided later
    effort: np.ndarray | None = None  # (m,) float32 grip effort in [0, 1] (0 where masked)
    effort_mask: np.ndarray | None = None  # (m,) bool; None: the session has no effort label

    @property
    def has_effort(self) -> bool:
        return self.effort_mask is not None and bool(np.asarray(self.effort_mask).any())

    @property
    def frames(self) -> int:
        return int(self.labels_rad.shape[0])

    @property
    def channels(self) -> int:
        return int(self.emg_uV.shape[1])


@dataclass
class DataSources:
    """What the user pointed at: session files and their manifest splits (if any)."""

    paths: list[Path]
    splits: dict[Path, str] = field(default_factory=dict)


def _split_name(name: str | None, manifest: Path) -> str | None:
    """Manifest split names → train / val / test; any held-out split counts as test."""
    if name is None:
        return None
    name = str(name).lower()
    if name in ("train", "training"):
        return "train"
    if name in ("val", "valid", "validation"):
        return "val"
    if name == "test" or name.startswith("heldout") or name.startswith("held_out"):
        return "test"
    raise DexemgError(f"{manifest}: unknown split {name!r}; use train, val, test or heldout_*")


def _read_manifest(path: Path) -> DataSources:
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise DexemgError(f"{path}: not a readable manifest ({exc})") from None
    base = path.parent
    entries: list[tuple[str, str | None]] = []
    split: str | None  # a split's name, or None where the manifest gives none
    if isinstance(doc, dict) and isinstance(doc.get("sessions"), list):
        for item in doc["sessions"]:
            if isinstance(item, str):
                entries.append((item, None))
            elif isinstance(item, dict) and "path" in item:
                entries.append((item["path"], item.get("split")))
            else:
                raise DexemgError(f"{path}: each session entry needs a 'path'")
    elif isinstance(doc, dict) and any(k in doc for k in SPLITS):
        for split in SPLITS:
            entries += [(p if isinstance(p, str) else p["path"], split)
                        for p in doc.get(split, [])]
    else:
        raise DexemgError(f"{path}: expected a 'sessions' list or 'train'/'val'/'test' lists")
    out = DataSources([])
    for rel, split in entries:
        p = (base / rel).resolve()
        # `dexemg retarget S.mcap` writes S.retargeted.mcap beside it: the labelled copy.
        labelled = p.with_name(p.stem + ".retargeted.mcap")
        if labelled.is_file():
            p = labelled
        out.paths.append(p)
        split = _split_name(split, path)
        if split is not None:
            out.splits[p] = split
    return out


def discover(inputs: Sequence[str | os.PathLike[str]]) -> DataSources:
    """Expand session files, folders (recursively, *.mcap) and manifest.json files."""
    if not inputs:
        raise DexemgError("no training data given; pass session files, folders or a manifest.json")
    found = DataSources([])
    for item in inputs:
        p = Path(item)
        if not p.exists():
            raise DexemgError(f"{p}: no such file or folder")
        if p.is_dir():
            manifest = p / "manifest.json"
            if manifest.is_file():
                sub = _read_manifest(manifest)
            else:
                sub = DataSources(sorted(q.resolve() for q in p.rglob("*.mcap")))
        elif p.suffix == ".json":
            sub = _read_manifest(p)
        elif p.suffix == ".mcap":
            sub = DataSources([p.resolve()])
        else:
            raise DexemgError(f"{p}: expected a .mcap session, a folder or a manifest.json")
        for q in sub.paths:
            if q not in found.paths:
                found.paths.append(q)
        found.splits.update(sub.splits)
    if not found.paths:
        raise DexemgError(f"no .mcap session files found in {', '.join(map(str, inputs))}")
    return found


def _task_codes(frame_t_ns: np.ndarray, segments: Sequence) -> np.ndarray:
    codes = np.zeros(frame_t_ns.shape[0], np.int8)
    for seg in sorted(segments, key=lambda s: s.end_ns - s.start_ns, reverse=True):
        if seg.label in TASKS:
            sel = (frame_t_ns >= seg.start_ns) & (frame_t_ns < seg.end_ns)
            codes[sel] = TASKS.index(seg.label)
    return codes


def _decode(path: Path, samples_per_frame_of: Callable[[float], int], config: DataConfig) -> dict:
    with Session(path) as s:
        if not s.has_topic("/robot/joint_targets"):
            return {}
        jt = s.joint_targets()
        t_emg, emg = s.emg()
        rate = float(s.emg_rate_hz) if emg.shape[0] else 0.0
        meta = s.metadata
        segments = s.segments() if s.has_topic("/task/segment") else []
        effort = s.grip_effort()
    if emg.shape[0] == 0:
        raise DexemgError(f"{path} has no EMG samples")
    p = samples_per_frame_of(rate)
    # NaN/inf EMG rows become 0 µV and the frames holding them leave the loss (refused
    # where there are too many to mask).
    emg, emg_ok = zero_nonfinite_emg(emg, p, str(path))
    t_frame = pose_frame_times(t_emg, p)
    usable = label_validity(jt.positions_rad, jt.held if config.mask_held else None,
                            jt.in_collision if config.mask_in_collision else None)
    aligned = align_labels(t_frame, jt.t_ns, jt.positions_rad, usable, config.max_label_gap_s)
    m = t_frame.shape[0]
    if effort is not None and effort.t_ns.size:
        eff = align_labels(t_frame, effort.t_ns, effort.effort[:, None], None,
                           config.max_label_gap_s)
        effort_values, effort_ok = eff.labels_rad[:, 0], eff.valid & emg_ok
    else:
        effort_values, effort_ok = np.zeros(m), np.zeros(m, bool)
    return {
        "emg": np.ascontiguousarray(emg, np.float32),
        "labels": aligned.labels_rad.astype(np.float32), "mask": aligned.valid & emg_ok,
        "task": _task_codes(t_frame, segments),
        "effort": np.clip(effort_values, 0.0, 1.0).astype(np.float32), "effort_mask": effort_ok,
        "meta": {
            "session_id": str(meta.get("session_id", path.stem)),
            "subject_id": str(meta.get("subject_id", "")),
            "emg_rate_hz": rate, "joint_names": list(jt.names),
            "has_effort": effort is not None,
        },
    }


def _cache_key(path: Path, samples_per_frame: int, config: DataConfig) -> str:
    st = path.stat()
    text = json.dumps([CACHE_VERSION, str(path), st.st_size, st.st_mtime_ns, samples_per_frame,
                       config.max_label_gap_s, config.mask_held, config.mask_in_collision])
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def load_session_arrays(path: Path, samples_per_frame_of: Callable[[float], int],
                        config: DataConfig, cache_dir: Path | None) -> SessionArrays | None:
    """Decode one session (or map its cached arrays); None when it has no joint targets.

    `samples_per_frame_of(emg_rate_hz) -> int` comes from the model configuration.
    """
    names = ("emg", "labels", "mask", "task", "effort", "effort_mask")
    entry = None
    if cache_dir is not None:
        # The rate is needed for the key; read it cheaply from the session header.
        with Session(path) as s:
            if not s.has_topic("/robot/joint_targets"):
                return None
            rate = float(s.emg_rate_hz)
        entry = cache_dir / _cache_key(path, samples_per_frame_of(rate), config)
        if (entry / "meta.json").is_file():
            meta = json.loads((entry / "meta.json").read_text())
            arrays = {n: np.load(entry / f"{n}.npy", mmap_mode="r") for n in names}
            return _arrays(path, meta, arrays)
    decoded = _decode(path, samples_per_frame_of, config)
    if not decoded:
        return None
    if entry is not None:
        with atomic_output_dir(entry) as tmp:
            for n in names:
                _save_npy(tmp / f"{n}.npy", decoded[n])
            (tmp / "meta.json").write_text(json.dumps(decoded["meta"]))
        arrays = {n: np.load(entry / f"{n}.npy", mmap_mode="r") for n in names}
        return _arrays(path, decoded["meta"], arrays)
    return _arrays(path, decoded["meta"], decoded)


class _Writes:
    """Only a file's `write`: numpy then writes in plain chunks, whose OSError carries the
    reason (disk full), instead of `tofile`, whose error says only how much was written."""

    def __init__(self, f) -> None:
        self.write = f.write


def _save_npy(path: Path, array: np.ndarray) -> None:
    with open(path, "wb") as f:
        np.lib.format.write_array(_Writes(f), np.asanyarray(array), allow_pickle=False)


def _arrays(path: Path, meta: dict, a: dict) -> SessionArrays:
    return SessionArrays(
        path=path, session_id=meta["session_id"], subject_id=meta["subject_id"],
        emg_rate_hz=float(meta["emg_rate_hz"]), joint_names=tuple(meta["joint_names"]),
        emg_uV=a["emg"], labels_rad=a["labels"], mask=a["mask"], task=a["task"],
        effort=a["effort"] if meta.get("has_effort") else None,
        effort_mask=a["effort_mask"] if meta.get("has_effort") else None,
    )


@dataclass(frozen=True)
class FrameRange:
    """Frames [start, stop) of session `index` in the loaded list."""

    index: int
    start: int
    stop: int


@dataclass
class Dataset:
    """All loaded sessions with their train / val / test frame ranges."""

    sessions: list[SessionArrays]
    train: list[FrameRange]
    val: list[FrameRange]
    test: list[FrameRange]
    skipped: list[Path]
    joint_names: tuple[str, ...]
    channels: int
    emg_rate_hz: float
    split_mode: str = "manifest"  # how val was chosen: manifest, session, time or none

    def labelled_frames(self, ranges: Sequence[FrameRange]) -> int:
        return int(sum(self.sessions[r.index].mask[r.start: r.stop].sum() for r in ranges))

    def has_effort(self, ranges: Sequence[FrameRange]) -> bool:
        """Whether any frame of `ranges` carries a grip-effort label."""
        return any((em := self.sessions[r.index].effort_mask) is not None
                   and bool(np.asarray(em[r.start: r.stop]).any()) for r in ranges)


def _reorder(s: SessionArrays, names: tuple[str, ...]) -> SessionArrays:
    if s.joint_names == names:
        return s
    if set(s.joint_names) != set(names):
        raise DexemgError(
            f"{s.path} has joint targets for a different joint set than {names[0]}…; train on "
            "sessions retargeted to the same robot"
        )
    order = [s.joint_names.index(n) for n in names]
    s.labels_rad = np.asarray(s.labels_rad)[:, order]
    s.joint_names = names
    return s


def build_dataset(sources: DataSources, samples_per_frame_of: Callable[[float], int],
                  config: DataConfig, cache_dir: Path | None, seed: int = 0,
                  progress: Callable[[float], None] | None = None) -> Dataset:
    """Load every labelled session, check they agree, and split them."""
    sessions, skipped = [], []
    for i, path in enumerate(sources.paths):
        arrays = load_session_arrays(path, samples_per_frame_of, config, cache_dir)
        if progress is not None:
            progress((i + 1) / len(sources.paths))
        if arrays is None:
            skipped.append(path)
            continue
        arrays.split = sources.splits.get(path)
        sessions.append(arrays)
    if not sessions:
        raise DexemgError(
            f"none of the {len(sources.paths)} session(s) has /robot/joint_targets labels; "
            "run `dexemg retarget` on them first"
        )
    first = sessions[0]
    for s in sessions[1:]:
        if s.channels != first.channels:
            raise DexemgError(
                f"EMG channel count differs: {first.path.name} has {first.channels}, "
                f"{s.path.name} has {s.channels}; train on one armband layout"
            )
        if abs(s.emg_rate_hz - first.emg_rate_hz) > 1e-6 * first.emg_rate_hz:
            raise DexemgError(
                f"EMG rate differs: {first.path.name} {first.emg_rate_hz:g} Hz, "
                f"{s.path.name} {s.emg_rate_hz:g} Hz"
            )
        _reorder(s, first.joint_names)
    train, val, test, mode = _split(sessions, config, seed)
    return Dataset(sessions, train, val, test, skipped, first.joint_names, first.channels,
                   first.emg_rate_hz, mode)


def val_mode_for(groups: int, config: DataConfig) -> str:
    """"session" or "time": the validation scheme for a pool of `groups` (subject, session)s.

    "auto" holds out whole sessions only when there are enough of them for val_fraction to
    be met with whole sessions (≥ 1 / val_fraction, 5 at the default 0.2); with fewer, a whole
    session would take a third or half of the data away from training (and from the
    baselines, which see exactly the same training frames), so every session gives its last
    val_fraction instead.
    """
    if config.val_mode != "auto":
        return "time" if groups <= 1 else config.val_mode
    return "session" if groups * config.val_fraction >= 1.0 - 1e-9 else "time"


def _split(sessions: list[SessionArrays], config: DataConfig, seed: int
           ) -> tuple[list[FrameRange], list[FrameRange], list[FrameRange], str]:
    """Manifest splits first; validation carved from the training pool when none was named:
    whole sessions ("session", grouped by subject and session id) or the last val_fraction of
    every session ("time"), chosen by `val_mode_for`. Returns the ranges and the mode used."""
    out: dict[str, list[FrameRange]] = {k: [] for k in SPLITS}
    pool = []
    for i, s in enumerate(sessions):
        if s.split in ("val", "test"):
            out[s.split].append(FrameRange(i, 0, s.frames))
        else:
            pool.append(i)
    frac = config.val_fraction
    groups = sorted({(sessions[i].subject_id, sessions[i].session_id) for i in pool})
    mode = "manifest" if out["val"] else ("none" if frac == 0 or not pool
                                          else val_mode_for(len(groups), config))
    if mode in ("manifest", "none"):
        out["train"] += [FrameRange(i, 0, sessions[i].frames) for i in pool]
    elif mode == "time":
        for i in pool:
            cut = int(round(sessions[i].frames * (1 - frac)))
            out["train"].append(FrameRange(i, 0, cut))
            out["val"].append(FrameRange(i, cut, sessions[i].frames))
    else:
        rng = np.random.default_rng(seed)
        n_val = min(max(1, int(round(frac * len(groups)))), len(groups) - 1)
        chosen = {groups[k] for k in rng.permutation(len(groups))[:n_val]}
        for i in pool:
            key = (sessions[i].subject_id, sessions[i].session_id)
            out["val" if key in chosen else "train"].append(FrameRange(i, 0, sessions[i].frames))
    if not out["train"]:
        raise DexemgError("the split leaves no training sessions; check the manifest")
    return out["train"], out["val"], out["test"], mode


def split_summary(ds: Dataset, config: DataConfig) -> SplitSummary:
    """The split as recorded in checkpoints and eval reports: mode and frames per session."""
    def ranges(rs: Sequence[FrameRange]) -> tuple[SplitRange, ...]:
        return tuple(SplitRange(
            session_id=ds.sessions[r.index].session_id,
            subject_id=ds.sessions[r.index].subject_id,
            path=ds.sessions[r.index].path.name, start_frame=r.start, stop_frame=r.stop,
            labelled_frames=int(np.asarray(ds.sessions[r.index].mask[r.start:r.stop]).sum()))
            for r in rs)

    return SplitSummary(ds.split_mode, config.val_fraction, ranges(ds.train), ranges(ds.val),
                        ranges(ds.test))


def limit_dataset(ds: Dataset, limit_s: float, val_fraction: float, pose_rate_hz: float
                  ) -> Dataset:
    """Only the first `limit_s` seconds of the training pool (sessions in order), re-split in
    time: the last val_fraction of each used session validates. For calibration curves and
    scaling studies, where the amount of labelled data is the variable."""
    pool = sorted({r.index for r in ds.train} | {r.index for r in ds.val})
    if limit_s <= 0:
        raise DexemgError("the data limit must be positive")
    left = int(round(limit_s * pose_rate_hz))
    train, val = [], []
    for i in pool:
        if left <= 0:
            break
        take = min(ds.sessions[i].frames, left)
        left -= take
        cut = int(round(take * (1 - val_fraction))) if val_fraction > 0 else take
        train.append(FrameRange(i, 0, cut))
        if cut < take:
            val.append(FrameRange(i, cut, take))
    return dataclasses.replace(ds, train=train, val=val, split_mode="time")
