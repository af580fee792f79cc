"""Running a checkpoint on EMG: whole sessions, live streams and sliding windows.

All three share one time grid: pose frame j is emitted once sample (j+1)·p − 1 has arrived
(p = EMG samples per pose frame), counting from the first sample given. Missing history is
zeros, so a stream from reset and a window from the start of an array agree exactly.

Grip effort: a checkpoint with an effort output (`Checkpoint.has_effort`) also gives the
effort of every pose frame, float64 in [0, 1] of the user's maximal grip. Predictors expose it
as `effort` after each `push()` (the `(m,)` values of the frames that push returned, None
without an effort output); `predict_session_effort` returns it for a whole array beside the
poses, and `predict_session` keeps returning poses only.
"""

from __future__ import annotations

import numpy as np
import torch

from dexemg_cli.errors import DexemgError
from dexemg_cli.model.checkpoint import Checkpoint
from dexemg_cli.model.features import CausalHighPass, rms_wl_features
from dexemg_cli.model.network import EMG2Pose

_RATE_TOLERANCE = 0.005


def check_input(ckpt: Checkpoint, emg_uV: np.ndarray, emg_rate_hz: float | None) -> np.ndarray:
    emg = np.asarray(emg_uV)
    if emg.ndim != 2:
        raise DexemgError(f"EMG must be (samples, channels), got shape {emg.shape}")
    if emg.shape[1] != ckpt.config.channels:
        raise DexemgError(
            f"the model expects {ckpt.config.channels} EMG channels but the data has "
            f"{emg.shape[1]}; use a checkpoint trained on this armband"
        )
    if emg_rate_hz is not None and abs(emg_rate_hz / ckpt.config.emg_rate_hz - 1) > \
            _RATE_TOLERANCE:
        raise DexemgError(
            f"the model expects EMG at {ckpt.config.emg_rate_hz:g} Hz but the data is at "
            f"{emg_rate_hz:g} Hz"
        )
    if not np.all(np.isfinite(emg)):
        raise DexemgError("EMG contains NaN or infinite samples")
    return emg


def normalise(ckpt: Checkpoint, emg_uV: np.ndarray) -> np.ndarray:
    """Per-channel standardisation with the training split's statistics, float32."""
    return ((np.asarray(emg_uV, dtype=np.float64) - ckpt.emg_mean) / ckpt.emg_std).astype(
        np.float32)


def ridge_highpass(ckpt: Checkpoint) -> CausalHighPass | None:
    """The ridge checkpoint's causal high-pass from rest (None: an unfiltered, older ridge)."""
    config = ckpt.baseline.get("highpass")
    return None if not config else CausalHighPass(config, ckpt.config.channels)


def _ridge_predict(ckpt: Checkpoint, x_hist: np.ndarray, ends: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray | None]:
    """Poses `(m, J)` and effort `(m,)` (None without an effort column) at sample `ends`."""
    b = ckpt.baseline
    feats = rms_wl_features(x_hist, ends, ckpt.ridge_spec)
    feats = (feats - b["feature_mean"]) / b["feature_std"]
    effort = None
    if "effort_weights" in b:
        effort = np.clip(feats @ b["effort_weights"] + float(b["effort_bias"]), 0.0, 1.0)
    return feats @ b["weights"] + b["bias"], effort


def _mean_effort(ckpt: Checkpoint, m: int) -> np.ndarray | None:
    value = ckpt.baseline.get("mean_effort")
    return None if value is None else np.full(m, float(value))


def no_effort(ckpt: Checkpoint) -> np.ndarray | None:
    """A predictor's `effort` for a push that completed no frame (and after a reset)."""
    return np.zeros(0) if ckpt.has_effort else None


def _effort_np(effort: torch.Tensor | None) -> np.ndarray | None:
    return None if effort is None else effort.numpy().astype(np.float64)


def _module(ckpt: Checkpoint) -> EMG2Pose:
    if ckpt.module is None:
        raise DexemgError("checkpoint of kind 'emg2pose' has no network weights")
    return ckpt.module  # type: ignore[return-value]


def _window_batch(module: EMG2Pose, x: np.ndarray, frame_starts: list[int], n_frames: int,
                  context: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Decode windows of `n_frames` frames starting at `frame_starts`, each from rest.

    Each gets `context` samples of history before its start (zeros before the array start);
    every window start minus context lies on the feature grid. Returns `(len(frame_starts),
    n_frames, J)` and the effort `(len(frame_starts), n_frames)` (None without a head).
    """
    p = module.config.samples_per_frame
    length = context + n_frames * p
    pad = max(0, context - min(frame_starts) * p)
    xp = np.concatenate([np.zeros((pad, x.shape[1]), np.float32), x]) if pad else x
    batch = np.stack([xp[f * p - context + pad: f * p - context + pad + length]
                      for f in frame_starts])
    with torch.inference_mode():
        out, effort = module(torch.from_numpy(batch).transpose(1, 2), context_samples=context,
                             with_effort=True)
    return out.transpose(1, 2).numpy(), _effort_np(effort)


def context_samples_for(module: EMG2Pose, frame_start: int) -> int:
    """History to feed before `frame_start`: the configured context rounded out to the feature
    grid, or, near the array start, everything since sample 0 plus one feature stride of zero
    samples, which is exactly what a stream from reset has seen (its priming)."""
    cfg = module.config
    s, p = cfg.feature_stride, cfg.samples_per_frame
    start = frame_start * p - cfg.context_samples
    aligned = max(-s, (start // s) * s)
    return frame_start * p - aligned


def predict_session(ckpt: Checkpoint, emg_uV: np.ndarray, emg_rate_hz: float | None,
                    mode: str = "window", hop_frames: int | None = None,
                    batch_size: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """Poses for a whole EMG array `(n, C)` µV.

    Returns `t_idx (m,)`, the index of the last EMG sample each pose frame has seen, and
    `angles_rad (m, J)`. mode "stream": one stream from reset over the whole array. mode
    "window": sliding windows of T* frames, each decoded from the rest pose with its EMG
    history, every `hop_frames` (default: the config's stream_hop) frames, keeping each
    window's newest frames, what `WindowPredictor` emits live when called every hop frames.
    With stream_start "rest" the two modes give the same poses.
    """
    t_idx, angles, _ = predict_session_effort(ckpt, emg_uV, emg_rate_hz, mode, hop_frames,
                                              batch_size)
    return t_idx, angles


def predict_session_effort(ckpt: Checkpoint, emg_uV: np.ndarray, emg_rate_hz: float | None,
                           mode: str = "window", hop_frames: int | None = None,
                           batch_size: int = 128
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """`predict_session` plus the grip effort `(m,)` of every frame (None when the checkpoint
    has no effort output); the poses are exactly `predict_session`'s."""
    if mode not in ("window", "stream"):
        raise DexemgError(f"unknown inference mode {mode!r}; use 'window' or 'stream'")
    emg = check_input(ckpt, emg_uV, emg_rate_hz)
    cfg = ckpt.config
    p = cfg.samples_per_frame
    m = emg.shape[0] // p
    t_idx = (np.arange(m, dtype=np.int64) + 1) * p - 1
    x = normalise(ckpt, emg)
    if ckpt.kind == "mean":
        return (t_idx, np.tile(np.asarray(ckpt.baseline["mean_pose_rad"]), (m, 1)),
                _mean_effort(ckpt, m))
    if ckpt.kind == "ridge":
        h = ckpt.ridge_spec.history_samples
        highpass = ridge_highpass(ckpt)
        if highpass is not None:
            x = highpass(x).astype(np.float32)
        xh = np.concatenate([np.zeros((h, x.shape[1]), np.float32), x])
        return (t_idx, *_ridge_predict(ckpt, xh, h + (np.arange(m) + 1) * p))
    module = _module(ckpt)
    has_effort = module.effort_head is not None
    if m == 0:
        return t_idx, np.zeros((0, cfg.joints)), (np.zeros(0) if has_effort else None)
    if mode == "stream":
        return (t_idx, *_predict_stream(ckpt, emg, m, has_effort))
    return (t_idx, *_predict_windows(ckpt, module, x, m, hop_frames, batch_size))


def _predict_stream(ckpt: Checkpoint, emg: np.ndarray, m: int, has_effort: bool
                    ) -> tuple[np.ndarray, np.ndarray | None]:
    """The m frames of one stream from reset over `emg`, pushed in chunks as live."""
    cfg = ckpt.config
    sp = StreamingPredictor(ckpt)
    chunk = cfg.feature_stride * 250
    parts: list[np.ndarray] = []
    efforts: list[np.ndarray] = []
    for i in range(0, m * cfg.samples_per_frame, chunk):
        parts.append(sp.push(emg[i: i + chunk]))
        if sp.effort is not None:
            efforts.append(sp.effort)
    return np.concatenate(parts)[:m], np.concatenate(efforts)[:m] if has_effort else None


class _SessionFrames:
    """The session's poses `(m, J)` and, with an effort head, efforts `(m,)`, filled window by
    window with each window's newest frames."""

    def __init__(self, m: int, joints: int, has_effort: bool) -> None:
        self.poses = np.empty((m, joints))
        self.effort = np.empty(m) if has_effort else None

    def put(self, lo: int, hi: int, poses: np.ndarray, effort: np.ndarray | None,
            first: int) -> None:
        """Frames [lo, hi) from a window's `poses[first:]` (and `effort[first:]`)."""
        self.poses[lo: hi] = poses[first:]
        if self.effort is not None and effort is not None:
            self.effort[lo: hi] = effort[first:]


def _predict_windows(ckpt: Checkpoint, module: EMG2Pose, x: np.ndarray, m: int,
                     hop_frames: int | None, batch_size: int
                     ) -> tuple[np.ndarray, np.ndarray | None]:
    """The m frames of sliding windows every hop frames, batched by equal context length."""
    cfg = ckpt.config
    tw, r = cfg.window_frames, cfg.frames_per_feature
    hop = hop_frames or cfg.stream_hop
    if hop % r or hop < 1 or hop > tw:
        raise DexemgError(f"hop_frames must be a multiple of {r} between {r} and {tw}")
    out = _SessionFrames(m, cfg.joints, module.effort_head is not None)
    if m <= tw:
        o, e = _window_batch(module, x, [0], m, context_samples_for(module, 0))
        out.put(0, m, o[0], None if e is None else e[0], 0)
        return out.poses, out.effort
    ends = list(range(tw, m + 1, hop))
    by_context: dict[int, list[int]] = {}
    for end in ends:
        by_context.setdefault(context_samples_for(module, end - tw), []).append(end)
    for ctx, group in by_context.items():
        for i in range(0, len(group), batch_size):
            chunk_ends = group[i: i + batch_size]
            poses_b, effort_b = _window_batch(module, x, [end - tw for end in chunk_ends], tw,
                                              ctx)
            for k, end in enumerate(chunk_ends):
                keep = tw if end == tw else hop
                out.put(end - keep, end, poses_b[k], None if effort_b is None else effort_b[k],
                        tw - keep)
    if ends[-1] < m:  # the window that would end at ends[-1] + hop, cut at the array end
        f0 = ends[-1] + hop - tw
        o, e = _window_batch(module, x, [f0], m - f0, context_samples_for(module, f0))
        out.put(ends[-1], m, o[0], None if e is None else e[0], ends[-1] - f0)
    return out.poses, out.effort


class StreamingPredictor:
    """Live inference with carried state: constant work per call, one pose per p samples.

    `push(emg_uV (k, C))` returns the `(m, J)` pose frames completed by these samples
    (m = 0 when none completed) and sets `effort` to their `(m,)` grip effort (float64 in
    [0, 1]; None when the checkpoint has no effort output). `reset(theta0_rad)` starts over
    from zero EMG history with the decoder at θ₀ (default: the rest pose).
    """

    def __init__(self, ckpt: Checkpoint) -> None:
        self.ckpt = ckpt
        self.pose_rate_hz = ckpt.config.pose_rate_hz
        self._p = ckpt.config.samples_per_frame
        self.effort: np.ndarray | None = None
        self.reset()

    def reset(self, theta0_rad: np.ndarray | None = None) -> None:
        ckpt = self.ckpt
        self.effort = no_effort(ckpt)
        self._samples = 0
        self._frames = 0
        if ckpt.kind == "emg2pose":
            module = _module(ckpt)
            theta0 = None if theta0_rad is None else torch.as_tensor(
                np.asarray(theta0_rad, dtype=np.float32)).reshape(1, -1)
            with torch.inference_mode():
                self._state = module.init_stream(1, theta0)
        elif ckpt.kind == "ridge":
            self._hist = np.zeros((ckpt.ridge_spec.history_samples, ckpt.config.channels),
                                  np.float32)
            self._highpass = ridge_highpass(ckpt)

    def push(self, emg_uV: np.ndarray) -> np.ndarray:
        ckpt = self.ckpt
        emg = check_input(ckpt, emg_uV, None)
        x = normalise(ckpt, emg)
        k = x.shape[0]
        total = self._samples + k
        first, last = self._frames, total // self._p
        self._samples, self._frames = total, last
        if ckpt.kind == "mean":
            self.effort = _mean_effort(ckpt, last - first)
            return np.tile(np.asarray(ckpt.baseline["mean_pose_rad"]), (last - first, 1))
        if ckpt.kind == "ridge":
            h = self._hist.shape[0]
            if self._highpass is not None:
                x = self._highpass(x).astype(np.float32)
            buf = np.concatenate([self._hist, x])
            ends = h + (np.arange(first, last) + 1) * self._p - (total - k)
            if last > first:
                out, self.effort = _ridge_predict(ckpt, buf, ends)
            else:
                out = np.zeros((0, ckpt.config.joints))
                self.effort = no_effort(ckpt)
            self._hist = buf[-h:]
            return out
        with torch.inference_mode():
            poses, self._state = _module(ckpt).stream(
                torch.from_numpy(x.T.copy()).unsqueeze(0), self._state)
        effort = self._state.effort
        self.effort = None if effort is None else effort[0].numpy().astype(np.float64)
        return poses[0].numpy().astype(np.float64)


class WindowPredictor:
    """Sliding-window live inference as published: each call decodes the newest T* frames
    from the rest pose (with the EMG history the encoder needs) and returns the frames that
    are new since the previous call, `(m, J)`, and sets `effort` to their `(m,)` grip effort
    (None without an effort output). Ridge and mean baselines have no windows and behave as
    `StreamingPredictor`.
    """

    def __init__(self, ckpt: Checkpoint) -> None:
        self.ckpt = ckpt
        self.pose_rate_hz = ckpt.config.pose_rate_hz
        self._p = ckpt.config.samples_per_frame
        self.effort: np.ndarray | None = None
        self.reset()

    def reset(self, theta0_rad: np.ndarray | None = None) -> None:
        """Start over; windows always begin at the rest pose, so `theta0_rad` is ignored."""
        del theta0_rad
        self.effort = no_effort(self.ckpt)
        cfg = self.ckpt.config
        self._fallback = StreamingPredictor(self.ckpt) if self.ckpt.kind != "emg2pose" else None
        self._keep = cfg.context_samples + cfg.window_samples + 2 * cfg.feature_stride
        self._buf = np.zeros((0, cfg.channels), np.float32)
        self._samples = 0
        self._frames = 0

    def push(self, emg_uV: np.ndarray) -> np.ndarray:
        if self._fallback is not None:
            poses = self._fallback.push(emg_uV)
            self.effort = self._fallback.effort
            return poses
        ckpt = self.ckpt
        module = _module(ckpt)
        cfg = ckpt.config
        x = normalise(ckpt, check_input(ckpt, emg_uV, None))
        self._samples += x.shape[0]
        self._buf = np.concatenate([self._buf, x])
        buf_start = self._samples - self._buf.shape[0]
        last = self._samples // self._p
        out: list[np.ndarray] = []
        eff: list[np.ndarray] = []
        tw = cfg.window_frames
        while self._frames < last:
            e = min(last, self._frames + tw)
            f0 = max(0, e - tw)
            ctx = context_samples_for(module, f0)
            a = f0 * self._p - ctx
            length = ctx + (e - f0) * self._p
            lo = a - buf_start
            seg = self._buf[max(0, lo): lo + length]
            if lo < 0:
                seg = np.concatenate([np.zeros((-lo, cfg.channels), np.float32), seg])
            x_seg = torch.from_numpy(seg.T.copy()).unsqueeze(0)
            with torch.inference_mode():
                # without a head, the call a traced window export (teleop) also takes
                o, oe = (module(x_seg, context_samples=ctx, with_effort=True)
                         if self.effort is not None
                         else (module(x_seg, context_samples=ctx), None))
            out.append(o[0].T.numpy()[(self._frames - f0):])
            if oe is not None:
                eff.append(oe[0].numpy()[(self._frames - f0):])
            self._frames = e
        if self._buf.shape[0] > self._keep:
            self._buf = self._buf[-self._keep:]
        if self.effort is not None:
            self.effort = np.concatenate(eff).astype(np.float64) if eff else np.zeros(0)
        if not out:
            return np.zeros((0, cfg.joints))
        return np.concatenate(out).astype(np.float64)
