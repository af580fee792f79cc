"""Convert the public emg2pose dataset's HDF5 files into DexEMG sessions.

emg2pose layout (one ~1-minute file per hand and stage): group `emg2pose`, dataset
`timeseries`, a compound array with fields `time` (f8, s), `emg` (f4, 16 channels) and
`joint_angles` (f8, 20, emg2pose order); group attributes `session`, `stage`, `user`, `side`,
`sample_rate`, `num_channels`, `start`, `end`. A sample whose 20 angles are all ≈ 0 is an
inverse-kinematics failure and is masked.

Each file becomes one session: `/emg/raw` at the file's rate, `/glove/joint_angles` (the human
angles) and `/robot/joint_targets` carrying the same 20 angles under their emg2pose names, with
IK failures flagged `held`, so `dexemg train --config` with `preset = "emg2pose"` trains on
them directly. Labels are subsampled to `label_rate_hz` (hand poses hold nothing above it).

Time: emg2pose's own reader and models count samples (a window is N samples at the
`sample_rate` attribute) and never read the `time` column, so any file it accepts must import
here too, even one whose column disagrees with the attribute (its test fixture has `time` =
0, 1, … s at `sample_rate` 2000). `time_source` says which to trust; see `resolve_timing`.

EMG units: the files do not state them; values are stored unchanged and labelled µV, the
unit emg2pose's own tools assume (a 16-channel wristband's raw sEMG, typically tens of µV).
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from dexemg_cli import __version__
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.human import HUMAN_JOINT_NAMES
from dexemg_cli.session import SessionWriter

IK_FAILURE_RAD = 1e-6
RATE_TOLERANCE = 0.02  # relative disagreement between attribute and column still called "agree"
TIME_SOURCES = ("auto", "attribute", "column")
DEFAULT_LABEL_RATE_HZ = 100.0
METADATA_NAMES = ("metadata.csv", "emg2pose_metadata.csv")


@dataclass(frozen=True)
class Emg2PoseFile:
    """One file's contents: attributes, time_s (n,), emg (n, C) float32, angles_rad (n, 20)."""

    attrs: dict
    time_s: np.ndarray
    emg: np.ndarray
    angles_rad: np.ndarray


@dataclass(frozen=True)
class Timing:
    """The sample clock chosen for a file: rate, per-sample times, and why (a note if unsure)."""

    rate_hz: float
    t_ns: np.ndarray
    source: str  # "attribute" or "column"
    note: str = ""


@dataclass(frozen=True)
class ImportResult:
    """What `import_emg2pose` wrote, and anything the user should know about it."""

    path: Path
    session_id: str
    emg_rate_hz: float
    time_source: str
    notes: tuple[str, ...] = ()


def _attr(attrs: h5py.AttributeManager, name: str, default: object = "") -> object:
    value = attrs.get(name, default)
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value


def read_emg2pose(path: Path) -> Emg2PoseFile:
    """Read one file with the checks emg2pose's reader makes (group, dataset, three fields)."""
    try:
        with h5py.File(path, "r") as f:
            if "emg2pose" not in f or "timeseries" not in f["emg2pose"]:
                raise DexemgError(f"{path}: no emg2pose/timeseries dataset; is this an "
                                  "emg2pose file?")
            group = f["emg2pose"]
            ts = group["timeseries"]
            fields = ts.dtype.names or ()
            missing = {"time", "emg", "joint_angles"} - set(fields)
            if missing:
                raise DexemgError(f"{path}: timeseries lacks field(s) {', '.join(sorted(missing))}")
            data = ts[()]
            attrs = {k: _attr(group.attrs, k) for k in group.attrs}
    except OSError as exc:
        raise DexemgError(f"{path}: not a readable HDF5 file ({exc})") from None
    emg = np.asarray(data["emg"], np.float32)
    angles = np.asarray(data["joint_angles"], np.float64)
    t = np.asarray(data["time"], np.float64).reshape(-1)
    if emg.ndim != 2 or angles.ndim != 2 or angles.shape[1] != len(HUMAN_JOINT_NAMES):
        raise DexemgError(f"{path}: expected emg (n, C) and joint_angles (n, 20), got "
                          f"{emg.shape} and {angles.shape}")
    if t.shape[0] < 2:
        raise DexemgError(f"{path}: {t.shape[0]} sample(s); a session needs at least two")
    return Emg2PoseFile(attrs, t, emg, angles)


def _column_rate_hz(time_s: np.ndarray) -> float | None:
    """The rate the time column implies, or None if it does not increase everywhere."""
    steps = np.diff(time_s)
    if not np.all(np.isfinite(time_s)) or np.any(steps <= 0):
        return None
    return 1.0 / float(np.median(steps))


def resolve_timing(attrs: dict, time_s: np.ndarray, time_source: str = "auto",
                   name: str = "") -> Timing:
    """Choose the sample clock.

    "attribute": samples are uniform at the `sample_rate` attribute from `time[0]` (what
    emg2pose's reader and models assume). "column": the `time` column as written, its median
    step as the rate. "auto": the column when the two agree within 2 %, else the attribute with
    a note saying so (the column alone when there is no attribute). When both agree the times
    come from the column and the nominal rate from the attribute.
    """
    if time_source not in TIME_SOURCES:
        raise DexemgError(f"unknown time source {time_source!r}; choose from "
                          f"{', '.join(TIME_SOURCES)}")
    try:
        attr_rate = float(attrs.get("sample_rate") or 0.0)
    except (TypeError, ValueError):
        attr_rate = 0.0
    attr_rate = attr_rate if np.isfinite(attr_rate) and attr_rate > 0 else 0.0
    col_rate = _column_rate_hz(time_s)
    label = f"{name}: " if name else ""
    if time_source == "column" or (time_source == "auto" and not attr_rate):
        if col_rate is None:
            raise DexemgError(f"{label}the time column does not increase, so it cannot give "
                              "the sample times" + ("; pass --time-source attribute to use the "
                                                    "sample_rate attribute" if attr_rate else
                                                    ", and there is no sample_rate attribute"))
        t_ns = np.round(time_s * 1e9).astype(np.int64)
        return Timing(col_rate, t_ns, "column")
    if not attr_rate:
        raise DexemgError(f"{label}no usable sample_rate attribute; use --time-source column")
    t0_s = float(time_s[0]) if np.isfinite(time_s[0]) else 0.0
    t_ns = int(round(t0_s * 1e9)) + np.round(np.arange(len(time_s)) * (1e9 / attr_rate)
                                             ).astype(np.int64)
    if time_source == "attribute":
        return Timing(attr_rate, t_ns, "attribute")
    if col_rate is not None and abs(col_rate / attr_rate - 1) <= RATE_TOLERANCE:
        # The column's times (device jitter kept), the attribute's nominal rate.
        return Timing(attr_rate, np.round(time_s * 1e9).astype(np.int64), "column")
    seen = "does not increase" if col_rate is None else f"implies {col_rate:.4g} Hz"
    note = (f"{label}the time column {seen} but the sample_rate attribute says "
            f"{attr_rate:g} Hz; trusting the attribute (emg2pose's reader counts samples at "
            "that rate). Pass --time-source column to use the column instead.")
    return Timing(attr_rate, t_ns, "attribute", note)


def session_id_of(path: Path) -> str:
    """Unique per file: the left- and right-hand files of one recording are two sessions.

    emg2pose names each file after its recording, stage and hand, so the stem is unique in
    the dataset; the recording itself stays in the metadata (`emg2pose.session`).
    """
    return path.stem


def import_emg2pose(path: str | os.PathLike[str], out_dir: str | os.PathLike[str],
                    force: bool = False, label_rate_hz: float = DEFAULT_LABEL_RATE_HZ,
                    time_source: str = "auto",
                    progress: Callable[[float], None] | None = None) -> ImportResult:
    """Write `out_dir/<file stem>.mcap` from one emg2pose HDF5 file."""
    path, out_dir = Path(path), Path(out_dir)
    if path.is_dir():
        raise DexemgError(f"{path} is a folder; pass it to `dexemg import emg2pose` to import "
                          "every .hdf5 in it")
    if not path.is_file():
        raise DexemgError(f"{path}: no such file")
    if not (math.isfinite(label_rate_hz) and label_rate_hz > 0):
        raise DexemgError(f"the label rate must be a positive number of Hz, got {label_rate_hz}")
    src = read_emg2pose(path)
    timing = resolve_timing(src.attrs, src.time_s, time_source, path.name)
    attrs, emg, angles, t_ns, rate = src.attrs, src.emg, src.angles_rad, timing.t_ns, timing.rate_hz
    if label_rate_hz > rate:
        raise DexemgError(f"the label rate ({label_rate_hz:g} Hz) cannot exceed the EMG rate "
                          f"of {path} ({rate:g} Hz)")
    n, channels = emg.shape
    ik_fail = np.all(np.abs(angles) < IK_FAILURE_RAD, axis=1) | ~np.all(np.isfinite(angles), 1)
    session_id = session_id_of(path)
    side = str(attrs.get("side", "right")).lower()
    meta = {
        "session_id": session_id, "subject_id": str(attrs.get("user", "")),
        "hand_side": side if side in ("left", "right") else "right", "source": "emg2pose",
        "emg_sample_rate_hz": rate, "emg_channel_count": channels, "emg_units": "uV",
        "devices": {"emg": "emg2pose dataset (16-channel sEMG wristband)",
                    "glove": "motion capture (emg2pose)"},
        "emg2pose": {k: (v if isinstance(v, (str, int, float, bool)) else str(v))
                     for k, v in attrs.items()},
        "import": {"time_source": timing.source, "label_rate_hz": label_rate_hz,
                   "emg_units": "assumed µV (the file does not say)"},
        "software_version": __version__, "imported_from": path.name,
    }
    out = out_dir / f"{path.stem}.mcap"
    chunk = max(1, int(round(0.02 * rate)))
    step = max(1, int(round(rate / label_rate_hz)))
    with SessionWriter(out, metadata=meta, force=force, derived=True) as w:
        for i in range(0, n, chunk):
            w.write_emg(int(t_ns[i]), emg[i: i + chunk], rate)
            if progress is not None and i % (chunk * 500) == 0:
                progress(0.8 * i / n)
        idx = np.arange(0, n, step)
        lab = np.where(ik_fail[idx, None], 0.0, angles[idx])
        w.write_joint_angles_batch(t_ns[idx][~ik_fail[idx]], HUMAN_JOINT_NAMES,
                                   lab[~ik_fail[idx]])
        w.write_joint_targets_batch(t_ns[idx], HUMAN_JOINT_NAMES, lab, np.zeros(len(idx)),
                                    np.zeros(len(idx), bool), ik_fail[idx])
        w.write_segment(int(t_ns[0]), int(t_ns[-1]) + 1, "free",
                        phase=str(attrs.get("stage", "")))
    if progress is not None:
        progress(1.0)
    notes = (timing.note,) if timing.note else ()
    if ik_fail.all():
        notes += (f"{path.name}: every sample is an IK failure; the session has no labels",)
    return ImportResult(out, session_id, rate, timing.source, notes)


# -- dataset splits ------------------------------------------------------------------------------
def expand_inputs(items: Iterable[str | os.PathLike[str]]) -> tuple[list[Path], Path | None]:
    """Files and folders → the .hdf5 files to import, and a folder's metadata.csv if it has one."""
    files: list[Path] = []
    metadata: Path | None = None
    for item in items:
        p = Path(item)
        if p.is_dir():
            found = sorted(p.glob("*.hdf5")) + sorted(p.glob("*.h5"))
            if not found:
                raise DexemgError(f"{p} is a folder with no .hdf5 files")
            files += found
            for name in METADATA_NAMES:
                if metadata is None and (p / name).is_file():
                    metadata = p / name
        elif p.is_file():
            files.append(p)
        else:
            raise DexemgError(f"{p}: no such file or folder")
    return list(dict.fromkeys(files)), metadata


def read_metadata_splits(path: Path) -> dict[str, dict[str, str]]:
    """emg2pose's metadata.csv → {file stem: row}; every row needs `filename` and `split`."""
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            columns = set(reader.fieldnames or ())
            missing = {"filename", "split"} - columns
            if missing:
                raise DexemgError(f"{path}: not an emg2pose metadata.csv (no column "
                                  f"{', '.join(sorted(missing))})")
            rows = {Path(r["filename"].strip()).name.removesuffix(".hdf5"): r for r in reader}
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise DexemgError(f"{path}: not a readable CSV file ({exc})") from None
    for stem, row in rows.items():
        if row["split"].strip().lower() not in ("train", "val", "test"):
            raise DexemgError(f"{path}: file {stem} has split {row['split']!r}; expected "
                              "train, val or test")
    return rows


def write_split_manifest(out_dir: Path, imported: Iterable[ImportResult],
                         rows: dict[str, dict[str, str]], source: Path) -> tuple[Path, list[str]]:
    """Write (or update) `out_dir/manifest.json` with each imported file's published split.

    Entries of other sessions already in the manifest are kept; an imported file that the
    metadata does not list gets no split (it joins the training pool). Returns the path and
    the stems that had no row.
    """
    manifest_path = out_dir / "manifest.json"
    doc: dict = {"manifest_version": 1, "sessions": []}
    if manifest_path.is_file():
        try:
            doc = json.loads(manifest_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise DexemgError(f"{manifest_path}: not a readable manifest ({exc}); move it "
                              "away to write the emg2pose splits") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("sessions"), list):
            raise DexemgError(f"{manifest_path} has no 'sessions' list; move it away to write "
                              "the emg2pose splits")
    entries = {e["path"] if isinstance(e, dict) else str(e): e for e in doc["sessions"]}
    unlisted = []
    for result in imported:
        stem = result.path.stem
        row = rows.get(stem)
        entry: dict = {"path": result.path.name}
        if row is None:
            unlisted.append(stem)
        else:
            entry["split"] = row["split"].strip().lower()
            entry.update({k: row[k] for k in ("user", "stage", "side", "generalization")
                          if row.get(k)})
        entries[entry["path"]] = entry
    doc["sessions"] = list(entries.values())
    if "splits" in doc:  # a manifest that also lists paths per split: keep it in step
        doc["splits"] = {split: [e["path"] for e in doc["sessions"]
                                 if isinstance(e, dict) and e.get("split") == split]
                         for split in ("train", "val", "test")}
    doc["source"] = {"emg2pose_metadata": source.name}
    tmp = manifest_path.with_name("manifest.json.partial")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    os.replace(tmp, manifest_path)
    return manifest_path, unlisted
