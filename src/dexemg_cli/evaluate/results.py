"""Evaluation results as typed, frozen data, and their one JSON form (metrics.json).

Why: the report, the console tables, `--json` and the benchmarks all read the same results;
as a dictionary every reader re-spelled its keys. Here each level is a small dataclass and
`EvalResults.to_json()` is the one place that writes metrics.json, key for key as the file has
always been laid out (a test pins the layout). The metric trees themselves (`metrics`, from
`metrics.compute_metrics`, and `effort`, from `effort.effort_metrics`) stay JSON-able tables:
their keys follow the frames and tasks of the data (per joint, per task, per category) and the
report walks them by path.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any


def json_safe(value: Any) -> Any:
    """Replace NaN/inf by None (JSON has no NaN) and numpy scalars by Python numbers."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, str):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


@dataclass(frozen=True)
class SessionSummary:
    """One evaluated session: where it is, how long, and how many of its label frames the
    first model could score."""

    path: str
    session_id: str
    subject_id: str
    duration_s: float
    emg_rate_hz: float
    emg_channels: int
    label_topic: str
    label_frames: int
    valid_frames: int
    segments: int

    def to_dict(self) -> dict[str, Any]:
        return {"path": self.path, "session_id": self.session_id,
                "subject_id": self.subject_id, "duration_s": self.duration_s,
                "emg_rate_hz": self.emg_rate_hz, "emg_channels": self.emg_channels,
                "label_topic": self.label_topic, "label_frames": self.label_frames,
                "valid_frames": self.valid_frames, "segments": self.segments}


@dataclass(frozen=True)
class FrameCounts:
    """Labelled frames, those scored, and those left out for a non-finite prediction or EMG."""

    labelled: int
    scored: int
    nonfinite_prediction: int
    nonfinite_emg: int

    def __add__(self, other: FrameCounts) -> FrameCounts:
        return FrameCounts(self.labelled + other.labelled, self.scored + other.scored,
                           self.nonfinite_prediction + other.nonfinite_prediction,
                           self.nonfinite_emg + other.nonfinite_emg)

    def to_dict(self) -> dict[str, int]:
        return {"labelled": self.labelled, "scored": self.scored,
                "nonfinite_prediction": self.nonfinite_prediction,
                "nonfinite_emg": self.nonfinite_emg}


@dataclass(frozen=True)
class SessionScore:
    """One model on one session: MAE over all scored frames and over active-task frames, and
    MAE per task label."""

    path: str
    session_id: str
    active_mae_rad: float
    active_frames: int
    mae_rad: float
    mae_deg: float
    frames: int
    per_task_mae_rad: Mapping[str, float]

    def to_dict(self) -> dict[str, Any]:
        return {"path": self.path, "session_id": self.session_id,
                "active_mae_rad": self.active_mae_rad, "active_frames": self.active_frames,
                "mae_rad": self.mae_rad, "mae_deg": self.mae_deg, "frames": self.frames,
                "per_task_mae_rad": dict(self.per_task_mae_rad)}


@dataclass(frozen=True)
class RidgePenalty:
    """The ridge baseline's chosen L2 penalty and the folds it was chosen on (None if fixed)."""

    alpha: Any
    folds: Any


@dataclass(frozen=True)
class TrainingProvenance:
    """What the checkpoint says it was trained on (from its `CheckpointInfo`): split mode and
    share, sessions and subjects, labelled frames per split (None where not recorded), the
    epoch of its weights, and for a ridge baseline its penalty."""

    split_mode: str | None = None
    val_fraction: float | None = None
    sessions: Mapping[str, list[str]] | None = None
    subjects: list[str] | None = None
    train_frames: int | None = None
    val_frames: int | None = None
    epoch: int | None = None
    ridge: RidgePenalty | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "split_mode": self.split_mode, "val_fraction": self.val_fraction,
            "sessions": None if self.sessions is None else dict(self.sessions),
            "subjects": self.subjects, "train_frames": self.train_frames,
            "val_frames": self.val_frames, "epoch": self.epoch}
        if self.ridge is not None:
            out["ridge_alpha"], out["ridge_alpha_folds"] = self.ridge.alpha, self.ridge.folds
        return out


@dataclass(frozen=True)
class Speed:
    """Seconds spent predicting (inference_s) and evaluating in all (eval_s) data_s seconds of
    sessions, and the real-time factors they give."""

    inference_s: float
    eval_s: float
    data_s: float

    @property
    def x_realtime(self) -> float:
        return self.data_s / max(self.eval_s, 1e-9)

    @property
    def inference_x_realtime(self) -> float:
        return self.data_s / max(self.inference_s, 1e-9)

    def to_dict(self) -> dict[str, float]:
        return {"inference_s": self.inference_s, "eval_s": self.eval_s, "data_s": self.data_s,
                "x_realtime": self.x_realtime,
                "inference_x_realtime": self.inference_x_realtime}


@dataclass(frozen=True)
class ModelResult:
    """One checkpoint's results: its frames, metric tree (`metrics.compute_metrics`), grip
    effort (`effort.effort_metrics`, or why not available), per-session scores, training
    provenance and speed."""

    name: str
    checkpoint: str
    kind: str
    frames: FrameCounts
    joint_names: tuple[str, ...]
    metrics: Mapping[str, Any]
    effort: Mapping[str, Any]
    per_session: tuple[SessionScore, ...]
    training: TrainingProvenance
    speed: Speed

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "checkpoint": self.checkpoint, "kind": self.kind,
                "frames": self.frames.to_dict(), "joint_names": list(self.joint_names),
                "metrics": dict(self.metrics), "effort": dict(self.effort),
                "per_session": [s.to_dict() for s in self.per_session],
                "training": self.training.to_dict(), "speed": self.speed.to_dict()}


@dataclass(frozen=True)
class EvalResults:
    """Everything one `dexemg eval` measured: how (mode, label topic, frame rate), on what
    (sessions), and per model; `figures` names the report's PNGs once they are drawn (None
    before)."""

    format: str
    created_utc: str
    software_version: str
    mode: str
    label_topic: str
    frame_rate_hz: float
    load_s: float
    sessions: tuple[SessionSummary, ...]
    models: tuple[ModelResult, ...]
    figures: Mapping[str, str] | None = field(default=None)

    def with_figures(self, figures: Mapping[str, str]) -> EvalResults:
        return replace(self, figures=dict(figures))

    def to_dict(self) -> dict[str, Any]:
        """The results as nested plain data, in metrics.json's key order (numpy scalars and
        NaN as they are; `to_json` makes them JSON)."""
        out: dict[str, Any] = {
            "format": self.format, "created_utc": self.created_utc,
            "software_version": self.software_version, "mode": self.mode,
            "label_topic": self.label_topic, "frame_rate_hz": self.frame_rate_hz,
            "load_s": self.load_s, "sessions": [s.to_dict() for s in self.sessions],
            "models": [m.to_dict() for m in self.models]}
        if self.figures is not None:
            out["figures"] = dict(self.figures)
        return out

    def to_json(self) -> str:
        """metrics.json's text: NaN and inf as null, two-space indent, a final newline."""
        return json.dumps(json_safe(self.to_dict()), indent=2, allow_nan=False) + "\n"
