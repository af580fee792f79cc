"""Checkpoints: one self-contained file a user can load without any of the training code.

A checkpoint is a `torch.save` of plain data (tensors, numbers, strings, lists, dicts), read
back with `weights_only=True`, so loading never executes code from the file. It holds the
kind (`emg2pose`, `ridge`, `mean`), the model configuration, the joint names, the per-channel
EMG normalisation, the rest pose, the weights and provenance (package version, git commit),
and the identity of the hand its labels belong to (`info.hand`, a fingerprint from
`dexemg_cli.hands.fingerprint`: joint names, axes, limits and their hash), so a model is never
run on another hand by name alone. Checkpoints written before fingerprints have none. The file
stores `info` as a plain table; in memory it is a `CheckpointInfo` (`dexemg_cli.model.info`),
read and checked once on load.

An ensemble file (`kind: "ensemble"`, `save_ensemble`) holds K such checkpoints, draws of one
recipe that decode together (`model.ensemble`), so one path names the whole decoder.
`read_models` (once, with the ensemble's own table) and `load_models` read either kind as its
members; `load_checkpoint` reads one model and refuses an ensemble with one line, so a command
that cannot use K models never silently takes the first.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from dexemg_cli.errors import DexemgError
from dexemg_cli.io_utils import write_buffered
from dexemg_cli.model.config import ModelConfig
from dexemg_cli.model.features import RidgeFeatureSpec
from dexemg_cli.model.info import CheckpointInfo
from dexemg_cli.model.network import EMG2Pose

FORMAT = "dexemg-checkpoint"
FORMAT_VERSION = 1
KINDS = ("emg2pose", "ridge", "mean")
ENSEMBLE_KIND = "ensemble"


@dataclass(frozen=True)
class Checkpoint:
    """A trained pose decoder and everything needed to feed it.

    emg_mean / emg_std `(C,)` µV: per-channel normalisation fitted on the training split.
    rest_pose_rad `(J,)`: θ₀ of window mode and of a stream reset. module: the EMG2Pose
    network (eval mode) for kind "emg2pose", else None. baseline: arrays of the ridge / mean
    baselines (ridge: `weights (D, J)`, `bias (J,)`, `feature_mean (D,)`, `feature_std (D,)`,
    `spec`; mean: `mean_pose_rad (J,)`; with a grip-effort output, ridge adds
    `effort_weights (D,)` and `effort_bias`, mean `mean_effort`). info: provenance and training
    summary, and the hand's fingerprint (`info.hand`, None in checkpoints older than
    fingerprints); a plain table is accepted too and read with `CheckpointInfo.from_dict`.
    """

    kind: str
    config: ModelConfig
    joint_names: tuple[str, ...]
    emg_mean: np.ndarray
    emg_std: np.ndarray
    rest_pose_rad: np.ndarray
    module: nn.Module | None = None
    baseline: dict[str, Any] = field(default_factory=dict)
    info: CheckpointInfo = field(default_factory=CheckpointInfo)

    def __post_init__(self) -> None:
        if not isinstance(self.info, CheckpointInfo):  # a table in the file's format
            object.__setattr__(self, "info", CheckpointInfo.from_dict(self.info))
        if self.kind not in KINDS:
            raise DexemgError(f"unknown checkpoint kind {self.kind!r}; expected one of {KINDS}")
        if len(self.joint_names) != self.config.joints:
            raise DexemgError(
                f"checkpoint has {len(self.joint_names)} joint names but the model config "
                f"{self.config.joints} joints"
            )
        for name, arr, n in (("emg_mean", self.emg_mean, self.config.channels),
                             ("emg_std", self.emg_std, self.config.channels),
                             ("rest_pose_rad", self.rest_pose_rad, self.config.joints)):
            if np.asarray(arr).shape != (n,):
                raise DexemgError(f"checkpoint {name} has shape {np.shape(arr)}, expected ({n},)")

    @property
    def hand(self) -> dict[str, Any] | None:
        """The fingerprint of the hand the model's labels belong to, or None (older files)."""
        return self.info.hand

    @property
    def has_effort(self) -> bool:
        """Whether the model also decodes grip effort (older checkpoints do not)."""
        if self.kind == "emg2pose":
            return bool(self.config.effort_head)
        key = "effort_weights" if self.kind == "ridge" else "mean_effort"
        return key in self.baseline

    @property
    def ridge_spec(self) -> RidgeFeatureSpec:
        return RidgeFeatureSpec(**self.baseline["spec"])

    def describe(self) -> dict[str, Any]:
        """Short facts for printing: kind, sizes, rates, parameters, receptive field."""
        cfg = self.config
        params = sum(p.numel() for p in self.module.parameters()) if self.module else (
            int(np.asarray(self.baseline.get("weights", np.zeros(0))).size))
        return {
            "kind": self.kind, "channels": cfg.channels, "joints": cfg.joints,
            "emg_rate_hz": cfg.emg_rate_hz, "pose_rate_hz": cfg.pose_rate_hz,
            "window_samples": cfg.window_samples, "parameters": params,
            "receptive_field_samples": cfg.receptive_field_samples,
            "has_effort": self.has_effort,
        }


def _tensor(a: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.asarray(a, dtype=np.float64)).clone()


def checkpoint_payload(ckpt: Checkpoint) -> dict[str, Any]:
    """The plain-data dictionary `save_checkpoint` writes."""
    baseline = {k: (_tensor(v) if isinstance(v, np.ndarray) else v)
                for k, v in ckpt.baseline.items()}
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "kind": ckpt.kind,
        "config": ckpt.config.to_dict(),
        "joint_names": list(ckpt.joint_names),
        "emg_mean": _tensor(ckpt.emg_mean),
        "emg_std": _tensor(ckpt.emg_std),
        "rest_pose_rad": _tensor(ckpt.rest_pose_rad),
        "state_dict": ({k: v.detach().cpu().clone() for k, v in ckpt.module.state_dict().items()}
                       if ckpt.module is not None else None),
        "baseline": baseline,
        "info": ckpt.info.to_dict(),
    }


def save_checkpoint(ckpt: Checkpoint, path: str | os.PathLike[str], force: bool = False) -> Path:
    """Write `ckpt` atomically; refuses to overwrite without `force`."""
    path = Path(path)
    check_finite(ckpt, f"refusing to write {path}")
    payload = checkpoint_payload(ckpt)
    return write_buffered(path, lambda f: torch.save(payload, f), force)


def check_finite(ckpt: Checkpoint, where: str) -> None:
    """Refuse a checkpoint with a NaN or inf parameter (normalisation, rest pose, weights):
    it would predict NaN for every input. Checked on save and on load."""
    from dexemg_cli.model.finite import nonfinite_parameters

    named = [("emg_mean", ckpt.emg_mean), ("emg_std", ckpt.emg_std),
             ("rest_pose_rad", ckpt.rest_pose_rad), *ckpt.baseline.items()]
    if ckpt.module is not None:
        named += list(ckpt.module.state_dict().items())
    bad = nonfinite_parameters(named)
    if bad:
        raise DexemgError(f"{where}: the checkpoint's {', '.join(bad[:3])}"
                          f"{f' (and {len(bad) - 3} more)' if len(bad) > 3 else ''} "
                          "hold NaN or inf values; retrain it on finite data")


def build_module(config: ModelConfig, rest_pose_rad: np.ndarray,
                 state_dict: dict[str, torch.Tensor] | None = None) -> EMG2Pose:
    """An EMG2Pose in eval mode with the given rest pose (and weights, when given)."""
    module = EMG2Pose(config)
    if state_dict is not None:
        module.load_state_dict(state_dict)
    module.rest_pose_rad.copy_(torch.as_tensor(np.asarray(rest_pose_rad), dtype=torch.float32))
    return module.eval()


def load_checkpoint(path: str | os.PathLike[str]) -> Checkpoint:
    """Read a checkpoint file; DexemgError if it is missing, corrupt, of a newer format or an
    ensemble (a command that takes one model cannot use K)."""
    path = Path(path)
    data = _read_payload(path)
    if data.get("kind") == ENSEMBLE_KIND:
        count = len(data.get("members") or ())
        raise DexemgError(f"{path} is an ensemble of {count} models; this command takes one "
                          "model: pass one of the checkpoints the ensemble was made from")
    return _from_payload(data, path, str(path))


@dataclass(frozen=True)
class ModelFile:
    """What one model file holds: its models (one checkpoint, or an ensemble's members) and,
    for an ensemble, the file's own table (package version, creation time, note, weight type;
    None for a single checkpoint)."""

    members: tuple[Checkpoint, ...]
    info: dict[str, Any] | None = None

    @property
    def note(self) -> str:
        return str((self.info or {}).get("note", ""))

    @property
    def half(self) -> bool:
        """Whether the ensemble stores its network weights as float16 (`save_ensemble`)."""
        return (self.info or {}).get("weights_dtype") == "float16"


def read_models(path: str | os.PathLike[str]) -> ModelFile:
    """Read a checkpoint or an ensemble file once: its models and the ensemble's table."""
    path = Path(path)
    data = _read_payload(path)
    if data.get("kind") != ENSEMBLE_KIND:
        return ModelFile((_from_payload(data, path, str(path)),))
    members = data.get("members")
    if not isinstance(members, list) or not members:
        raise DexemgError(f"{path} is a damaged ensemble (it holds no member models)")
    names = [f"{path} member {k + 1}" for k in range(len(members))]
    ckpts = tuple(_from_payload(m, path, name) for m, name in zip(members, names, strict=True))
    from dexemg_cli.model.ensemble import check_members

    check_members(ckpts, names)
    info = data.get("info")
    return ModelFile(ckpts, dict(info) if isinstance(info, dict) else {})


def load_models(path: str | os.PathLike[str]) -> tuple[Checkpoint, ...]:
    """The models a file holds: one for a checkpoint, its members for an ensemble."""
    return read_models(path).members


def save_ensemble(members: tuple[Checkpoint, ...], path: str | os.PathLike[str],
                  force: bool = False, note: str = "", half: bool = False,
                  names: Sequence[str] | None = None) -> Path:
    """Write K checkpoints as one ensemble file, atomically; refuses to overwrite without
    `force`. The members must decode the same frames (`ensemble.check_members`, naming them
    by `names`, e.g. their files); each keeps its own weights, normalisation, rest pose and
    provenance. `note`: how they were chosen. `half`: network weights stored as float16 (half
    the size, for shipping: each weight rounded to 11 significant bits), read back as float32;
    everything else stays exact."""
    from dexemg_cli import __version__
    from dexemg_cli.model.ensemble import check_members

    path = Path(path)
    if len(members) < 2:
        raise DexemgError("an ensemble needs at least two models")
    check_members(members, list(names) if names is not None
                  else [f"member {k + 1}" for k in range(len(members))])
    for ckpt in members:
        check_finite(ckpt, f"refusing to write {path}")
    payload = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "kind": ENSEMBLE_KIND,
        "members": [_halved(checkpoint_payload(c)) if half else checkpoint_payload(c)
                    for c in members],
        "info": {"package_version": __version__, "note": note,
                 "weights_dtype": "float16" if half else "float32",
                 "created_utc": datetime.now(UTC).isoformat(timespec="seconds")},
    }
    return write_buffered(path, lambda f: torch.save(payload, f), force)


def _halved(payload: dict[str, Any]) -> dict[str, Any]:
    """A member's payload with its float32 network weights stored as float16."""
    state = payload["state_dict"]
    if state is not None:
        payload["state_dict"] = {k: v.half() if v.dtype == torch.float32 else v
                                 for k, v in state.items()}
    return payload


def _read_payload(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise DexemgError(f"checkpoint {path} does not exist")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for damaged files
        raise DexemgError(f"{path} is not a readable checkpoint ({type(exc).__name__}); "
                          "re-train or re-download it") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise DexemgError(f"{path} is not a dexemg checkpoint")
    if int(data.get("format_version", 0)) > FORMAT_VERSION:
        raise DexemgError(f"{path} was written by a newer dexemg (format "
                          f"{data['format_version']}); upgrade the package")
    return data


def _from_payload(data: Any, path: Path, where: str) -> Checkpoint:
    """One checkpoint from its plain-data payload (`where` names it in errors)."""
    try:
        if not isinstance(data, dict):
            raise TypeError("a member is not a table")
        config = ModelConfig.from_dict(data["config"])
        rest = data["rest_pose_rad"].numpy()
        module = None
        if data["kind"] == "emg2pose":
            module = build_module(config, rest, data["state_dict"])
        baseline = {k: (v.numpy() if isinstance(v, torch.Tensor) else v)
                    for k, v in (data.get("baseline") or {}).items()}
        ckpt = Checkpoint(
            kind=data["kind"], config=config, joint_names=tuple(data["joint_names"]),
            emg_mean=data["emg_mean"].numpy(), emg_std=data["emg_std"].numpy(),
            rest_pose_rad=rest, module=module, baseline=baseline,
            info=CheckpointInfo.from_dict(data.get("info"), str(path)),
        )
        check_finite(ckpt, f"{where} cannot be used")
        return ckpt
    except DexemgError:
        raise
    except (KeyError, RuntimeError, TypeError, ValueError, AttributeError) as exc:
        raise DexemgError(f"{where} is a damaged checkpoint ({exc.__class__.__name__}: "
                          f"{str(exc).splitlines()[0][:120]})") from None
