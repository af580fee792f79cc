"""Write a synthetic session into an open SessionWriter, or stream one live."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.human import HUMAN_JOINT_NAMES
from dexemg_cli.synth.config import SynthConfig
from dexemg_cli.synth.cue_motion import CueMotion, EffortCue
from dexemg_cli.synth.engine import Motion, SynthEngine

BLOCK_S = 4.0  # generation block: amortises per-call overhead, bounds memory


def session_metadata(config: SynthConfig) -> dict[str, Any]:
    """The metadata `generate(config, …)` uses; pass it to SessionWriter(metadata=…)."""
    return SynthEngine(config).metadata()


def generate(config: SynthConfig, writer: Any,
             progress: Callable[[float], None] | None = None,
             cues: list[EffortCue] | None = None) -> dict[str, Any]:
    """Write every topic of one synthetic session into `writer`; returns its metadata.

    Topics: /emg/raw (chunks of `emg_chunk_samples`), /glove/keypoints (manus-25),
    /glove/joint_angles (20 human angles), /wrist/pose, /task/segment and /label/grip_effort
    (the grip force as a share of the user's maximum, `synth.effort`). Open the writer with
    `metadata=session_metadata(config)` so the file documents its generator. `progress`
    receives the fraction done (0–1) after each block.

    `cues`: timed grip-effort cues the operator follows (`CueMotion`) instead of the
    protocol; the segments are then the cues and /label/grip_effort is the cued level over each
    cue's steady part (with the operator's actual force as force_n), as in a cued recording.
    """
    if not isinstance(config, SynthConfig):
        raise DexemgError(f"generate needs a SynthConfig, got {type(config).__name__}")
    engine = SynthEngine(config)
    cue_motion = None
    if cues:
        cue_motion = CueMotion(cues, engine.hand, engine.style,
                               np.random.default_rng([config.effective_seed, 9]),
                               engine.max_grip_n)
        engine.motion = cue_motion
    rate = config.emg_rate_hz
    total = round(config.duration_s * rate)
    end_ns = engine.start_ns + round(total * 1e9 / rate)
    block = round(BLOCK_S * rate)
    chunk = config.emg_chunk_samples
    names = list(HUMAN_JOINT_NAMES)
    cue_segments = 0  # cue segments written so far
    while engine.samples_done < total:
        b = engine.next_block(min(block, total - engine.samples_done))
        for j in range(0, len(b.emg_t_ns), chunk):
            writer.write_emg(int(b.emg_t_ns[j]), b.emg_uV[j:j + chunk], rate)
        if len(b.keypoints_t_ns):
            writer.write_keypoints_batch(b.keypoints_t_ns, b.keypoints_m, b.keypoints_valid,
                                         "manus-25")
            writer.write_joint_angles_batch(b.keypoints_t_ns, names, b.joint_angles_rad)
        if len(b.wrist_t_ns):
            writer.write_wrist_pose_batch(b.wrist_t_ns, b.wrist_position_m,
                                          b.wrist_orientation_xyzw)
        last_ns = int(b.emg_t_ns[-1]) + 1
        if cue_motion is not None and cues:
            cue_segments = _write_cued(writer, engine, cue_motion, b, cues, last_ns, end_ns,
                                       cue_segments)
        else:
            if len(b.effort_t_ns):
                writer.write_grip_effort_batch(b.effort_t_ns, b.effort, b.grip_force_n)
            for start, stop, s in engine.segments(last_ns, end_ns):
                writer.write_segment(start, stop, s.label, s.object_category, s.trial, s.phase)
        if progress is not None:
            progress(engine.samples_done / total)
    return engine.metadata()


def _write_cued(writer: Any, engine: SynthEngine, motion: CueMotion, b: Any,
                cues: list[EffortCue], until_ns: int, end_ns: int, done: int) -> int:
    """A block's cue segments (at cue times; `done` written before, returns the new count)
    and cued effort labels."""
    from dexemg_cli.session.labels import cue_label_times

    segs = motion.segments
    while done < len(segs):
        s = segs[done]
        start = engine.start_ns + round(s.start_s * 1e9)
        if start >= min(until_ns, end_ns):
            break
        stop = min(engine.start_ns + round(s.end_s * 1e9), end_ns)
        writer.write_segment(start, stop, s.label, s.object_category, s.trial, s.phase)
        done += 1
    for cue in cues:
        t0 = engine.start_ns + round(cue.start_s * 1e9)
        t1 = engine.start_ns + round(cue.end_s * 1e9)
        t = cue_label_times(t0, t1, b.effort_t_ns)
        if len(t):
            pick = np.searchsorted(b.effort_t_ns, t)
            writer.write_grip_effort_batch(t, np.full(len(t), cue.level), b.grip_force_n[pick],
                                           [cue.name] * len(t))
    return done


class SyntheticStream:
    """An endless synthetic operator for live use (record, teleop demos, LSL outlets).

    Times start at `start_ns` (default: the host clock now). `read(duration_s)` returns the
    next span; its content does not depend on how the stream is cut into reads (it equals the
    file `generate` writes for the same config and start). Internally it generates
    `AHEAD_S` at a time, so a 20 ms read costs a fraction of a block.
    """

    AHEAD_S = 0.2
    _KEYS = {
        "emg": ("emg_t_ns", "emg_uV"),
        "keypoints": ("keypoints_t_ns", "keypoints_m", "keypoints_valid", "joint_angles_rad"),
        "wrist": ("wrist_t_ns", "wrist_position_m", "wrist_orientation_xyzw"),
    }

    def __init__(self, config: SynthConfig | None = None, start_ns: int | None = None,
                 motion: Motion | None = None) -> None:
        """`motion`: an intent to follow instead of the protocol's program (`SynthEngine`)."""
        self.config = config or SynthConfig()
        self.engine = SynthEngine(self.config,
                                  time.time_ns() if start_ns is None else int(start_ns),
                                  motion=motion)
        self._carry = 0.0
        self._buf: dict[str, np.ndarray] = {
            k: v for k, v in _empty(self.config.emg_channel_count).items() if k != "segments"
        }

    @property
    def metadata(self) -> dict[str, Any]:
        return self.engine.metadata()

    def _fill(self, n: int) -> None:
        have = len(self._buf["emg_t_ns"])
        if have >= n:
            return
        ahead = round(self.AHEAD_S * self.config.emg_rate_hz)
        b = self.engine.next_block(max(n - have, ahead))
        for keys in self._KEYS.values():
            for k in keys:
                self._buf[k] = np.concatenate([self._buf[k], getattr(b, k)])

    def _take(self, n: int) -> dict[str, Any]:
        """Split the first n EMG samples, and the frames before the next sample, off the buffer."""
        buf = self._buf
        if len(buf["emg_t_ns"]) > n:
            t_end = int(buf["emg_t_ns"][n])
        else:
            i = self.engine.samples_done
            t_end = self.engine.start_ns + round(i * (1e9 / self.config.emg_rate_hz))
        out: dict[str, Any] = {}
        for kind, keys in self._KEYS.items():
            cut = n if kind == "emg" else int(np.searchsorted(buf[keys[0]], t_end, side="left"))
            for k in keys:
                out[k], buf[k] = buf[k][:cut], buf[k][cut:]
        return out

    def read(self, duration_s: float) -> dict[str, Any]:
        """The next `duration_s` of data.

        Keys: emg_t_ns (n,), emg_uV (n, C) float32; keypoints_t_ns (k,), keypoints_m
        (k, 25, 3), keypoints_valid (k, 25), joint_angles_rad (k, 20); wrist_t_ns (w,),
        wrist_position_m (w, 3), wrist_orientation_xyzw (w, 4); segments: list of dicts
        (start_ns, end_ns, label, object_category, trial, phase) starting in this span.
        """
        if not duration_s >= 0:
            raise DexemgError(f"read duration must be ≥ 0 s, got {duration_s}")
        want = duration_s * self.config.emg_rate_hz + self._carry
        n = int(np.floor(want))
        self._carry = want - n
        if n == 0:
            return _empty(self.config.emg_channel_count)
        self._fill(n)
        out = self._take(n)
        until = int(out["emg_t_ns"][-1]) + 1
        out["segments"] = [
            {"start_ns": s0, "end_ns": s1, "label": s.label, "object_category": s.object_category,
             "trial": s.trial, "phase": s.phase}
            for s0, s1, s in self.engine.segments(until)
        ]
        return out


def _empty(channels: int) -> dict[str, Any]:
    t = np.zeros(0, np.int64)
    return {
        "emg_t_ns": t, "emg_uV": np.zeros((0, channels), np.float32),
        "keypoints_t_ns": t, "keypoints_m": np.zeros((0, 25, 3), np.float32),
        "keypoints_valid": np.zeros((0, 25), bool), "joint_angles_rad": np.zeros((0, 20)),
        "wrist_t_ns": t, "wrist_position_m": np.zeros((0, 3)),
        "wrist_orientation_xyzw": np.zeros((0, 4)), "segments": [],
    }
