"""Hostile EMG for the teleop safety tests and benchmarks/teleop/teleop_hostile.py: a source wrapper
that corrupts a real source's chunks during timed segments (gaps, saturation, NaN/inf bursts,
noise up to float32 max), timed on the loop's clock."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

KINDS = ("gap", "saturate", "nan", "inf", "noise", "channel_nan")
FLOAT32_MAX = float(np.finfo(np.float32).max)


@dataclass(frozen=True)
class Segment:
    """kind over [start_s, start_s + duration_s) of source time; amplitude in µV."""

    kind: str
    start_s: float
    duration_s: float
    amplitude_uV: float = 1e30

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s


class HostileSource:
    """Wraps a Source; chunks read while a segment is active are dropped or corrupted."""

    def __init__(self, inner, clock, segments: list[Segment], seed: int = 0) -> None:
        self.inner, self.clock, self.segments = inner, clock, list(segments)
        self.kind, self.name = inner.kind, "hostile"
        self.rng = np.random.default_rng(seed)
        self._t0_ns = 0

    def start(self) -> None:
        self.inner.start()
        self._t0_ns = self.clock.now_ns()

    @property
    def exhausted(self) -> bool:
        return self.inner.exhausted

    def stop(self) -> None:
        self.inner.stop()

    def active(self, t_s: float) -> Segment | None:
        for seg in self.segments:
            if seg.start_s <= t_s < seg.end_s:
                return seg
        return None

    def read(self, timeout_s: float) -> list:
        chunks = self.inner.read(timeout_s)
        seg = self.active((self.clock.now_ns() - self._t0_ns) / 1e9)
        if seg is None:
            return chunks
        if seg.kind == "gap":
            return []
        return [replace(c, values=self._corrupt(seg, np.array(c.values, np.float32)))
                for c in chunks]

    def _corrupt(self, seg: Segment, x: np.ndarray) -> np.ndarray:
        a = np.float32(min(seg.amplitude_uV, FLOAT32_MAX))
        if seg.kind == "saturate":
            return np.where(x >= 0, a, -a).astype(np.float32)
        if seg.kind == "noise":
            return (self.rng.uniform(-1.0, 1.0, x.shape) * float(a)).astype(np.float32)
        if seg.kind == "nan":
            x[self.rng.random(x.shape) < 0.5] = np.nan
            return x
        if seg.kind == "inf":
            x[self.rng.random(x.shape) < 0.5] = np.inf
            x[self.rng.random(x.shape) < 0.2] = -np.inf
            return x
        if seg.kind == "channel_nan":
            x[:, 0] = np.nan
            return x
        raise ValueError(seg.kind)
