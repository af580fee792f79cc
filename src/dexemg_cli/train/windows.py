"""Training windows: EMG with history, the labels of its T* frames, masks; augmentations.

A window starting at pose frame f0 holds EMG samples [f0·p − context, f0·p + T) (zeros outside
the session), labels and masks of frames [f0, f0 + T*), and the true pose just before f0 (for
decoder starts from the truth). Batches are drawn from the in-memory or memory-mapped arrays,
so an epoch never touches MCAP.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from dexemg_cli.model.config import ModelConfig
from dexemg_cli.train.config import AugmentConfig
from dexemg_cli.train.data import Dataset, FrameRange


@dataclass
class Batch:
    emg: Tensor  # (B, C, context + T) normalised
    labels: Tensor  # (B, T*, J)
    mask: Tensor  # (B, T*) bool
    start_pose: Tensor  # (B, J) true pose before the window (rest where unknown)
    start_known: Tensor  # (B,) bool
    effort: Tensor | None = None  # (B, T*) grip-effort labels
    effort_mask: Tensor | None = None  # (B, T*) bool: frames with an effort label


class WindowSampler:
    """Draws windows from a dataset's frame ranges (train: random; val: fixed tiling)."""

    def __init__(self, dataset: Dataset, ranges: Sequence[FrameRange], model: ModelConfig,
                 emg_mean: np.ndarray, emg_std: np.ndarray, rest_pose_rad: np.ndarray) -> None:
        self.ds, self.cfg = dataset, model
        self.tw = model.window_frames
        self.ranges = [r for r in ranges if r.stop - r.start >= self.tw]
        self.counts = np.array([r.stop - r.start - self.tw + 1 for r in self.ranges], np.int64)
        self.mean = emg_mean.astype(np.float32)
        self.inv_std = (1.0 / emg_std).astype(np.float32)
        self.rest = rest_pose_rad.astype(np.float32)

    @property
    def empty(self) -> bool:
        return not self.ranges

    def random_starts(self, n: int, rng: np.random.Generator) -> list[tuple[int, int]]:
        """n (range index, f0) pairs, uniform over all valid window starts."""
        p = self.counts / self.counts.sum()
        which = rng.choice(len(self.ranges), size=n, p=p)
        offs = (rng.random(n) * self.counts[which]).astype(np.int64)
        return [(int(w), int(self.ranges[w].start + o)) for w, o in zip(which, offs, strict=True)]

    def tiled_starts(self) -> list[tuple[int, int]]:
        out = []
        for w, r in enumerate(self.ranges):
            out += [(w, f0) for f0 in range(r.start, r.stop - self.tw + 1, self.tw)]
        return out

    def batch(self, items: Sequence[tuple[int, int]], shifts: np.ndarray | None = None) -> Batch:
        cfg = self.cfg
        p, ctx, t = cfg.samples_per_frame, cfg.context_samples, cfg.window_samples
        length = ctx + t
        b = len(items)
        emg = np.zeros((b, length, cfg.channels), np.float32)
        labels = np.zeros((b, self.tw, cfg.joints), np.float32)
        mask = np.zeros((b, self.tw), bool)
        start = np.tile(self.rest, (b, 1))
        known = np.zeros(b, bool)
        effort = np.zeros((b, self.tw), np.float32)
        effort_mask = np.zeros((b, self.tw), bool)
        for i, (w, f0) in enumerate(items):
            s = self.ds.sessions[self.ranges[w].index]
            a = f0 * p - ctx + (int(shifts[i]) if shifts is not None else 0)
            lo, hi = max(a, 0), min(a + length, s.emg_uV.shape[0])
            if hi > lo:
                emg[i, lo - a: hi - a] = (s.emg_uV[lo:hi] - self.mean) * self.inv_std
            labels[i] = s.labels_rad[f0: f0 + self.tw]
            mask[i] = s.mask[f0: f0 + self.tw]
            if s.effort is not None and s.effort_mask is not None:
                effort[i] = s.effort[f0: f0 + self.tw]
                effort_mask[i] = s.effort_mask[f0: f0 + self.tw]
            if f0 > 0 and s.mask[f0 - 1]:
                start[i] = s.labels_rad[f0 - 1]
                known[i] = True
        # Missing history stays zero after normalisation, as in every predictor.
        return Batch(torch.from_numpy(emg).transpose(1, 2).contiguous(),
                     torch.from_numpy(labels), torch.from_numpy(mask),
                     torch.from_numpy(start), torch.from_numpy(known),
                     torch.from_numpy(effort), torch.from_numpy(effort_mask))


def augment(emg: Tensor, config: AugmentConfig, gen: torch.Generator) -> Tensor:
    """Armband rotation (fractional channel roll), per-channel gain, additive noise.

    emg `(B, C, T)` normalised; returns a new tensor. Rotation assumes electrodes evenly
    spaced around the forearm, so channel c + 1 neighbours channel c cyclically.
    """
    b, c, _ = emg.shape
    x = emg
    if config.rotation_channels > 0:
        shift = (torch.rand(b, generator=gen) * 2 - 1) * config.rotation_channels
        k = torch.floor(shift)
        frac = (shift - k).view(b, 1, 1)
        base = torch.arange(c).view(1, c)
        idx0 = torch.remainder(base - k.long().view(b, 1), c)
        idx1 = torch.remainder(idx0 - 1, c)
        g0 = torch.gather(x, 1, idx0.unsqueeze(-1).expand_as(x))
        g1 = torch.gather(x, 1, idx1.unsqueeze(-1).expand_as(x))
        x = (1 - frac) * g0 + frac * g1
    if config.amplitude_log_std > 0:
        x = x * torch.exp(torch.randn(b, c, 1, generator=gen) * config.amplitude_log_std)
    if config.noise_std > 0:
        x = x + torch.randn(x.shape, generator=gen) * config.noise_std
    return x


def masked_effort_l1(effort: Tensor, labels: Tensor, mask: Tensor) -> Tensor:
    """Mean |effort error| over the frames with an effort label; all `(B, T*)`."""
    m = mask.to(effort.dtype)
    return ((effort - labels).abs() * m).sum() / m.sum().clamp(min=1.0)


def masked_l1(pred: Tensor, labels: Tensor, mask: Tensor) -> Tensor:
    """Mean |error| over the valid frames' joints; pred/labels `(B, T*, J)`, mask `(B, T*)`."""
    m = mask.unsqueeze(-1).to(pred.dtype)
    denom = (m.sum() * pred.shape[-1]).clamp(min=1.0)
    return ((pred - labels).abs() * m).sum() / denom
