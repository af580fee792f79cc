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
from typing import Annotated, Any, Literal

from annotated_types import Interval

from dexemg_cli.errors import DexemgError
from dexemg_cli.model.config import ModelConfig
from dexemg_cli.session.labels import MAX_LABEL_GAP_S
from dexemg_cli.toml_config import load, read_toml

Epochs = Annotated[int, Interval(ge=0, le=100_000)]  # a count of epochs; 0 = never
Weight = Annotated[float, Interval(ge=0.0, le=1e6)]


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

    max_label_gap_s: Annotated[float, Interval(gt=0.0, le=60.0)] = MAX_LABEL_GAP_S
    mask_held: bool = True
    mask_in_collision: bool = True
    val_fraction: Annotated[float, Interval(ge=0.0, lt=1.0)] = 0.2
    val_mode: Literal["auto", "session", "time"] = "auto"
    cache: bool = True


@dataclass(frozen=True)
class AugmentConfig:
    """Training-time augmentations (all off when zero).

    rotation_channels: armband rotation, uniform in ±this many electrodes, fractional values
    interpolate between neighbouring electrodes. amplitude_log_std: per-channel gain
    exp(N(0, σ)). noise_std: additive Gaussian noise in normalised units. time_shift_samples:
    EMG shifted against labels by up to ± this many samples.
    """

    rotation_channels: Annotated[float, Interval(ge=0.0, le=256.0)] = 1.0
    amplitude_log_std: Annotated[float, Interval(ge=0.0, le=5.0)] = 0.1
    noise_std: Annotated[float, Interval(ge=0.0, le=100.0)] = 0.05
    time_shift_samples: Annotated[int, Interval(ge=0, le=100_000)] = 5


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
    effort_weight (adds weight × mean |effort error| over the frames with a grip-effort label;
    with > 0 and any training session labelled, the network gets an effort head; 0 = none),
    seed, threads (torch CPU threads per process; 0 = 1, the fastest on a shared machine),
    amp (mixed precision for the encoder: float16 with gradient scaling on CUDA, bfloat16 on
    CPU; the decoder recurrence stays float32),
    ema_epochs (validate, early-stop and save an exponential moving average of the weights
    with this time constant in epochs instead of the raw weights; 0 = off; see
    dexemg_cli.train.averaging)."""

    epochs: Annotated[int, Interval(ge=1, le=100_000)] = 30
    batch_size: Annotated[int, Interval(ge=1, le=65_536)] = 32
    lr: Annotated[float, Interval(gt=0.0, le=10.0)] = 1e-3
    weight_decay: Annotated[float, Interval(ge=0.0, le=10.0)] = 0.0
    grad_clip: Weight = 1.0  # 0 = no clipping
    patience: Epochs = 20
    lr_patience: Epochs = 5
    windows_per_epoch: Annotated[int, Interval(ge=0, le=100_000_000)] = 0
    truth_start_prob: Annotated[float, Interval(ge=0.0, le=1.0)] = 0.3
    start_noise_rad: Annotated[float, Interval(ge=0.0, le=10.0)] = 0.05
    fingertip_weight: Weight = 0.0
    effort_weight: Weight = 1.0
    seed: Annotated[int, Interval(ge=0, le=2**32 - 1)] = 0
    threads: Annotated[int, Interval(ge=0, le=256)] = 0
    amp: bool = False
    ema_epochs: Annotated[float, Interval(ge=0.0, le=10_000.0)] = 0.0


@dataclass(frozen=True)
class RidgeConfig:
    """Ridge baseline: RMS + waveform length over window_s, stacked at `lags` lags lag_s apart,
    L2 penalty alpha on standardised features: "auto" picks it by cross-validation on the
    training frames (leave one session out, or five time blocks of a single session)."""

    window_s: Annotated[float, Interval(gt=0.0, le=10.0)] = 0.2
    lags: Annotated[int, Interval(ge=1, le=100)] = 4
    lag_s: Annotated[float, Interval(ge=0.0, le=10.0)] = 0.1
    alpha: Annotated[float, Interval(ge=0.0, le=1e12)] | Literal["auto"] = "auto"
    # causal 2nd-order Butterworth high-pass before the features (Hz); 0 → none (older ridges)
    highpass_hz: Annotated[float, Interval(ge=0.0, le=1000.0)] = 20.0


@dataclass(frozen=True)
class TrainConfig:
    """A whole `train.toml`: one field per table (each field's type and range is checked on
    load, see `load_train_config`)."""

    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    ridge: RidgeConfig = field(default_factory=RidgeConfig)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def with_overrides(self, **optim: Any) -> TrainConfig:
        """A copy with some optim fields replaced (for --epochs, --seed), validated."""
        given = {k: v for k, v in optim.items() if v is not None}
        if not given:
            return self
        table = self.to_dict()
        table["optim"].update(given)
        return config_from_dict(table, "command line")


def config_from_dict(raw: dict[str, Any], source: str = "training config") -> TrainConfig:
    """Validate a parsed TOML document; unknown tables or keys are errors, not ignored."""
    raw = dict(raw)
    model = raw.pop("model", {})
    if not isinstance(model, dict):
        raise DexemgError(f"{source}: model = {model!r}: expected a table")
    config = load(TrainConfig, raw, source)
    return dataclasses.replace(config, model=ModelConfig.from_dict(model, source, ("model",)))


def load_train_config(path: str | os.PathLike[str] | None) -> TrainConfig:
    """Read `train.toml` (None = all defaults)."""
    if path is None:
        return TrainConfig()
    return config_from_dict(read_toml(path, "training config"), f"training config {path}")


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
