"""Classic myoelectric features (RMS and waveform length) for the ridge baseline.

Computed from cumulative sums, so a whole session and a streaming buffer use the same code and
give the same numbers: `x` carries its own history (zeros where none exists).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexemg_cli.errors import DexemgError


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


# The causal pre-processing a practitioner applies before the envelope: a high-pass that takes
# out motion artefacts, electrode drift and baseline wander (surface EMG has little power
# below 20 Hz). Stored in a ridge checkpoint as second-order sections, so training, `eval` and
# `teleop` filter with the same numbers; checkpoints without it are decoded unfiltered.
HIGHPASS_ORDER = 2


def highpass_config(cutoff_hz: float, rate_hz: float, order: int = HIGHPASS_ORDER) -> dict:
    """A Butterworth high-pass as checkpoint data: order, cutoff and its `sos (S, 6)` list."""
    from scipy.signal import butter

    if not 0.0 < cutoff_hz < rate_hz / 2:
        raise DexemgError(f"ridge high-pass cutoff {cutoff_hz} Hz must lie between 0 and "
                          f"{rate_hz / 2:g} Hz (half the EMG rate); set [ridge] highpass_hz")
    sos = butter(order, cutoff_hz, btype="highpass", fs=rate_hz, output="sos")
    return {"kind": "butterworth", "order": int(order), "cutoff_hz": float(cutoff_hz),
            "sos": sos.tolist()}


class CausalHighPass:
    """The stored high-pass, run causally with carried state: filtering a session at once and
    in any chunks of it gives the same samples (each starts from rest, zero state)."""

    def __init__(self, config: dict, channels: int) -> None:
        self.sos = np.asarray(config["sos"], np.float64).reshape(-1, 6)
        self.channels = channels
        self.reset()

    def reset(self) -> None:
        self._zi = np.zeros((self.sos.shape[0], 2, self.channels))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Filter the next samples `x (n, C)` → `(n, C)` float64."""
        from scipy.signal import sosfilt

        x = np.asarray(x, np.float64)
        if x.shape[0] == 0:
            return x
        y, self._zi = sosfilt(self.sos, x, axis=0, zi=self._zi)
        return y
