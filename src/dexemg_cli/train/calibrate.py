"""Adapting a trained decoder to a new wearer: a new donning from EMG alone, a new user from a
short labelled recording.

Donning (no glove): putting the armband on again moves the electrodes round the forearm and
changes skin contact. Both show in the per-channel EMG amplitude: a rotation by s electrodes
rolls the amplitude profile by s, a contact change scales channels. `adapt_donning` estimates
s by matching the recording's profile against the checkpoint's (circular correlation of
log-RMS profiles at 0.1-electrode steps), folds the rotation into the first convolution's input
channels (so no inference code changes), and re-fits the per-channel normalisation on the
recording.

New user (labelled): `calibrate_labelled` fine-tunes every weight from the checkpoint on the
first `limit_s` seconds of the recording (validation on its last 20 %), with the
checkpoint's model configuration and a lower learning rate.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from dexemg_cli.errors import DexemgError
from dexemg_cli.model.checkpoint import Checkpoint, build_module
from dexemg_cli.model.finite import finite_emg_rows
from dexemg_cli.model.info import Donning

ROTATION_STEP = 0.1  # electrodes


@dataclass(frozen=True)
class DonningFit:
    """What `adapt_donning` estimated: rotation (electrodes; + = channel c now reads what
    channel c − s read in training), the profile correlation at it, the new normalisation."""

    rotation_channels: float
    correlation: float
    emg_mean: np.ndarray
    emg_std: np.ndarray

    def to_dict(self) -> dict:
        return {"rotation_channels": self.rotation_channels, "correlation": self.correlation,
                "emg_mean": self.emg_mean.tolist(), "emg_std": self.emg_std.tolist()}


def fractional_roll(x: np.ndarray, shift: float, axis: int = 0) -> np.ndarray:
    """out[c] = (1 − f)·x[c − k] + f·x[c − k − 1] with shift = k + f, cyclically along `axis`
    (the armband rotation of training augmentation)."""
    k = int(np.floor(shift))
    f = shift - k
    return (1 - f) * np.roll(x, k, axis=axis) + f * np.roll(x, k + 1, axis=axis)


def channel_stats_uV(emg_uV: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel mean and standard deviation `(C,)` µV (float64, chunked)."""
    total = np.zeros(emg_uV.shape[1])
    total_sq = np.zeros(emg_uV.shape[1])
    for a in range(0, emg_uV.shape[0], 1 << 18):
        block = np.asarray(emg_uV[a: a + (1 << 18)], np.float64)
        total += block.sum(axis=0)
        total_sq += (block * block).sum(axis=0)
    n = max(emg_uV.shape[0], 1)
    mean = total / n
    std = np.sqrt(np.maximum(total_sq / n - mean * mean, 0.0))
    return mean, np.where(std > 1e-6, std, 1.0)


def _z(v: np.ndarray) -> np.ndarray:
    v = v - v.mean()
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


def estimate_rotation(reference_std: np.ndarray, std: np.ndarray,
                      max_shift: float | None = None) -> tuple[float, float]:
    """(shift, correlation): the roll of the reference amplitude profile that best matches.

    Log amplitudes, so a global gain change does not matter; searched over ±max_shift
    electrodes (default: half the armband) in ROTATION_STEP steps.
    """
    c = reference_std.shape[0]
    limit = c / 2 if max_shift is None else max_shift
    ref, new = np.log(reference_std), _z(np.log(std))
    shifts = np.arange(-limit, limit + 1e-9, ROTATION_STEP)
    scores = np.array([float(_z(fractional_roll(ref, s)) @ new) for s in shifts])
    best = int(np.argmax(scores))
    return float(np.round(shifts[best], 6)), float(scores[best])


def rotate_input_channels(module: torch.nn.Module, shift: float) -> None:
    """Fold an armband rotation into the first convolution: weights of input channel c come
    from channel c − shift (interpolated), so rotated EMG meets the weights it was trained for.
    """
    first = next((m for m in module.modules() if isinstance(m, torch.nn.Conv1d)), None)
    if first is None:
        raise DexemgError("the checkpoint's network has no input convolution to rotate")
    w = first.weight.detach().cpu().numpy()
    rolled = fractional_roll(w, shift, axis=1)
    with torch.no_grad():
        first.weight.copy_(torch.as_tensor(rolled, dtype=first.weight.dtype))


def adapt_donning(ckpt: Checkpoint, emg_uV: np.ndarray, rotation: bool = True,
                  max_shift: float | None = None) -> tuple[Checkpoint, DonningFit]:
    """A copy of `ckpt` for a new donning, from unlabelled EMG `(n, C)` µV of it."""
    if emg_uV.ndim != 2 or emg_uV.shape[1] != ckpt.config.channels:
        raise DexemgError(f"the recording has {emg_uV.shape[-1]} EMG channels, the model "
                          f"{ckpt.config.channels}")
    if emg_uV.shape[0] < 10 * ckpt.config.samples_per_frame:
        raise DexemgError("the recording is too short to re-estimate the normalisation")
    emg_uV = finite_emg_rows(emg_uV, "the calibration EMG")  # a NaN row would make mean NaN
    mean, std = channel_stats_uV(emg_uV)
    shift, corr = (estimate_rotation(np.asarray(ckpt.emg_std), std, max_shift)
                   if rotation and ckpt.kind == "emg2pose" else (0.0, float("nan")))
    module = ckpt.module
    if module is not None and shift != 0.0:
        module = build_module(ckpt.config, ckpt.rest_pose_rad,
                              {k: v.clone() for k, v in module.state_dict().items()})
        rotate_input_channels(module, shift)
    fit = DonningFit(shift, corr, mean, std)
    info = dataclasses.replace(ckpt.info, donning=Donning(fit.rotation_channels,
                                                          fit.correlation))
    return dataclasses.replace(ckpt, emg_mean=mean, emg_std=std, module=module, info=info), fit


def read_emg(paths: Sequence[str | os.PathLike[str]]) -> tuple[np.ndarray, float]:
    """EMG of one or more sessions, concatenated `(n, C)` µV, and its rate."""
    from dexemg_cli.session import Session

    parts, rate = [], None
    for p in paths:
        with Session(Path(p)) as s:
            _, emg = s.emg()
            r = float(s.emg_rate_hz) if emg.shape[0] else 0.0
        if emg.shape[0] == 0:
            raise DexemgError(f"{p} has no EMG samples")
        if rate is not None and abs(r - rate) > 1e-6 * rate:
            raise DexemgError(f"{p}: EMG at {r:g} Hz, the other sessions at {rate:g} Hz")
        rate = r
        parts.append(np.asarray(emg, np.float32))
    if not parts or rate is None:
        raise DexemgError("no session given to calibrate on")
    return np.concatenate(parts), float(rate)
