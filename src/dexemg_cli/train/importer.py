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
0, 1, … s at `sample_rate` 2000), and a wild attribute (1e12 Hz) must not override a sound
column. `time_source` says which to trust; see `resolve_timing`.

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
from dexemg_cli.train.import_options import DEFAULT_LABEL_RATE_HZ, TIME_SOURCES

IK_FAILURE_RAD = 1e-6
RATE_TOLERANCE = 0.02  # relative disagreement between attribute and column still called "agree"
METADATA_NAMES = ("metadata.csv", "emg2pose_metadata.csv")
MAX_TIMESERIES_BYTES = 4 * 10**9  # ~2.5 h at 2 kHz × 16 ch; far above any emg2pose file
PLAUSIBLE_RATE_HZ = (50.0, 100_000.0)  # sEMG is sampled somewhere in here
MAX_T_NS = 2**63 - 1  # MCAP times are unsigned; dexemg keeps them in int64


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
    resumed: bool = False  # the session was already there from an identical import; kept


def _attr(attrs: h5py.AttributeManager, name: str, default: object = "") -> object:
    value = attrs.get(name, default)
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _no_external(parent: h5py.Group, name: str, where: str, path: Path) -> None:
    link = parent.get(name, getlink=True)
    if isinstance(link, h5py.ExternalLink):
        raise DexemgError(f"{path}: {where} is an external link to {link.filename}; emg2pose "
                          "files hold their data inline (copy the data into the file)")


def _timeseries(f: h5py.File, path: Path) -> h5py.Dataset:
    """The `emg2pose/timeseries` dataset, refusing what emg2pose's reader would trip on."""
    if "emg2pose" not in f:
        raise DexemgError(f"{path}: no emg2pose/timeseries dataset; is this an emg2pose file?")
    _no_external(f, "emg2pose", "emg2pose", path)
    group = f["emg2pose"]
    if not isinstance(group, h5py.Group):
        raise DexemgError(f"{path}: emg2pose is a dataset, not a group; is this an emg2pose "
                          "file?")
    if "timeseries" not in group:
        raise DexemgError(f"{path}: no emg2pose/timeseries dataset; is this an emg2pose file?")
    _no_external(group, "timeseries", "emg2pose/timeseries", path)
    try:
        ts = group["timeseries"]
    except KeyError:
        link = group.get("timeseries", getlink=True)
        target = getattr(link, "path", "?")
        raise DexemgError(f"{path}: emg2pose/timeseries is a link to {target}, which is not "
                          "in the file; is this an emg2pose file?") from None
    if not isinstance(ts, h5py.Dataset):
        raise DexemgError(f"{path}: emg2pose/timeseries is a group, not a dataset of samples; "
                          "is this an emg2pose file?")
    fields = ts.dtype.names or ()
    missing = {"time", "emg", "joint_angles"} - set(fields)
    if missing:
        raise DexemgError(f"{path}: timeseries lacks field(s) {', '.join(sorted(missing))}")
    if ts.ndim != 1:
        raise DexemgError(f"{path}: timeseries has shape {ts.shape}; expected one row per "
                          "sample")
    declared = int(ts.shape[0]) * ts.dtype.itemsize
    if declared > MAX_TIMESERIES_BYTES:
        raise DexemgError(
            f"{path}: timeseries declares {ts.shape[0]:,} samples ({declared / 1e9:.3g} GB), "
            f"over the {MAX_TIMESERIES_BYTES / 1e9:g} GB one import reads (an emg2pose file "
            "is ~1 minute, ~30 MB); split the recording")
    return ts


def check_emg2pose(path: Path) -> None:
    """The layout checks of `read_emg2pose` without reading the samples: run over every input
    before anything is written, so a bad file fails the run before it starts."""
    try:
        with h5py.File(path, "r") as f:
            _timeseries(f, path)
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise DexemgError(f"{path}: not a readable HDF5 file ({exc})") from None


def read_emg2pose(path: Path) -> Emg2PoseFile:
    """Read one file with the checks emg2pose's reader makes (group, dataset, three fields)."""
    try:
        with h5py.File(path, "r") as f:
            ts = _timeseries(f, path)
            try:
                data = ts[()]
            except MemoryError:
                raise DexemgError(f"{path}: its {ts.shape[0]:,} samples do not fit in memory "
                                  "here; split the recording") from None
            group = f["emg2pose"]
            attrs = {k: _attr(group.attrs, k) for k in group.attrs}
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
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
    median_hz = 1.0 / float(np.median(steps))
    # Over the whole span the rounding of epoch-scale float times (~0.2 µs) averages out;
    # the median step guards against gaps.
    span_hz = (len(time_s) - 1) / float(time_s[-1] - time_s[0])
    return span_hz if abs(span_hz / median_hz - 1) < 0.01 else median_hz


def _plausible(rate_hz: float | None) -> bool:
    return rate_hz is not None and PLAUSIBLE_RATE_HZ[0] <= rate_hz <= PLAUSIBLE_RATE_HZ[1]


def _check_span(first_s: float, last_s: float, label: str) -> None:
    """Sample times must fit nanosecond timestamps (0 to ~292 years after 1970)."""
    if not (math.isfinite(first_s) and math.isfinite(last_s)) or first_s < 0 \
            or last_s * 1e9 >= MAX_T_NS:
        raise DexemgError(f"{label}sample times run from {first_s:g} to {last_s:g} s, outside "
                          f"what session timestamps hold (0 to {MAX_T_NS / 1e9:.3g} s after "
                          "1970); check the file's time column and start attribute")


def _column_timing(time_s: np.ndarray, rate_hz: float, label: str, note: str = "") -> Timing:
    _check_span(float(time_s.min()), float(time_s.max()), label)
    return Timing(rate_hz, np.round(time_s * 1e9).astype(np.int64), "column", note)


def _attribute_timing(time_s: np.ndarray, rate_hz: float, label: str, note: str = "") -> Timing:
    if rate_hz > 1e9:
        raise DexemgError(f"{label}the sample_rate attribute says {rate_hz:g} Hz: samples "
                          "closer than 1 ns cannot be timestamped; use --time-source column")
    t0_s = float(time_s[0]) if np.isfinite(time_s[0]) else 0.0
    _check_span(t0_s, t0_s + (len(time_s) - 1) / rate_hz, label)
    t_ns = int(round(t0_s * 1e9)) + np.round(np.arange(len(time_s)) * (1e9 / rate_hz)
                                             ).astype(np.int64)
    return Timing(rate_hz, t_ns, "attribute", note)


def resolve_timing(attrs: dict, time_s: np.ndarray, time_source: str = "auto",
                   name: str = "") -> Timing:
    """Choose the sample clock.

    "attribute": samples are uniform at the `sample_rate` attribute from `time[0]` (what
    emg2pose's reader and models assume). "column": the `time` column as written, its median
    step as the rate. "auto": the column when the two agree within 2 % (times from the column,
    the nominal rate from the attribute). When they disagree, the one that gives a plausible
    sEMG rate (50 Hz–100 kHz) wins, the column when both do, with a note saying so: a 1e12 Hz
    attribute never overrides a sound column, and emg2pose's own fixture (a column counting
    whole seconds at a 2 kHz attribute) still imports at 2 kHz. Neither plausible: refused.
    """
    if time_source not in TIME_SOURCES:
        raise DexemgError(f"unknown time source {time_source!r}; choose from "
                          f"{', '.join(TIME_SOURCES)}")
    attr_rate = _attribute_rate_hz(attrs)
    col_rate = _column_rate_hz(time_s)
    label = f"{name}: " if name else ""
    if time_source == "column" or (time_source == "auto" and not attr_rate):
        if col_rate is None:
            raise DexemgError(f"{label}the time column does not increase, so it cannot give "
                              "the sample times" + ("; pass --time-source attribute to use the "
                                                    "sample_rate attribute" if attr_rate else
                                                    ", and there is no sample_rate attribute"))
        return _column_timing(time_s, col_rate, label)
    if not attr_rate:
        raise DexemgError(f"{label}no usable sample_rate attribute; use --time-source column")
    if time_source == "attribute":
        return _attribute_timing(time_s, attr_rate, label)
    if col_rate is not None and abs(col_rate / attr_rate - 1) <= RATE_TOLERANCE:
        # The column's times (device jitter kept), the attribute's nominal rate.
        return _column_timing(time_s, attr_rate, label)
    return _disagreeing_timing(time_s, attr_rate, col_rate, label)


def _attribute_rate_hz(attrs: dict) -> float:
    """The `sample_rate` attribute in Hz, 0.0 where it is missing, not a number or not > 0."""
    try:
        attr_rate = float(attrs.get("sample_rate") or 0.0)
    except (TypeError, ValueError):
        attr_rate = 0.0
    return attr_rate if np.isfinite(attr_rate) and attr_rate > 0 else 0.0


def _disagreeing_timing(time_s: np.ndarray, attr_rate: float, col_rate: float | None,
                        label: str) -> Timing:
    """"auto" where the attribute and the column disagree: the plausible one, the column
    when both are, with a note saying which won; refused when neither is plausible."""
    seen = "does not increase" if col_rate is None else f"implies {col_rate:.4g} Hz"
    if col_rate is not None and _plausible(col_rate):
        odd = "" if _plausible(attr_rate) else ", not a plausible sEMG rate,"
        return _column_timing(time_s, col_rate, label, (
            f"{label}the sample_rate attribute says {attr_rate:g} Hz{odd} but the time column "
            f"{seen} with consistent steps; trusting the column. Pass --time-source attribute "
            "to count samples at the attribute's rate instead."))
    if not _plausible(attr_rate):
        raise DexemgError(f"{label}neither the sample_rate attribute ({attr_rate:g} Hz) nor the "
                          f"time column (it {seen}) gives a plausible sEMG rate "
                          f"({PLAUSIBLE_RATE_HZ[0]:g} Hz–{PLAUSIBLE_RATE_HZ[1]:g} Hz); pass "
                          "--time-source attribute or column to choose")
    note = (f"{label}the time column {seen} but the sample_rate attribute says "
            f"{attr_rate:g} Hz; trusting the attribute (emg2pose's reader counts samples at "
            "that rate). Pass --time-source column to use the column instead.")
    return _attribute_timing(time_s, attr_rate, label, note)


def session_id_of(path: Path) -> str:
    """Unique per file: the left- and right-hand files of one recording are two sessions.

    emg2pose names each file after its recording, stage and hand, so the stem is unique in
    the dataset; the recording itself stays in the metadata (`emg2pose.session`).
    """
    return path.stem


def _sha256(path: Path) -> str:
    import hashlib

    digest = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
    except OSError as exc:
        raise DexemgError(f"{path}: cannot read ({exc.strerror or exc})") from None
    return digest.hexdigest()


def _finished_import(out: Path, settings: dict) -> ImportResult | None:
    """The result of an earlier import that wrote `out` from the same bytes with the same
    options (a rerun after a failure part-way resumes instead of refusing); else None, and
    the writer refuses an existing file as usual."""
    if not out.is_file():
        return None
    from dexemg_cli.session import Session

    try:
        with Session(out) as s:
            meta = s.metadata
    except DexemgError:
        return None
    done = meta.get("import") or {}
    if any(done.get(k) != v for k, v in settings.items()):
        return None
    return ImportResult(out, str(meta.get("session_id", out.stem)),
                        float(meta.get("emg_sample_rate_hz", 0.0)), str(done.get("time_source")),
                        tuple(done.get("notes") or ()), resumed=True)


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
    out = out_dir / f"{path.stem}.mcap"
    settings = {"time_source_option": time_source, "label_rate_hz": label_rate_hz,
                "source_sha256": _sha256(path)}
    if not force:
        done = _finished_import(out, settings)
        if done is not None:
            return done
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
        "import": {"time_source": timing.source, "emg_units": "assumed µV (the file does not say)",
                   "notes": [timing.note] if timing.note else [], **settings},
        "software_version": __version__, "imported_from": path.name,
    }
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
    notes: tuple[str, ...] = (timing.note,) if timing.note else ()
    if ik_fail.all():
        notes += (f"{path.name}: every sample is an IK failure; the session has no labels",)
    return ImportResult(out, session_id, rate, timing.source, notes)


# -- dataset splits ------------------------------------------------------------------------------
@dataclass(frozen=True)
class ImportInput:
    """One file to import and the metadata.csv whose split applies to it (its own folder's,
    or the one given with --metadata), if any."""

    path: Path
    metadata: Path | None


def expand_inputs(items: Iterable[str | os.PathLike[str]],
                  metadata: Path | None = None) -> list[ImportInput]:
    """Files and folders → the .hdf5 files to import, each with its metadata.csv.

    A folder's own metadata.csv applies to that folder's files only; `metadata` (the
    --metadata option) applies to every file. One file reached twice is imported once; two
    different files with one name would become one session, so they are refused.
    """
    found: dict[Path, ImportInput] = {}
    for given in items:
        p = Path(given)
        if p.is_dir():
            files = sorted(p.glob("*.hdf5")) + sorted(p.glob("*.h5"))
            if not files:
                raise DexemgError(f"{p} is a folder with no .hdf5 files")
            own = next((p / n for n in METADATA_NAMES if (p / n).is_file()), None)
            for f in files:
                found.setdefault(f.resolve(), ImportInput(f, metadata or own))
        elif p.is_file():
            found.setdefault(p.resolve(), ImportInput(p, metadata))
        else:
            raise DexemgError(f"{p}: no such file or folder")
    by_stem: dict[str, Path] = {}
    for item in found.values():
        other = by_stem.setdefault(item.path.stem, item.path)
        if other != item.path:
            raise DexemgError(f"{other} and {item.path} would both become session "
                              f"{item.path.stem}.mcap; import them into separate output folders")
    return list(found.values())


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


def _source_name(source: Path) -> str:
    return f"{source.parent.name}/{source.name}" if source.parent.name else source.name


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
            entry["metadata"] = _source_name(source)
            entry.update({k: row[k] for k in ("user", "stage", "side", "generalization")
                          if row.get(k)})
        entries[entry["path"]] = entry
    doc["sessions"] = list(entries.values())
    if "splits" in doc:  # a manifest that also lists paths per split: keep it in step
        doc["splits"] = {split: [e["path"] for e in doc["sessions"]
                                 if isinstance(e, dict) and e.get("split") == split]
                         for split in ("train", "val", "test")}
    names = (doc.get("source") or {}).get("emg2pose_metadata", [])
    names = [names] if isinstance(names, str) else list(names)
    doc["source"] = {"emg2pose_metadata": sorted(set(names) | {_source_name(source)})}
    tmp = manifest_path.with_name("manifest.json.partial")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    os.replace(tmp, manifest_path)
    return manifest_path, unlisted
