"""Classic myoelectric features (RMS and waveform length) for the ridge baseline.

Computed from cumulative sums, so a whole session and a streaming buffer use the same code and
give the same numbers: `x` carries its own history (zeros where none exists).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RidgeFeatureSpec:
    """window_samples: RMS/WL window; lags × lag_samples: how far back the stacked copies go."""

    window_samples: int = 100
    lags: int = 4
    lag_samples: int = 50

    @property
    def history_samples(self) -> int:
        """Samples before a frame's end that its features read (plus one for the first diff)."""
        return self.window_samples + (self.lags - 1) * self.lag_samples + 1

    def dim(self, channels: int) -> int:
        return 2 * channels * self.lags


def ridge_penalty_note(alpha: float, folds: str | None) -> str:
    """How a ridge baseline's L2 penalty came about, for reports and the train summary."""
    return f"penalty {alpha:g}" + (f" (cross-validated: {folds})" if folds else " (fixed)")


def rms_wl_features(x: np.ndarray, ends: np.ndarray, spec: RidgeFeatureSpec) -> np.ndarray:
    """Features `(m, 2·C·lags)` for frames ending (exclusive) at sample indices `ends (m,)` of
    `x (n, C)`; requires ends ≥ spec.history_samples (prepend zeros for missing history)."""
    x = np.asarray(x, dtype=np.float64)
    ends = np.asarray(ends, dtype=np.int64)
    if ends.size and ends.min() < spec.history_samples:
        raise ValueError("ends must leave history_samples of history in x")
    c = x.shape[1]
    sq = np.concatenate([np.zeros((1, c)), np.cumsum(x * x, axis=0)])
    dif = np.abs(np.diff(x, axis=0, prepend=x[:1]))
    dif[0] = 0.0
    dl = np.concatenate([np.zeros((1, c)), np.cumsum(dif, axis=0)])
    w = spec.window_samples
    parts = []
    for lag in range(spec.lags):
        e = ends - lag * spec.lag_samples
        rms = np.sqrt(np.maximum(sq[e] - sq[e - w], 0.0) / w)
        wl = (dl[e] - dl[e - w]) / w
        parts += [np.log(rms + 1e-3), np.log(wl + 1e-3)]
    return np.concatenate(parts, axis=1)
