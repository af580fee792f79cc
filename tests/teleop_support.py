"""Shared fixtures for the teleop and replay tests: a real session file and a real checkpoint."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from dexemg_cli.hands import wave22
from dexemg_cli.model import Checkpoint, ModelConfig, save_checkpoint
from dexemg_cli.model.checkpoint import build_module
from dexemg_cli.model.hand import wave22_fingerprint
from dexemg_cli.session import SessionWriter

EMG_RATE_HZ = 500.0
T0_NS = 1_750_000_000_000_000_000


def emg_signal(duration_s: float, seed: int = 0, channels: int = 8) -> np.ndarray:
    """(n, channels) µV: band-limited noise whose amplitude follows slow per-channel bursts."""
    rng = np.random.default_rng(seed)
    n = int(duration_s * EMG_RATE_HZ)
    t = np.arange(n) / EMG_RATE_HZ
    envelope = 20 + 60 * (0.5 + 0.5 * np.sin(2 * np.pi * 0.7 * t[:, None]
                                               + rng.uniform(0, 6.3, channels)))
    noise = rng.standard_normal((n, channels))
    noise = np.diff(noise, axis=0, prepend=0)  # high-pass: EMG has little low-frequency power
    return (envelope * noise).astype(np.float32)


def write_session(path: Path, duration_s: float = 4.0, seed: int = 0, channels: int = 8,
                  rate_hz: float = EMG_RATE_HZ, wrist: bool = True) -> Path:
    """A session with /emg/raw in 20 ms chunks and a 100 Hz /wrist/pose trajectory."""
    samples = emg_signal(duration_s, seed, channels)
    per_chunk = int(rate_hz * 0.02)
    with SessionWriter(path, metadata={"session_id": path.stem, "hand_side": "right",
                                       "source": "synthetic", "emg_sample_rate_hz": rate_hz,
                                       "emg_channel_count": channels, "emg_units": "uV"}) as w:
        for i in range(0, len(samples), per_chunk):
            w.write_emg(T0_NS + int(i * 1e9 / rate_hz), samples[i:i + per_chunk], rate_hz)
        if wrist:
            n = int(duration_s * 100)
            t_ns = T0_NS + (np.arange(n) * 1e7).astype(np.int64)
            ang = np.linspace(0, 0.5, n)
            pos = np.stack([0.1 * np.sin(ang), np.zeros(n), 0.2 + 0.05 * ang], axis=1)
            quat = np.stack([np.zeros(n), np.zeros(n), np.sin(ang / 2), np.cos(ang / 2)], axis=1)
            w.write_wrist_pose_batch(t_ns, pos, quat)
    return path


def small_config(**overrides) -> ModelConfig:
    base = dict(lstm_hidden=32, lstm_layers=1, mlp_hidden=32)
    base.update(overrides)
    return ModelConfig(**base)


def write_checkpoint(path: Path, seed: int = 0, config: ModelConfig | None = None) -> Path:
    """A real EMG2Pose checkpoint with seeded random weights (inference needs no training)."""
    torch.manual_seed(seed)
    cfg = config or small_config()
    names = wave22.joint_names("right")
    lower, upper = wave22.joint_limits("right")
    rest = np.clip(0.2 * np.ones(len(names)), lower, upper)
    module = build_module(cfg, rest)
    ckpt = Checkpoint(kind="emg2pose", config=cfg, joint_names=names,
                      emg_mean=np.zeros(cfg.channels), emg_std=np.full(cfg.channels, 40.0),
                      rest_pose_rad=rest, module=module,
                      info={"hand": wave22_fingerprint("right")})  # as `train` records it
    return save_checkpoint(ckpt, path)
