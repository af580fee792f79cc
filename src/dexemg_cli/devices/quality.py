"""EMG signal quality over a short window: RMS, saturation and mains pickup per channel.

One definition for every live view (the record panel and the teleop panel), so a channel reads
the same wherever it is shown. Runs at panel rate, not per sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAINS_HZ = (50.0, 60.0)
MAINS_HARMONICS = (1, 2, 3)
MIN_SAMPLES = 64  # below this the spectrum cannot separate mains from EMG
FULL_SCALE_MARGIN = 0.99  # a sample at or above this share of the full scale counts as clipped
PLATEAU_SHARE = 0.01  # without a full scale: a signal touches its peak once; a clipped one sits


@dataclass(frozen=True)
class EmgQuality:
    """Per-channel health of one window of EMG.

    rms_uV: RMS about the channel mean (an offset is not EMG); saturation: share of samples
    clipped (at the ADC full scale when known, else sitting on a plateau at the channel's own
    peak); mains_hz: the mains frequency that dominates (NaN when the window is too short);
    mains_fraction: share of the channel's power within ±1.5 spectral bins of that frequency
    and its 2nd and 3rd harmonics.
    """

    rms_uV: np.ndarray  # (C,)
    saturation: np.ndarray  # (C,)
    mains_hz: float
    mains_fraction: np.ndarray  # (C,)


def _saturation(x: np.ndarray, rms: np.ndarray, full_scale_uV: float | None) -> np.ndarray:
    magnitude = np.abs(x)
    if full_scale_uV:
        return np.mean(magnitude >= FULL_SCALE_MARGIN * full_scale_uV, axis=0)
    peak = magnitude.max(axis=0)
    share = np.mean(magnitude >= 0.999 * peak, axis=0)
    return np.where((share > PLATEAU_SHARE) & (rms > 0) & (peak > 0), share, 0.0)


def emg_quality(samples_uV: np.ndarray, rate_hz: float,
                full_scale_uV: float | None = None) -> EmgQuality:
    """Quality of a window (n, C) of EMG in µV, oldest sample first."""
    x = np.asarray(samples_uV, dtype=np.float64)
    n, c = x.shape
    centred = x - x.mean(axis=0)
    rms = np.sqrt(np.mean(centred**2, axis=0))
    saturation = _saturation(x, rms, full_scale_uV)
    mains_hz, mains = float("nan"), np.full(c, np.nan)
    if n >= MIN_SAMPLES and rate_hz > 2 * MAINS_HZ[-1]:
        power = np.abs(np.fft.rfft(centred * np.hanning(n)[:, None], axis=0)) ** 2
        freqs = np.fft.rfftfreq(n, 1.0 / rate_hz)
        half_band_hz = 1.5 * rate_hz / n
        total = power[1:].sum(axis=0)
        shares = []
        for base in MAINS_HZ:
            mask = np.zeros(len(freqs), bool)
            for k in MAINS_HARMONICS:
                if base * k < rate_hz / 2:
                    mask |= np.abs(freqs - base * k) <= half_band_hz
            with np.errstate(invalid="ignore", divide="ignore"):
                shares.append(np.where(total > 0, power[mask].sum(axis=0) / total, 0.0))
        pick = int(np.argmax([s.sum() for s in shares]))
        mains_hz, mains = MAINS_HZ[pick], shares[pick]
    return EmgQuality(rms, saturation, mains_hz, mains)
