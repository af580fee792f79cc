"""EMG2Pose configuration: every size of the network is data, validated on construction.

The default is the DexEMG model (8 channels at 500 Hz, 22 robot joints, 400-sample windows,
32 features at a quarter of the pose rate). `PRESETS["emg2pose"]` matches the public emg2pose
setting (16 channels at 2 kHz, 20 human joint angles, the vemg2pose layer sizes).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

from annotated_types import Interval, Len

from dexemg_cli.errors import DexemgError
from dexemg_cli.toml_config import Loc, load

Width = Annotated[int, Interval(ge=1, le=8192)]  # channels or features of a layer
Kernel = Annotated[int, Interval(ge=1, le=1024)]  # samples (or feature frames) of a kernel
Stride = Annotated[int, Interval(ge=1, le=64)]


@dataclass(frozen=True)
class ConvSpec:
    """One causal Conv1d block of the featuriser: `out_channels`, `kernel`, `stride` (samples)."""

    out_channels: Width
    kernel: Kernel
    stride: Stride


@dataclass(frozen=True)
class TdsStageSpec:
    """One TDS stage: a strided causal Conv1d to `features = channels × width`, then blocks.

    Each block is a 2-D convolution over (channels, time) shared across the feature width, a
    LayerNorm, a two-layer feed-forward block and a LayerNorm, each with a residual connection.
    """

    features: Width
    channels: Width
    conv_kernel: Kernel
    conv_stride: Stride
    blocks: Annotated[int, Interval(ge=0, le=64)]
    block_kernel: Kernel


def _default_convs() -> tuple[ConvSpec, ...]:
    return (ConvSpec(64, 10, 5), ConvSpec(64, 4, 2))


def _default_tds() -> tuple[TdsStageSpec, ...]:
    return (
        TdsStageSpec(features=64, channels=4, conv_kernel=4, conv_stride=2, blocks=2,
                     block_kernel=5),
        TdsStageSpec(features=32, channels=4, conv_kernel=4, conv_stride=2, blocks=2,
                     block_kernel=3),
    )


def _invalid(msg: str) -> DexemgError:
    return DexemgError(f"invalid model config: {msg}")


@dataclass(frozen=True)
class ModelConfig:
    """Sizes and rates of one EMG2Pose network (defaults: the 8-channel / 22-joint model).

    channels: EMG channels in. joints: angles out. emg_rate_hz / pose_rate_hz: input and output
    rates (their ratio must be an integer: samples per pose frame). window_samples: EMG samples
    per window in window mode (T); T* = window_samples / samples-per-frame pose frames.
    convs / tds: the encoder; the product of strides is the feature stride, which must be a
    multiple of the samples per pose frame (features are held for stride/frame pose frames).
    lstm_hidden / lstm_layers: the decoder; mlp_hidden: the head's hidden width (0 = linear).
    velocity_scale: head output × scale = rad per pose frame (0.01 as in emg2pose).
    stream_hop_frames: streaming runs T*/hop decoder recurrences side by side (one batch),
    starting one every hop frames and reading each frame from the oldest, so no recurrence runs
    longer than the T* frames it was trained on; with stream_start "rest" this is exactly window
    mode with that hop, at constant work per sample. 0: automatic (≈ T*/5, see `stream_hop`).
    stream_carry: instead, one recurrence carried forever (a stream equals one long window).
    stream_start: θ₀ of each new recurrence, "rest" (as windows) or "estimate" (the newest
    output pose, the carried-state variant).
    effort_head: a second output, grip effort in [0, 1] per pose frame: a small MLP with
    `effort_hidden` hidden units (0 = linear) and a sigmoid on each frame's decoder input (the
    encoder feature held for that frame and its age one-hot) and the per-channel log mean
    square of the last `effort_window_samples` EMG samples (the amplitude the encoder's
    LayerNorms divide out) at the frame and up to `effort_lags − 1` times
    `effort_lag_frames` frames earlier (as many as the context holds, `effort_lag_count`), so
    it is causal and pointwise and streams exactly like window mode.
    `dexemg train` switches it on when the training sessions carry a grip-effort label and
    `[optim] effort_weight` > 0; checkpoints written before it have none.
    """

    channels: Annotated[int, Interval(ge=1, le=256)] = 8
    joints: Annotated[int, Interval(ge=1, le=256)] = 22
    emg_rate_hz: Annotated[float, Interval(ge=1.0, le=100_000.0)] = 500.0
    pose_rate_hz: Annotated[float, Interval(ge=1.0, le=10_000.0)] = 50.0
    window_samples: Annotated[int, Interval(ge=1, le=200_000)] = 400
    convs: Annotated[tuple[ConvSpec, ...], Len(1, 16)] = field(default_factory=_default_convs)
    tds: Annotated[tuple[TdsStageSpec, ...], Len(1, 16)] = field(default_factory=_default_tds)
    lstm_hidden: Width = 128
    lstm_layers: Annotated[int, Interval(ge=1, le=16)] = 2
    mlp_hidden: Annotated[int, Interval(ge=0, le=8192)] = 128
    velocity_scale: Annotated[float, Interval(gt=0.0, le=10.0)] = 0.01
    stream_hop_frames: Annotated[int, Interval(ge=0, le=100_000)] = 0
    stream_start: Literal["rest", "estimate"] = "rest"
    stream_carry: bool = False
    effort_head: bool = False
    effort_hidden: Annotated[int, Interval(ge=0, le=8192)] = 32
    effort_window_samples: Annotated[int, Interval(ge=1, le=100_000)] = 100
    effort_lags: Annotated[int, Interval(ge=1, le=16)] = 4
    effort_lag_frames: Annotated[int, Interval(ge=1, le=1000)] = 5

    def __post_init__(self) -> None:
        """Rules between fields (each field's own type and range is checked on load), in this
        order, so the first broken rule is the one reported."""
        self._check_layers()
        self._check_windows()
        self._check_effort_window()
        self._check_stream_hop()

    def _check_layers(self) -> None:
        """The sample rates and the encoder's conv and TDS stages."""
        ratio = self.emg_rate_hz / self.pose_rate_hz
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise _invalid(
                f"emg_rate_hz / pose_rate_hz = {ratio:g} must be a whole number of samples"
            )
        if not self.convs or not self.tds:
            raise _invalid("need at least one conv block and one TDS stage")
        for c in self.convs:
            if c.kernel < c.stride or c.stride < 1 or c.out_channels < 1:
                raise _invalid(f"conv {c}: need out_channels ≥ 1 and kernel ≥ stride ≥ 1")
        for t in self.tds:
            if t.features % t.channels:
                raise _invalid(f"TDS stage {t}: features must be a multiple of channels")
            if t.conv_kernel < t.conv_stride or t.conv_stride < 1 or t.block_kernel < 1:
                raise _invalid(f"TDS stage {t}: need conv_kernel ≥ conv_stride ≥ 1")

    def _check_windows(self) -> None:
        """Feature frames, windows and pose frames fit each other's grids."""
        if self.feature_stride % self.samples_per_frame:
            raise _invalid(
                f"feature stride {self.feature_stride} samples must be a multiple of the "
                f"{self.samples_per_frame} samples per pose frame"
            )
        if self.window_samples % self.feature_stride:
            raise _invalid(
                f"window_samples {self.window_samples} must be a multiple of the feature "
                f"stride {self.feature_stride}"
            )
        if self.window_frames % self.frames_per_feature:
            raise _invalid("window frames must be a multiple of the frames per feature")

    def _check_effort_window(self) -> None:
        """The effort head's envelope window fits between one frame and a window's context."""
        if self.effort_head and (
                self.effort_window_samples < self.samples_per_frame
                or self.effort_window_samples > self.context_samples + self.samples_per_frame):
            raise _invalid(
                f"effort_window_samples {self.effort_window_samples} must be at least the "
                f"{self.samples_per_frame} samples per pose frame and at most the "
                f"{self.context_samples + self.samples_per_frame} samples a window's context "
                "leaves before its first frame"
            )

    def _check_stream_hop(self) -> None:
        """A configured stream hop divides the window and is whole feature frames."""
        if self.stream_hop_frames < 0 or (self.stream_hop_frames and (
                self.window_frames % self.stream_hop_frames
                or self.stream_hop_frames % self.frames_per_feature)):
            raise _invalid(
                f"stream_hop_frames {self.stream_hop_frames} must divide the {self.window_frames} "
                f"window frames and be a multiple of {self.frames_per_feature} (or 0)"
            )

    @property
    def effort_lag_count(self) -> int:
        """Envelope lags the effort head reads: `effort_lags`, or as many as fit in the
        history a window's context leaves (at least the current frame's)."""
        room = self.context_samples + self.samples_per_frame - self.effort_window_samples
        fit = 1 + max(room, 0) // (self.effort_lag_frames * self.samples_per_frame)
        return max(1, min(self.effort_lags, fit))

    @property
    def samples_per_frame(self) -> int:
        """EMG samples per pose frame (p)."""
        return int(round(self.emg_rate_hz / self.pose_rate_hz))

    @property
    def feature_stride(self) -> int:
        """EMG samples per encoder feature frame (S, the product of all strides)."""
        return math.prod(c.stride for c in self.convs) * math.prod(t.conv_stride for t in self.tds)

    @property
    def frames_per_feature(self) -> int:
        """Pose frames per feature frame (features are held this long)."""
        return self.feature_stride // self.samples_per_frame

    @property
    def window_frames(self) -> int:
        """T*: pose frames per window."""
        return self.window_samples // self.samples_per_frame

    @property
    def stream_hop(self) -> int:
        """Frames between recurrence starts in streaming (and window mode's default hop): the
        configured value, else the largest multiple of frames_per_feature dividing T* that is
        at most max(frames_per_feature, T*/5)."""
        if self.stream_hop_frames:
            return self.stream_hop_frames
        r, tw = self.frames_per_feature, self.window_frames
        limit = max(r, tw // 5)
        return max(d for d in range(r, tw + 1, r) if tw % d == 0 and d <= limit)

    @property
    def feature_dim(self) -> int:
        return self.tds[-1].features

    @property
    def receptive_field_samples(self) -> int:
        """EMG samples one feature frame depends on (the encoder's causal receptive field)."""
        rf, jump = 1, 1
        for c in self.convs:
            rf += (c.kernel - 1) * jump
            jump *= c.stride
        for t in self.tds:
            rf += (t.conv_kernel - 1) * jump
            jump *= t.conv_stride
            rf += t.blocks * (t.block_kernel - 1) * jump
        return rf

    @property
    def context_samples(self) -> int:
        """History to feed before a window so its first feature sees no padding (multiple of S)."""
        s = self.feature_stride
        return int(math.ceil((self.receptive_field_samples - 1) / s)) * s

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(data: dict[str, Any], source: str = "model config", where: Loc = ()
                  ) -> ModelConfig:
        """Build from a plain dict (a TOML table or a checkpoint's record), validated.

        `preset` (optional) names the starting point; the other keys replace its values.
        source / where: the file and the table's position in it, for error messages.
        """
        data = dict(data)
        preset = data.pop("preset", "default")
        if not isinstance(preset, str) or preset not in PRESETS:
            names = ", ".join(f'"{p}"' for p in PRESETS)
            raise DexemgError(f"{source}: {'.'.join(map(str, (*where, 'preset')))} = "
                              f"{preset!r}: expected one of {names}")
        return load(ModelConfig, {**PRESETS[preset].to_dict(), **data}, source, where)


EMG2POSE_PRESET = ModelConfig(
    channels=16,
    joints=20,
    emg_rate_hz=2000.0,
    pose_rate_hz=50.0,
    window_samples=4000,
    convs=(ConvSpec(256, 11, 5), ConvSpec(256, 5, 2)),
    tds=(
        TdsStageSpec(features=256, channels=16, conv_kernel=17, conv_stride=4, blocks=2,
                     block_kernel=9),
        TdsStageSpec(features=64, channels=16, conv_kernel=9, conv_stride=2, blocks=2,
                     block_kernel=5),
    ),
    lstm_hidden=512,
    lstm_layers=2,
    mlp_hidden=512,
    velocity_scale=0.01,
)

PRESETS: dict[str, ModelConfig] = {"default": ModelConfig(), "emg2pose": EMG2POSE_PRESET}
