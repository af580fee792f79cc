"""Small labelled sessions for the model/train tests: EMG whose envelope drives the joints.

Four latent activations (smoothed, rectified random walks) set the amplitude of band-limited
noise on 8 channels through a fixed mixing matrix; the 22 joint targets are a linear map of the
same activations delayed by 50 ms. So the relation is learnable from the EMG envelope, as in
the real problem, and a model that learns it beats the mean pose.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dexemg_cli.session import SessionWriter

JOINTS = tuple(f"right_j{i:02d}" for i in range(22))


def make_session(path: Path, seed: int, duration_s: float = 30.0, rate_hz: float = 500.0,
                 channels: int = 8, label_rate_hz: float = 100.0, held_every: int = 0,
                 joint_names: tuple[str, ...] = JOINTS, with_labels: bool = True,
                 subject: str = "u0", with_effort: bool = False) -> Path:
    """`with_effort`: also a grip-effort label, the delayed summed activation over 4 (clipped
    to [0, 1]), on the label grid."""
    rng = np.random.default_rng(seed)
    mix_rng = np.random.default_rng(1234)  # the same physiology in every session
    n = int(duration_s * rate_hz)
    k = 4
    steps = rng.normal(size=(n, k))
    a = np.zeros((n, k))
    alpha = 1.0 / (0.3 * rate_hz)
    for i in range(1, n):
        a[i] = a[i - 1] * (1 - alpha) + alpha * steps[i] * 6.0
    a = np.abs(a)
    gain = np.abs(mix_rng.normal(size=(k, channels))) + 0.1
    w_joint = mix_rng.normal(scale=0.4, size=(k, len(joint_names)))
    envelope = 0.2 + a @ gain
    carrier = rng.normal(size=(n, channels))
    carrier = carrier - np.concatenate([carrier[:1], carrier[:-1]]) * 0.5  # mildly high-passed
    emg_uV = (50.0 * envelope * carrier).astype(np.float32)
    delay = int(0.05 * rate_hz)
    a_del = np.concatenate([np.repeat(a[:1], delay, 0), a[:-delay]])
    t_emg_ns = (np.arange(n) * 1e9 / rate_hz).astype(np.int64) + 1_000_000_000
    step = int(rate_hz / label_rate_hz)
    lab_idx = np.arange(0, n, step)
    labels = (a_del @ w_joint)[lab_idx]
    meta = {"session_id": f"s{seed}", "subject_id": subject, "hand_side": "right",
            "source": "synthetic", "emg_sample_rate_hz": rate_hz,
            "emg_channel_count": channels, "emg_units": "uV"}
    with SessionWriter(path, metadata=meta) as w:
        chunk = int(0.02 * rate_hz)
        for i in range(0, n, chunk):
            w.write_emg(int(t_emg_ns[i]), emg_uV[i: i + chunk], rate_hz)
        if with_labels:
            held = np.zeros(len(lab_idx), bool)
            if held_every:
                held[::held_every] = True
            w.write_joint_targets_batch(t_emg_ns[lab_idx], joint_names, labels,
                                        np.zeros(len(lab_idx)), np.zeros(len(lab_idx), bool),
                                        held)
        if with_effort:
            effort = np.clip(a_del.sum(axis=1) / 4.0, 0.0, 1.0)[lab_idx]
            w.write_grip_effort_batch(t_emg_ns[lab_idx], effort)
        half = int(t_emg_ns[n // 2])
        w.write_segment(int(t_emg_ns[0]), half, "rest")
        w.write_segment(half, int(t_emg_ns[-1]), "grasp", object_category="sphere")
    return path


TINY_MODEL = {
    "convs": [{"out_channels": 16, "kernel": 10, "stride": 5},
              {"out_channels": 16, "kernel": 4, "stride": 2}],
    "tds": [{"features": 16, "channels": 4, "conv_kernel": 4, "conv_stride": 2, "blocks": 1,
             "block_kernel": 3}],
    "window_samples": 200, "lstm_hidden": 32, "lstm_layers": 1, "mlp_hidden": 32,
}
