"""The EMG2Pose network: causal convolutional encoder, LSTM velocity decoder with pose feedback.

Every temporal layer is causal (left padding only), so the network has two exactly equivalent
ways to run: over a whole window (`EMG2Pose.forward`) and incrementally (`EMG2Pose.stream`),
where each layer keeps just the input frames its kernel still needs. Pointwise layers
(LayerNorm, feed-forward) need no state. Shapes: EMG `(B, C, T)` normalised samples, features
`(B, F, T/S)`, poses `(B, J, T*)` radians with T* = T / samples-per-frame, grip effort (when
the configuration has an effort head) `(B, T*)` in [0, 1].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from dexemg_cli.model.config import ModelConfig
from dexemg_cli.model.recurrence import run_recurrence


class CausalConv1d(nn.Module):
    """Strided Conv1d whose output k sees only input frames ≤ (k+1)·stride − 1."""

    def __init__(self, in_ch: int, out_ch: int, kernel: int, stride: int) -> None:
        super().__init__()
        self.conv = nn.Conv1d(in_ch, out_ch, kernel, stride=stride)
        self.kernel, self.stride, self.pad = kernel, stride, kernel - stride

    @property
    def in_channels(self) -> int:
        return self.conv.in_channels

    @property
    def out_channels(self) -> int:
        return self.conv.out_channels

    def forward(self, x: Tensor) -> Tensor:
        return self.conv(F.pad(x, (self.pad, 0)))

    def _convolve(self, x: Tensor) -> Tensor:
        """The unpadded convolution of complete input frames (the stream's step)."""
        return self.conv(x)

    def init_state(self, x_like: Tensor) -> Tensor:
        return x_like.new_zeros(x_like.shape[0], self.in_channels, self.pad)

    def stream(self, x: Tensor, buf: Tensor) -> tuple[Tensor, Tensor]:
        """Consume new frames `x (B, C, n)`; returns the outputs that became complete."""
        buf = torch.cat([buf, x], dim=-1)
        n_out = (buf.shape[-1] - self.kernel) // self.stride + 1 if buf.shape[-1] >= self.kernel \
            else 0
        if n_out <= 0:
            return buf.new_zeros(buf.shape[0], self.out_channels, 0), buf
        used = (n_out - 1) * self.stride + self.kernel
        return self._convolve(buf[..., :used]), buf[..., n_out * self.stride:]


class ConvBlock(nn.Module):
    """Featuriser block: causal strided Conv1d and LeakyReLU.

    No normalisation here on purpose: a per-time-step norm over channels would divide out the
    signal amplitude, which is where sEMG carries muscle activation.
    """

    def __init__(self, in_ch: int, out_ch: int, kernel: int, stride: int) -> None:
        super().__init__()
        self.conv = CausalConv1d(in_ch, out_ch, kernel, stride)

    def forward(self, x: Tensor) -> Tensor:
        return F.leaky_relu(self.conv(x))

    def init_state(self, x_like: Tensor) -> list[Tensor]:
        return [self.conv.init_state(x_like)]

    def stream(self, x: Tensor, state: list[Tensor]) -> tuple[Tensor, list[Tensor]]:
        y, buf = self.conv.stream(x, state[0])
        return F.leaky_relu(y), [buf]


class TdsBlock(nn.Module):
    """Time-depth-separable block: 2-D conv over (channels, time) shared across width, LN, FF, LN.

    Input `(B, channels·width, T)`; the conv kernel is `(1, kernel)` with causal padding, so
    features mix across channels and time but each width slot shares the same filter.
    """

    def __init__(self, features: int, channels: int, kernel: int) -> None:
        super().__init__()
        self.channels, self.width, self.kernel = channels, features // channels, kernel
        self.conv = nn.Conv2d(channels, channels, (1, kernel))
        self.norm1 = nn.LayerNorm(features)
        self.ff = nn.Sequential(nn.Linear(features, features), nn.ReLU(),
                                nn.Linear(features, features))
        self.norm2 = nn.LayerNorm(features)

    def _conv(self, padded: Tensor) -> Tensor:
        b, f, t = padded.shape
        y = self.conv(padded.reshape(b, self.channels, self.width, t))
        return F.relu(y).reshape(b, f, -1)

    def _pointwise(self, x: Tensor, conv_out: Tensor) -> Tensor:
        z = self.norm1((x + conv_out).transpose(1, 2))
        z = self.norm2(z + self.ff(z))
        return z.transpose(1, 2)

    def forward(self, x: Tensor) -> Tensor:
        return self._pointwise(x, self._conv(F.pad(x, (self.kernel - 1, 0))))

    def init_state(self, x_like: Tensor) -> list[Tensor]:
        return [x_like.new_zeros(x_like.shape[0], self.channels * self.width, self.kernel - 1)]

    def stream(self, x: Tensor, state: list[Tensor]) -> tuple[Tensor, list[Tensor]]:
        if x.shape[-1] == 0:
            return x, state
        buf = torch.cat([state[0], x], dim=-1)
        return self._pointwise(x, self._conv(buf)), [buf[..., buf.shape[-1] - (self.kernel - 1):]]


class TdsStage(nn.Module):
    """A strided causal Conv1d to `features`, then TDS blocks."""

    def __init__(self, in_features: int, spec) -> None:
        super().__init__()
        self.down = ConvBlock(in_features, spec.features, spec.conv_kernel, spec.conv_stride)
        # A ModuleList (so the blocks are registered), typed as what it holds.
        self.blocks = cast("Sequence[TdsBlock]", nn.ModuleList(
            TdsBlock(spec.features, spec.channels, spec.block_kernel) for _ in range(spec.blocks)
        ))

    def forward(self, x: Tensor) -> Tensor:
        x = self.down(x)
        for block in self.blocks:
            x = block(x)
        return x

    def init_state(self, x_like: Tensor) -> list[Tensor]:
        state = self.down.init_state(x_like)
        probe = x_like.new_zeros(x_like.shape[0], self.down.conv.out_channels, 0)
        for block in self.blocks:
            state += block.init_state(probe)
        return state

    def stream(self, x: Tensor, state: list[Tensor]) -> tuple[Tensor, list[Tensor]]:
        x, s0 = self.down.stream(x, state[:1])
        new = list(s0)
        for i, block in enumerate(self.blocks):
            x, s = block.stream(x, state[1 + i: 2 + i])
            new += s
        return x, new


class Encoder(nn.Module):
    """Conv1d blocks then TDS stages: `(B, C, T)` → `(B, F, T / S)`."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        layers: list[ConvBlock | TdsStage] = []
        width = config.channels
        for c in config.convs:
            layers.append(ConvBlock(width, c.out_channels, c.kernel, c.stride))
            width = c.out_channels
        for t in config.tds:
            layers.append(TdsStage(width, t))
            width = t.features
        self.layers = cast("Sequence[ConvBlock | TdsStage]", nn.ModuleList(layers))

    def forward(self, x: Tensor) -> Tensor:
        for layer in self.layers:
            x = layer(x)
        return x

    def init_state(self, batch: int, channels: int, like: Tensor) -> list[list[Tensor]]:
        states, probe = [], like.new_zeros(batch, channels, 0)
        for layer in self.layers:
            states.append(layer.init_state(probe))
            out_ch = (layer.conv.out_channels if isinstance(layer, ConvBlock)
                      else layer.down.conv.out_channels)
            probe = like.new_zeros(batch, out_ch, 0)
        return states

    def stream(self, x: Tensor, states: list[list[Tensor]]) -> tuple[Tensor, list[list[Tensor]]]:
        new = []
        for layer, state in zip(self.layers, states, strict=True):
            x, s = layer.stream(x, state)
            new.append(s)
        return x, new


class Decoder(nn.Module):
    """LSTM fed [feature, feature-age one-hot, previous pose] → MLP → velocity; θₜ = θₜ₋₁ + θ̇ₜ.

    The step loop is written for speed: the feature part of the first layer's input projection
    is one matmul over all frames, each layer's step is one fused matmul on [input, h], and
    training back-propagates through the steps by hand (dexemg_cli.model.recurrence).
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.joints, self.hidden, self.layers = config.joints, config.lstm_hidden, \
            config.lstm_layers
        self.in_frame = config.feature_dim + config.frames_per_feature
        self.lstm = nn.LSTM(self.in_frame + config.joints, config.lstm_hidden,
                            num_layers=config.lstm_layers, batch_first=True)
        if config.mlp_hidden > 0:
            self.head = nn.Sequential(nn.Linear(config.lstm_hidden, config.mlp_hidden),
                                      nn.LeakyReLU(), nn.Linear(config.mlp_hidden, config.joints))
        else:
            self.head = nn.Sequential(nn.LeakyReLU(), nn.Linear(config.lstm_hidden, config.joints))
        self.velocity_scale = config.velocity_scale

    def init_state(self, theta0: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        b = theta0.shape[0]
        z = theta0.new_zeros(self.layers, b, self.hidden)
        return z, z.clone(), theta0

    def forward(self, frames: Tensor, state: tuple[Tensor, Tensor, Tensor]
                ) -> tuple[Tensor, tuple[Tensor, Tensor, Tensor]]:
        """frames `(B, T*, F + r)`, state (h, c `(L, B, H)`, θ `(B, J)`) → poses `(B, T*, J)`."""
        h0, c0, theta = state
        # torch types parameters registered by name (LSTM weights, Sequential items) as
        # `Tensor | Module`; these are Parameters and nn.Linear layers.
        lstm: Any = self.lstm
        w0: Tensor = lstm.weight_ih_l0
        pre = torch.matmul(frames, w0[:, : self.in_frame].t()) + (lstm.bias_ih_l0 + lstm.bias_hh_l0)
        w_rec = [torch.cat([w0[:, self.in_frame:], lstm.weight_hh_l0], dim=1).t()]
        biases: list[Tensor | None] = [None]
        for layer in range(1, self.layers):
            w_rec.append(torch.cat([getattr(lstm, f"weight_ih_l{layer}"),
                                    getattr(lstm, f"weight_hh_l{layer}")], dim=1).t())
            biases.append(getattr(lstm, f"bias_ih_l{layer}") + getattr(lstm, f"bias_hh_l{layer}"))
        mlp: Any = self.head
        if len(mlp) == 3:
            head = [mlp[0].weight.t(), mlp[0].bias, mlp[2].weight.t(),
                    mlp[2].bias]
        else:
            head = [mlp[1].weight.t(), mlp[1].bias]
        poses, h, c, theta = run_recurrence(pre, theta, h0, c0, w_rec, biases, head,
                                            self.velocity_scale)
        return poses, (h, c, theta)


class CausalEnvelope(nn.Module):
    """Per channel, the log mean square of the last `window` samples, one value per `stride`
    samples: `(B, C, T)` → `(B, C, T / stride)`, output k ending at sample (k+1)·stride − 1.

    Grip force lives in the EMG amplitude, which the encoder's LayerNorms divide out; this
    keeps it, for the effort head. No weights; streams with a buffer like CausalConv1d.
    """

    def __init__(self, window: int, stride: int) -> None:
        super().__init__()
        self.window, self.stride, self.pad = window, stride, window - stride

    def _envelope(self, padded: Tensor) -> Tensor:
        power = F.avg_pool1d(padded.float() ** 2, self.window, self.stride)
        return torch.log(power + 1e-3)

    def forward(self, x: Tensor) -> Tensor:
        return self._envelope(F.pad(x, (self.pad, 0)))

    def silence(self, x_like: Tensor, channels: int, frames: int) -> Tensor:
        """`(B, C, frames)`: the envelope of zero history (computed as the envelope is)."""
        one = self._envelope(x_like.new_zeros(x_like.shape[0], channels, self.window))
        return one.expand(-1, -1, frames).contiguous()

    def init_state(self, x_like: Tensor, channels: int) -> Tensor:
        return x_like.new_zeros(x_like.shape[0], channels, self.pad)

    def stream(self, x: Tensor, buf: Tensor) -> tuple[Tensor, Tensor]:
        """Consume new samples `x (B, C, n)`; returns the outputs that became complete."""
        buf = torch.cat([buf, x], dim=-1)
        n_out = (buf.shape[-1] - self.window) // self.stride + 1 \
            if buf.shape[-1] >= self.window else 0
        if n_out <= 0:
            return buf.new_zeros(buf.shape[0], buf.shape[1], 0), buf
        used = (n_out - 1) * self.stride + self.window
        return self._envelope(buf[..., :used]), buf[..., n_out * self.stride:]


def stack_lags(env: Tensor, start: int, frames: int, lags: int, lag: int) -> Tensor:
    """`(B, C·lags, frames)`: envelope frames start … start+frames−1 of `env (B, C, K)` and the
    same `lag`, 2·lag, … frames earlier (`start` ≥ (lags − 1)·lag)."""
    return torch.cat([env[..., start - k * lag: start - k * lag + frames] for k in range(lags)],
                     dim=1)


class EffortHead(nn.Module):
    """Grip effort in [0, 1] per pose frame from its decoder input `(B, T*, F + r)` and the
    EMG envelope at that frame and `effort_lag_count − 1` earlier ones `(B, T*, C·lags)` →
    `(B, T*)`.

    Pointwise over frames on causal inputs, so window and stream agree exactly; it reads the
    EMG amplitude rather than the pose recurrence, which the training labels teach to ignore
    amplitude (a grip holds the posture while its force varies).
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        width = config.feature_dim + config.frames_per_feature + \
            config.channels * config.effort_lag_count
        if config.effort_hidden > 0:
            self.net = nn.Sequential(nn.Linear(width, config.effort_hidden), nn.LeakyReLU(),
                                     nn.Linear(config.effort_hidden, 1))
        else:
            self.net = nn.Sequential(nn.Linear(width, 1))

    def forward(self, frames: Tensor, envelope: Tensor) -> Tensor:
        x = torch.cat([frames.float(), envelope.float()], dim=-1)
        return torch.sigmoid(self.net(x))[..., 0]


@dataclass
class StreamState:
    """Everything `EMG2Pose.stream` carries between calls (batch-first tensors)."""

    encoder: list[list[Tensor]]
    decoder: tuple[Tensor, Tensor, Tensor]
    last_feature: Tensor  # (B, F, 1): the newest complete feature frame
    features_seen: int  # complete feature frames since reset (the priming one is index −1)
    samples_seen: int
    frames_emitted: int
    last_pose: Tensor  # (B, J): the newest pose returned
    effort: Tensor | None = None  # (B, m): effort of the frames the last call returned
    envelope: Tensor | None = None  # the effort head's envelope buffer
    envelope_lags: Tensor | None = None  # (B, C, (lags − 1)·lag): the latest envelope frames


class EMG2Pose(nn.Module):
    """EMG `(B, C, T)` → robot joint angles `(B, J, T*)` (see the module docstring)."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = Encoder(config)
        self.decoder = Decoder(config)
        self.effort_head = EffortHead(config) if config.effort_head else None
        self.envelope = (CausalEnvelope(config.effort_window_samples, config.samples_per_frame)
                         if config.effort_head else None)
        self.rest_pose_rad: Tensor  # a buffer: saved in the state dict, moved with .to()
        self.register_buffer("rest_pose_rad", torch.zeros(config.joints))

    # -- frame bookkeeping ------------------------------------------------------------------
    def _frame_inputs(self, feats: Tensor, first_index: int, sample_ends: Tensor) -> Tensor:
        """Hold each feature for its pose frames and append a one-hot of the feature's age.

        feats `(B, F, K)` with feats[..., 0] = global feature `first_index`; sample_ends
        `(m,)` = samples seen (global, since the stream start) at each pose frame.
        """
        cfg = self.config
        s, p, r = cfg.feature_stride, cfg.samples_per_frame, cfg.frames_per_feature
        k = torch.div(sample_ends, s, rounding_mode="floor") - 1 - first_index
        age = torch.remainder(sample_ends, s) // p
        held = feats.index_select(2, k).transpose(1, 2)  # (B, m, F)
        onehot = F.one_hot(age, r).to(feats.dtype).expand(feats.shape[0], -1, -1)
        return torch.cat([held, onehot], dim=2)

    def forward(self, emg: Tensor, theta0: Tensor | None = None, context_samples: int = 0,
                with_effort: bool = False) -> Tensor | tuple[Tensor, Tensor | None]:
        """Window mode: poses `(B, J, T*)` for the last `T − context_samples` samples of `emg`.

        `with_effort`: return (poses, effort `(B, T*)` or None without an effort head).

        `emg (B, C, T)` is normalised EMG whose first sample lies on the feature grid (global
        sample index a multiple of S); the first `context_samples` (a multiple of the samples
        per frame) only warm up the encoder. Missing history is zeros, exactly as in streaming
        from reset. The decoder starts from θ₀ (default: the rest pose) with a zero LSTM state.
        """
        cfg = self.config
        s, p = cfg.feature_stride, cfg.samples_per_frame
        if context_samples % p:
            raise ValueError("context_samples must be a multiple of the samples per frame")
        if context_samples < s:
            emg = F.pad(emg, (s, 0))
            context_samples += s
        n_frames = (emg.shape[-1] - context_samples) // p
        feats = self.encoder(emg)
        ends = context_samples + p * torch.arange(1, n_frames + 1, device=emg.device)
        frames = self._frame_inputs(feats, 0, ends)
        if theta0 is None:
            theta0 = self.rest_pose_rad.expand(emg.shape[0], -1)
        # Under mixed precision only the encoder runs in half precision: the hand-written
        # recurrence integrates T* velocity steps and stays float32.
        with torch.autocast(emg.device.type, enabled=False):
            poses, _ = self.decoder(frames.float(), self.decoder.init_state(theta0.float()))
            effort = None
            if self.effort_head is not None and self.envelope is not None and with_effort:
                span = (cfg.effort_lag_count - 1) * cfg.effort_lag_frames
                env = self.envelope(emg)
                # before the array start the history is zeros, as a stream from reset has seen
                env = torch.cat([self.envelope.silence(emg, cfg.channels, span), env], dim=2)
                first = context_samples // p + span  # the envelope frame of the first pose frame
                env = stack_lags(env, first, n_frames, cfg.effort_lag_count,
                                 cfg.effort_lag_frames)
                effort = self.effort_head(frames, env.transpose(1, 2))
        return (poses.transpose(1, 2), effort) if with_effort else poses.transpose(1, 2)

    # -- streaming --------------------------------------------------------------------------
    def _slots(self) -> int:
        cfg = self.config
        return 1 if cfg.stream_carry else cfg.window_frames // cfg.stream_hop

    def init_stream(self, batch: int = 1, theta0: Tensor | None = None) -> StreamState:
        """Fresh state: zero history (the same as window mode's padding), decoder at θ₀."""
        ref = self.rest_pose_rad
        if theta0 is None:
            theta0 = ref.expand(batch, -1).clone()
        enc = self.encoder.init_state(batch, self.config.channels, ref)
        prime = ref.new_zeros(batch, self.config.channels, self.config.feature_stride)
        feat, enc = self.encoder.stream(prime, enc)
        dec = self.decoder.init_state(theta0.repeat(self._slots(), 1))
        env, lags = None, None
        if self.envelope is not None:  # primed with the same zeros, its outputs dropped
            cfg = self.config
            like = ref.expand(batch, -1)
            _, env = self.envelope.stream(prime, self.envelope.init_state(like, cfg.channels))
            lags = self.envelope.silence(like, cfg.channels,
                                         (cfg.effort_lag_count - 1) * cfg.effort_lag_frames)
        return StreamState(enc, dec, feat[..., -1:], 0, 0, 0, theta0.clone(), None, env, lags)

    def stream(self, emg: Tensor, state: StreamState) -> tuple[Tensor, StreamState]:
        """Consume new normalised samples `(B, C, k)`; returns the new poses `(B, m, J)`
        (and, with an effort head, their effort `(B, m)` in the new state's `effort`)."""
        cfg = self.config
        p = cfg.samples_per_frame
        feats, enc = self.encoder.stream(emg, state.encoder)
        table = torch.cat([state.last_feature, feats], dim=2)
        samples = state.samples_seen + emg.shape[-1]
        first, last = state.frames_emitted, samples // p
        ends = p * torch.arange(first + 1, last + 1, device=emg.device)
        frames = self._frame_inputs(table, state.features_seen - 1, ends)
        h, c, theta = state.decoder
        b, tw, slots = frames.shape[0], cfg.window_frames, self._slots()
        hop = 0 if cfg.stream_carry else cfg.stream_hop
        last_pose = state.last_pose
        parts, j = [], first
        while j < last:
            if hop == 0:
                k, oldest = last, 0
            else:
                if j > 0 and j % hop == 0:  # start the next recurrence
                    slot = (j // hop) % slots
                    rows = slice(slot * b, (slot + 1) * b)
                    h, c, theta = h.clone(), c.clone(), theta.clone()
                    h[:, rows], c[:, rows] = 0.0, 0.0
                    theta[rows] = self.rest_pose_rad if cfg.stream_start == "rest" else last_pose
                k = min(last, (j // hop + 1) * hop)
                oldest = 0 if j < tw else (j // hop + 1) % slots
            seg = frames[:, j - first: k - first].repeat(slots, 1, 1)
            out, (h, c, theta) = self.decoder(seg, (h, c, theta))
            out = out[oldest * b: (oldest + 1) * b]
            parts.append(out)
            last_pose = out[:, -1]
            j = k
        poses = torch.cat(parts, dim=1) if parts else frames.new_zeros(b, 0, cfg.joints)
        effort, env_buf, lag_buf = None, state.envelope, state.envelope_lags
        if self.effort_head is not None and self.envelope is not None and env_buf is not None \
                and lag_buf is not None:
            env, env_buf = self.envelope.stream(emg, env_buf)
            span = lag_buf.shape[-1]
            seq = torch.cat([lag_buf, env], dim=2)
            stacked = stack_lags(seq, span, env.shape[-1], cfg.effort_lag_count,
                                 cfg.effort_lag_frames)
            effort = self.effort_head(frames, stacked.transpose(1, 2))
            lag_buf = seq[..., seq.shape[-1] - span:]
        return poses, StreamState(enc, (h, c, theta), table[..., -1:],
                                  state.features_seen + feats.shape[-1], samples, last, last_pose,
                                  effort, env_buf, lag_buf)

    def parameter_count(self) -> int:
        return sum(p.numel() for p in self.parameters())
