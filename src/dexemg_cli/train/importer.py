"""Convert the public emg2pose dataset's HDF5 files into DexEMG sessions.

emg2pose layout (one ~1-minute file per recording): group `emg2pose`, dataset `timeseries`, a
compound array with fields `time` (f8, s), `emg` (f4, 16 channels) and `joint_angles` (f8, 20,
emg2pose order); group attributes `session`, `stage`, `user`, `side`, `sample_rate`,
`num_channels`, `start`, `end`. A sample whose 20 angles are all ≈ 0 is an inverse-kinematics
failure and is masked.

Each file becomes one session: `/emg/raw` at the file's rate, `/glove/joint_angles` (the human
angles) and `/robot/joint_targets` carrying the same 20 angles under their emg2pose names, with
IK failures flagged `held`, so `dexemg train --config` with `preset = "emg2pose"` trains on
them directly. Labels are decimated to `label_rate_hz` (the pose rate needs no more).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np

from dexemg_cli import __version__
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.human import HUMAN_JOINT_NAMES
from dexemg_cli.session import SessionWriter

IK_FAILURE_RAD = 1e-6


def _attr(attrs: h5py.AttributeManager, name: str, default: object = "") -> object:
    value = attrs.get(name, default)
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value


def read_emg2pose(path: Path) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
    """(attributes, time_s (n,), emg (n, C) float32, joint_angles_rad (n, 20)) of one file."""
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
    t = np.asarray(data["time"], np.float64)
    if emg.ndim != 2 or angles.ndim != 2 or angles.shape[1] != len(HUMAN_JOINT_NAMES):
        raise DexemgError(f"{path}: expected emg (n, C) and joint_angles (n, 20), got "
                          f"{emg.shape} and {angles.shape}")
    if t.shape[0] < 2 or np.any(np.diff(t) <= 0):
        raise DexemgError(f"{path}: time must increase over at least two samples")
    return attrs, t, emg, angles


def import_emg2pose(path: str | os.PathLike[str], out_dir: str | os.PathLike[str],
                    force: bool = False, label_rate_hz: float = 100.0,
                    progress: Callable[[float], None] | None = None) -> Path:
    """Write `out_dir/<file stem>.mcap` from one emg2pose HDF5 file; returns its path."""
    path, out_dir = Path(path), Path(out_dir)
    if not (math.isfinite(label_rate_hz) and label_rate_hz > 0):
        raise DexemgError(f"the label rate must be a positive number of Hz, got {label_rate_hz}")
    if not path.is_file():
        raise DexemgError(f"{path}: no such file")
    attrs, t_s, emg, angles = read_emg2pose(path)
    n, channels = emg.shape
    measured = 1.0 / float(np.median(np.diff(t_s)))
    rate = float(attrs.get("sample_rate") or measured)
    if abs(measured / rate - 1) > 0.02:
        raise DexemgError(f"{path}: sample_rate attribute {rate:g} Hz disagrees with the "
                          f"timestamps ({measured:.1f} Hz)")
    if label_rate_hz > rate:
        raise DexemgError(f"the label rate ({label_rate_hz:g} Hz) cannot exceed the EMG rate "
                          f"of {path} ({rate:g} Hz)")
    t_ns = np.round(t_s * 1e9).astype(np.int64)
    ik_fail = np.all(np.abs(angles) < IK_FAILURE_RAD, axis=1) | ~np.all(np.isfinite(angles), 1)
    session_id = "-".join(str(x) for x in (attrs.get("session", ""), attrs.get("stage", ""))
                          if x) or path.stem
    side = str(attrs.get("side", "right")).lower()
    meta = {
        "session_id": session_id, "subject_id": str(attrs.get("user", "")),
        "hand_side": side if side in ("left", "right") else "right", "source": "emg2pose",
        "emg_sample_rate_hz": rate, "emg_channel_count": channels, "emg_units": "uV",
        "devices": {"emg": "emg2pose dataset (16-channel sEMG wristband)",
                    "glove": "motion capture (emg2pose)"},
        "emg2pose": {k: (v if isinstance(v, (str, int, float, bool)) else str(v))
                     for k, v in attrs.items()},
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
    return out
