"""K trained draws of one EMG2Pose architecture streaming as one batched network.

Why: an ensemble (`model.ensemble`) of K draws costs K model updates per tick when each member
streams on its own, and at this network's size an update is mostly per-operation overhead,
not arithmetic. Stacked, the K members become the batch dimension of one network whose
convolutions are unfolded frames times one weight matrix per member and whose matmuls are
batched (one matrix a member), so a tick runs the operations of one network, each K times
wider. The result is the same as K separate streams (tested to float32 rounding).

Only the streaming path is stacked: each Stacked* layer is the network's own class with its
weight-bearing step replaced, so `EMG2Pose.init_stream` / `stream` run unchanged on them
(batch = K, one stream per member); window mode keeps one predictor per member.
Members must share the whole model configuration; each keeps its own weights, rest pose and
(in `StackedStreamingPredictor`) its own input normalisation.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from dexemg_cli.errors import DexemgError
from dexemg_cli.model.checkpoint import Checkpoint
from dexemg_cli.model.inference import check_input, no_effort
from dexemg_cli.model.network import (
    CausalConv1d,
    ConvBlock,
    Decoder,
    EffortHead,
    EMG2Pose,
    Encoder,
    TdsBlock,
    TdsStage,
)
from dexemg_cli.model.recurrence import run_recurrence


def _stack(tensors: Sequence[Tensor]) -> Tensor:
    return torch.stack([t.detach() for t in tensors], dim=0)


def _bias(conv: nn.Conv1d | nn.Conv2d) -> Tensor:
    """A convolution's bias (zeros for one built without)."""
    return conv.bias if conv.bias is not None else conv.weight.new_zeros(conv.out_channels)


def _linear(layers: Sequence[nn.Linear]) -> tuple[Tensor, Tensor]:
    """(K, in, out) weights and (K, 1, out) biases of K members' Linear layers."""
    return (_stack([m.weight.t() for m in layers]),
            _stack([m.bias for m in layers]).unsqueeze(1))


def _batched_linear(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """Member k's Linear on x[k]: x `(K, n, in)` → `(K, n, out)`."""
    return torch.baddbmm(bias, x, weight)


class StackedConv1d(CausalConv1d):
    """K members' CausalConv1d over `(K, C, T)` (batch = member), as unfolded frames times one
    weight matrix per member: at these sizes that is several times faster on a CPU than a
    grouped convolution, and than one convolution per member. Streams as CausalConv1d does."""

    def __init__(self, convs: Sequence[CausalConv1d]) -> None:
        nn.Module.__init__(self)
        first = convs[0]
        self.kernel, self.stride, self.pad = first.kernel, first.stride, first.pad
        self._channels = (first.in_channels, first.out_channels)
        # member k's (out, in, kernel) weight as an (in·kernel, out) matrix
        self.weight = _stack([c.conv.weight.reshape(first.out_channels, -1).t() for c in convs])
        self.bias = _stack([_bias(c.conv) for c in convs]).unsqueeze(1)

    @property
    def in_channels(self) -> int:
        return self._channels[0]

    @property
    def out_channels(self) -> int:
        return self._channels[1]

    def _convolve(self, x: Tensor) -> Tensor:
        k, c, _ = x.shape
        frames = x.unfold(2, self.kernel, self.stride)  # (K, C, n, kernel)
        n = frames.shape[2]
        y = torch.baddbmm(self.bias, frames.permute(0, 2, 1, 3).reshape(k, n, c * self.kernel),
                          self.weight)
        return y.transpose(1, 2)


class StackedConvBlock(ConvBlock):
    def __init__(self, blocks: Sequence[ConvBlock]) -> None:
        nn.Module.__init__(self)
        self.conv = StackedConv1d([b.conv for b in blocks])


class StackedTdsBlock(TdsBlock):
    """K members' TdsBlock: the (1, kernel) conv as StackedConv1d's matmuls, the LayerNorms and
    the feed-forward with each member's own affine weights and matrices."""

    def __init__(self, blocks: Sequence[TdsBlock]) -> None:
        nn.Module.__init__(self)
        first = blocks[0]
        self.channels, self.width, self.kernel = first.channels, first.width, first.kernel
        self.features = first.channels * first.width
        # member k's (out, in, 1, kernel) weight as an (in·kernel, out) matrix
        self.conv_weight = _stack([b.conv.weight.reshape(self.channels, -1).t() for b in blocks])
        self.conv_bias = _stack([_bias(b.conv) for b in blocks]).unsqueeze(1)
        self.norms = [(_stack([n.weight for n in norms]).unsqueeze(1),
                       _stack([n.bias for n in norms]).unsqueeze(1), norms[0].eps)
                      for norms in ([b.norm1 for b in blocks], [b.norm2 for b in blocks])]
        ff: list[Any] = [b.ff for b in blocks]  # Sequential(Linear, ReLU, Linear)
        self.ff1 = _linear([f[0] for f in ff])
        self.ff2 = _linear([f[2] for f in ff])

    def _conv(self, padded: Tensor) -> Tensor:
        k, f, t = padded.shape
        ch, width = self.channels, self.width
        frames = padded.reshape(k, ch, width, t).unfold(3, self.kernel, 1)  # (K, ch, w, n, kernel)
        n = frames.shape[3]
        y = torch.baddbmm(self.conv_bias, frames.permute(0, 2, 3, 1, 4).reshape(
            k, width * n, ch * self.kernel), self.conv_weight)  # (K, w·n, ch)
        return F.relu(y.reshape(k, width, n, ch).permute(0, 3, 1, 2).reshape(k, f, n))

    def _norm(self, z: Tensor, which: int) -> Tensor:
        weight, bias, eps = self.norms[which]
        return F.layer_norm(z, (self.features,), eps=eps) * weight + bias

    def _pointwise(self, x: Tensor, conv_out: Tensor) -> Tensor:
        z = self._norm((x + conv_out).transpose(1, 2), 0)
        ff = _batched_linear(F.relu(_batched_linear(z, *self.ff1)), *self.ff2)
        return self._norm(z + ff, 1).transpose(1, 2)


class StackedTdsStage(TdsStage):
    def __init__(self, stages: Sequence[TdsStage]) -> None:
        nn.Module.__init__(self)
        self.down = StackedConvBlock([s.down for s in stages])
        self.blocks = cast("Sequence[TdsBlock]", nn.ModuleList(
            StackedTdsBlock(blocks) for blocks in zip(*(s.blocks for s in stages), strict=True)))


class StackedEncoder(Encoder):
    """K members' encoders, streaming `(K, C, n)` → `(K, F, n / S)`."""

    def __init__(self, networks: Sequence[EMG2Pose]) -> None:
        nn.Module.__init__(self)
        layers: list[ConvBlock | TdsStage] = [
            StackedConvBlock(group) if isinstance(group[0], ConvBlock) else StackedTdsStage(group)
            for group in zip(*(n.encoder.layers for n in networks), strict=True)]
        self.layers = cast("Sequence[ConvBlock | TdsStage]", nn.ModuleList(layers))


class StackedDecoder(Decoder):
    """K members' decoders. `EMG2Pose.stream` hands the decoder `slots × K` rows, slot-major
    (each slot's K members together); the recurrence runs them as `(K, slots, …)` so each step
    is one batched matmul per layer."""

    def __init__(self, decoders: Sequence[Decoder]) -> None:
        nn.Module.__init__(self)
        first = decoders[0]
        self.joints, self.hidden, self.layers = first.joints, first.hidden, first.layers
        self.in_frame, self.velocity_scale = first.in_frame, first.velocity_scale
        self.members = len(decoders)
        lstms: list[Any] = [d.lstm for d in decoders]
        self.w_in = _stack([lstm.weight_ih_l0[:, : self.in_frame].t() for lstm in lstms])
        self.b_in = _stack([lstm.bias_ih_l0 + lstm.bias_hh_l0 for lstm in lstms]).unsqueeze(1)
        self.w_rec = [_stack([torch.cat([lstm.weight_ih_l0[:, self.in_frame:],
                                         lstm.weight_hh_l0], dim=1).t() for lstm in lstms])]
        self.biases: list[Tensor | None] = [None]
        for layer in range(1, self.layers):
            self.w_rec.append(_stack([torch.cat([getattr(lstm, f"weight_ih_l{layer}"),
                                                 getattr(lstm, f"weight_hh_l{layer}")],
                                                dim=1).t() for lstm in lstms]))
            self.biases.append(_stack([getattr(lstm, f"bias_ih_l{layer}")
                                       + getattr(lstm, f"bias_hh_l{layer}")
                                       for lstm in lstms]).unsqueeze(1))
        heads: list[Any] = [d.head for d in decoders]
        if len(heads[0]) == 3:
            self.head_weights = [*_linear([h[0] for h in heads]), *_linear([h[2] for h in heads])]
        else:
            self.head_weights = list(_linear([h[1] for h in heads]))

    def _by_member(self, x: Tensor, dim: int) -> Tensor:
        """Rows `slots × K` (slot-major) of dimension `dim` → `(…, K, slots, …)`."""
        shape = x.shape
        k = self.members
        x = x.reshape(*shape[:dim], shape[dim] // k, k, *shape[dim + 1:])
        return x.transpose(dim, dim + 1)

    def _by_slot(self, x: Tensor, dim: int) -> Tensor:
        """The inverse of `_by_member`."""
        x = x.transpose(dim, dim + 1)
        return x.reshape(*x.shape[:dim], -1, *x.shape[dim + 2:])

    def forward(self, frames: Tensor, state: tuple[Tensor, Tensor, Tensor]
                ) -> tuple[Tensor, tuple[Tensor, Tensor, Tensor]]:
        h0, c0, theta = state
        seg = self._by_member(frames, 0)  # (K, slots, T*, F + r)
        pre = torch.matmul(seg, self.w_in.unsqueeze(1)) + self.b_in.unsqueeze(1)
        poses, h, c, theta = run_recurrence(pre, self._by_member(theta, 0),
                                            self._by_member(h0, 1), self._by_member(c0, 1),
                                            self.w_rec, self.biases, self.head_weights,
                                            self.velocity_scale)
        return self._by_slot(poses, 0), (self._by_slot(h, 1), self._by_slot(c, 1),
                                         self._by_slot(theta, 0))


class StackedEffortHead(EffortHead):
    """K members' effort heads on `(K, T*, …)` inputs (batch = member)."""

    def __init__(self, heads: Sequence[EffortHead]) -> None:
        nn.Module.__init__(self)
        nets: list[Any] = [h.net for h in heads]
        self.layers = [_linear([n[i] for n in nets]) for i in range(0, len(nets[0]), 2)]

    def forward(self, frames: Tensor, envelope: Tensor) -> Tensor:
        x = torch.cat([frames.float(), envelope.float()], dim=-1)
        for i, (weight, bias) in enumerate(self.layers):
            x = _batched_linear(x if i == 0 else F.leaky_relu(x), weight, bias)
        return torch.sigmoid(x)[..., 0]


def stack_networks(networks: Sequence[EMG2Pose]) -> EMG2Pose:
    """One EMG2Pose that streams all `networks` at once, batch = member (see the module
    docstring); DexemgError when their configurations differ."""
    first = networks[0]
    for net in networks[1:]:
        if net.config != first.config:
            raise DexemgError("stacked ensemble members must share the model configuration")
    with torch.random.fork_rng(devices=[]):  # the shell's own init must not move the seed
        stacked = EMG2Pose(first.config)
    stacked.encoder = StackedEncoder(networks)
    stacked.decoder = StackedDecoder([n.decoder for n in networks])
    if first.effort_head is not None:
        stacked.effort_head = StackedEffortHead(
            [n.effort_head for n in networks if n.effort_head is not None])
    stacked.rest_pose_rad = _stack([n.rest_pose_rad for n in networks])
    return stacked.eval()


def can_stack(ckpts: Sequence[Checkpoint]) -> bool:
    """Whether `ckpts` can stream stacked: all EMG2Pose networks of one configuration."""
    if len(ckpts) < 2 or any(c.kind != "emg2pose" or c.module is None for c in ckpts):
        return False
    return all(c.module.config == ckpts[0].module.config for c in ckpts[1:])  # type: ignore


class StackedStreamingPredictor:
    """Teleop's `Predictor` for an ensemble that can stack (`can_stack`): the mean pose and
    effort of K members, what `EnsemblePredictor` over their `StreamingPredictor`s returns
    (to float32 rounding), at about one network's operation count per push."""

    def __init__(self, ckpts: Sequence[Checkpoint]) -> None:
        if not can_stack(ckpts):
            raise DexemgError("a stacked ensemble needs two or more EMG2Pose checkpoints of "
                              "one model configuration")
        self.ckpts = tuple(ckpts)
        first = self.ckpts[0]
        self.pose_rate_hz = first.config.pose_rate_hz
        self._net = stack_networks([c.module for c in self.ckpts])  # type: ignore[misc]
        self._mean = np.stack([np.asarray(c.emg_mean, np.float64) for c in self.ckpts])[:, None]
        self._std = np.stack([np.asarray(c.emg_std, np.float64) for c in self.ckpts])[:, None]
        self.effort: np.ndarray | None = None
        self.reset()

    def reset(self, theta0_rad: np.ndarray | None = None) -> None:
        k = len(self.ckpts)
        theta0 = None if theta0_rad is None else torch.as_tensor(
            np.asarray(theta0_rad, dtype=np.float32)).reshape(1, -1).repeat(k, 1)
        with torch.inference_mode():
            self._state = self._net.init_stream(k, theta0)
        self.effort = no_effort(self.ckpts[0])

    def push(self, emg_uV: np.ndarray) -> np.ndarray:
        emg = check_input(self.ckpts[0], emg_uV, None)
        x = ((np.asarray(emg, np.float64)[None] - self._mean) / self._std).astype(np.float32)
        with torch.inference_mode():
            poses, self._state = self._net.stream(
                torch.from_numpy(np.ascontiguousarray(x.transpose(0, 2, 1))), self._state)
        effort = self._state.effort
        self.effort = None if effort is None else \
            effort.numpy().astype(np.float64).mean(axis=0)
        return poses.numpy().astype(np.float64).mean(axis=0)
