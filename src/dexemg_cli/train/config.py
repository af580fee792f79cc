"""Training configuration: frozen dataclasses loaded from TOML, every field defaulted.

A `train.toml` has up to five tables; any omitted key keeps its default:

    [model]     preset = "emg2pose" or any ModelConfig field (see dexemg_cli.model.config)
    [data]      label masking, splits, caching
    [augment]   armband rotation, amplitude, noise, time shift
    [optim]     epochs, batch size, learning rate, clipping, early stopping, seed
    [ridge]     the ridge baseline's features and regularisation
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any

from dexemg_cli.errors import DexemgError
from dexemg_cli.model.config import ModelConfig
from dexemg_cli.session.labels import MAX_LABEL_GAP_S
from dexemg_cli.toml_config import check_keys, read_toml


@dataclass(frozen=True)
class DataConfig:
    """How sessions become labelled windows.

    max_label_gap_s: a pose frame whose bracketing label samples are further apart is masked.
    mask_held / mask_in_collision: mask frames whose bracketing label was held (retarget kept
    the last solution) or flagged in collision. val_fraction: share of the training pool held
    out for validation when no manifest names a val split. val_mode: "session" holds out whole
    sessions, "time" the last val_fraction of every training session (always so with a single
    session), "auto" whole sessions only when there are at least 1 / val_fraction of them,
    else time slices. cache: keep decoded arrays under OUT/cache as .npy files.
    """

    max_label_gap_s: float = MAX_LABEL_GAP_S
    mask_held: bool = True
    mask_in_collision: bool = True
    val_fraction: float = 0.2
    val_mode: str = "auto"
    cache: bool = True


@dataclass(frozen=True)
class AugmentConfig:
    """Training-time augmentations (all off when zero).

    rotation_channels: armband rotation, uniform in ±this many electrodes, fractional values
    interpolate between neighbouring electrodes. amplitude_log_std: per-channel gain
    exp(N(0, σ)). noise_std: additive Gaussian noise in normalised units. time_shift_samples:
    EMG shifted against labels by up to ± this many samples.
    """

    rotation_channels: float = 1.0
    amplitude_log_std: float = 0.1
    noise_std: float = 0.05
    time_shift_samples: int = 5


@dataclass(frozen=True)
class OptimConfig:
    """epochs, batch_size (windows), lr (Adam), weight_decay, grad_clip (global norm),
    patience (epochs without a validation improvement before stopping; 0 = never),
    lr_patience (halve the learning rate, down to lr/100, after this many epochs without
    improvement; 0 = never),
    windows_per_epoch (0 = each labelled frame covered about once), truth_start_prob (share of
    windows whose decoder starts from the true pose, plus N(0, start_noise_rad) noise, instead
    of rest), fingertip_weight (adds weight × mean fingertip distance in metres through a torch
    forward kinematics of the wave22 hand; 0 = angle L1 only; emg2pose's 0.01/mm is 10),
    seed, threads (torch CPU threads per process; 0 = one per core, at most 2), amp (mixed
    precision for the encoder: float16 with gradient scaling on CUDA, bfloat16 on CPU; the
    decoder recurrence stays float32)."""

    epochs: int = 30
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 0.0
    grad_clip: float = 1.0
    patience: int = 20
    lr_patience: int = 5
    windows_per_epoch: int = 0
    truth_start_prob: float = 0.3
    start_noise_rad: float = 0.05
    fingertip_weight: float = 0.0
    seed: int = 0
    threads: int = 0
    amp: bool = False


@dataclass(frozen=True)
class RidgeConfig:
    """Ridge baseline: RMS + waveform length over window_s, stacked at `lags` lags lag_s apart,
    L2 penalty alpha on standardised features."""

    window_s: float = 0.2
    lags: int = 4
    lag_s: float = 0.1
    alpha: float = 1.0


@dataclass(frozen=True)
class TrainConfig:
    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    ridge: RidgeConfig = field(default_factory=RidgeConfig)

    def __post_init__(self) -> None:
        o, d, a = self.optim, self.data, self.augment
        checks = [
            (o.epochs >= 1, "optim.epochs must be ≥ 1"),
            (o.batch_size >= 1, "optim.batch_size must be ≥ 1"),
            (o.lr > 0, "optim.lr must be positive"),
            (o.grad_clip >= 0, "optim.grad_clip must be ≥ 0"),
            (o.fingertip_weight >= 0, "optim.fingertip_weight must be ≥ 0"),
            (0 <= o.truth_start_prob <= 1, "optim.truth_start_prob must be in [0, 1]"),
            (0 <= d.val_fraction < 1, "data.val_fraction must be in [0, 1)"),
            (d.max_label_gap_s > 0, "data.max_label_gap_s must be positive"),
            (d.val_mode in ("auto", "session", "time"),
             "data.val_mode must be 'auto', 'session' or 'time'"),
            (a.rotation_channels >= 0 and a.amplitude_log_std >= 0 and a.noise_std >= 0
             and a.time_shift_samples >= 0, "augment values must be ≥ 0"),
            (self.ridge.alpha >= 0 and self.ridge.lags >= 1 and self.ridge.window_s > 0,
             "ridge: need alpha ≥ 0, lags ≥ 1, window_s > 0"),
        ]
        for ok, msg in checks:
            if not ok:
                raise DexemgError(f"invalid training config: {msg}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def with_overrides(self, **optim: Any) -> TrainConfig:
        """A copy with some optim fields replaced (for --epochs, --seed)."""
        given = {k: v for k, v in optim.items() if v is not None}
        return dataclasses.replace(self, optim=dataclasses.replace(self.optim, **given))


_SECTIONS = {"data": DataConfig, "augment": AugmentConfig, "optim": OptimConfig,
             "ridge": RidgeConfig}


def config_from_dict(raw: dict[str, Any]) -> TrainConfig:
    """Validate a parsed TOML document; unknown tables or keys are errors, not ignored."""
    unknown = set(raw) - set(_SECTIONS) - {"model"}
    if unknown:
        raise DexemgError(f"unknown training config tables: {', '.join(sorted(unknown))}")
    parts: dict[str, Any] = {"model": ModelConfig.from_dict(raw.get("model", {}))}
    for name, cls in _SECTIONS.items():
        table = raw.get(name, {})
        if not isinstance(table, dict):
            raise DexemgError(f"training config [{name}] must be a table")
        check_keys(table, (f.name for f in dataclasses.fields(cls)), f"training config [{name}]")
        try:
            parts[name] = cls(**table)
        except TypeError as exc:
            raise DexemgError(f"invalid [{name}] table: {exc}") from None
    return TrainConfig(**parts)


def load_train_config(path: str | os.PathLike[str] | None) -> TrainConfig:
    """Read `train.toml` (None = all defaults)."""
    if path is None:
        return TrainConfig()
    return config_from_dict(read_toml(path, "training config"))


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    return repr(v)


def dump_train_config(config: TrainConfig) -> str:
    """The resolved configuration as TOML, so a run folder records exactly what it used."""
    lines = []
    for name, table in config.to_dict().items():
        lines.append(f"[{name}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
        lines.append("")
    return "\n".join(lines)
